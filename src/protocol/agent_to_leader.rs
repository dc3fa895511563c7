//! What agents send leaders: each round's measurements, one batch per node (or one bundle per
//! agent process hosting several nodes), on `swarmloc/<swarm>/meas/…`.

use serde::{Deserialize, Serialize};

/// One two-way exchange as reported by the batch's node (SPEC `range` fields). On the wire
/// the peer and then the report's fields in order, as if flat (bincode has no nesting).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireRange {
    pub to: String,
    pub report: crate::model::network::RangeReport,
}

/// Everything one node measured in one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasBatch {
    pub node: String,
    pub round: u64,
    /// Measurement time, seconds since the swarm's epoch.
    pub t: f64,
    /// Wall clock at publication (µs since the Unix epoch), for end-to-end latency.
    pub sent_unix_us: u64,
    /// IMU roll and pitch, when the node has one.
    pub attitude: Option<(f64, f64)>,
    /// Known position (x, y, z) and its standard deviation, for a static anchor.
    pub anchor: Option<([f64; 3], Option<f64>)>,
    pub ranges: Vec<WireRange>,
}

/// One round's batches of the nodes one agent process hosts, published on
/// `…/meas/<host>` (see [`super::keys`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasBundle {
    pub host: String,
    pub batches: Vec<MeasBatch>,
}
