//! What the aggregator publishes for everyone: the stitched pose table of each round
//! (`…/poses`) and each node's pose (`…/pose/<node>`).

use serde::{Deserialize, Serialize};

use super::term::Term;

/// One node's estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WirePose {
    pub id: String,
    pub position: [f64; 3],
    /// Full orientation as a unit quaternion (w, x, y, z), when the yaw is observable.
    pub rotation: Option<[f64; 4]>,
    /// IMU roll and pitch when the rotation is not known.
    pub roll_pitch: Option<(f64, f64)>,
    pub std_m: Option<f64>,
    pub subgraph: u32,
    pub anchored: bool,
}

impl WirePose {
    /// A pose at `position` and nothing else known (no rotation, attitude or `std_m`; subgraph
    /// 0, not anchored).
    pub fn at(id: String, position: [f64; 3]) -> Self {
        Self { id, position, rotation: None, roll_pitch: None, std_m: None, subgraph: 0, anchored: false }
    }
}

/// The stitched map of the swarm for one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseTable {
    pub term: Term,
    pub round: u64,
    pub t: f64,
    pub oldest_sent_unix_us: u64,
    /// The aggregator's clock at the start of the tick that stitched the table (before that
    /// tick's solves; the shared-memory header stamps its own publication).
    pub published_unix_us: u64,
    pub poses: Vec<WirePose>,
    /// Nodes whose agent left (liveliness token gone) or went silent.
    pub lost: Vec<String>,
    /// The schedule's length this round under the latency model (ms).
    pub round_latency_ms: f64,
    pub edges: u32,
}
