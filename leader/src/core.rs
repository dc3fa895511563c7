//! A leader candidate's state machine: what it has heard (measurement windows, liveliness, the
//! plan, the latest map) and how messages and ticks drive it. The work of each tick is in the
//! modules beside this one: [`crate::election`], [`crate::solving`], [`crate::aggregation`],
//! [`crate::selection`].

use crate::admission::{RoundClock, Senders};
use crate::config::LeaderConfig;
use crate::links::LinkBook;
use crate::window::{Intake, MeasWindow};
use crate::Output;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::sync::{Arc, RwLock};
use swarmloc::protocol::keys::{Keys, Role};
use swarmloc::protocol::wire::{self, Decoded, MeasBatch, Message, Plan, PoseTable, SubgraphSolution, Term, WireStats};
use swarmloc::protocol::Liveliness;
use swarmloc::solve::clock::{Clock, WallClock};
use swarmloc::solve::levelled::Analysis;
use swarmloc::solve::PriorPose;

/// What a leader did, for reports and tests.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LeaderCounters {
    pub batches: u64,
    pub subgraph_solves: u64,
    pub tables: u64,
    pub plans: u64,
    pub takeovers: u64,
    pub solve_us_total: u64,
    /// Each table's stitch (µs): the subgraph solutions moved into one frame; the last
    /// [`STITCH_SAMPLES`] of them, and their total.
    pub stitch_us: Vec<u64>,
    pub stitch_us_total: u64,
    /// A subgraph's basin checks that found another basin (its next solve starts from their
    /// map) and that found the current one; the aggregator's of the whole map likewise (their
    /// map is the next table's).
    pub basin_adopted: u64,
    pub basin_agreed: u64,
    pub map_basin_adopted: u64,
    pub map_basin_agreed: u64,
    /// Schedules sent (a node's peers changed, or the periodic re-send).
    pub schedules: u64,
    /// Bearings the prior angle filter dropped (subgraph solves and the aggregator's).
    pub prior_dropped_bearings: u64,
    /// Subgraph solves on the large-network path that reused their last symbolic analysis,
    /// and those that analysed their pattern (see `large::Analysis`).
    pub analyses_reused: u64,
    pub analyses_made: u64,
    /// What this process heard on measurement keys since its subscriptions last changed (see
    /// [`LeaderCore::hearing`]): messages and bytes, and the bytes of the batches of the core
    /// nodes it serves (each once, as [`wire::batch_len`] counts them) — the swarm's traffic
    /// about its subgraphs, against which its inbound traffic is measured. Before a plan every
    /// leader hears every node; after, each its subgraphs' cores and halos.
    pub inbound_meas_messages: u64,
    pub inbound_meas_bytes: u64,
    pub core_batch_bytes: u64,
    /// The rounds those counters cover (the newest round heard when they started, and now), and
    /// the nodes of the cores and halos served meanwhile.
    pub inbound_from_round: u64,
    pub inbound_to_round: u64,
    pub served_core_nodes: u64,
    pub served_halo_nodes: u64,
}

/// How many stitch durations the counters keep.
pub const STITCH_SAMPLES: usize = 100_000;

impl LeaderCounters {
    pub(crate) fn record_stitch(&mut self, us: u64) {
        if self.stitch_us.len() < STITCH_SAMPLES {
            self.stitch_us.push(us);
        }
        self.stitch_us_total += us;
    }
}

/// The basin checks of one subgraph: one is out, the round of the last, the rounds until the
/// next (see `basin_check_max_rounds`), and the map of one that found another basin (the start
/// of the subgraph's next solve).
#[derive(Default)]
pub(crate) struct BasinState {
    pub(crate) pending: bool,
    pub(crate) round: Option<u64>,
    pub(crate) interval: u64,
    pub(crate) found: Option<HashMap<String, PriorPose>>,
}

pub(crate) struct AgentSeen {
    pub(crate) alive: bool,
    pub(crate) last_round: u64,
}

/// One leader candidate (and, when elected, the aggregator).
pub struct LeaderCore {
    pub id: String,
    pub(crate) cfg: LeaderConfig,
    pub(crate) keys: Keys,
    pub(crate) leaders: BTreeSet<String>,
    pub(crate) agents: BTreeMap<String, AgentSeen>,
    /// Leaders alive but passed over: an aggregator that stalled (no table while it held its
    /// token), or this process once another took over while it was stopped.
    pub(crate) passed_over: BTreeSet<String>,
    /// The elected aggregator as this process last saw it, and since when it waits for its
    /// table: the later of its election and its last table (µs).
    pub(crate) awaited: Option<(String, u64)>,
    /// When this process first ticked (µs).
    pub(crate) started_us: Option<u64>,
    /// A term in this aggregator's name outranks its own: issue a newer one.
    pub(crate) reassert: bool,
    /// A plan in this aggregator's name that it did not issue went out: publish its own again
    /// (at most once a round).
    pub(crate) republish_plan: bool,
    /// The last tick (µs), and when a tick last came after a stop longer than
    /// `stalled_aggregator_ms` (the process was stopped, or hung).
    pub(crate) last_tick_us: Option<u64>,
    pub(crate) resumed_us: Option<u64>,
    /// Rounds read against this process's clock, and which host speaks for each node (see
    /// [`crate::admission`]).
    pub(crate) round_clock: RoundClock,
    /// Tokens and claims, shared with the receive threads' gate (see [`LeaderCore::gate`]).
    pub(crate) senders: Arc<RwLock<Senders>>,
    pub(crate) forgotten_round: u64,
    /// The last `window_rounds` batches of each node.
    pub(crate) window: MeasWindow,
    /// Local arrival time of each recent round's first batch.
    pub(crate) first_seen: BTreeMap<u64, u64>,
    pub(crate) newest_round: u64,
    /// The round in which a node was first heard from, most recently.
    pub(crate) last_new_node_round: u64,
    pub(crate) max_epoch: u64,
    /// Shared, so that the per-tick checks do not copy a large swarm's partition.
    pub(crate) plan: Option<Arc<Plan>>,
    pub(crate) plan_published_round: u64,
    /// Subgraphs this process served at its last tick (to notice take-overs).
    pub(crate) serving: BTreeSet<u32>,
    pub(crate) solved_round: HashMap<u32, u64>,
    /// Links seen measured, the candidates of edge selection.
    pub(crate) links: LinkBook,
    /// per subgraph served, the last solve's symbolic analysis (see [`Analysis`])
    pub(crate) analyses: HashMap<u32, Analysis>,
    /// Solves of each subgraph this process served (the large path's `std_m` comes with every
    /// `uncertainty_every_tables`-th).
    pub(crate) solves_of: HashMap<u32, u64>,
    /// each node's latest `std_m`, carried into the tables that do not compute it (see
    /// `uncertainty_every_tables`)
    pub(crate) last_std: HashMap<String, f64>,
    /// The schedule last sent to each node this process serves, and when they were all sent
    /// again last (a restarted agent gets its schedule back).
    pub(crate) scheduled: HashMap<String, Option<Vec<String>>>,
    pub(crate) schedules_resent_round: u64,
    /// The latest map (from any aggregator), the warm start of every solve.
    pub(crate) prior: HashMap<String, PriorPose>,
    pub(crate) prior_term: Term,
    // aggregator
    pub(crate) aggregating: Option<Term>,
    pub(crate) solutions: BTreeMap<u32, SubgraphSolution>,
    pub(crate) table_round: Option<u64>,
    /// The basin checks of each subgraph this process serves (see [`crate::basin`]).
    pub(crate) basins: HashMap<u32, BasinState>,
    /// The aggregator's checks of the whole map's basin (with several subgraphs), on the
    /// networks the leaders last reported; a check that found another basin is the next
    /// table's map.
    pub(crate) map_basin: BasinState,
    pub(crate) reported_networks: BTreeMap<u32, swarmloc::protocol::leader_to_leader::SubgraphNetwork>,
    pub(crate) basin: Option<HashMap<String, PriorPose>>,
    /// The links each subgraph's leader last reported seeing measured (see
    /// `links_every_solves`): what the aggregator partitions the swarm from.
    pub(crate) reported_links: BTreeMap<u32, swarmloc::protocol::leader_to_leader::SeenLinks>,
    /// The measurement keys this process subscribes to, and the core nodes of the subgraphs it
    /// serves (see [`LeaderCore::hearing`]).
    pub(crate) heard_patterns: Vec<String>,
    pub(crate) served_core: HashSet<String>,
    /// The plan those were made for.
    pub(crate) heard_plan: Option<Arc<Plan>>,
    /// The plan the aggregator last stitched under, and which subgraph owns each node in it.
    pub(crate) owners: Option<(Arc<Plan>, rustc_hash::FxHashMap<String, u32>)>,
    /// When each subgraph's current solution arrived (µs).
    pub(crate) solution_arrived_us: BTreeMap<u32, u64>,
    pub stats: WireStats,
    pub counters: LeaderCounters,
    /// Return every accepted batch as [`Output::Handled`] (for recording).
    pub emit_handled: bool,
    /// What the solves' and the table's durations are read from (the counters, `solve_us`, the
    /// debug log); the system's clock unless [`LeaderCore::with_clock`] says otherwise.
    pub(crate) clock: Arc<dyn Clock>,
}

impl LeaderCore {
    pub fn new(id: &str, mut cfg: LeaderConfig) -> Result<Self, swarmloc::protocol::keys::KeyError> {
        swarmloc::protocol::keys::check_chunk("leader id", id)?;
        cfg.solver = cfg.fused_solver();
        let keys = Keys::new(&cfg.swarm)?;
        let window = MeasWindow::new(cfg.window_rounds, cfg.solver.measurement.clone());
        let round_clock = RoundClock::new(cfg.round_period_ms, cfg.epoch_unix_us, cfg.clock_window_ms);
        let mut leaders = BTreeSet::new();
        leaders.insert(id.to_string());
        Ok(Self {
            id: id.to_string(),
            cfg,
            keys,
            leaders,
            agents: BTreeMap::new(),
            passed_over: BTreeSet::new(),
            awaited: None,
            started_us: None,
            reassert: false,
            republish_plan: false,
            last_tick_us: None,
            resumed_us: None,
            round_clock,
            senders: Arc::default(),
            forgotten_round: 0,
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
            solves_of: HashMap::new(),
            last_std: HashMap::new(),
            scheduled: HashMap::new(),
            schedules_resent_round: 0,
            prior: HashMap::new(),
            prior_term: Term::default(),
            aggregating: None,
            solutions: BTreeMap::new(),
            table_round: None,
            basins: HashMap::new(),
            map_basin: BasinState::default(),
            reported_networks: BTreeMap::new(),
            basin: None,
            reported_links: BTreeMap::new(),
            heard_patterns: Vec::new(),
            served_core: HashSet::new(),
            heard_plan: None,
            owners: None,
            solution_arrived_us: BTreeMap::new(),
            stats: WireStats::default(),
            counters: LeaderCounters::default(),
            emit_handled: false,
            clock: Arc::new(WallClock::default()),
        })
    }

    /// The same leader timing its work on `clock` (a scripted one makes the counters
    /// repeatable).
    pub fn with_clock(self, clock: Arc<dyn Clock>) -> Self {
        Self { clock, ..self }
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    /// Whether a message on `key` is worth decoding (see [`Senders::admits`]): with
    /// `require_tokens`, measurements only from known nodes and hosts; everything else is.
    pub fn gate(&self) -> swarmloc::transport::Gate {
        let senders = self.senders.clone();
        let keys = self.keys.clone();
        let on = self.cfg.require_tokens;
        Arc::new(move |key: &str| {
            // the sender is the last chunk, under a subgraph or not
            !on || !keys.is_meas(key) || senders.read().is_ok_and(|s| s.admits(Keys::last_chunk(key)))
        })
    }

    /// The key expressions this process subscribes to, measurements aside (see
    /// [`Self::hearing`]).
    pub fn subscriptions(&self) -> Vec<String> {
        vec![self.keys.plan(), self.keys.subgraph_all(), self.keys.poses()]
    }

    /// The measurement keys this process is to hear, when they or the partition changed since it
    /// last asked: before a plan every node's; then those of the subgraphs it serves (their
    /// cores and halos), and the aggregator's also the nodes no plan names yet. Its inbound
    /// counters start again with each change.
    pub fn hearing(&mut self) -> Option<Vec<String>> {
        let plan = self.plan.clone();
        let served: Vec<u32> = plan.as_ref().map_or(Vec::new(), |p| {
            (0..p.core.len() as u32).filter(|&k| self.leader_of(k) == Some(&self.id)).collect()
        });
        let mut patterns = Vec::new();
        match &plan {
            // every node, planned or not: a leader that (re)starts among others learns the
            // swarm before it may aggregate
            None => patterns.push(self.keys.meas_any()),
            Some(_) => {
                if self.is_aggregator() || self.aggregating.is_some() {
                    patterns.push(self.keys.meas_all());
                }
                patterns.extend(served.iter().map(|&k| self.keys.meas_part_all(k)));
            }
        }
        // (a plan published again is the same partition; a new one may serve other nodes under
        // the same keys)
        let same_plan = match (&plan, &self.heard_plan) {
            (Some(a), Some(b)) => Arc::ptr_eq(a, b) || a.core == b.core,
            (None, None) => true,
            _ => false,
        };
        self.heard_plan = plan.clone();
        if patterns == self.heard_patterns && same_plan {
            return None;
        }
        let mut core = HashSet::new();
        let mut halo = 0;
        if let Some(p) = &plan {
            for &k in &served {
                core.extend(p.core[k as usize].iter().cloned());
                halo += p.halo[k as usize].len();
            }
        }
        let c = &mut self.counters;
        (c.inbound_meas_messages, c.inbound_meas_bytes, c.core_batch_bytes) = (0, 0, 0);
        (c.inbound_from_round, c.inbound_to_round) = (self.newest_round, self.newest_round);
        (c.served_core_nodes, c.served_halo_nodes) = (core.len() as u64, halo as u64);
        self.served_core = core;
        self.heard_patterns = patterns.clone();
        Some(patterns)
    }

    /// The leaders that serve: live, not passed over, in id order.
    pub(crate) fn serving_leaders(&self) -> impl Iterator<Item = &String> + '_ {
        self.leaders.iter().filter(|l| !self.passed_over.contains(*l))
    }

    /// The aggregator: the lowest serving leader's id.
    pub fn elected(&self) -> Option<&String> {
        self.serving_leaders().next()
    }

    pub fn is_aggregator(&self) -> bool {
        self.elected() == Some(&self.id)
    }

    /// Whether `term` may come from this swarm: issued by a live leader, at an epoch at most
    /// [`swarmloc::protocol::term::EPOCH_STEP`] beyond the highest seen (epochs grow by one per
    /// take-over; a forged epoch of `u64::MAX` would outrank every later aggregator).
    pub(crate) fn plausible_term(&self, term: &Term) -> bool {
        self.leaders.contains(&term.leader) && term.within_step_of(self.max_epoch)
    }

    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_deref()
    }

    /// The live leader serving subgraph `k` (the rule every process evaluates alike).
    pub fn leader_of(&self, k: u32) -> Option<&String> {
        let n = self.serving_leaders().count();
        (n > 0).then(|| self.serving_leaders().nth(k as usize % n)).flatten()
    }

    pub fn on_liveliness(&mut self, l: &Liveliness) {
        match l.role {
            Role::Leader => {
                if l.alive {
                    self.leaders.insert(l.id.clone());
                } else if l.id != self.id {
                    self.leaders.remove(&l.id);
                    // whoever was passed over may serve again (a stalled one is passed over
                    // again if it still publishes nothing)
                    self.passed_over.clear();
                    tracing::info!(leader = %l.id, "leader left");
                }
            }
            Role::Agent => {
                let a = self
                    .agents
                    .entry(l.id.clone())
                    .or_insert(AgentSeen { alive: l.alive, last_round: self.newest_round });
                a.alive = l.alive;
                if let Ok(mut s) = self.senders.write() {
                    if l.alive {
                        s.tokens.insert(l.id.clone());
                    } else {
                        s.tokens.remove(&l.id);
                    }
                }
                if !l.alive {
                    tracing::warn!(node = %l.id, "agent left: node lost");
                }
            }
            Role::Host => {
                if let (Some((host, node)), Ok(mut s)) = (l.id.split_once('/'), self.senders.write()) {
                    s.on_hosted(host, node, l.alive);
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
        if self.keys.is_meas(key) {
            self.counters.inbound_meas_messages += 1;
            self.counters.inbound_meas_bytes += d.len as u64;
        }
        let Some(msg) = self.stats.count(key, d) else { return Vec::new() };
        match msg {
            Message::Measurements(b) => {
                if Keys::last_chunk(key) != b.node {
                    self.stats.refuse("batch under another node's key");
                    return Vec::new();
                }
                let host = b.node.clone();
                self.accept_batch(b, &host, now_us).into_iter().collect()
            }
            Message::MeasBundle(bundle) => {
                if Keys::last_chunk(key) != bundle.host {
                    self.stats.refuse("bundle under another host's key");
                    return Vec::new();
                }
                let host = bundle.host;
                bundle.batches.into_iter().filter_map(|b| self.accept_batch(b, &host, now_us)).collect()
            }
            Message::Plan(p) => {
                self.accept_plan(p, now_us);
                Vec::new()
            }
            Message::Subgraph(s) => {
                self.accept_solution(*s, now_us);
                Vec::new()
            }
            Message::Poses(t) => {
                self.accept_table(t, now_us);
                Vec::new()
            }
            Message::Schedule(_) => Vec::new(),
        }
    }

    /// A node's batch into the window, as `host` published it; returned for recording when that
    /// is asked for.
    pub(crate) fn accept_batch(&mut self, mut b: MeasBatch, host: &str, now_us: u64) -> Option<Output> {
        if self.cfg.require_tokens && !self.agents.get(&b.node).is_some_and(|a| a.alive) {
            self.stats.refuse("node without a liveliness token");
            return None;
        }
        let round = match self.round_clock.admit(&b.node, b.round, now_us) {
            Ok(r) => r,
            Err(cause) => {
                self.stats.refuse(cause);
                return None;
            }
        };
        if self.cfg.require_tokens && host != b.node && !self.senders.read().is_ok_and(|s| s.hosts(host, &b.node)) {
            self.stats.refuse("node in a bundle of a host without its token");
            return None;
        }
        let allowed =
            self.senders.write().is_ok_and(|mut s| s.claims.allow(&b.node, host, round, self.cfg.silent_rounds));
        if !allowed {
            self.stats.refuse("node spoken for by another host");
            return None;
        }
        if self.window.newest(&b.node).is_none() && self.window.heard_count() >= self.cfg.max_nodes {
            self.stats.refuse("more nodes than max_nodes");
            return None;
        }
        b.round = round;
        self.counters.batches += 1;
        self.first_seen.entry(b.round).or_insert(now_us);
        self.newest_round = self.newest_round.max(b.round);
        let a = self.agents.entry(b.node.clone()).or_insert(AgentSeen { alive: true, last_round: b.round });
        a.last_round = a.last_round.max(b.round);
        let intake = self.window.push(&b);
        match intake {
            Intake::NewNode => self.last_new_node_round = b.round,
            Intake::Accepted => {}
            Intake::Stale => self.stats.stale += 1,
        }
        if intake != Intake::Stale && self.served_core.contains(&b.node) {
            self.counters.core_batch_bytes += wire::batch_len(&b) as u64;
        }
        self.counters.inbound_to_round = self.newest_round;
        self.emit_handled.then_some(Output::Handled(b))
    }

    /// A plan: the current one when the elected aggregator issued it under a newer term. An
    /// aggregator that was stopped and finds another issuing a newer term (it was passed over)
    /// yields to it; one that was not outbids it (a forged plan in another leader's name, or a
    /// leader that passed it over wrongly, would otherwise split the swarm).
    pub(crate) fn accept_plan(&mut self, p: Plan, now_us: u64) {
        if !self.plausible_term(&p.term) {
            self.stats.refuse("plan from no live leader, or at a far epoch");
            return;
        }
        if p.term.leader == self.id {
            // this process's own plan, delivered back; any other in its name is forged
            if !self.plan.as_ref().is_some_and(|q| q.term == p.term && q.round == p.round) {
                self.stats.refuse("plan in this leader's name");
                self.outbid(&p.term);
                // agents follow the latest plan of the tables' term: the real one again
                self.republish_plan = true;
            }
            return;
        }
        self.max_epoch = self.max_epoch.max(p.term.epoch);
        if self.elected() != Some(&p.term.leader) {
            let outranked = self.aggregating.as_ref().is_some_and(|t| p.term > *t);
            let was_stopped =
                self.resumed_us.is_some_and(|r| now_us < r.saturating_add(5 * self.cfg.stalled_aggregator_ms * 1000));
            if !(outranked && was_stopped) {
                self.stats.refuse("plan not from the elected aggregator");
                self.outbid(&p.term);
                return;
            }
            tracing::warn!(id = %self.id, by = %p.term.leader, "another aggregator took over while this one was stopped: passed over");
            self.passed_over.insert(self.id.clone());
        }
        let newer = self.plan.as_ref().is_none_or(|q| (&p.term, p.round) > (&q.term, q.round));
        if newer && self.aggregating.as_ref().is_none_or(|t| p.term > *t) {
            if self.aggregating.take().is_some() {
                tracing::info!(term = ?p.term, "a newer aggregator took over");
            }
            if self.plan.as_ref().is_none_or(|q| q.core != p.core) {
                // another partition: its subgraphs' basins are checked afresh
                self.basins.clear();
            }
            self.plan = Some(Arc::new(p));
        } else if !newer {
            self.stats.stale += 1;
        }
    }

    /// A pose table: the start of the next solves when the elected aggregator published it under
    /// the newest term; any plausible one teaches the epoch.
    pub(crate) fn accept_table(&mut self, t: PoseTable, now_us: u64) {
        if !self.plausible_term(&t.term) {
            self.stats.refuse("table from no live leader, or at a far epoch");
            return;
        }
        if t.term.leader == self.id {
            // this process's own table, delivered back; any other in its name is forged
            if self.aggregating.as_ref() != Some(&t.term) {
                self.stats.refuse("table in this leader's name");
            }
            return;
        }
        self.max_epoch = self.max_epoch.max(t.term.epoch);
        if self.passed_over.remove(&t.term.leader) {
            // it publishes again: it serves again (and is passed over again if it stops)
            tracing::info!(leader = %t.term.leader, "a passed-over aggregator publishes again");
        }
        if self.awaited.as_ref().is_some_and(|(a, _)| *a == t.term.leader) {
            self.awaited = Some((t.term.leader.clone(), now_us));
        }
        if self.elected() != Some(&t.term.leader) {
            self.stats.refuse("table not from the elected aggregator");
        } else if self.plan.as_ref().is_some_and(|p| p.term != t.term) {
            // an aggregator's tables carry the term of the plan it issued first
            self.stats.refuse("table under another term than the plan's");
        } else if t.term >= self.prior_term {
            self.prior_term = t.term.clone();
            self.prior = t.poses.iter().map(|p| (p.id.clone(), p.prior())).collect();
        } else {
            self.stats.stale += 1;
        }
    }

    /// A term in this aggregator's name that it did not issue: when it outranks its own, the
    /// next tick issues a newer one (others would follow the forged one).
    fn outbid(&mut self, forged: &Term) {
        if self.aggregating.as_ref().is_some_and(|t| forged > t) {
            self.max_epoch = self.max_epoch.max(forged.epoch);
            self.reassert = true;
        }
    }

    /// Forgets nodes neither heard from for `forget_after_rounds` nor holding a token (checked
    /// every 20 rounds).
    pub(crate) fn forget_quiet_nodes(&mut self) {
        if self.newest_round < self.forgotten_round.saturating_add(20) {
            return;
        }
        self.forgotten_round = self.newest_round;
        let before = self.newest_round.saturating_sub(self.cfg.forget_after_rounds);
        let gone: HashSet<String> = self
            .window
            .quiet_since(before)
            .into_iter()
            .filter(|n| !self.agents.get(n).is_some_and(|a| a.alive))
            .collect();
        if gone.is_empty() {
            return;
        }
        tracing::info!(nodes = gone.len(), "forgot nodes long silent and without a token");
        self.window.forget(&gone);
        for n in &gone {
            self.agents.remove(n);
            if let Ok(mut s) = self.senders.write() {
                s.claims.forget(n);
            }
            self.round_clock.forget(n);
            self.last_std.remove(n);
            self.scheduled.remove(n);
        }
    }

    pub(crate) fn accept_solution(&mut self, mut s: SubgraphSolution, now_us: u64) {
        let Some(plan) = &self.plan else { return };
        if self.aggregating.is_none() || s.plan != plan.term || s.subgraph as usize >= plan.core.len() {
            self.stats.stale += 1;
            return;
        }
        if self.leader_of(s.subgraph) != Some(&s.leader) {
            self.stats.refuse("solution from a leader not serving its subgraph");
            return;
        }
        if s.round > self.newest_round.saturating_add(self.cfg.clock_window_ms / self.cfg.round_period_ms.max(1)) {
            self.stats.refuse("solution of a round ahead of the leader's clock");
            return;
        }
        let k = s.subgraph as usize;
        let members: HashSet<&str> = plan.core[k].iter().chain(&plan.halo[k]).map(String::as_str).collect();
        if !s.poses.iter().all(|p| members.contains(p.id.as_str())) {
            self.stats.refuse("solution places nodes outside its subgraph");
            return;
        }
        if let Some(l) = s.links.take() {
            self.reported_links.insert(s.subgraph, l);
        }
        if let Some(n) = s.network.take() {
            self.reported_networks.insert(s.subgraph, n);
        }
        if self.solutions.get(&s.subgraph).is_some_and(|o| o.round >= s.round) {
            return;
        }
        self.solution_arrived_us.insert(s.subgraph, now_us);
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
        self.started_us.get_or_insert(now_us);
        if self.last_tick_us.is_some_and(|t| now_us > t.saturating_add(self.cfg.stalled_aggregator_ms * 1000)) {
            tracing::warn!(id = %self.id, "this process was stopped or hung; it resumes");
            self.resumed_us = Some(now_us);
        }
        self.last_tick_us = Some(now_us);
        self.forget_quiet_nodes();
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
    }

    pub(crate) fn publish(&self, key: String, msg: &Message, out: &mut Vec<Output>) {
        out.push(Output::Publish { key, bytes: wire::encode(msg) });
    }
}
