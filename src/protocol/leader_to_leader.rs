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
}
