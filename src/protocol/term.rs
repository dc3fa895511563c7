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

/// How far beyond the newest epoch a receiver has seen a term's epoch may be: epochs grow by one
/// per take-over, and a forged `u64::MAX` would outrank (or, for an agent, lock out) every later
/// aggregator.
pub const EPOCH_STEP: u64 = 1024;

impl Term {
    /// Whether this term's epoch is at most [`EPOCH_STEP`] beyond `newest_epoch`.
    pub fn within_step_of(&self, newest_epoch: u64) -> bool {
        self.epoch <= newest_epoch.saturating_add(EPOCH_STEP)
    }
}
