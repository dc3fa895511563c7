//! What leaders send each other: the aggregator's plan (`…/plan`) and each leader's solution
//! of the subgraphs it serves (`…/subgraph/<NNNN>`), both under the issuing aggregator's term.

use serde::{Deserialize, Serialize};

use super::poses::WirePose;
pub use super::term::Term;

/// The partition of the swarm into subgraphs, issued by the aggregator. Subgraph `k`'s core
/// members are `core[k]`; `halo[k]` are neighbours it also solves, shared with the subgraphs
/// that own them, so that solutions can be stitched.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub term: Term,
    pub round: u64,
    pub core: Vec<Vec<String>>,
    pub halo: Vec<Vec<String>>,
}

/// A leader's solution of one subgraph for one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SubgraphSolution {
    /// The plan this subgraph belongs to.
    pub plan: Term,
    pub leader: String,
    pub subgraph: u32,
    pub round: u64,
    /// Earliest publication time of the batches used (µs since the Unix epoch).
    pub oldest_sent_unix_us: u64,
    pub solve_us: u64,
    pub poses: Vec<WirePose>,
    /// Every node's frame is levelled by its IMU (roll and pitch known): the subgraph's frame
    /// differs from the world's by a yaw and a translation only.
    pub levelled: bool,
    /// The fused measurements between this subgraph's core and the nodes other subgraphs own
    /// (its halo): what the aggregator stitches the subgraphs' frames through.
    pub critical: Vec<CriticalEdge>,
}

/// One measured link between a core node of a subgraph (`from`) and a node another subgraph
/// owns (`to`), fused over the solve's window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriticalEdge {
    pub from: String,
    pub to: String,
    pub range_m: f64,
    pub range_std_m: f64,
    /// `from`'s angle of arrival of `to` (a unit vector in `from`'s body frame), and `to`'s of
    /// `from`.
    pub bearing_from: Option<WireBearing>,
    pub bearing_to: Option<WireBearing>,
}

/// An angle of arrival as a unit vector in the observer's body frame, with its standard
/// deviation (rad).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireBearing {
    pub u_body: [f64; 3],
    pub std_rad: f64,
}
