//! Time as the solver sees it. A solve is handed a [`Clock`] and reads nothing else: the
//! `[large] time_budget_s` deadline and the debug log's stage timings come from it, so a solve
//! under a budget is replayed exactly by a [`ScriptedClock`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// A source of time for the solver.
pub trait Clock: Send + Sync {
    /// Seconds since an origin of the clock's choosing; only differences are used.
    fn now_s(&self) -> f64;

    /// Milliseconds since `since_s` (a reading of this clock), for the debug log.
    fn ms_since(&self, since_s: f64) -> f64 {
        (self.now_s() - since_s) * 1e3
    }
}

/// The system's monotonic clock, counted from its creation.
#[derive(Debug)]
pub struct WallClock {
    origin: Instant,
}

impl Default for WallClock {
    fn default() -> Self {
        Self { origin: Instant::now() }
    }
}

impl Clock for WallClock {
    fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }
}

/// A clock that moves on by `step_s` each time it is read: the same solve reads it at the same
/// points, so it sees the same times and stops where it stopped before. (Tiles solved on
/// several threads read it in an order that varies; there it is only as repeatable as that
/// order.)
#[derive(Debug)]
pub struct ScriptedClock {
    step_s: f64,
    readings: AtomicU64,
}

impl ScriptedClock {
    pub fn new(step_s: f64) -> Self {
        Self { step_s, readings: AtomicU64::new(0) }
    }

    /// How often the clock has been read.
    pub fn readings(&self) -> u64 {
        self.readings.load(Ordering::Relaxed)
    }
}

impl Clock for ScriptedClock {
    fn now_s(&self) -> f64 {
        self.readings.fetch_add(1, Ordering::Relaxed) as f64 * self.step_s
    }
}

/// A solve's `[large] time_budget_s`, counted from when it was made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deadline {
    /// The clock's reading at which the budget is spent (s).
    pub at_s: f64,
    /// The budget it came from (s).
    pub budget_s: f64,
}

impl Deadline {
    /// `budget_s` from now on `clock`, when there is one (negative taken as 0, NaN or
    /// infinite as none to speak of).
    pub fn after(budget_s: Option<f64>, clock: &dyn Clock) -> Option<Self> {
        Self::from(budget_s, clock.now_s())
    }

    /// `budget_s` from the clock's reading `start_s`, as [`Deadline::after`].
    pub fn from(budget_s: Option<f64>, start_s: f64) -> Option<Self> {
        budget_s.map(|s| {
            let s = if s.is_finite() { s.max(0.0) } else { 1e9 };
            Self { at_s: start_s + s, budget_s: s }
        })
    }

    /// Seconds left at `now_s` (0 once past).
    pub fn left_s(&self, now_s: f64) -> f64 {
        (self.at_s - now_s).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scripted_clock_steps_at_each_reading() {
        let c = ScriptedClock::new(0.5);
        assert_eq!((c.now_s(), c.now_s(), c.now_s()), (0.0, 0.5, 1.0));
        assert_eq!(c.readings(), 3);
        let d = Deadline::after(Some(1.0), &c).unwrap();
        assert_eq!((d.at_s, d.left_s(2.0), d.left_s(2.5)), (2.5, 0.5, 0.0));
        assert_eq!(Deadline::after(None, &c), None);
    }
}
