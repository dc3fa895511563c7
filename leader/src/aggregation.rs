//! The aggregator's table: the subgraph solutions stitched into one frame through their shared
//! nodes and critical edges, the basin checks' results adopted, and the pose table published.

use crate::basin::*;
use crate::core::*;
use crate::stitch::*;
use crate::Output;
use std::collections::HashMap;
use std::sync::Arc;
use swarmloc::protocol::wire::{Message, PoseTable, SubgraphSolution, WirePose};

impl LeaderCore {
    /// The aggregator: stitch the subgraph solutions and publish the map when a round is in.
    pub(crate) fn stitch_due(&mut self, now_us: u64, emit: &mut dyn FnMut(Output)) {
        let Some(plan) = self.plan.clone() else { return };
        let Some(term) = self.aggregating.clone() else { return };
        if self.solutions.is_empty() {
            return;
        }
        let newest = self.solutions.values().map(|s| s.round).max().unwrap_or(0);
        if self.table_round.is_some_and(|r| r >= newest) {
            return;
        }
        // due when every subgraph has reported since the last table, or when the first report
        // since then has waited twice the collection window: leaders solve different rounds at
        // their own pace, so waiting for one round from all of them would rarely end
        let fresh = |s: &SubgraphSolution| self.table_round.is_none_or(|r| s.round > r);
        let all_in = (0..plan.core.len() as u32).all(|k| self.solutions.get(&k).is_some_and(fresh));
        let waited = self
            .solutions
            .iter()
            .filter(|(_, s)| fresh(s))
            .filter_map(|(k, _)| self.solution_arrived_us.get(k))
            .min()
            .is_some_and(|&t| now_us >= t.saturating_add(2 * self.cfg.collect_ms * 1000));
        if !all_in && !waited {
            return;
        }
        let t_stitch = self.clock.now_s();
        let sols: Vec<&SubgraphSolution> = self.solutions.values().collect();
        // which subgraph owns each node: made once per plan
        if !self.owners.as_ref().is_some_and(|(p, _)| Arc::ptr_eq(p, &plan)) {
            let owner: rustc_hash::FxHashMap<String, u32> =
                plan.core.iter().enumerate().flat_map(|(k, c)| c.iter().map(move |n| (n.clone(), k as u32))).collect();
            self.owners = Some((plan.clone(), owner));
        }
        let owner = &self.owners.as_ref().expect("made above").1;
        let stitched = stitch(&sols, owner, &self.cfg.stitch);
        let oldest = sols.iter().filter(|s| s.round == newest).map(|s| s.oldest_sent_unix_us).min().unwrap_or(0);
        let mut poses = stitched.poses;
        // a whole-map check that found another basin: its map is this table's where it places
        // a node (the next solves start from it), the stitch's where it does not
        if let Some(basin) = self.basin.take() {
            for p in &mut poses {
                if let Some(b) = basin.get(&p.id) {
                    p.set_pose(b);
                }
            }
        }
        let stitch_us = (self.clock.ms_since(t_stitch) * 1e3) as u64;
        self.counters.record_stitch(stitch_us);
        tracing::debug!(
            round = newest,
            subgraphs = sols.len(),
            solved = stitched.solved,
            isolated = stitched.isolated,
            shared = stitched.shared,
            critical = stitched.critical,
            iterations = stitched.iterations,
            cost_start = stitched.cost_start,
            cost_end = stitched.cost_end,
            stitch_us,
            "stitched"
        );
        // no pose that is not finite leaves this process (every receiver would drop the table)
        let before = poses.len();
        poses.retain(|p| p.position.iter().all(|v| v.is_finite()));
        if poses.len() < before {
            tracing::warn!(dropped = before - poses.len(), "poses that are not finite left out of the table");
        }
        // (in id order: the stitch's)
        carry_std(&mut poses, &mut self.last_std);
        // lost: its token is gone, or its leader has not heard from it for `silent_rounds` (this
        // process hears only the nodes of its own subgraphs and those no plan names)
        let reported: std::collections::HashSet<&str> =
            sols.iter().flat_map(|s| &s.silent).map(String::as_str).collect();
        let lost: Vec<String> = self
            .agents
            .iter()
            .filter(|(id, a)| {
                let heard_here = owner.get(*id).is_none_or(|&k| self.leader_of(k) == Some(&self.id));
                !a.alive || reported.contains(id.as_str()) || (heard_here && self.silent(a))
            })
            .map(|(id, _)| id.clone())
            .collect();
        // the edges each subgraph's core measured, and the longest subgraph's schedule (they
        // measure side by side)
        let edges = sols.iter().map(|s| s.round_edges).sum();
        let latency = sols.iter().map(|s| s.round_latency_ms).fold(0.0, f64::max);
        let table = PoseTable {
            term,
            round: newest,
            t: self.window.newest_batches().map(|b| b.t).fold(0.0, f64::max),
            oldest_sent_unix_us: oldest,
            published_unix_us: now_us,
            poses,
            lost,
            round_latency_ms: latency,
            edges,
        };
        self.table_round = Some(newest);
        tracing::debug!(round = newest, ms = self.clock.ms_since(t_stitch), "table");
        self.counters.tables += 1;
        self.prior = table.poses.iter().map(|p| (p.id.clone(), p.prior())).collect();
        self.prior_term = table.term.clone();
        // the local shared-memory table first, handed over before the zenoh streams are
        // encoded: its readers get the latency the runtime promises
        emit(Output::Table(table.clone()));
        let mut out = Vec::new();
        let out = &mut out;
        self.publish(self.keys.poses(), &Message::Poses(table.clone()), out);
        if self.cfg.per_node_poses {
            // one pose each under the table's header (not a copy of the whole table per node)
            let header = PoseTable { poses: Vec::new(), lost: Vec::new(), ..table.clone() };
            for p in &table.poses {
                let single = PoseTable { poses: vec![p.clone()], ..header.clone() };
                self.publish(self.keys.pose(&p.id), &Message::Poses(single), out);
            }
        }
        self.check_map_basin(newest, out);
        out.drain(..).for_each(emit);
    }

    /// A basin check of the whole map, when one is due (as a subgraph's, see `check_basin`),
    /// none is out, the plan has several subgraphs (one subgraph's check is the whole map's)
    /// and every subgraph's leader has reported its network.
    fn check_map_basin(&mut self, round: u64, out: &mut Vec<Output>) {
        let Some(plan) = &self.plan else { return };
        let first = self.cfg.basin_check_rounds;
        let b = &self.map_basin;
        if first == 0 || plan.core.len() < 2 || b.pending {
            return;
        }
        if b.round.is_some_and(|r| round < r.saturating_add(b.interval.max(first))) {
            return;
        }
        if (0..plan.core.len() as u32).any(|k| !self.reported_networks.contains_key(&k)) {
            return;
        }
        let parts: Vec<_> = self.reported_networks.values().collect();
        let net = whole_network(&parts);
        self.map_basin.pending = true;
        self.map_basin.round = Some(round);
        let cfg = self.basin_cfg();
        out.push(Output::Job(Box::new(BasinJob { subgraph: WHOLE_MAP, round, net, prior: self.prior.clone(), cfg })));
    }

    /// A basin check came back: the subgraph's next solve starts from it when it found another,
    /// better basin (see [`adopts`]); else solving from it would only repeat the map — and the subgraph's next check waits twice as long (up to
    /// `basin_check_max_rounds`).
    pub fn on_basin_result(&mut self, r: BasinResult) {
        if r.subgraph == WHOLE_MAP {
            return self.on_map_basin(r);
        }
        let serving = self.plan.as_ref().is_some_and(|p| (r.subgraph as usize) < p.core.len())
            && self.leader_of(r.subgraph) == Some(&self.id);
        let first = self.cfg.basin_check_rounds;
        let max = self.cfg.basin_check_max_rounds.max(first);
        let agreed = !adopts(&r, &self.prior, self.cfg.basin_adopt_margin, self.cfg.basin_adopt_m);
        let Some(b) = self.basins.get_mut(&r.subgraph) else { return };
        b.pending = false;
        if !serving {
            return;
        }
        if agreed {
            self.counters.basin_agreed += 1;
            b.interval = (2 * b.interval.max(first)).min(max);
            tracing::debug!(
                subgraph = r.subgraph,
                round = r.round,
                next_in_rounds = b.interval,
                "basin check agreed with the map"
            );
        } else {
            self.counters.basin_adopted += 1;
            b.interval = first;
            tracing::debug!(subgraph = r.subgraph, round = r.round, nodes = r.poses.len(), "basin check adopted");
            b.found = Some(r.poses);
        }
    }

    /// The aggregator's whole-map check came back: its map, moved onto the current one's
    /// frame, is the next table's if it found another, better basin (see [`adopts`]).
    fn on_map_basin(&mut self, r: BasinResult) {
        self.map_basin.pending = false;
        if self.aggregating.is_none() {
            return;
        }
        let first = self.cfg.basin_check_rounds;
        let max = self.cfg.basin_check_max_rounds.max(first);
        let b = &mut self.map_basin;
        if !adopts(&r, &self.prior, self.cfg.basin_adopt_margin, self.cfg.basin_adopt_m) {
            self.counters.map_basin_agreed += 1;
            b.interval = (2 * b.interval.max(first)).min(max);
            tracing::debug!(round = r.round, next_in_rounds = b.interval, "whole-map basin check agreed with the map");
        } else {
            self.counters.map_basin_adopted += 1;
            b.interval = first;
            tracing::debug!(round = r.round, nodes = r.poses.len(), "whole-map basin check adopted");
            self.basin = Some(onto_map(&r.poses, &self.prior));
        }
    }
}

/// A table's poses without a fresh `std_m` take their node's last one (see
/// `uncertainty_every_tables`); those with one update it.
pub(crate) fn carry_std(poses: &mut [WirePose], last: &mut HashMap<String, f64>) {
    for p in poses {
        match p.std_m {
            Some(s) => {
                last.insert(p.id.clone(), s);
            }
            None => p.std_m = last.get(&p.id).copied(),
        }
    }
}
