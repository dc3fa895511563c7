//! A leader candidate of the semi-distributed runtime (Locate3D), and, when elected, the
//! aggregator.
//!
//! Agents publish one measurement batch per node and round; the aggregator (the lowest live
//! leader id) partitions the swarm into subgraphs with a halo of shared nodes ([`partition`]);
//! subgraph `k` is served by the `k mod n`-th live leader in id order, a rule every process
//! evaluates from the same liveliness view. Once planned, each batch goes under the keys of the
//! subgraphs that solve it, and each leader hears only the subgraphs it serves
//! ([`LeaderCore::hearing`]); leaders solve their subgraphs (in parallel, warm-started from the
//! last map) and publish their solutions with the critical edges across their boundaries (and,
//! now and then, the links and the network they have seen, which the aggregator partitions and
//! checks the whole map's basin on: [`basin`]); the aggregator stitches them into one frame
//! through their shared nodes and critical edges ([`stitch`]: one rigid transform per subgraph)
//! and publishes the pose table.
//!
//! [`LeaderCore`] is the state machine: it takes messages, liveliness changes and clock readings
//! (µs since the Unix epoch) and returns what to publish, free of I/O. [`process`] runs it over
//! any [`swarmloc::transport::Transport`] (the in-memory bus of the tests, or zenoh), and [`run`]
//! is the `swarmloc-leader` process: its arguments, zenoh, shared memory and recording.

// Numeric kernels index several parallel arrays by node; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod admission;
mod aggregation;
pub mod basin;
pub mod config;
mod core;
mod election;
pub mod links;
pub mod partition;
pub mod process;
pub mod run;
mod selection;
mod solving;
pub mod stitch;
#[cfg(test)]
mod tests;
pub mod window;

pub use crate::core::{LeaderCore, LeaderCounters};
pub use config::LeaderConfig;

use swarmloc::protocol::wire::{MeasBatch, PoseTable};

/// What the state machine asks of the process that runs it.
#[derive(Clone, Debug)]
pub enum Output {
    /// Put `bytes` (an encoded wire message) on `key`.
    Publish { key: String, bytes: Vec<u8> },
    /// The aggregator's new pose table, for the local shared-memory service and recording.
    Table(PoseTable),
    /// A measurement batch was accepted (for recording).
    Handled(MeasBatch),
    /// Work to run off the state machine's thread; its result goes back to
    /// [`LeaderCore::on_basin_result`].
    Job(Box<basin::BasinJob>),
}
