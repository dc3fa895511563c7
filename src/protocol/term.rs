//! The aggregator's authority: every plan, schedule and pose table carries the term it was
//! issued under.

use serde::{Deserialize, Serialize};

/// Who issued a plan or a pose table: the aggregator's id and its epoch (incremented at each
/// take-over). Consumers keep the highest term they have seen and drop older ones, so a
/// deposed aggregator cannot overwrite its successor.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, Default)]
pub struct Term {
    pub epoch: u64,
    pub leader: String,
}
