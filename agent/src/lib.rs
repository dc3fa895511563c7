//! The agent of the runtime: one process per swarm node, or per group of simulated nodes. Each
//! round it publishes what its nodes measured (from a simulated radio, a recorded log, or a
//! device driver on stdin), and it follows the schedules its leaders send: which peers each
//! node is to measure.
//!
//! [`AgentCore`] is the state machine, free of I/O; [`process`] runs it over any
//! [`swarmloc::transport::Transport`]; [`run`] is the `swarmloc-agent` process (arguments,
//! sources, zenoh).

pub mod core;
pub mod process;
pub mod run;

pub use crate::core::{log_nodes, replay_rounds, AgentConfig, AgentCore, Source};

use swarmloc::model::format::PoseRecord;

/// What the state machine asks of the process that runs it.
#[derive(Clone, Debug)]
pub enum Output {
    /// Put `bytes` (an encoded wire message) on `key`.
    Publish { key: String, bytes: Vec<u8> },
    /// A pose of one of this agent's own nodes arrived (printed or forwarded).
    OwnPose(PoseRecord),
    /// What the device driver of a node on the stdin source is to measure from `round` on
    /// (`None`: every peer it reaches), each time that changes (a new schedule, a full round).
    DriverSchedule { node: String, round: u64, peers: Option<Vec<String>> },
}
