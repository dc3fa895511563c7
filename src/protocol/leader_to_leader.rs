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
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
    pub critical: Vec<FusedEdge>,
    /// Core nodes this leader has not heard from for its `silent_rounds`: the aggregator,
    /// which does not hear them, reports them lost.
    pub silent: Vec<String>,
    /// Edges the subgraph's core measured in this round (a link across a boundary is counted by
    /// the side of its lower id) and their schedule length under the latency model.
    pub round_edges: u32,
    pub round_latency_ms: f64,
    /// Every link this leader has seen measured, on every `links_every_solves`-th solve: what
    /// the aggregator, which hears only its own subgraphs, partitions the swarm from.
    pub links: Option<SeenLinks>,
    /// The subgraph's fused network as this solve saw it, on the same solves as `links`: what
    /// the aggregator, which does not hear the measurements, checks the whole map's basin on.
    pub network: Option<SubgraphNetwork>,
}

/// A subgraph's network as its leader fused it: every edge with an end in its core (an edge to
/// a halo node is its neighbour's too), and its core's anchors and IMU attitudes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SubgraphNetwork {
    pub edges: Vec<FusedEdge>,
    /// (node, position, std_m): 0 for a surveyed anchor.
    pub anchors: Vec<(String, [f64; 3], f64)>,
    /// (node, roll, pitch).
    pub attitudes: Vec<(String, f64, f64)>,
}

/// Links seen measured: node ids and undirected links between them as index pairs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SeenLinks {
    pub ids: Vec<String>,
    pub pairs: Vec<(u32, u32)>,
}

/// One measured link fused over a solve's window: as a critical edge, between a core node of a
/// subgraph (`from`) and a node another subgraph owns (`to`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FusedEdge {
    pub from: String,
    pub to: String,
    pub range_m: f64,
    pub range_std_m: f64,
    /// `Some(false)` when a report flagged it NLOS; how many of its reports did, of how many.
    pub los: Option<bool>,
    pub nlos_reports: u32,
    pub reports: u32,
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
