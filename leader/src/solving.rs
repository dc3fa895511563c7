//! The subgraphs a leader serves: when a round is complete, the window of measurements it
//! fuses, the warm solve from the latest map, and the prior angle filter.

use crate::basin::BasinJob;
use crate::core::*;
use crate::window::MeasWindow;
use crate::Output;
use rayon::prelude::*;
use std::collections::{BTreeSet, HashMap, HashSet};
use swarmloc::model::geometry::{Mat3, Vec3};
use swarmloc::model::network::Network;
use swarmloc::protocol::leader_to_leader::{FusedEdge, SeenLinks, SubgraphNetwork, WireBearing};
use swarmloc::protocol::wire::{Message, Plan, SubgraphSolution, WirePose};
use swarmloc::solve::levelled::Analysis;
use swarmloc::solve::{self, Options, PriorPose, Quiet, SolverConfig};

impl LeaderCore {
    /// Solves the subgraphs this process serves whose round is complete; returns what the
    /// edge selection needs of each solve (see [`Self::select_edges`]).
    pub(crate) fn solve_due(&mut self, now_us: u64, out: &mut Vec<Output>) -> Vec<Solved> {
        let Some(plan) = self.plan.clone() else { return Vec::new() };
        let mine: BTreeSet<u32> =
            (0..plan.core.len() as u32).filter(|&k| self.leader_of(k) == Some(&self.id)).collect();
        let taken: Vec<u32> = mine.difference(&self.serving).copied().collect();
        for k in taken {
            tracing::info!(id = %self.id, subgraph = k, "serving subgraph");
            // every peer until this process has selected (a cold start, or a take-over)
            for node in &plan.core[k as usize] {
                self.send_schedule(&plan, node, None, out);
            }
        }
        self.serving = mine.clone();
        let due: Vec<(u32, u64)> = mine
            .iter()
            .filter_map(|&k| {
                let r = self.round_ready(&plan, k, now_us)?;
                (self.solved_round.get(&k).is_none_or(|&s| r > s)).then_some((k, r))
            })
            .collect();
        if due.is_empty() {
            return Vec::new();
        }
        // each subgraph's solve reuses its last symbolic analysis (see `large::Analysis`)
        // ... computes its nodes' large-path `std_m` every `uncertainty_every_tables` solves,
        // reports the links seen every `links_every_solves`, and starts from the map of a basin
        // check that found another basin
        let links_every = self.cfg.links_every_solves;
        let jobs: Vec<SolveJob> = due
            .iter()
            .map(|&(k, r)| {
                let mut members = plan.core[k as usize].clone();
                members.extend(plan.halo[k as usize].iter().cloned());
                let solves = self.solves_of.get(&k).copied().unwrap_or(0);
                let prior = self.basins.get_mut(&k).and_then(|b| b.found.take()).map(|found| {
                    let mut p: HashMap<String, PriorPose> =
                        members.iter().filter_map(|m| Some((m.clone(), *self.prior.get(m)?))).collect();
                    p.extend(found);
                    p
                });
                SolveJob {
                    subgraph: k,
                    round: r,
                    members,
                    analysis: self.analyses.remove(&k).unwrap_or_else(Analysis::for_sequence),
                    std_due: self.uncertainty_due(solves),
                    links_due: links_every > 0 && solves.is_multiple_of(links_every),
                    prior,
                }
            })
            .collect();
        let window = &self.window;
        let first_seen = &self.first_seen;
        let from = self.window_start();
        let prior = &self.prior;
        // a subgraph solution is the map of its core (the aggregator only moves it into the
        // map's frame): the final map's settings
        let cfgs = [self.warm_cfg(false), self.warm_cfg(true)];
        let prior_limit = self.prior_fov_limit_rad();
        let cfgs = &cfgs;
        let id = &self.id;
        let clock = &*self.clock;
        let slot_ms = self.cfg.slot_ms;
        let silent: Vec<Vec<String>> = due
            .iter()
            .map(|&(k, _)| {
                let core = plan.core[k as usize].iter();
                core.filter(|m| self.agents.get(*m).is_some_and(|a| self.silent(a))).cloned().collect()
            })
            .collect();
        let solved: Vec<_> = jobs
            .into_par_iter()
            .zip(silent)
            .map(|(job, silent)| {
                let SolveJob { subgraph: k, round: r, members, mut analysis, std_due, links_due, prior: own } = job;
                let prior = own.as_ref().unwrap_or(prior);
                let started = clock.now_s();
                let (mut net, oldest) = window.network(&members, from);
                // how long the round waited before this solve began (its first batch here, its
                // oldest batch sent): the e2e latency is that, the solve and the table
                let waited_ms = first_seen.get(&r).map_or(f64::NAN, |&t| now_us.saturating_sub(t) as f64 / 1e3);
                let since_sent_ms = now_us.saturating_sub(oldest) as f64 / 1e3;
                let dropped = drop_impossible_bearings(&mut net, prior, prior_limit);
                let built_ms = clock.ms_since(started);
                let counted = analysis.counts();
                let cfg = &cfgs[usize::from(std_due)];
                let (poses, _) = solve_network(&net, prior, cfg, Some(k), Start::Warm, Some(&mut analysis));
                let critical = critical_edges(&net, &plan.core[k as usize]);
                let core: HashSet<&str> = plan.core[k as usize].iter().map(String::as_str).collect();
                let (round_edges, round_latency_ms) = round_edges(window, r, &core, slot_ms);
                let network = links_due.then(|| subgraph_network(&net, &plan.core[k as usize]));
                let links = links_due.then(|| {
                    let (ids, pairs) = window.links_seen();
                    SeenLinks {
                        ids: ids.into_iter().map(str::to_string).collect(),
                        pairs: pairs.into_iter().map(|(a, b)| (a as u32, b as u32)).collect(),
                    }
                });
                let levelled = net.node_count() > 0 && net.attitude.len() == net.node_count();
                tracing::debug!(
                    subgraph = k,
                    round = r,
                    nodes = net.node_count(),
                    edges = net.edges.len(),
                    waited_ms,
                    since_sent_ms,
                    built_ms,
                    solved_ms = clock.ms_since(started) - built_ms,
                    "subgraph solved"
                );
                let s = SubgraphSolution {
                    plan: plan.term.clone(),
                    leader: id.clone(),
                    subgraph: k,
                    round: r,
                    oldest_sent_unix_us: oldest,
                    solve_us: (clock.ms_since(started) * 1e3) as u64,
                    poses,
                    levelled,
                    critical,
                    silent,
                    round_edges,
                    round_latency_ms,
                    links,
                    network,
                };
                (s, net, dropped, (analysis, counted))
            })
            .collect();
        let mut to_select = Vec::new();
        for (s, net, dropped, (analysis, (reused, made))) in solved {
            self.check_basin(&s, &net, out);
            let (now_reused, now_made) = analysis.counts();
            self.counters.analyses_reused += now_reused - reused;
            self.counters.analyses_made += now_made - made;
            self.analyses.insert(s.subgraph, analysis);
            self.counters.prior_dropped_bearings += dropped as u64;
            if self.cfg.select_edges {
                to_select.push(Solved { subgraph: s.subgraph, round: s.round, net, poses: s.poses.clone() });
            }
            self.solved_round.insert(s.subgraph, s.round);
            *self.solves_of.entry(s.subgraph).or_insert(0) += 1;
            self.counters.subgraph_solves += 1;
            self.counters.solve_us_total += s.solve_us;
            self.publish(self.keys.subgraph(s.subgraph), &Message::Subgraph(Box::new(s.clone())), out);
            if self.aggregating.is_some() {
                self.accept_solution(s, now_us);
            }
        }
        to_select
    }

    /// A basin check of subgraph `s.subgraph` on the network it was just solved from, when one
    /// is due (every `basin_check_rounds`, backing off while they agree) and none is out.
    fn check_basin(&mut self, s: &SubgraphSolution, net: &Network, out: &mut Vec<Output>) {
        // with several subgraphs the aggregator checks the whole map (see `check_map_basin`): a
        // subgraph alone may prefer a boundary the whole does not
        if self.cfg.basin_check_rounds == 0 || self.plan.as_ref().is_some_and(|p| p.core.len() > 1) {
            return;
        }
        let first = self.cfg.basin_check_rounds;
        // the subgraphs' first checks spread over the first interval (the leaders' checks would
        // otherwise come together, and double together, all competing for the same cores)
        let subgraphs = self.plan.as_ref().map_or(1, |p| p.core.len().max(1)) as u64;
        let offset = first * (s.subgraph as u64 % subgraphs) / subgraphs;
        let b = self.basins.entry(s.subgraph).or_insert_with(|| BasinState {
            round: Some((s.round + offset).saturating_sub(first)),
            ..Default::default()
        });
        let interval = b.interval.max(first);
        if b.pending || b.round.is_some_and(|r| s.round < r.saturating_add(interval)) {
            return;
        }
        b.pending = true;
        b.round = Some(s.round);
        let prior = net.ids.iter().filter_map(|id| Some((id.clone(), *self.prior.get(id)?))).collect();
        let cfg = self.basin_cfg();
        out.push(Output::Job(Box::new(BasinJob {
            subgraph: s.subgraph,
            round: s.round,
            net: net.clone(),
            prior,
            cfg,
        })));
    }

    /// A basin check's solver settings: the solver's own (a cold multi-start), with
    /// `basin_repair_passes`.
    pub(crate) fn basin_cfg(&self) -> SolverConfig {
        let large = swarmloc::solve::LargeConfig {
            repair_passes: self.cfg.basin_repair_passes,
            ..self.cfg.solver.large.clone()
        };
        SolverConfig { large, ..self.cfg.solver.clone() }
    }

    /// The newest round of subgraph `k` that is complete (every member reported) or whose
    /// collection window has passed.
    pub(crate) fn round_ready(&self, plan: &Plan, k: u32, now_us: u64) -> Option<u64> {
        let members = plan.core[k as usize].iter();
        let mut newest = 0;
        let mut complete = u64::MAX;
        for m in members {
            let r = self.window.newest(m).map_or(0, |b| b.round);
            newest = newest.max(r);
            let alive = self.agents.get(m).is_none_or(|a| a.alive && !self.silent(a));
            if alive {
                complete = complete.min(r);
            }
        }
        if self.window.is_empty() {
            return None;
        }
        if complete != u64::MAX && complete >= newest {
            return Some(newest);
        }
        let t = *self.first_seen.get(&newest)?;
        (now_us >= t.saturating_add(self.cfg.collect_ms * 1000)).then_some(newest)
    }

    /// The prior angle filter's limit (field of view plus margin), 0 when it is off.
    pub(crate) fn prior_fov_limit_rad(&self) -> f64 {
        if self.cfg.prior_fov_margin_deg < 0.0 {
            return 0.0;
        }
        (self.cfg.solver.measurement.fov_deg + self.cfg.prior_fov_margin_deg).to_radians()
    }

    /// Whether a subgraph's solve that follows `solves` earlier ones computes its nodes'
    /// large-path `std_m` (see `uncertainty_every_tables`).
    pub(crate) fn uncertainty_due(&self, solves: u64) -> bool {
        let every = self.cfg.uncertainty_every_tables;
        every > 0 && solves.is_multiple_of(every)
    }

    /// Solver settings of the warm solves of a live round: they start near the optimum (the
    /// last map), so a looser tolerance, one alternation and no relocation sweep (the basin
    /// checks move misplaced nodes); the small path's exact marginals on every solve, the
    /// large path's `std_m` (a selected inversion) only when `std_due`.
    pub(crate) fn warm_cfg(&self, std_due: bool) -> SolverConfig {
        let s = &self.cfg.solver;
        SolverConfig {
            max_iterations: self.cfg.refine_iterations,
            outer_rounds: 1,
            relocation_sweeps: 0,
            relative_tolerance: self.cfg.warm_relative_tolerance,
            exact_std_max_nodes: s.exact_std_max_nodes,
            // where the map does not cover a component yet (cold start, joining nodes) one
            // angle start is enough: the basin checks try them all
            init_seeds: 1,
            range_start_max_nodes: 0,
            // the basin checks move misplaced nodes (as `relocation_sweeps: 0` above)
            large: swarmloc::solve::LargeConfig {
                warm_iterations: self.cfg.warm_large_iterations,
                warm_relocation: false,
                // the large path's `std_m` (a selected inversion) on the tables that compute it;
                // the small path's exact marginals (≤ 300 nodes) are cheap, on every table
                uncertainty_max_nodes: if std_due { s.large.uncertainty_max_nodes } else { 0 },
                ..s.large.clone()
            },
            ..s.clone()
        }
    }

    /// The oldest round a solve fuses (repeated reports of an edge are averaged).
    pub(crate) fn window_start(&self) -> u64 {
        self.newest_round.saturating_add(1).saturating_sub(self.cfg.window_rounds.max(1) as u64)
    }

    pub(crate) fn silent(&self, a: &AgentSeen) -> bool {
        a.last_round.saturating_add(self.cfg.silent_rounds) < self.newest_round
    }
}

/// What one subgraph's solve is given.
struct SolveJob {
    subgraph: u32,
    round: u64,
    members: Vec<String>,
    analysis: Analysis,
    std_due: bool,
    links_due: bool,
    /// The start of the solve where it is not the map: a basin check's that found another basin.
    prior: Option<HashMap<String, PriorPose>>,
}

/// The edges `core` measured in `round` as the window holds them (a link to a node outside
/// `core` counted when the core's end has the lower id: the subgraph on the other side counts
/// it otherwise), and their schedule length under the latency model (`slot_ms` per slot).
pub(crate) fn round_edges(window: &MeasWindow, round: u64, core: &HashSet<&str>, slot_ms: f64) -> (u32, f64) {
    // that round's batch of each node (newer rounds may have come in since: the window keeps
    // the last few, so the round is looked up, not assumed to be the latest)
    let (names, pairs) = window.links(|h| h.iter().rev().find(|b| b.round == round));
    let counted = |a: &str, b: &str| core.contains(a) && (core.contains(b) || a < b);
    let edges: Vec<(usize, usize)> =
        pairs.into_iter().filter(|&(a, b)| counted(names[a], names[b]) || counted(names[b], names[a])).collect();
    let latency = swarmloc::rounds::schedule::round_latency_ms(&edges, names.len(), slot_ms);
    (edges.len() as u32, latency)
}

/// The links of `net` between a node of `core` and one outside it (a halo node, which another
/// subgraph owns), fused as `net` fused them: what the aggregator stitches subgraphs through.
pub(crate) fn critical_edges(net: &Network, core: &[String]) -> Vec<FusedEdge> {
    fused_edges(net, core, false)
}

/// `net` as the aggregator's whole-map basin check needs it: every edge with an end in `core`,
/// and the core's anchors and attitudes.
pub(crate) fn subgraph_network(net: &Network, core: &[String]) -> SubgraphNetwork {
    let in_core: HashSet<&str> = core.iter().map(String::as_str).collect();
    let mine = |i: &usize| in_core.contains(net.ids[*i].as_str());
    let mut anchors: Vec<(String, [f64; 3], f64)> = net
        .anchors
        .iter()
        .filter(|(i, _)| mine(i))
        .map(|(&i, a)| (net.ids[i].clone(), [a.position.x, a.position.y, a.position.z], a.std_m))
        .collect();
    let mut attitudes: Vec<(String, f64, f64)> =
        net.attitude.iter().filter(|(i, _)| mine(i)).map(|(&i, &(r, p))| (net.ids[i].clone(), r, p)).collect();
    anchors.sort_by(|a, b| a.0.cmp(&b.0));
    attitudes.sort_by(|a, b| a.0.cmp(&b.0));
    SubgraphNetwork { edges: fused_edges(net, core, true), anchors, attitudes }
}

/// The fused edges of `net` with an end in `core` (`from` in it): those to nodes outside it,
/// and with `inside` those within it too.
fn fused_edges(net: &Network, core: &[String], inside: bool) -> Vec<FusedEdge> {
    let core: HashSet<&str> = core.iter().map(String::as_str).collect();
    let bearing = |b: Option<swarmloc::model::network::Bearing>| {
        b.and_then(|b| {
            let u = b.u_body.try_normalize(1e-12)?;
            (b.std_rad.is_finite() && b.std_rad > 0.0).then(|| WireBearing {
                u_body: [u.x, u.y, u.z],
                std_rad: b.std_rad.max(swarmloc::model::rules::MIN_STD),
            })
        })
    };
    net.edges
        .iter()
        .filter_map(|e| {
            let (a, b) = (net.ids[e.a].as_str(), net.ids[e.b].as_str());
            let (from, to) = match (core.contains(a), core.contains(b)) {
                (true, false) => (e.a, e.b),
                (false, true) => (e.b, e.a),
                (true, true) if inside => (e.a, e.b),
                _ => return None,
            };
            let ok = e.range_m.is_finite() && e.range_m > 0.0 && e.range_std_m.is_finite() && e.range_std_m > 0.0;
            ok.then(|| FusedEdge {
                from: net.ids[from].clone(),
                to: net.ids[to].clone(),
                range_m: e.range_m,
                range_std_m: e.range_std_m.max(swarmloc::model::rules::MIN_STD),
                los: e.los,
                nlos_reports: e.nlos_reports as u32,
                reports: e.reports as u32,
                bearing_from: bearing(e.bearing_from(from)),
                bearing_to: bearing(e.bearing_from(to)),
            })
        })
        .collect()
}

/// A subgraph just solved, as the next round's edge selection needs it.
pub(crate) struct Solved {
    pub(crate) subgraph: u32,
    pub(crate) round: u64,
    pub(crate) net: Network,
    pub(crate) poses: Vec<WirePose>,
}

/// How a solve uses its prior: as the start (cold where it covers too little), or as one
/// more candidate among the cold starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Start {
    Warm,
    Candidate,
}

/// The prior angle filter of the rounds on a leader's network: a bearing of a node
/// with known roll/pitch whose peer the previous map puts outside its array's field of view
/// (plus a margin, `limit_rad`) is wrong; it is dropped, the range kept. Returns how many
/// (none when `limit_rad` is 0: the filter is off).
pub(crate) fn drop_impossible_bearings(net: &mut Network, prior: &HashMap<String, PriorPose>, limit_rad: f64) -> usize {
    if limit_rad <= 0.0 {
        return 0;
    }
    let poses: Vec<Option<(Vec3, Mat3)>> =
        net.ids.iter().map(|id| prior.get(id).and_then(|p| Some((p.position, p.rotation?)))).collect();
    net.drop_bearings_outside_fov(&poses, limit_rad)
}

/// Solves `net`, warm from `prior` where it covers it. Returns the poses and the final cost.
pub(crate) fn solve_network(
    net: &Network,
    prior: &HashMap<String, PriorPose>,
    cfg: &SolverConfig,
    label: Option<u32>,
    mode: Start,
    analysis: Option<&mut Analysis>,
) -> (Vec<WirePose>, f64) {
    let warm: Vec<Option<PriorPose>> = net.ids.iter().map(|id| prior.get(id).copied()).collect();
    let sol = match (mode, analysis) {
        (Start::Warm, Some(a)) => solve::solve_with(net, cfg, Options::warm(&warm).reusing(a), &mut Quiet),
        (Start::Warm, None) => solve::solve_with(net, cfg, Options::warm(&warm), &mut Quiet),
        (Start::Candidate, _) => solve::solve_with(net, cfg, Options::candidate(&warm), &mut Quiet),
    };
    // a leader labels poses with its subgraph; the stitched map with its connected components
    let poses = sol
        .poses
        .iter()
        .map(|p| WirePose::from_node_pose(&net.ids[p.node], p, label.unwrap_or(p.subgraph as u32)))
        .collect();
    let cost = sol.report.components.iter().map(|c| c.final_cost).sum();
    (poses, cost)
}
