//! What a leader sends the nodes it serves: the peers to measure, on
//! `swarmloc/<swarm>/schedule/<node>`.

use serde::{Deserialize, Serialize};

use super::term::Term;
/// The peers a node is to measure from `round` on (`None`: every peer it can reach), as its
/// leader selected them (Locate3D's Algorithm 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    pub term: Term,
    pub round: u64,
    pub node: String,
    pub peers: Option<Vec<String>>,
    /// Appended: in rounds that are a multiple of this the node measures every peer it can
    /// reach (0: never), so links that appear are found; the same rounds in every node.
    pub full_every_rounds: u64,
}
