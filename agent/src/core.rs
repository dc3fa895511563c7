//! The agent of one process as a state machine: the nodes it hosts, their measurement source,
//! their schedules. It takes messages and clock readings (µs since the Unix epoch) and returns
//! what to publish, free of I/O.

use crate::Output;
use std::collections::{BTreeMap, HashMap};
use swarmloc::model::format::{RangeRecord, Record};
use swarmloc::protocol::keys::{check_chunk, KeyError, Keys};
use swarmloc::protocol::wire::{self, Decoded, MeasBatch, MeasBundle, Message, Term, WireRange, WireStats};
use swarmloc::sim::World;

/// Where a node's measurements come from.
pub enum Source {
    /// The simulated radio of a shared scenario: `nodes` are indices into the world.
    Sim { world: std::sync::Arc<World>, nodes: Vec<usize> },
    /// A recorded interchange log: its records grouped into rounds by time, played from the
    /// first live round on (the last round is held: static nodes keep reporting it).
    Replay { rounds: Vec<Vec<Record>>, statics: Vec<Record> },
    /// Records pushed by a device driver (JSON Lines on stdin), flushed once per round.
    Lines { pending: Vec<Record>, statics: Vec<Record> },
}

/// Agent settings (`configs/agent.toml`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    pub swarm: String,
    /// Round period (ms): 50 = the 20 Hz of the paper's radios.
    pub round_period_ms: u64,
    /// Start of round 0 (µs since the Unix epoch); 0 = when the agent starts.
    pub epoch_unix_us: u64,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self { swarm: "default".into(), round_period_ms: 50, epoch_unix_us: 0 }
    }
}

pub struct AgentCore {
    keys: Keys,
    cfg: AgentConfig,
    /// Ids of the hosted nodes.
    pub nodes: Vec<String>,
    source: Source,
    /// Peers each node is to measure (absent: all it can reach), and its full rounds.
    schedules: HashMap<String, (Vec<String>, u64)>,
    /// The peers last passed on to the device driver (the stdin source), per node.
    driver_told: HashMap<String, Option<Vec<String>>>,
    last_round: Option<u64>,
    first_round: Option<u64>,
    pub stats: WireStats,
    pub published: u64,
    /// The newest term of a schedule or table taken (see [`AgentCore::current_term`]), and the
    /// round it last spoke in.
    term: Term,
    term_round: u64,
    /// The subgraphs the current plan puts each hosted node in (its core's first, then those
    /// whose halo it is in), and that plan's term and round. A node no plan names publishes
    /// under the one-chunk keys the aggregator hears.
    parts: HashMap<String, Vec<u32>>,
    /// A plan under a newer term than the tables': followed once that term's first table or
    /// schedule comes (a plan that only claims a newer term would otherwise redirect the
    /// batches away from the leaders that serve them).
    pending_plan: Option<swarmloc::protocol::wire::Plan>,
}

/// Rounds after which a term that has said nothing gives way to an older one.
pub const TERM_LAPSE_ROUNDS: u64 = 100;

impl AgentCore {
    pub fn new(cfg: AgentConfig, nodes: Vec<String>, source: Source) -> Result<Self, KeyError> {
        for n in &nodes {
            check_chunk("node id", n)?;
        }
        if let (true, Some(first)) = (nodes.len() > 1, nodes.first()) {
            check_chunk("host id (host-<first node>)", &format!("host-{first}"))?;
        }
        Ok(Self {
            keys: Keys::new(&cfg.swarm)?,
            cfg,
            nodes,
            source,
            schedules: HashMap::new(),
            driver_told: HashMap::new(),
            last_round: None,
            first_round: None,
            stats: WireStats::default(),
            published: 0,
            term: Term::default(),
            term_round: 0,
            parts: HashMap::new(),
            pending_plan: None,
        })
    }

    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    pub fn subscriptions(&self) -> Vec<String> {
        let mut v: Vec<String> = self.nodes.iter().flat_map(|n| [self.keys.schedule(n), self.keys.pose(n)]).collect();
        v.push(self.keys.plan());
        v
    }

    /// The subgraphs whose keys `node`'s batches go under (empty: the plan does not name it).
    pub fn parts(&self, node: &str) -> &[u32] {
        self.parts.get(node).map_or(&[], Vec::as_slice)
    }

    /// A record from the device driver (the `Lines` source); other sources ignore it.
    pub fn push_record(&mut self, rec: Record) {
        if let Source::Lines { pending, statics } = &mut self.source {
            match rec {
                Record::Anchor(_) | Record::Attitude(_) => {
                    statics.retain(|s| !same_static(s, &rec));
                    statics.push(rec);
                }
                other => pending.push(other),
            }
        }
    }

    pub fn on_message(&mut self, key: &str, bytes: &[u8]) -> Vec<Output> {
        self.on_decoded(key, Decoded::of(bytes))
    }

    /// A message arrived on `key`, decoded by the transport.
    pub fn on_decoded(&mut self, key: &str, d: Decoded) -> Vec<Output> {
        let Some(msg) = self.stats.count(key, d) else { return Vec::new() };
        match msg {
            Message::Schedule(s) if self.nodes.contains(&s.node) => {
                if Keys::last_chunk(key) != s.node {
                    self.stats.refuse("schedule under another node's key");
                } else if s.peers.as_ref().is_some_and(Vec::is_empty) {
                    // a leader always leaves a node at least one edge; none would silence it
                    self.stats.refuse("schedule of no peer");
                } else if !self.current_term(&s.term) {
                    self.stats.refuse("schedule from an older term, or at a far epoch");
                } else {
                    match s.peers {
                        Some(p) => self.schedules.insert(s.node, (p, s.full_every_rounds)),
                        None => self.schedules.remove(&s.node),
                    };
                }
                Vec::new()
            }
            Message::Plan(p) => {
                // the plan of the tables' term, the latest to arrive (its aggregator publishes
                // it again when it hears one in its name that it did not issue); one of a newer
                // term waits for that term's tables
                if p.term == self.term {
                    self.take_plan(&p);
                } else if p.term > self.term && p.term.within_step_of(self.term.epoch) {
                    self.pending_plan = Some(p);
                } else {
                    self.stats.refuse("plan from an older term, or at a far epoch");
                }
                Vec::new()
            }
            Message::Poses(t) => {
                if !self.current_term(&t.term) {
                    self.stats.refuse("table from an older term, or at a far epoch");
                    return Vec::new();
                }
                t.poses.iter().filter(|p| self.nodes.contains(&p.id)).map(|p| Output::OwnPose(p.record(t.t))).collect()
            }
            _ => {
                self.stats.stale += 1;
                Vec::new()
            }
        }
    }

    /// Which subgraphs the plan puts each hosted node in.
    fn take_plan(&mut self, p: &swarmloc::protocol::wire::Plan) {
        let hosted: std::collections::HashSet<&str> = self.nodes.iter().map(String::as_str).collect();
        let mut parts: HashMap<String, Vec<u32>> = HashMap::new();
        for (k, core) in p.core.iter().enumerate() {
            for n in core.iter().filter(|n| hosted.contains(n.as_str())) {
                parts.entry(n.clone()).or_default().insert(0, k as u32);
            }
        }
        for (k, halo) in p.halo.iter().enumerate() {
            for n in halo.iter().filter(|n| hosted.contains(n.as_str())) {
                let v = parts.entry(n.clone()).or_default();
                if !v.contains(&(k as u32)) {
                    v.push(k as u32);
                }
            }
        }
        self.parts = parts;
    }

    /// Whether `term` is at least the newest seen, at most
    /// [`swarmloc::protocol::term::EPOCH_STEP`] epochs beyond it
    /// (then it is the newest). A newest term that has said nothing for [`TERM_LAPSE_ROUNDS`]
    /// lapses: leaders restarted all at once begin again at epoch 1.
    fn current_term(&mut self, term: &Term) -> bool {
        let round = self.last_round.unwrap_or(0);
        let lapsed = round > self.term_round.saturating_add(TERM_LAPSE_ROUNDS);
        if (*term < self.term && !lapsed) || !term.within_step_of(self.term.epoch) {
            return false;
        }
        if *term != self.term {
            self.term = term.clone();
            if let Some(p) = self.pending_plan.take_if(|p| p.term == *term) {
                self.take_plan(&p);
            }
        }
        self.term_round = round;
        true
    }

    /// Microseconds from `now_us` to the start of the next round.
    pub fn until_next_round(&self, now_us: u64) -> u64 {
        let period = self.cfg.round_period_ms.max(1) * 1000;
        if self.cfg.epoch_unix_us == 0 || now_us < self.cfg.epoch_unix_us {
            return self.cfg.epoch_unix_us.saturating_sub(now_us).min(period);
        }
        period - (now_us - self.cfg.epoch_unix_us) % period
    }

    fn round_at(&self, now_us: u64) -> u64 {
        now_us.saturating_sub(self.cfg.epoch_unix_us) / (self.cfg.round_period_ms.max(1) * 1000)
    }

    /// Publishes the batches of a new round when the clock enters one.
    pub fn tick(&mut self, now_us: u64) -> Vec<Output> {
        if self.cfg.epoch_unix_us == 0 {
            self.cfg.epoch_unix_us = now_us;
        }
        if now_us < self.cfg.epoch_unix_us {
            // the swarm's round 0 has not begun: a batch now would claim it early
            return Vec::new();
        }
        let round = self.round_at(now_us);
        if self.last_round.is_some_and(|r| r >= round) {
            return Vec::new();
        }
        self.last_round = Some(round);
        let first = *self.first_round.get_or_insert(round);
        let t = round as f64 * self.cfg.round_period_ms as f64 / 1000.0;
        // a device driver learns what to measure this round when it changes
        let mut told = Vec::new();
        if matches!(self.source, Source::Lines { .. }) {
            for n in &self.nodes {
                let peers = self.scheduled(n, round).map(<[String]>::to_vec);
                if self.driver_told.get(n) != Some(&peers) {
                    self.driver_told.insert(n.clone(), peers.clone());
                    told.push(Output::DriverSchedule { node: n.clone(), round, peers });
                }
            }
        }
        let batches = self.measure(round, round - first, t, now_us);
        self.published += batches.len() as u64;
        self.publish(batches, &mut told);
        told
    }

    /// One message per key per round: the batches of the nodes no plan names under the
    /// one-chunk key, and those of each subgraph the plan puts hosted nodes in under its key
    /// (a node in a halo goes out once more for each subgraph that shares it) — a bundle when
    /// this process hosts several nodes, the batch itself when it hosts one.
    fn publish(&self, batches: Vec<MeasBatch>, out: &mut Vec<Output>) {
        let mut unplanned = Vec::new();
        let mut by_part: BTreeMap<u32, Vec<MeasBatch>> = BTreeMap::new();
        for b in batches {
            match self.parts.get(&b.node).map(Vec::as_slice) {
                None | Some([]) => unplanned.push(b),
                Some(ks) => {
                    for &k in &ks[1..] {
                        by_part.entry(k).or_default().push(b.clone());
                    }
                    by_part.entry(ks[0]).or_default().push(b);
                }
            }
        }
        let host = self.host_id();
        let mut send = |key_of: &dyn Fn(&str) -> String, mut batches: Vec<MeasBatch>| {
            if self.bundles() {
                if !batches.is_empty() {
                    let bundle = Message::MeasBundle(MeasBundle { host: host.clone(), batches });
                    out.push(Output::Publish { key: key_of(&host), bytes: wire::encode(&bundle) });
                }
            } else if let Some(b) = batches.pop() {
                out.push(Output::Publish { key: key_of(&b.node), bytes: wire::encode(&Message::Measurements(b)) });
            }
        };
        send(&|sender| self.keys.meas(sender), unplanned);
        for (k, batches) in by_part {
            send(&|sender| self.keys.meas_part(k, sender), batches);
        }
    }

    /// Whether this process publishes its nodes' batches as one bundle (it hosts several).
    pub fn bundles(&self) -> bool {
        self.nodes.len() > 1
    }

    /// The name this process publishes its bundles under: `host-<its first node>`.
    pub fn host_id(&self) -> String {
        format!("host-{}", self.nodes.first().map_or("", String::as_str))
    }

    /// The peers `node` was last told to measure (`None`: every peer it reaches).
    pub fn scheduled_peers(&self, node: &str) -> Option<&[String]> {
        self.schedules.get(node).map(|(p, _)| p.as_slice())
    }

    /// The peers `node` is to measure in `round` (`None`: every peer it can reach).
    fn scheduled(&self, node: &str, round: u64) -> Option<&[String]> {
        let (peers, full_every) = self.schedules.get(node)?;
        let full = *full_every > 0 && round.is_multiple_of(*full_every);
        (!full).then_some(peers.as_slice())
    }

    fn measure(&mut self, round: u64, played: u64, t: f64, now_us: u64) -> Vec<MeasBatch> {
        let batch = |node: &str, ranges: Vec<WireRange>, statics: &[Record]| {
            let mut b =
                MeasBatch { node: node.into(), round, t, sent_unix_us: now_us, attitude: None, anchor: None, ranges };
            for s in statics {
                match s {
                    Record::Anchor(a) if a.id == node => b.anchor = Some(([a.x, a.y, a.z], a.std_m)),
                    Record::Attitude(a) if a.node == node => b.attitude = Some((a.roll_rad, a.pitch_rad)),
                    _ => {}
                }
            }
            b
        };
        // this round's peers of the nodes that follow a selection
        let scheduled: HashMap<String, Vec<String>> =
            self.nodes.iter().filter_map(|n| self.scheduled(n, round).map(|p| (n.clone(), p.to_vec()))).collect();
        match &mut self.source {
            Source::Sim { world, nodes } => nodes
                .iter()
                .map(|&i| {
                    let id = &world.ids[i];
                    let peers: Option<Vec<usize>> = scheduled
                        .get(id)
                        .map(|p| p.iter().filter_map(|q| world.ids.iter().position(|x| x == q)).collect());
                    let ranges = world.measure(i, round, t, peers.as_deref()).iter().map(WireRange::from).collect();
                    let mut b = batch(id, ranges, &[]);
                    b.attitude = world.attitude[i].as_ref().map(|a| (a.roll_rad, a.pitch_rad));
                    b.anchor = world.anchor(i).map(|a| ([a.x, a.y, a.z], a.std_m));
                    b
                })
                .collect(),
            Source::Replay { rounds, statics } => {
                let Some(recs) = rounds.get(played as usize).or(rounds.last()) else { return Vec::new() };
                group(recs, &self.nodes, &scheduled).into_iter().map(|(n, r)| batch(&n, r, statics)).collect()
            }
            Source::Lines { pending, statics } => {
                let recs = std::mem::take(pending);
                group(&recs, &self.nodes, &scheduled).into_iter().map(|(n, r)| batch(&n, r, statics)).collect()
            }
        }
    }
}

fn same_static(a: &Record, b: &Record) -> bool {
    match (a, b) {
        (Record::Anchor(x), Record::Anchor(y)) => x.id == y.id,
        (Record::Attitude(x), Record::Attitude(y)) => x.node == y.node,
        _ => false,
    }
}

/// Range records of the hosted `nodes`, per node (every hosted node gets a batch).
fn group(
    recs: &[Record],
    nodes: &[String],
    schedules: &HashMap<String, Vec<String>>,
) -> BTreeMap<String, Vec<WireRange>> {
    let mut out: BTreeMap<String, Vec<WireRange>> = nodes.iter().map(|n| (n.clone(), Vec::new())).collect();
    for r in recs {
        if let Record::Range(r) = r {
            let scheduled = schedules.get(&r.from).is_none_or(|p| p.contains(&r.to));
            if let (Some(v), true) = (out.get_mut(&r.from), scheduled) {
                v.push(WireRange::from(r));
            }
        }
    }
    out
}

/// A log's records as replay rounds: ranges grouped by time (`period_s` buckets from the
/// first range), anchors and attitudes kept as statics.
pub fn replay_rounds(records: Vec<Record>, period_s: f64) -> (Vec<Vec<Record>>, Vec<Record>) {
    let t0 = records
        .iter()
        .filter_map(|r| if let Record::Range(x) = r { Some(x.t) } else { None })
        .fold(f64::INFINITY, f64::min);
    let mut rounds: BTreeMap<u64, Vec<Record>> = BTreeMap::new();
    let mut statics = Vec::new();
    for r in records {
        match &r {
            Record::Range(RangeRecord { t, .. }) => {
                let k = ((t - t0) / period_s.max(1e-6)).floor().max(0.0) as u64;
                rounds.entry(k).or_default().push(r);
            }
            Record::Anchor(_) | Record::Attitude(_) => statics.push(r),
            _ => {}
        }
    }
    (rounds.into_values().collect(), statics)
}

/// The node ids a log reports for (`from` of its ranges, sorted).
pub fn log_nodes(records: &[Record]) -> Vec<String> {
    let mut v: Vec<String> =
        records.iter().filter_map(|r| if let Record::Range(x) = r { Some(x.from.clone()) } else { None }).collect();
    v.sort();
    v.dedup();
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmloc::protocol::wire::{Schedule, Term};

    fn told(outs: &[Output]) -> Vec<(u64, Option<Vec<String>>)> {
        outs.iter()
            .filter_map(|o| match o {
                Output::DriverSchedule { round, peers, .. } => Some((*round, peers.clone())),
                _ => None,
            })
            .collect()
    }

    /// A device driver (the stdin source) is told what to range when that changes: every
    /// peer until a schedule comes, then the scheduled peers, every peer in full rounds; the
    /// ranges it reports to other peers meanwhile are not published.
    #[test]
    fn the_driver_is_told_its_schedule_and_full_rounds() {
        let cfg = AgentConfig { swarm: "t".into(), round_period_ms: 50, epoch_unix_us: 1_000_000 };
        let src = Source::Lines { pending: Vec::new(), statics: Vec::new() };
        let mut a = AgentCore::new(cfg, vec!["dev".into()], src).unwrap();
        let at = |round: u64| 1_000_000 + round * 50_000 + 10;
        assert_eq!(told(&a.tick(at(1))), [(1, None)]);
        let s = Schedule {
            term: Term { epoch: 1, leader: "l".into() },
            round: 2,
            node: "dev".into(),
            peers: Some(vec!["p1".into()]),
            full_every_rounds: 10,
        };
        let bytes = wire::encode(&Message::Schedule(s));
        assert!(a.on_message("swarmloc/t/schedule/dev", &bytes).is_empty());
        for to in ["p1", "p2"] {
            a.push_record(Record::Range(RangeRecord {
                t: 0.1,
                from: "dev".into(),
                to: to.into(),
                range_m: 2.0,
                range_std_m: None,
                azimuth_rad: None,
                elevation_rad: None,
                angle_std_rad: None,
                los: None,
            }));
        }
        let outs = a.tick(at(2));
        assert_eq!(told(&outs), [(2, Some(vec!["p1".to_string()]))]);
        let published: Vec<MeasBatch> = outs
            .iter()
            .filter_map(|o| match o {
                Output::Publish { bytes, .. } => match wire::decode(bytes) {
                    Ok((Message::Measurements(b), _)) => Some(b),
                    _ => None,
                },
                _ => None,
            })
            .collect();
        assert_eq!(published.len(), 1);
        assert_eq!(published[0].ranges.iter().map(|r| r.to.as_str()).collect::<Vec<_>>(), ["p1"]);
        let mut later = Vec::new();
        for r in 3..=11 {
            later.extend(told(&a.tick(at(r))));
        }
        assert_eq!(later, [(10, None), (11, Some(vec!["p1".to_string()]))]);
    }

    /// Before a plan a bundle goes under the host's one-chunk key; once the plan names the
    /// nodes, one bundle per subgraph they are in, a halo node in each subgraph that shares it,
    /// and a node the plan leaves out still under the one-chunk key.
    #[test]
    fn batches_go_under_the_subgraphs_the_plan_puts_them_in() {
        let cfg = AgentConfig { swarm: "t".into(), round_period_ms: 50, epoch_unix_us: 1_000_000 };
        let src = Source::Lines { pending: Vec::new(), statics: Vec::new() };
        let nodes = vec!["a".to_string(), "b".into(), "c".into()];
        let mut agent = AgentCore::new(cfg, nodes, src).unwrap();
        let at = |round: u64| 1_000_000 + round * 50_000 + 10;
        let sent = |outs: Vec<Output>| -> Vec<(String, Vec<String>)> {
            outs.into_iter()
                .filter_map(|o| match o {
                    Output::Publish { key, bytes } => match wire::decode(&bytes) {
                        Ok((Message::MeasBundle(m), _)) => Some((key, m.batches.into_iter().map(|b| b.node).collect())),
                        _ => None,
                    },
                    _ => None,
                })
                .collect()
        };
        let batches = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(sent(agent.tick(at(1))), [("swarmloc/t/meas/host-a".to_string(), batches(&["a", "b", "c"]))]);
        let plan = swarmloc::protocol::wire::Plan {
            term: Term { epoch: 1, leader: "l".into() },
            round: 1,
            core: vec![vec!["a".into(), "x".into()], vec!["b".into()]],
            halo: vec![vec!["b".into()], vec!["a".into(), "y".into()]],
        };
        assert!(agent.on_message("swarmloc/t/plan", &wire::encode(&Message::Plan(plan.clone()))).is_empty());
        assert_eq!(agent.parts("a"), &[] as &[u32], "a plan waits for its term's first table");
        let table = swarmloc::protocol::wire::PoseTable {
            term: plan.term.clone(),
            round: 1,
            t: 0.05,
            oldest_sent_unix_us: 0,
            published_unix_us: 0,
            poses: Vec::new(),
            lost: Vec::new(),
            round_latency_ms: 0.0,
            edges: 0,
        };
        agent.on_message("swarmloc/t/poses", &wire::encode(&Message::Poses(table)));
        assert_eq!((agent.parts("a"), agent.parts("b"), agent.parts("c")), (&[0, 1][..], &[1, 0][..], &[][..]));
        assert_eq!(
            sent(agent.tick(at(2))),
            [
                ("swarmloc/t/meas/host-a".to_string(), batches(&["c"])),
                ("swarmloc/t/meas/0000/host-a".to_string(), batches(&["a", "b"])),
                ("swarmloc/t/meas/0001/host-a".to_string(), batches(&["a", "b"])),
            ]
        );
        // a plan of an older term is not followed, nor one of a newer term before its tables
        let old =
            swarmloc::protocol::wire::Plan { term: Term { epoch: 0, leader: "l".into() }, round: 9, ..plan.clone() };
        agent.on_message("swarmloc/t/plan", &wire::encode(&Message::Plan(old)));
        let swapped = swarmloc::protocol::wire::Plan {
            term: Term { epoch: 2, leader: "m".into() },
            core: vec![vec!["b".into()], vec!["a".into()]],
            ..plan
        };
        agent.on_message("swarmloc/t/plan", &wire::encode(&Message::Plan(swapped)));
        assert_eq!(agent.parts("a"), &[0, 1]);
    }
}
