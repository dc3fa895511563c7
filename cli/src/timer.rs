//! Stage timings and progress of a solve on stderr.

use std::collections::HashMap;
use std::time::{Duration, Instant};
use swarmloc::solve::{Stage, StageObserver};

/// Times stages and prints progress lines once a run has lasted more than two seconds.
pub struct StageTimer {
    start: Instant,
    entered: HashMap<Stage, Instant>,
    pub totals: HashMap<Stage, Duration>,
    verbose_after: Duration,
}

impl StageTimer {
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            entered: HashMap::new(),
            totals: HashMap::new(),
            verbose_after: Duration::from_secs(2),
        }
    }
    pub fn ms(&self, s: Stage) -> f64 {
        self.totals.get(&s).map_or(0.0, |d| d.as_secs_f64() * 1e3)
    }
}

impl Default for StageTimer {
    fn default() -> Self {
        Self::new()
    }
}

impl StageObserver for StageTimer {
    fn enter(&mut self, stage: Stage) {
        self.entered.insert(stage, Instant::now());
    }
    fn leave(&mut self, stage: Stage) {
        if let Some(t) = self.entered.remove(&stage) {
            *self.totals.entry(stage).or_default() += t.elapsed();
        }
    }
    fn step(&mut self, what: &str, done: usize, total: usize, cost: Option<f64>) {
        if self.start.elapsed() > self.verbose_after {
            let cost = cost.map_or(String::new(), |c| format!(", best cost so far {c:.1}"));
            eprintln!("[{:6.1}s]   {what} {done}/{total}{cost}", self.start.elapsed().as_secs_f64());
        }
    }
    fn progress(&mut self, component: usize, components: usize, nodes: usize) {
        if self.start.elapsed() > self.verbose_after {
            eprintln!(
                "[{:6.1}s] solving component {}/{} ({} nodes)",
                self.start.elapsed().as_secs_f64(),
                component + 1,
                components,
                nodes
            );
        }
    }
}
