//! swarmloc — localization of UWB swarms from peer-to-peer ranges and angles of arrival.
//!
//! Data flow: [`format`](mod@format) (interchange records) → [`network`] (fused edges, angle filter) →
//! [`orientation`] → [`solver`] (init, joint refinement; [`mds`] for range-only) → poses,
//! scored by [`eval`] against [`sim`] truth and bounded by [`crlb`].
//! The math modules are pure: no files, clocks or network.

// Numeric kernels index several parallel arrays by node; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod bench;
pub mod cli;
pub mod crlb;
pub mod eval;
pub mod format;
pub mod geometry;
pub mod io;
pub mod large;
pub mod launch;
pub mod mds;
pub mod mst;
pub mod network;
pub mod orientation;
pub mod plot;
pub mod process;
pub mod report;
pub mod rigidity;
pub mod robust;
pub mod rounds;
pub mod runtime;
pub mod scale;
pub mod schedule;
pub mod selfloc;
pub mod sim;
pub mod solver;
pub mod sparse;
pub mod tiles;
pub mod tracking;
pub mod transport;
