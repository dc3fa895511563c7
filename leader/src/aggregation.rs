//! The aggregator's table: the subgraph solutions stitched, the whole map refined from the last
//! one, the basin checks' results adopted, and the pose table published.

use crate::basin::*;
use crate::core::*;
use crate::solving::*;
use crate::stitch::*;
use crate::Output;
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use swarmloc::model::network::Network;
use swarmloc::protocol::wire::{Message, PoseTable, SubgraphSolution, WirePose};
use swarmloc::solve::levelled::Analysis;
use swarmloc::solve::SolverConfig;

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
        let all_in = (0..plan.core.len() as u32).all(|k| self.solutions.get(&k).is_some_and(|s| s.round >= newest));
        let waited = self
            .first_solution_us
            .get(&newest)
            .is_some_and(|&t| now_us >= t.saturating_add(2 * self.cfg.collect_ms * 1000));
        if !all_in && !waited {
            return;
        }
        let t_stitch = self.clock.now_s();
        let sols: Vec<&SubgraphSolution> = self.solutions.values().collect();
        let owner: HashMap<&str, u32> =
            plan.core.iter().enumerate().flat_map(|(k, c)| c.iter().map(move |n| (n.as_str(), k as u32))).collect();
        let stitched = stitch(&sols, &owner);
        let oldest = sols.iter().filter(|s| s.round == newest).map(|s| s.oldest_sent_unix_us).min().unwrap_or(0);
        // refine the whole map on every node's latest batch
        let members = self.window.heard_sorted();
        let refine_cfg = self.warm_cfg(true);
        // one subgraph over every node, solved here from the previous map with the final map's
        // settings: that solve is the whole map's refinement, and refining it again from the
        // same prior would double the work per table (at 1,000 nodes, a few hundred ms)
        let planned: HashSet<&str> = plan.core.iter().chain(&plan.halo).flatten().map(String::as_str).collect();
        let whole_map = plan.core.len() == 1
            && sols.len() == 1
            && sols[0].leader == self.id
            && self.basin.is_none()
            && members.iter().all(|m| planned.contains(m.as_str()));
        // the whole map's network of this tick: the refinement's, and a basin check's when one
        // is due (built once for both, unless the prior filter changed it: a check judges the
        // map, so it gets every angle)
        let mut whole_net: Option<Network> = None;
        let mut whole_net_filtered = false;
        let mut poses = if whole_map {
            let p = sols[0].poses.clone();
            self.counters.whole_map_tables += 1;
            p
        } else {
            // refine the stitched map, the previous map and a basin check's result when one
            // came back; the lowest cost wins (warm subgraph solutions can drift where a
            // subgraph is weakly connected inside; the previous map keeps a good basin). The
            // stitched map almost never beats the previous one by the margin below (campus,
            // 2 leaders: 2 of 254 tables; building, 3 leaders: 1 of 402), so it competes every
            // `stitch_every_tables` tables, and whenever the previous map lacks a node
            let had_prior = !self.prior.is_empty();
            let prior_covers = members.iter().all(|m| self.prior.contains_key(m));
            self.tables_since_stitched += 1;
            let with_stitched =
                !had_prior || !prior_covers || self.tables_since_stitched >= self.cfg.stitch_every_tables.max(1);
            let mut starts = Vec::new();
            if with_stitched {
                self.tables_since_stitched = 0;
                starts.push(stitched);
            }
            if had_prior {
                starts.push(std::mem::take(&mut self.prior));
            }
            starts.extend(self.basin.take());
            let mut built = self.window.network(&members, self.window_start()).0;
            // the previous map when there is one (the rounds' prior), else the stitched one
            let reference = &starts[usize::from(had_prior && with_stitched)];
            let dropped = drop_impossible_bearings(&mut built, reference, self.prior_fov_limit_rad());
            self.counters.prior_dropped_bearings += dropped as u64;
            whole_net_filtered = dropped > 0;
            let net = &*whole_net.insert(built);
            // each start keeps the analysis of its slot (stitched, previous map, basin check):
            // the whole map's pattern changes little from table to table
            let mut analyses = std::mem::take(&mut self.stitch_analyses);
            analyses.resize_with(starts.len(), Analysis::for_sequence);
            let mut refined: Vec<(Vec<WirePose>, f64)> = starts
                .par_iter()
                .zip(analyses.par_iter_mut())
                .map(|(s, a)| solve_network(net, s, &refine_cfg, None, Start::Warm, Some(a)))
                .collect();
            self.stitch_analyses = analyses;
            // the stitched map must beat the previous map's by `stitch_switch_margin` to replace
            // its basin: NLOS-biased objectives have near-equal minima metres apart, and a
            // stitch of noisy subgraph solutions would otherwise make the map jump between them
            if had_prior && with_stitched {
                refined[0].1 *= 1.0 + self.cfg.stitch_switch_margin;
            }
            // a NaN cost never wins
            let key = |c: f64| if c.is_nan() { f64::INFINITY } else { c };
            let Some((poses, _)) = refined.into_iter().min_by(|a, b| key(a.1).total_cmp(&key(b.1))) else { return };
            poses
        };
        // no pose that is not finite leaves this process (every receiver would drop the table)
        let before = poses.len();
        poses.retain(|p| p.position.iter().all(|v| v.is_finite()));
        if poses.len() < before {
            tracing::warn!(dropped = before - poses.len(), "poses that are not finite left out of the table");
        }
        poses.sort_by(|a, b| a.id.cmp(&b.id));
        carry_std(&mut poses, &mut self.last_std);
        let lost: Vec<String> =
            self.agents.iter().filter(|(_, a)| !a.alive || self.silent(a)).map(|(id, _)| id.clone()).collect();
        let (edges, latency) = self.round_edges(newest);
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
        let interval = self.basin_interval.max(self.cfg.basin_check_rounds);
        let check_due = self.basin_round.is_none_or(|r| newest >= r.saturating_add(interval));
        if !self.basin_pending && check_due && self.cfg.basin_check_rounds > 0 {
            self.basin_pending = true;
            self.basin_round = Some(newest);
            let net = whole_net
                .take()
                .filter(|_| !whole_net_filtered)
                .unwrap_or_else(|| self.window.network(&members, self.window_start()).0);
            out.push(Output::Job(Box::new(BasinJob {
                round: newest,
                net,
                prior: self.prior.clone(),
                cfg: SolverConfig {
                    large: swarmloc::solve::LargeConfig {
                        repair_passes: self.cfg.basin_repair_passes,
                        ..self.cfg.solver.large.clone()
                    },
                    ..self.cfg.solver.clone()
                },
            })));
        }
        out.drain(..).for_each(emit);
    }

    /// A basin check came back: the next map starts from it, unless it landed in the current
    /// map's basin (see [`same_basin`]), where refining it again would only cost a table — and
    /// the next check waits twice as long (up to `basin_check_max_rounds`).
    pub fn on_basin_result(&mut self, r: BasinResult) {
        self.basin_pending = false;
        if self.aggregating.is_none() {
            return;
        }
        let first = self.cfg.basin_check_rounds;
        if same_basin(&r.poses, &self.prior, self.cfg.basin_adopt_m) {
            self.counters.basin_agreed += 1;
            let costly = r.poses.len() >= self.cfg.solver.large.min_nodes;
            self.basin_interval = if costly {
                (2 * self.basin_interval.max(first)).min(self.cfg.basin_check_max_rounds.max(first))
            } else {
                first
            };
            tracing::debug!(round = r.round, next_in_rounds = self.basin_interval, "basin check agreed with the map");
        } else {
            self.counters.basin_adopted += 1;
            self.basin_interval = first;
            tracing::debug!(round = r.round, nodes = r.poses.len(), "basin check adopted");
            self.basin = Some(r.poses);
        }
    }

    /// Edges measured in `round` and their schedule length under the latency model.
    pub(crate) fn round_edges(&self, round: u64) -> (u32, f64) {
        // that round's batch of each node (newer rounds may have come in since: the window
        // keeps the last few, so the round is looked up, not assumed to be the latest)
        let (names, pairs) = self.window.links(|h| h.iter().rev().find(|b| b.round == round));
        let edges: Vec<(usize, usize)> = pairs.into_iter().collect();
        (edges.len() as u32, swarmloc::rounds::schedule::round_latency_ms(&edges, names.len(), self.cfg.slot_ms))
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
