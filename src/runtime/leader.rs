//! Leader candidates and the aggregator (see the module docs of [`crate::runtime`]).

use super::keys::{Keys, Role};
use super::links::LinkBook;
use super::window::{Intake, MeasWindow};
use super::wire::{
    self, Decoded, MeasBatch, Message, Plan, PoseTable, Schedule, SubgraphSolution, Term, WirePose, WireStats,
};
use super::{Liveliness, Output};
use crate::geometry::{kabsch, Mat3, Vec3};
use crate::large::Analysis;
use crate::network::Network;
use crate::solver::{self, PriorPose, Quiet, SolverConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet, VecDeque};
use std::sync::Arc;

/// Leader settings (`configs/leader.toml`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderConfig {
    pub swarm: String,
    /// Subgraphs in a plan; 0 = one per live leader when the plan is made.
    pub subgraphs: usize,
    /// How long a leader waits after a round's first batch for the rest of it (ms).
    pub collect_ms: u64,
    /// A node not heard from for this many rounds is reported lost.
    pub silent_rounds: u64,
    /// Round period of the agents (ms); used to turn silence into rounds.
    pub round_period_ms: u64,
    /// Exchange slot of the latency model (ms).
    pub slot_ms: f64,
    /// The aggregator re-issues its plan this often (rounds), for leaders that join late, and
    /// re-partitions at most this often when new nodes appeared.
    pub replan_every_rounds: u64,
    /// The first partition waits until no new node has appeared for this many rounds.
    pub settle_rounds: u64,
    /// LM iterations of a warm solve (subgraphs, and the aggregator's refinement) on the
    /// multi-start solver; solves that take the large path use `warm_large_iterations` and
    /// `solver.large.relative_tolerance` instead.
    pub refine_iterations: usize,
    /// LM iterations of a warm solve on the large-network path (`solver.large.min_nodes` nodes or
    /// more): the map is refined again with every round, so each solve only has to follow it.
    pub warm_large_iterations: usize,
    /// Publish each node's pose on its own key as well as the table.
    pub per_node_poses: bool,
    /// The aggregator checks its map's basin this often (rounds; 0 = never), see [`BasinJob`].
    pub basin_check_rounds: u64,
    /// While checks agree with a map of `solver.large.min_nodes` nodes or more (where a check, a
    /// cold solve of the whole map, is costly), the interval doubles up to this (rounds); a
    /// check that is adopted, a new plan or a take-over start again from `basin_check_rounds`.
    /// Smaller maps are checked every `basin_check_rounds`.
    pub basin_check_max_rounds: u64,
    /// The searches after convergence a basin check (a cold large-path solve) runs: its
    /// `[large] repair_passes` (the relocation's repair always runs). They doubled a 1,000-node
    /// check on the worker thread, which competes with the round's solve: campus p99 125–140 ms
    /// with the solver's 4, 77–95 ms with none, the same median (0.19 m).
    pub basin_repair_passes: usize,
    /// A basin check's map is adopted only when it places some node farther than this from the
    /// current map (m): a different basin moves a group by metres, the same one by its noise
    /// and the nodes' motion since the check's round.
    pub basin_adopt_m: f64,
    /// The aggregator's refinement of the stitched subgraph solutions replaces the refined
    /// previous map only when its cost is lower by more than this fraction.
    pub stitch_switch_margin: f64,
    /// With a previous map that covers every node, the stitched subgraph solutions compete as
    /// a start of the aggregator's refinement every this many tables (1 = every table).
    pub stitch_every_tables: u64,
    /// Each node's large-path `std_m` (the selected inversion of the final map's factor: 12 ms
    /// of a 30 ms solve at 1,000 nodes) is computed once every this many tables and carried in
    /// the tables between (1 = every table; 0 = never).
    pub uncertainty_every_tables: u64,
    /// LM stops a warm solve when a step lowers the cost by less than this fraction (the
    /// multi-start solver, as `refine_iterations`).
    pub warm_relative_tolerance: f64,
    /// Rounds of measurements each solve fuses (repeated reports of an edge are averaged):
    /// static nodes gain accuracy and a stable map; 1 = each round on its own.
    pub window_rounds: usize,
    /// After each solve, send the subgraph's nodes the peers Algorithm 1 selects (the minimum
    /// spanning tree by area of uncertainty plus critical edges, see [`super::links`]); off:
    /// every node measures every peer it reaches, every round.
    pub select_edges: bool,
    /// With `select_edges`: rounds that are a multiple of this are full rounds, where every
    /// node measures all it reaches (new links are found there); 0 = never. At most
    /// `window_rounds`, so that every solve fuses a full round (building, 3 leaders, before
    /// the NLOS cap of [`Self::fused_solver`]: every 20 rounds, median 2.6-2.7 m; every 10,
    /// 1.8 m).
    pub full_round_every: u64,
    /// A link not measured for this many rounds is no longer a candidate.
    pub link_memory_rounds: u64,
    /// Links already selected count with their area of uncertainty times this (1 = no
    /// preference): fewer schedule changes (see [`super::links`]).
    pub selection_stickiness: f64,
    /// The prior angle filter (issue 3) in every solve: a bearing of a node with known
    /// roll/pitch whose peer the previous map puts outside its array's field of view plus this
    /// margin (degrees) is dropped, the range kept; negative = off. Building, 3 leaders, 30 s,
    /// five interleaved pairs: median 1.19–1.27 m against 1.21–1.28 m without (lower in each
    /// pair), p90 1.80–1.93 against 1.85–1.97 m; campus, one pair: 0.190 against 0.195 m.
    pub prior_fov_margin_deg: f64,
    pub selection: crate::mst::SelectionConfig,
    pub solver: SolverConfig,
}

impl Default for LeaderConfig {
    fn default() -> Self {
        Self {
            swarm: "default".into(),
            subgraphs: 0,
            collect_ms: 20,
            silent_rounds: 20,
            round_period_ms: 50,
            slot_ms: 50.0,
            replan_every_rounds: 20,
            settle_rounds: 5,
            refine_iterations: 20,
            warm_large_iterations: 1,
            per_node_poses: true,
            basin_check_rounds: 10,
            basin_check_max_rounds: 80,
            basin_repair_passes: 0,
            basin_adopt_m: 2.0,
            window_rounds: 10,
            warm_relative_tolerance: 1e-4,
            stitch_switch_margin: 0.05,
            stitch_every_tables: 10,
            uncertainty_every_tables: 10,
            select_edges: true,
            full_round_every: 10,
            link_memory_rounds: 60,
            selection_stickiness: 0.5,
            prior_fov_margin_deg: 10.0,
            selection: crate::mst::SelectionConfig::default(),
            solver: SolverConfig::default(),
        }
    }
}

impl LeaderConfig {
    /// The solver settings of the leaders' solves. With `select_edges` the window holds the
    /// selected edges of every round but the other links of its full rounds only: an NLOS
    /// range's reports then count as at most those of its full rounds (both ends each), so
    /// that the link biases of the edges measured every round do not outweigh the rest
    /// (building, 3 leaders, 100 rounds: tables drifted to 4 m median without it). Unless
    /// `solver.measurement.nlos_max_reports` is set.
    pub fn fused_solver(&self) -> SolverConfig {
        let mut s = self.solver.clone();
        if self.select_edges && self.full_round_every > 0 && s.measurement.nlos_max_reports == 0 {
            let full_rounds = (self.window_rounds as u64).div_ceil(self.full_round_every).max(1);
            s.measurement.nlos_max_reports = 2 * full_rounds as usize;
        }
        s
    }
}

/// What a leader did, for reports and tests.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LeaderCounters {
    pub batches: u64,
    pub subgraph_solves: u64,
    pub tables: u64,
    pub plans: u64,
    pub takeovers: u64,
    pub solve_us_total: u64,
    /// Tables published straight from the aggregator's own single-subgraph solve.
    pub whole_map_tables: u64,
    /// Basin checks that found another basin (their map starts the next refinement) and that
    /// found the current one (dropped: refining the same map again would only cost a table).
    pub basin_adopted: u64,
    pub basin_agreed: u64,
    /// Schedules sent (a node's peers changed, or the periodic re-send).
    pub schedules: u64,
    /// Bearings the prior angle filter dropped (subgraph solves and the aggregator's).
    pub prior_dropped_bearings: u64,
    /// Subgraph solves on the large-network path that reused their last symbolic analysis,
    /// and those that analysed their pattern (see `large::Analysis`).
    pub analyses_reused: u64,
    pub analyses_made: u64,
}

struct AgentSeen {
    alive: bool,
    last_round: u64,
}

/// One leader candidate (and, when elected, the aggregator).
pub struct LeaderCore {
    pub id: String,
    cfg: LeaderConfig,
    keys: Keys,
    leaders: BTreeSet<String>,
    agents: BTreeMap<String, AgentSeen>,
    /// The last `window_rounds` batches of each node.
    window: MeasWindow,
    /// Local arrival time of each recent round's first batch.
    first_seen: BTreeMap<u64, u64>,
    newest_round: u64,
    /// The round in which a node was first heard from, most recently.
    last_new_node_round: u64,
    max_epoch: u64,
    /// Shared, so that the per-tick checks do not copy a large swarm's partition.
    plan: Option<Arc<Plan>>,
    plan_published_round: u64,
    /// Subgraphs this process served at its last tick (to notice take-overs).
    serving: BTreeSet<u32>,
    solved_round: HashMap<u32, u64>,
    /// Links seen measured, the candidates of edge selection.
    links: LinkBook,
    /// per subgraph served, the last solve's symbolic analysis (see [`Analysis`])
    analyses: HashMap<u32, Analysis>,
    /// the aggregator's, per start of its refinement of the stitched map
    stitch_analyses: Vec<Analysis>,
    /// tables since the stitched map last competed (see `stitch_every_tables`)
    tables_since_stitched: u64,
    /// each node's latest `std_m`, carried into the tables that do not compute it (see
    /// `uncertainty_every_tables`)
    last_std: HashMap<String, f64>,
    /// The schedule last sent to each node this process serves, and when they were all sent
    /// again last (a restarted agent gets its schedule back).
    scheduled: HashMap<String, Option<Vec<String>>>,
    schedules_resent_round: u64,
    /// The latest map (from any aggregator), the warm start of every solve.
    prior: HashMap<String, PriorPose>,
    prior_term: Term,
    // aggregator
    aggregating: Option<Term>,
    solutions: BTreeMap<u32, SubgraphSolution>,
    table_round: Option<u64>,
    /// A basin check is out (see [`BasinJob`]).
    basin_pending: bool,
    basin_round: Option<u64>,
    /// Rounds between basin checks now (see `basin_check_max_rounds`).
    basin_interval: u64,
    /// A basin check's result, the start of the next map.
    basin: Option<HashMap<String, PriorPose>>,
    first_solution_us: BTreeMap<u64, u64>,
    pub stats: WireStats,
    pub counters: LeaderCounters,
    /// Return every accepted batch as [`Output::Handled`] (for recording).
    pub emit_handled: bool,
}

impl LeaderCore {
    pub fn new(id: &str, mut cfg: LeaderConfig) -> Result<Self, super::keys::KeyError> {
        super::keys::check_chunk("leader id", id)?;
        cfg.solver = cfg.fused_solver();
        let keys = Keys::new(&cfg.swarm)?;
        let window = MeasWindow::new(cfg.window_rounds, cfg.solver.measurement.clone());
        let mut leaders = BTreeSet::new();
        leaders.insert(id.to_string());
        Ok(Self {
            id: id.to_string(),
            cfg,
            keys,
            leaders,
            agents: BTreeMap::new(),
            window,
            first_seen: BTreeMap::new(),
            newest_round: 0,
            last_new_node_round: 0,
            max_epoch: 0,
            plan: None,
            plan_published_round: 0,
            serving: BTreeSet::new(),
            solved_round: HashMap::new(),
            links: LinkBook::default(),
            analyses: HashMap::new(),
            stitch_analyses: Vec::new(),
            tables_since_stitched: 0,
            last_std: HashMap::new(),
            scheduled: HashMap::new(),
            schedules_resent_round: 0,
            prior: HashMap::new(),
            prior_term: Term::default(),
            aggregating: None,
            solutions: BTreeMap::new(),
            table_round: None,
            basin_pending: false,
            basin_round: None,
            basin_interval: 0,
            basin: None,
            first_solution_us: BTreeMap::new(),
            stats: WireStats::default(),
            counters: LeaderCounters::default(),
            emit_handled: false,
        })
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// The key expressions this process subscribes to.
    pub fn subscriptions(&self) -> Vec<String> {
        vec![self.keys.meas_all(), self.keys.plan(), self.keys.subgraph_all(), self.keys.poses()]
    }

    pub fn is_aggregator(&self) -> bool {
        self.leaders.first() == Some(&self.id)
    }

    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_deref()
    }

    /// The live leader serving subgraph `k` (the rule every process evaluates alike).
    pub fn leader_of(&self, k: u32) -> Option<&String> {
        let n = self.leaders.len();
        (n > 0).then(|| self.leaders.iter().nth(k as usize % n)).flatten()
    }

    pub fn on_liveliness(&mut self, l: &Liveliness) {
        match l.role {
            Role::Leader => {
                if l.alive {
                    self.leaders.insert(l.id.clone());
                } else if l.id != self.id {
                    self.leaders.remove(&l.id);
                    tracing::info!(leader = %l.id, "leader left");
                }
            }
            Role::Agent => {
                let a = self
                    .agents
                    .entry(l.id.clone())
                    .or_insert(AgentSeen { alive: l.alive, last_round: self.newest_round });
                a.alive = l.alive;
                if !l.alive {
                    tracing::warn!(node = %l.id, "agent left: node lost");
                }
            }
        }
    }

    /// A message arrived on `key`.
    pub fn on_message(&mut self, key: &str, bytes: &[u8], now_us: u64) -> Vec<Output> {
        self.on_decoded(key, Decoded::of(bytes), now_us)
    }

    /// A message arrived on `key`, decoded by the transport.
    pub fn on_decoded(&mut self, key: &str, d: Decoded, now_us: u64) -> Vec<Output> {
        let Some(msg) = self.stats.count(key, d) else { return Vec::new() };
        match msg {
            Message::Measurements(b) => {
                if Keys::last_chunk(key) != b.node {
                    self.stats.stale += 1;
                    tracing::warn!(key, node = %b.node, "batch published under another node's key: dropped");
                    return Vec::new();
                }
                self.accept_batch(b, now_us).into_iter().collect()
            }
            Message::MeasBundle(bundle) => {
                if Keys::last_chunk(key) != bundle.host {
                    self.stats.stale += 1;
                    tracing::warn!(key, host = %bundle.host, "bundle published under another host's key: dropped");
                    return Vec::new();
                }
                bundle.batches.into_iter().filter_map(|b| self.accept_batch(b, now_us)).collect()
            }
            Message::Plan(p) => {
                self.max_epoch = self.max_epoch.max(p.term.epoch);
                let newer = self.plan.as_ref().is_none_or(|q| (&p.term, p.round) > (&q.term, q.round));
                if newer && self.aggregating.as_ref().is_none_or(|t| p.term > *t) {
                    if self.aggregating.take().is_some() {
                        tracing::info!(term = ?p.term, "a newer aggregator took over");
                    }
                    self.plan = Some(Arc::new(p));
                } else if !newer {
                    self.stats.stale += 1;
                }
                Vec::new()
            }
            Message::Subgraph(s) => {
                self.accept_solution(s, now_us);
                Vec::new()
            }
            Message::Poses(t) => {
                self.max_epoch = self.max_epoch.max(t.term.epoch);
                if t.term >= self.prior_term {
                    self.prior_term = t.term.clone();
                    self.prior = t.poses.iter().map(|p| (p.id.clone(), p.prior())).collect();
                } else {
                    self.stats.stale += 1;
                }
                Vec::new()
            }
            Message::Schedule(_) => Vec::new(),
        }
    }

    /// A node's batch into the window; returned for recording when that is asked for.
    fn accept_batch(&mut self, b: MeasBatch, now_us: u64) -> Option<Output> {
        self.counters.batches += 1;
        self.first_seen.entry(b.round).or_insert(now_us);
        self.newest_round = self.newest_round.max(b.round);
        let a = self.agents.entry(b.node.clone()).or_insert(AgentSeen { alive: true, last_round: b.round });
        a.last_round = a.last_round.max(b.round);
        match self.window.push(&b) {
            Intake::NewNode => self.last_new_node_round = b.round,
            Intake::Accepted => {}
            Intake::Stale => self.stats.stale += 1,
        }
        self.emit_handled.then_some(Output::Handled(b))
    }

    fn accept_solution(&mut self, s: SubgraphSolution, now_us: u64) {
        let Some(plan) = &self.plan else { return };
        if self.aggregating.is_none() || s.plan != plan.term || s.subgraph as usize >= plan.core.len() {
            self.stats.stale += 1;
            return;
        }
        if self.solutions.get(&s.subgraph).is_some_and(|o| o.round >= s.round) {
            return;
        }
        self.first_solution_us.entry(s.round).or_insert(now_us);
        self.solutions.insert(s.subgraph, s);
    }

    /// Advances the state machine: plans, solves, stitches and publishes what is due.
    pub fn tick(&mut self, now_us: u64) -> Vec<Output> {
        let mut out = Vec::new();
        self.tick_into(now_us, &mut |o| out.push(o));
        out
    }

    /// [`Self::tick`], handing each output to `emit` as soon as it is ready: the pose table
    /// (and the streams of the map) before the subgraph messages and before the next round's
    /// edge selection is computed, so a transport that acts on each output at once publishes
    /// the map without waiting for schedules that are due a round later.
    pub fn tick_into(&mut self, now_us: u64, emit: &mut dyn FnMut(Output)) {
        let mut out = Vec::new();
        self.elect(now_us, &mut out);
        let mut solved = Vec::new();
        let to_select = self.solve_due(now_us, &mut solved);
        out.drain(..).for_each(&mut *emit);
        if self.aggregating.is_some() {
            self.stitch_due(now_us, emit);
        }
        solved.into_iter().for_each(&mut *emit);
        self.select_edges(to_select, &mut out);
        out.into_iter().for_each(emit);
        // forget old rounds
        let keep_from = self.newest_round.saturating_sub(8);
        self.first_seen = self.first_seen.split_off(&keep_from);
        self.first_solution_us = self.first_solution_us.split_off(&keep_from);
    }

    fn publish(&self, key: String, msg: &Message, out: &mut Vec<Output>) {
        out.push(Output::Publish { key, bytes: wire::encode(msg) });
    }

    /// Aggregator election and the plan.
    fn elect(&mut self, now_us: u64, out: &mut Vec<Output>) {
        if !self.is_aggregator() {
            if self.aggregating.take().is_some() {
                tracing::info!(id = %self.id, "no longer the aggregator");
            }
            return;
        }
        if self.aggregating.is_none() {
            self.max_epoch += 1;
            let term = Term { epoch: self.max_epoch, leader: self.id.clone() };
            tracing::info!(id = %self.id, epoch = term.epoch, "elected aggregator");
            self.counters.takeovers += 1;
            self.solutions.clear();
            self.basin_interval = self.cfg.basin_check_rounds;
            // keep the partition of the previous aggregator: its subgraphs are re-served
            if let Some(p) = self.plan.as_mut().map(Arc::make_mut) {
                p.term = term.clone();
                p.round = self.newest_round;
            }
            self.aggregating = Some(term);
            if let Some(p) = self.plan.as_deref() {
                let msg = Message::Plan(p.clone());
                self.publish(self.keys.plan(), &msg, out);
                self.plan_published_round = self.newest_round;
                self.counters.plans += 1;
            }
        }
        let Some(term) = self.aggregating.clone() else { return };
        // a (re)plan once a round has been collected, or when unplanned nodes appear. Any
        // round of the last few counts: a leader busy solving takes each round's first batch
        // in just before it ticks, so the newest round has always "just arrived" — waiting for
        // it would never replan a saturated leader (late nodes left unplanned, measuring every
        // peer in every round)
        let collected = self.first_seen.values().any(|&t| now_us >= t + self.cfg.collect_ms * 1000);
        if !collected {
            return;
        }
        // a plan once no new node has appeared for `settle_rounds` (agents start at different
        // moments), later ones at most every `replan_every_rounds` (a joining node waits until
        // then; the aggregator's refinement places it meanwhile)
        let settled = self.newest_round >= self.last_new_node_round + self.cfg.settle_rounds;
        let replan_due = settled
            && match &self.plan {
                None => true,
                Some(p) => self.newest_round >= p.round + self.cfg.replan_every_rounds,
            };
        let unplanned = if replan_due {
            let planned: HashSet<&str> =
                self.plan.iter().flat_map(|p| p.core.iter().flatten()).map(String::as_str).collect();
            self.window.heard().filter(|n| !planned.contains(n)).count()
        } else {
            0
        };
        if unplanned > 0 {
            let k = if self.cfg.subgraphs > 0 { self.cfg.subgraphs } else { self.leaders.len() };
            let (names, links) = self.window.links(VecDeque::back);
            let (core, halo) = partition(&names, &links, k.max(1));
            tracing::info!(subgraphs = core.len(), nodes = names.len(), unplanned, "new plan");
            self.plan = Some(Arc::new(Plan { term, round: self.newest_round, core, halo }));
            self.solutions.clear();
            self.basin_round = None;
            self.basin_interval = self.cfg.basin_check_rounds;
        } else if self.newest_round < self.plan_published_round + self.cfg.replan_every_rounds {
            return;
        }
        self.plan_published_round = self.newest_round;
        if let Some(p) = &self.plan {
            self.publish(self.keys.plan(), &Message::Plan((**p).clone()), out);
            self.counters.plans += 1;
        }
    }

    /// Solves the subgraphs this process serves whose round is complete; returns what the
    /// edge selection needs of each solve (see [`Self::select_edges`]).
    fn solve_due(&mut self, now_us: u64, out: &mut Vec<Output>) -> Vec<Solved> {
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
        let jobs: Vec<(u32, u64, Vec<String>, Analysis)> = due
            .iter()
            .map(|&(k, r)| {
                let mut members = plan.core[k as usize].clone();
                members.extend(plan.halo[k as usize].iter().cloned());
                (k, r, members, self.analyses.remove(&k).unwrap_or_else(Analysis::for_sequence))
            })
            .collect();
        let window = &self.window;
        let first_seen = &self.first_seen;
        let from = self.window_start();
        let prior = &self.prior;
        // a subgraph solution is a start for the aggregator: no uncertainty, one relocation sweep;
        // but the aggregator's own single subgraph is the whole map (see `whole_map`)
        let sub_cfg = self.warm_cfg(self.aggregating.is_some() && plan.core.len() == 1);
        let prior_limit = self.prior_fov_limit_rad();
        let cfg = &sub_cfg;
        let id = &self.id;
        let solved: Vec<_> = jobs
            .into_par_iter()
            .map(|(k, r, members, mut analysis)| {
                let started = std::time::Instant::now();
                let (mut net, oldest) = window.network(&members, from);
                // how long the round waited before this solve began (its first batch here, its
                // oldest batch sent): the e2e latency is that, the solve and the table
                let waited_ms = first_seen.get(&r).map_or(f64::NAN, |&t| now_us.saturating_sub(t) as f64 / 1e3);
                let since_sent_ms = now_us.saturating_sub(oldest) as f64 / 1e3;
                let dropped = drop_impossible_bearings(&mut net, prior, prior_limit);
                let built_ms = started.elapsed().as_secs_f64() * 1e3;
                let counted = analysis.counts();
                let (poses, _) = solve_network(&net, prior, cfg, Some(k), Start::Warm, Some(&mut analysis));
                tracing::debug!(
                    subgraph = k,
                    round = r,
                    nodes = net.node_count(),
                    edges = net.edges.len(),
                    waited_ms,
                    since_sent_ms,
                    built_ms,
                    solved_ms = started.elapsed().as_secs_f64() * 1e3 - built_ms,
                    "subgraph solved"
                );
                let s = SubgraphSolution {
                    plan: plan.term.clone(),
                    leader: id.clone(),
                    subgraph: k,
                    round: r,
                    oldest_sent_unix_us: oldest,
                    solve_us: started.elapsed().as_micros() as u64,
                    poses,
                };
                (s, net, dropped, (analysis, counted))
            })
            .collect();
        let mut to_select = Vec::new();
        for (s, net, dropped, (analysis, (reused, made))) in solved {
            let (now_reused, now_made) = analysis.counts();
            self.counters.analyses_reused += now_reused - reused;
            self.counters.analyses_made += now_made - made;
            self.analyses.insert(s.subgraph, analysis);
            self.counters.prior_dropped_bearings += dropped as u64;
            if self.cfg.select_edges {
                to_select.push(Solved { subgraph: s.subgraph, round: s.round, net, poses: s.poses.clone() });
            }
            self.solved_round.insert(s.subgraph, s.round);
            self.counters.subgraph_solves += 1;
            self.counters.solve_us_total += s.solve_us;
            self.publish(self.keys.subgraph(s.subgraph), &Message::Subgraph(s.clone()), out);
            if self.aggregating.is_some() {
                self.accept_solution(s, now_us);
            }
        }
        to_select
    }

    /// The next round's edges of each subgraph just solved (Algorithm 1 over what the links
    /// showed, see [`super::links`]), sent to its nodes as schedules.
    fn select_edges(&mut self, solved: Vec<Solved>, out: &mut Vec<Output>) {
        let Some(plan) = self.plan.clone() else { return };
        if solved.is_empty() {
            return;
        }
        // a restarted agent, or a lost message, gets its schedule back
        if self.newest_round >= self.schedules_resent_round + self.cfg.replan_every_rounds.max(1) {
            self.schedules_resent_round = self.newest_round;
            self.scheduled.clear();
        }
        let memory = self.cfg.link_memory_rounds.max(1);
        self.links.forget_before(self.newest_round.saturating_sub(memory));
        for s in solved {
            self.links.learn(&s.net, s.round);
            let peers = self.links.select(&s.poses, &self.cfg.selection, self.cfg.selection_stickiness);
            for node in plan.core.get(s.subgraph as usize).into_iter().flatten() {
                self.send_schedule(&plan, node, peers.get(node), out);
            }
        }
    }

    /// Sends `node` its peers (`None`: every peer it reaches) unless it has them already.
    fn send_schedule(&mut self, plan: &Plan, node: &str, peers: Option<&Vec<String>>, out: &mut Vec<Output>) {
        if self.scheduled.get(node).is_some_and(|sent| sent.as_ref() == peers) {
            return;
        }
        let peers = peers.cloned();
        let s = Schedule {
            term: plan.term.clone(),
            round: self.newest_round + 1,
            node: node.to_string(),
            peers: peers.clone(),
            full_every_rounds: self.cfg.full_round_every,
        };
        self.publish(self.keys.schedule(node), &Message::Schedule(s), out);
        self.counters.schedules += 1;
        self.scheduled.insert(node.to_string(), peers);
    }

    /// The newest round of subgraph `k` that is complete (every member reported) or whose
    /// collection window has passed.
    fn round_ready(&self, plan: &Plan, k: u32, now_us: u64) -> Option<u64> {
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
        (now_us >= t + self.cfg.collect_ms * 1000).then_some(newest)
    }

    /// The prior angle filter's limit (field of view plus margin), 0 when it is off.
    fn prior_fov_limit_rad(&self) -> f64 {
        if self.cfg.prior_fov_margin_deg < 0.0 {
            return 0.0;
        }
        (self.cfg.solver.measurement.fov_deg + self.cfg.prior_fov_margin_deg).to_radians()
    }

    /// Whether the next table computes each node's large-path `std_m` (see
    /// `uncertainty_every_tables`).
    fn uncertainty_due(&self) -> bool {
        let every = self.cfg.uncertainty_every_tables;
        every > 0 && self.counters.tables.is_multiple_of(every)
    }

    /// Solver settings of the warm solves of a live round: they start near the optimum (the
    /// last map), so a looser tolerance, one alternation and no relocation sweep (the basin
    /// checks move misplaced nodes); subgraph solutions (starts for the aggregator) skip the
    /// uncertainty, and the final map's large-path solves compute it only for every
    /// `uncertainty_every_tables` tables.
    fn warm_cfg(&self, final_map: bool) -> SolverConfig {
        let s = &self.cfg.solver;
        SolverConfig {
            max_iterations: self.cfg.refine_iterations,
            outer_rounds: 1,
            relocation_sweeps: 0,
            relative_tolerance: self.cfg.warm_relative_tolerance,
            exact_std_max_nodes: if final_map { s.exact_std_max_nodes } else { 0 },
            // where the map does not cover a component yet (cold start, joining nodes) one
            // angle start is enough: the basin checks try them all
            init_seeds: 1,
            range_start_max_nodes: 0,
            // the basin checks move misplaced nodes (as `relocation_sweeps: 0` above)
            large: crate::large::LargeConfig {
                warm_iterations: self.cfg.warm_large_iterations,
                warm_relocation: false,
                // the large path's `std_m` (a selected inversion) on the tables that compute it;
                // the small path's exact marginals (≤ 300 nodes) are cheap, on every table
                uncertainty_max_nodes: if final_map && self.uncertainty_due() {
                    s.large.uncertainty_max_nodes
                } else {
                    0
                },
                ..s.large.clone()
            },
            ..s.clone()
        }
    }

    /// The oldest round a solve fuses (repeated reports of an edge are averaged).
    fn window_start(&self) -> u64 {
        (self.newest_round + 1).saturating_sub(self.cfg.window_rounds.max(1) as u64)
    }

    fn silent(&self, a: &AgentSeen) -> bool {
        a.last_round + self.cfg.silent_rounds < self.newest_round
    }

    /// The aggregator: stitch the subgraph solutions and publish the map when a round is in.
    fn stitch_due(&mut self, now_us: u64, emit: &mut dyn FnMut(Output)) {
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
        let waited = self.first_solution_us.get(&newest).is_some_and(|&t| now_us >= t + 2 * self.cfg.collect_ms * 1000);
        if !all_in && !waited {
            return;
        }
        let t_stitch = std::time::Instant::now();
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
            let Some((poses, _)) = refined.into_iter().min_by(|a, b| a.1.total_cmp(&b.1)) else { return };
            poses
        };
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
        tracing::debug!(round = newest, ms = t_stitch.elapsed().as_secs_f64() * 1e3, "table");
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
        let check_due = self.basin_round.is_none_or(|r| newest >= r + interval);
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
                    large: crate::large::LargeConfig {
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
    fn round_edges(&self, round: u64) -> (u32, f64) {
        // that round's batch of each node (newer rounds may have come in since: the window
        // keeps the last few, so the round is looked up, not assumed to be the latest)
        let (names, pairs) = self.window.links(|h| h.iter().rev().find(|b| b.round == round));
        let edges: Vec<(usize, usize)> = pairs.into_iter().collect();
        (edges.len() as u32, crate::schedule::round_latency_ms(&edges, names.len(), self.cfg.slot_ms))
    }
}

/// Whether a basin check's map is the current map's basin: every node it places is in the map,
/// within `tolerance_m` of the map's position (nodes that joined since the check's round do not
/// count; a node the check places and the map lacks does). The check keeps the map's frame when
/// the map wins inside it; a cold start that wins moves a group by more than noise.
pub fn same_basin(check: &HashMap<String, PriorPose>, map: &HashMap<String, PriorPose>, tolerance_m: f64) -> bool {
    !map.is_empty()
        && check.iter().all(|(id, p)| map.get(id).is_some_and(|q| (p.position - q.position).norm() <= tolerance_m))
}

/// A subgraph just solved, as the next round's edge selection needs it.
struct Solved {
    subgraph: u32,
    round: u64,
    net: Network,
    poses: Vec<WirePose>,
}

/// A basin check: the whole map of one round solved cold, the current map competing as one
/// more start (the lower cost wins). Warm refinement never leaves a wrong basin (a flipped or
/// misregistered group of nodes); this does, off the round's critical path: the transport
/// runs it on a worker thread and hands the result back with
/// [`LeaderCore::on_basin_result`].
#[derive(Clone, Debug)]
pub struct BasinJob {
    pub round: u64,
    net: Network,
    prior: HashMap<String, PriorPose>,
    cfg: SolverConfig,
}

#[derive(Clone, Debug)]
pub struct BasinResult {
    pub round: u64,
    poses: HashMap<String, PriorPose>,
}

impl BasinJob {
    pub fn run(self) -> BasinResult {
        let (poses, _) = solve_network(&self.net, &self.prior, &self.cfg, None, Start::Candidate, None);
        BasinResult { round: self.round, poses: poses.iter().map(|p| (p.id.clone(), p.prior())).collect() }
    }
}

/// How a solve uses its prior: as the start (cold where it covers too little), or as one
/// more candidate among the cold starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Start {
    Warm,
    Candidate,
}

/// The prior angle filter of the rounds (issue 3) on a leader's network: a bearing of a node
/// with known roll/pitch whose peer the previous map puts outside its array's field of view
/// (plus a margin, `limit_rad`) is wrong; it is dropped, the range kept. Returns how many
/// (none when `limit_rad` is 0: the filter is off).
fn drop_impossible_bearings(net: &mut Network, prior: &HashMap<String, PriorPose>, limit_rad: f64) -> usize {
    if limit_rad <= 0.0 {
        return 0;
    }
    let poses: Vec<Option<(Vec3, Mat3)>> =
        net.ids.iter().map(|id| prior.get(id).and_then(|p| Some((p.position, p.rotation?)))).collect();
    net.drop_bearings_outside_fov(&poses, limit_rad)
}

/// Solves `net`, warm from `prior` where it covers it. Returns the poses and the final cost.
fn solve_network(
    net: &Network,
    prior: &HashMap<String, PriorPose>,
    cfg: &SolverConfig,
    label: Option<u32>,
    mode: Start,
    analysis: Option<&mut Analysis>,
) -> (Vec<WirePose>, f64) {
    let warm: Vec<Option<PriorPose>> = net.ids.iter().map(|id| prior.get(id).copied()).collect();
    let sol = match (mode, analysis) {
        (Start::Warm, Some(a)) => solver::solve_warm_reusing(net, cfg, &warm, &mut Quiet, a),
        (Start::Warm, None) => solver::solve_warm(net, cfg, &warm, &mut Quiet),
        (Start::Candidate, _) => solver::solve_with_candidate(net, cfg, &warm, &mut Quiet),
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

/// Partition of the measurement graph — `ids` and the `links` between them (index pairs) —
/// into `k` connected regions (multi-source BFS from seeds spread by hop distance), each with a
/// halo: the outside nodes with two or more links into it. Deterministic in the order of `ids`.
pub fn partition(ids: &[&str], links: &BTreeSet<(usize, usize)>, k: usize) -> (Vec<Vec<String>>, Vec<Vec<String>>) {
    let n = ids.len();
    let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    for &(a, c) in links {
        if a != c {
            adj[a].insert(c);
            adj[c].insert(a);
        }
    }
    let bfs = |sources: &[usize]| -> (Vec<usize>, Vec<usize>) {
        let mut dist = vec![usize::MAX; n];
        let mut owner = vec![usize::MAX; n];
        let mut q = VecDeque::new();
        for (s, &v) in sources.iter().enumerate() {
            dist[v] = 0;
            owner[v] = s;
            q.push_back(v);
        }
        while let Some(v) = q.pop_front() {
            for &w in &adj[v] {
                if dist[w] == usize::MAX {
                    dist[w] = dist[v] + 1;
                    owner[w] = owner[v];
                    q.push_back(w);
                }
            }
        }
        (dist, owner)
    };
    let k = k.min(n).max(1);
    let mut seeds = vec![0usize];
    while seeds.len() < k {
        let (dist, _) = bfs(&seeds);
        // the farthest node (unreached nodes first: they start their own region)
        let far = (0..n).filter(|v| !seeds.contains(v)).max_by_key(|&v| (dist[v], std::cmp::Reverse(v)));
        match far {
            Some(v) => seeds.push(v),
            None => break,
        }
    }
    let (_, mut owner) = bfs(&seeds);
    // nodes no seed reaches join the first region (solved as their own component)
    for o in &mut owner {
        if *o == usize::MAX {
            *o = 0;
        }
    }
    let mut core = vec![Vec::new(); seeds.len()];
    for v in 0..n {
        core[owner[v]].push(ids[v].to_string());
    }
    let mut halo = vec![Vec::new(); seeds.len()];
    for v in 0..n {
        let mut links: BTreeMap<usize, usize> = BTreeMap::new();
        for &w in &adj[v] {
            if owner[w] != owner[v] {
                *links.entry(owner[w]).or_insert(0) += 1;
            }
        }
        for (g, c) in links {
            if c >= 2 {
                halo[g].push(ids[v].to_string());
            }
        }
    }
    (core, halo)
}

/// Brings subgraph solutions into one frame: anchored ones are already in the world frame;
/// the others are aligned (Kabsch on shared nodes, or a shared node's rotation when fewer
/// than three are shared) to what is placed, largest first. A node takes its pose from the
/// subgraph that owns it (`owner`; halo poses are weakly constrained and only align), else
/// from the first subgraph that placed it.
pub fn stitch(sols: &[&SubgraphSolution], owner: &HashMap<&str, u32>) -> HashMap<String, PriorPose> {
    let mut order: Vec<&SubgraphSolution> = sols.to_vec();
    order.sort_by_key(|s| {
        (std::cmp::Reverse(s.poses.iter().any(|p| p.anchored)), std::cmp::Reverse(s.poses.len()), s.subgraph)
    });
    let mut placed: HashMap<String, PriorPose> = HashMap::new();
    let mut pending: Vec<&SubgraphSolution> = order;
    let mut first = true;
    while !pending.is_empty() {
        let mut progress = false;
        let mut rest = Vec::new();
        for s in pending {
            let anchored = s.poses.iter().any(|p| p.anchored);
            let motion =
                if first || anchored { Some(crate::geometry::RigidMotion::identity()) } else { align(s, &placed) };
            match motion {
                Some(m) => {
                    for p in &s.poses {
                        let pr = p.prior();
                        let moved = PriorPose {
                            position: m.apply(&pr.position),
                            rotation: pr.rotation.map(|r| m.rotation * r),
                        };
                        if owner.get(p.id.as_str()) == Some(&s.subgraph) {
                            placed.insert(p.id.clone(), moved);
                        } else {
                            placed.entry(p.id.clone()).or_insert(moved);
                        }
                    }
                    first = false;
                    progress = true;
                }
                None => rest.push(s),
            }
        }
        if !progress {
            // no shared nodes: such a subgraph keeps its own frame
            for s in &rest {
                for p in &s.poses {
                    placed.entry(p.id.clone()).or_insert(p.prior());
                }
            }
            break;
        }
        pending = rest;
    }
    placed
}

fn align(s: &SubgraphSolution, placed: &HashMap<String, PriorPose>) -> Option<crate::geometry::RigidMotion> {
    let shared: Vec<(PriorPose, PriorPose)> =
        s.poses.iter().filter_map(|p| placed.get(&p.id).map(|q| (p.prior(), *q))).collect();
    if shared.is_empty() {
        return None;
    }
    let from: Vec<Vec3> = shared.iter().map(|(a, _)| a.position).collect();
    let to: Vec<Vec3> = shared.iter().map(|(_, b)| b.position).collect();
    let spread = from.iter().map(|p| (p - from[0]).norm()).fold(0.0, f64::max);
    if shared.len() >= 3 && spread > 1.0 {
        return Some(kabsch(&from, &to, None, false));
    }
    // a shared node whose rotation both know fixes the rotation
    let (a, b) = shared.iter().find(|(a, b)| a.rotation.is_some() && b.rotation.is_some())?;
    let rotation = b.rotation? * a.rotation?.transpose();
    Some(crate::geometry::RigidMotion { rotation, translation: b.position - rotation * a.position })
}

/// A table's poses without a fresh `std_m` take their node's last one (see
/// `uncertainty_every_tables`); those with one update it.
fn carry_std(poses: &mut [WirePose], last: &mut HashMap<String, f64>) {
    for p in poses {
        match p.std_m {
            Some(s) => {
                last.insert(p.id.clone(), s);
            }
            None => p.std_m = last.get(&p.id).copied(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::wire::{encode, MeasBatch, Message, WireRange};

    #[test]
    fn a_basin_check_is_adopted_only_when_it_moves_a_node_beyond_the_tolerance() {
        let pose = |x: f64| PriorPose { position: Vec3::new(x, 0.0, 0.0), rotation: None };
        let map: HashMap<String, PriorPose> = (0..5).map(|i| (format!("n{i}"), pose(i as f64))).collect();
        let mut check = map.clone();
        check.insert("n2".into(), pose(2.5));
        assert!(same_basin(&check, &map, 2.0), "half a metre is noise and motion");
        check.remove("n4");
        assert!(same_basin(&check, &map, 2.0), "a node that joined after the check does not count");
        check.insert("n1".into(), pose(6.0));
        assert!(!same_basin(&check, &map, 2.0), "a node 5 m away is another basin");
        let mut new_node = map.clone();
        new_node.insert("n9".into(), pose(0.0));
        assert!(!same_basin(&new_node, &map, 2.0), "a node the map lacks is news");
        assert!(!same_basin(&map, &HashMap::new(), 2.0), "no map yet: adopt");
    }

    /// Agreeing checks space the next ones out (×2 up to the maximum); an adopted one starts
    /// again from the first interval.
    #[test]
    fn basin_checks_back_off_while_they_agree() {
        let mut cfg = LeaderConfig {
            swarm: "t".into(),
            basin_check_rounds: 10,
            basin_check_max_rounds: 40,
            ..Default::default()
        };
        let mut small = LeaderCore::new("leader-1", cfg.clone()).unwrap();
        cfg.solver.large.min_nodes = 3; // a "large" map of three nodes
        let mut l = LeaderCore::new("leader-0", cfg).unwrap();
        l.aggregating = Some(Term::default());
        let pose = |x: f64| PriorPose { position: Vec3::new(x, 0.0, 0.0), rotation: None };
        l.prior = (0..3).map(|i| (format!("n{i}"), pose(i as f64))).collect();
        let agree = BasinResult { round: 1, poses: l.prior.clone() };
        let mut intervals = Vec::new();
        for _ in 0..4 {
            l.on_basin_result(agree.clone());
            intervals.push(l.basin_interval);
        }
        assert_eq!(intervals, [20, 40, 40, 40]);
        small.aggregating = Some(Term::default());
        small.prior = l.prior.clone();
        small.on_basin_result(agree.clone());
        assert_eq!(small.basin_interval, 10, "a small map's checks are cheap: no back-off");
        let mut moved = l.prior.clone();
        moved.insert("n1".into(), pose(9.0));
        l.on_basin_result(BasinResult { round: 2, poses: moved });
        assert_eq!((l.basin_interval, l.counters.basin_adopted, l.counters.basin_agreed), (10, 1, 4));
    }

    fn batch(node: &str, peer: &str, round: u64) -> MeasBatch {
        MeasBatch {
            node: node.into(),
            round,
            t: round as f64 * 0.05,
            sent_unix_us: 0,
            attitude: None,
            anchor: None,
            ranges: vec![WireRange {
                to: peer.into(),
                report: crate::network::RangeReport {
                    range_m: 5.0,
                    range_std_m: Some(0.1),
                    azimuth_rad: None,
                    elevation_rad: None,
                    angle_std_rad: None,
                    los: Some(true),
                },
            }],
        }
    }

    /// The prior angle filter maps the previous map onto the network by node id: b sits
    /// behind a (a faces +x, its roll/pitch known), so a's angle of b is dropped, the range
    /// kept; a prior without rotations judges nothing.
    #[test]
    fn the_prior_drops_angles_the_array_cannot_see() {
        let mut a = batch("a", "b", 1);
        a.attitude = Some((0.0, 0.0));
        a.ranges[0].report.azimuth_rad = Some(0.3);
        a.ranges[0].report.elevation_rad = Some(0.0);
        let recs: Vec<_> = [a, batch("b", "a", 1)].iter().flat_map(|b| b.records()).collect();
        let fresh = || Network::from_records(&recs, &Default::default());
        assert!(fresh().edges[0].bearing_ab.is_some(), "inside the field of view: the plain filter keeps it");
        let pose = |x: f64, rotation| PriorPose { position: Vec3::new(x, 0.0, 0.0), rotation };
        let behind: HashMap<String, PriorPose> =
            [("a".into(), pose(0.0, Some(Mat3::identity()))), ("b".into(), pose(-5.0, Some(Mat3::identity())))].into();
        assert_eq!(drop_impossible_bearings(&mut fresh(), &behind, 0.0), 0, "a limit of 0: the filter is off");
        let mut net = fresh();
        assert_eq!(drop_impossible_bearings(&mut net, &behind, 70f64.to_radians()), 1);
        assert!(net.edges[0].bearing_ab.is_none() && net.edges[0].bearing_ba.is_none());
        assert!((net.edges[0].range_m - 5.0).abs() < 1e-9, "the range is kept");
        let in_front: HashMap<String, PriorPose> =
            [("a".into(), pose(0.0, Some(Mat3::identity()))), ("b".into(), pose(5.0, None))].into();
        assert_eq!(drop_impossible_bearings(&mut fresh(), &in_front, 70f64.to_radians()), 0);
        let unrotated: HashMap<String, PriorPose> =
            [("a".into(), pose(0.0, None)), ("b".into(), pose(-5.0, None))].into();
        assert_eq!(drop_impossible_bearings(&mut fresh(), &unrotated, 70f64.to_radians()), 0);
    }

    /// The final map's large-path `std_m` is computed for every `uncertainty_every_tables`
    /// tables (1: every table, 0: never), and the tables between carry each node's last one;
    /// the small path's exact marginals stay on every table, subgraph solutions get none.
    #[test]
    fn the_final_maps_std_is_computed_every_few_tables_and_carried_between() {
        let mut l = LeaderCore::new("leader-0", LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() }).unwrap();
        let full = l.cfg.solver.large.uncertainty_max_nodes;
        let every = l.cfg.uncertainty_every_tables;
        assert!(every > 1 && full > 0);
        let with_std: Vec<bool> = (0..2 * every)
            .map(|t| {
                l.counters.tables = t;
                l.warm_cfg(true).large.uncertainty_max_nodes == full
            })
            .collect();
        assert_eq!(with_std.iter().filter(|&&w| w).count(), 2, "{with_std:?}");
        assert!(with_std[0] && with_std[every as usize]);
        l.counters.tables = 1;
        assert_eq!(l.warm_cfg(true).exact_std_max_nodes, l.cfg.solver.exact_std_max_nodes);
        assert_eq!(l.warm_cfg(false).large.uncertainty_max_nodes, 0);
        l.cfg.uncertainty_every_tables = 1;
        assert_eq!(l.warm_cfg(true).large.uncertainty_max_nodes, full);
        l.cfg.uncertainty_every_tables = 0;
        l.counters.tables = 0;
        assert_eq!(l.warm_cfg(true).large.uncertainty_max_nodes, 0);
        let pose = |id: &str, std_m: Option<f64>| WirePose {
            id: id.into(),
            position: [0.0; 3],
            rotation: None,
            roll_pitch: None,
            std_m,
            subgraph: 0,
            anchored: false,
        };
        let mut last = HashMap::new();
        let mut fresh = vec![pose("a", Some(0.2)), pose("b", Some(0.5))];
        carry_std(&mut fresh, &mut last);
        let mut next = vec![pose("a", None), pose("b", Some(0.4)), pose("c", None)];
        carry_std(&mut next, &mut last);
        let stds: Vec<Option<f64>> = next.iter().map(|p| p.std_m).collect();
        assert_eq!(stds, [Some(0.2), Some(0.4), None]);
    }

    /// A table's edges are its own round's, even when newer rounds came in before the stitch.
    #[test]
    fn round_edges_are_those_of_the_round_asked_for() {
        let mut l = LeaderCore::new("leader-0", LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() }).unwrap();
        let keys = l.keys().clone();
        for round in 1..=3 {
            for (a, b) in [("a", "b"), ("b", "c"), ("c", "b")] {
                l.on_message(&keys.meas(a), &encode(&Message::Measurements(batch(a, b, round))), 0);
            }
        }
        // round 4 measures only a–b
        l.on_message(&keys.meas("a"), &encode(&Message::Measurements(batch("a", "b", 4))), 0);
        assert_eq!(l.round_edges(2).0, 2, "round 2 had a–b and b–c");
        assert_eq!(l.round_edges(4).0, 1);
    }
}
