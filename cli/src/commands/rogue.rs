//! `swarmloc rogue`: a rogue peer for drills. It publishes what a process that joined a swarm's
//! zenoh endpoint without credentials can — garbage, truncated and replayed messages, and valid
//! encodings with extreme fields (rounds and epochs near `u64::MAX`, NaNs, halos shorter than
//! cores, bundles of thousands of made-up nodes, schedules of no peer, tables that put every
//! node on one point) — under the names of the nodes and leaders it overhears.
//! `swarmloc launch --hostile RATE` starts one against the swarm it runs.

use anyhow::Result;
use clap::Args;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use swarmloc::transport::process::stop_signal;
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};
use swarmloc::transport::{Event, Transport};

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::BTreeSet;
use swarmloc::model::network::RangeReport;
use swarmloc::protocol::keys::Keys;
use swarmloc::protocol::wire::{
    self, MeasBatch, MeasBundle, Message, Plan, PoseTable, Schedule, SubgraphSolution, Term, WirePose, WireRange,
};

#[derive(Args, Debug)]
pub struct RogueArgs {
    #[arg(long)]
    pub swarm: String,
    /// Hostile messages per second
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    #[arg(long, default_value = "60s", value_parser = crate::args::parse_duration)]
    pub duration: Duration,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop when stdin closes (set by `swarmloc launch`)
    #[arg(long)]
    pub stop_on_stdin_eof: bool,
    /// Names it knows beforehand (an insider's: the swarm's nodes and leaders), where it cannot
    /// overhear them (its certificate lets it subscribe to nothing)
    #[arg(long, value_delimiter = ',')]
    pub nodes: Vec<String>,
    #[arg(long, value_delimiter = ',')]
    pub leaders: Vec<String>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Listens a second to learn names, then publishes `rate` hostile messages per second for
/// `duration`; prints how many it sent (`rogue sent=N`).
pub fn run(a: RogueArgs) -> Result<()> {
    let keys = Keys::new(&a.swarm)?;
    let stop = stop_signal(a.stop_on_stdin_eof);
    let mut transport = ZenohTransport::open(&a.zenoh)?;
    transport.subscribe(&keys.meas_all())?;
    transport.subscribe(&keys.poses())?;
    transport.subscribe(&keys.plan())?;
    let mut rogue = Rogue::new(a.seed, keys);
    rogue.know(&a.nodes, &a.leaders);
    let started = Instant::now();
    let mut heard = 0u64;
    while started.elapsed() < a.duration + Duration::from_secs(1) && !stop.load(Ordering::Relaxed) {
        for e in transport.recv(Duration::from_millis(1)) {
            if let Event::Message { key, message: swarmloc::protocol::wire::Decoded { result: Ok((m, _)), .. } } = e {
                heard += 1;
                rogue.learn(&m);
                if heard.is_multiple_of(20) {
                    rogue.overheard(&key, &wire::encode(&m));
                }
            }
        }
        let attacking = started.elapsed().saturating_sub(Duration::from_secs(1));
        let due = (attacking.as_secs_f64() * a.rate) as u64;
        for _ in 0..due.saturating_sub(rogue.sent).min(2000) {
            let (key, bytes) = rogue.next_message();
            transport.publish(&key, bytes);
        }
    }
    println!("rogue sent={} nodes_heard={} leaders_heard={}", rogue.sent, rogue.nodes.len(), rogue.leaders.len());
    Ok(())
}

/// Hostile messages kept ready (see [`Rogue::next_message`]).
pub const POOL: usize = 1024;

pub struct Rogue {
    rng: StdRng,
    keys: Keys,
    nodes: Vec<String>,
    leaders: Vec<String>,
    known: BTreeSet<String>,
    /// Real messages seen, replayed later (bounded).
    seen: Vec<(String, Vec<u8>)>,
    pool: Vec<(String, Vec<u8>)>,
    pub sent: u64,
}

impl Rogue {
    pub fn new(seed: u64, keys: Keys) -> Self {
        Self {
            rng: StdRng::seed_from_u64(seed),
            keys,
            nodes: Vec::new(),
            leaders: Vec::new(),
            known: BTreeSet::new(),
            seen: Vec::new(),
            pool: Vec::new(),
            sent: 0,
        }
    }

    /// The names a real message gives away: its nodes, its leader.
    pub fn learn(&mut self, m: &Message) {
        let add = |known: &mut BTreeSet<String>, list: &mut Vec<String>, id: &str, tag: &str| {
            // (not the made-up names of its own messages, which it hears too)
            if !id.starts_with("ghost") && id != "a" && known.insert(format!("{tag}{id}")) {
                list.push(id.to_string());
            }
        };
        match m {
            Message::Measurements(b) => add(&mut self.known, &mut self.nodes, &b.node, "n:"),
            Message::MeasBundle(b) => {
                for x in &b.batches {
                    add(&mut self.known, &mut self.nodes, &x.node, "n:");
                }
            }
            Message::Poses(t) => add(&mut self.known, &mut self.leaders, &t.term.leader, "l:"),
            Message::Plan(p) => add(&mut self.known, &mut self.leaders, &p.term.leader, "l:"),
            _ => {}
        }
    }

    /// Names known beforehand.
    pub fn know(&mut self, nodes: &[String], leaders: &[String]) {
        for n in nodes {
            if self.known.insert(format!("n:{n}")) {
                self.nodes.push(n.clone());
            }
        }
        for l in leaders {
            if self.known.insert(format!("l:{l}")) {
                self.leaders.push(l.clone());
            }
        }
    }

    /// Keeps a real message to replay it later.
    pub fn overheard(&mut self, key: &str, bytes: &[u8]) {
        if self.seen.len() < 256 {
            self.seen.push((key.to_string(), bytes.to_vec()));
        } else {
            let i = self.rng.random_range(0..self.seen.len());
            self.seen[i] = (key.to_string(), bytes.to_vec());
        }
    }

    fn round(&mut self) -> u64 {
        match self.rng.random_range(0..5) {
            0 => u64::MAX,
            1 => u64::MAX / 2,
            2 => 0,
            3 => self.rng.random_range(0..100_000),
            _ => self.rng.random(),
        }
    }

    fn value(&mut self) -> f64 {
        match self.rng.random_range(0..6) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => -1.0,
            3 => 1e-300,
            4 => 1e300,
            _ => self.rng.random_range(0.1..100.0),
        }
    }

    fn node(&mut self) -> String {
        if self.rng.random_bool(0.8) && !self.nodes.is_empty() {
            self.nodes[self.rng.random_range(0..self.nodes.len())].clone()
        } else {
            format!("ghost{}", self.rng.random_range(0..1000))
        }
    }

    fn leader(&mut self) -> String {
        if self.rng.random_bool(0.8) && !self.leaders.is_empty() {
            self.leaders[self.rng.random_range(0..self.leaders.len())].clone()
        } else {
            "a".into()
        }
    }

    fn batch(&mut self, node: String) -> MeasBatch {
        let to = self.node();
        let report = RangeReport {
            range_m: self.value(),
            range_std_m: None,
            azimuth_rad: Some(0.1),
            elevation_rad: None,
            angle_std_rad: None,
            los: None,
        };
        MeasBatch {
            node,
            round: self.round(),
            t: 0.0,
            sent_unix_us: 0,
            attitude: None,
            anchor: None,
            ranges: vec![WireRange { to, report }],
        }
    }

    fn poses(&mut self) -> Vec<WirePose> {
        let x = self.value();
        self.nodes.iter().map(|id| WirePose::at(id.clone(), [x, 0.0, 0.0])).collect()
    }

    /// The next hostile message: one of a pool of [`POOL`] made in advance, a tenth of which is
    /// made anew every [`POOL`] messages (an attacker replays what it made rather than spend
    /// the machine's cores — which here are the swarm's — making each).
    pub fn next_message(&mut self) -> (String, Vec<u8>) {
        self.sent += 1;
        if self.pool.len() < POOL {
            let m = self.make();
            self.pool.push(m.clone());
            return m;
        }
        if self.sent.is_multiple_of(10) {
            let i = self.rng.random_range(0..POOL);
            self.pool[i] = self.make();
        }
        self.pool[self.rng.random_range(0..POOL)].clone()
    }

    fn make(&mut self) -> (String, Vec<u8>) {
        let term = |r: &mut Self| {
            let epoch = r.round();
            Term { epoch, leader: r.leader() }
        };
        let msg = match self.rng.random_range(0..10) {
            0 => {
                let n = self.rng.random_range(0..256);
                let bytes: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
                return (self.keys.plan(), bytes);
            }
            1 if !self.seen.is_empty() => {
                // a replay, sometimes truncated
                let (k, mut b) = self.seen[self.rng.random_range(0..self.seen.len())].clone();
                if self.rng.random_bool(0.5) && !b.is_empty() {
                    b.truncate(self.rng.random_range(0..b.len()));
                }
                return (k, b);
            }
            2 => {
                let node = self.node();
                let b = self.batch(node.clone());
                return (self.keys.meas(&node), wire::encode(&Message::Measurements(b)));
            }
            3 => {
                // a bundle of up to 4,096 made-up nodes (or real ones, spoken for by a stranger)
                let host = format!("host-{}", self.node());
                let n = self.rng.random_range(1..4096);
                let batches = (0..n).map(|k| self.batch(format!("ghost{k}"))).collect();
                return (self.keys.meas(&host), wire::encode(&Message::MeasBundle(MeasBundle { host, batches })));
            }
            4 => {
                let cores = self.rng.random_range(1..4);
                let halos = self.rng.random_range(0..cores + 1);
                let ids = |r: &mut Self, k: usize| (0..k).map(|_| vec![r.node()]).collect();
                let core = ids(self, cores);
                let halo = ids(self, halos);
                Message::Plan(Plan { term: term(self), round: self.round(), core, halo })
            }
            5 | 6 => Message::Poses(PoseTable {
                term: term(self),
                round: self.round(),
                t: 0.0,
                oldest_sent_unix_us: 0,
                published_unix_us: 0,
                poses: self.poses(),
                lost: vec![],
                round_latency_ms: 0.0,
                edges: 0,
            }),
            7 => {
                let subgraph = self.rng.random_range(0..4);
                let s = SubgraphSolution {
                    plan: term(self),
                    leader: self.leader(),
                    subgraph,
                    round: self.round(),
                    poses: self.poses(),
                    ..Default::default()
                };
                return (self.keys.subgraph(subgraph), wire::encode(&Message::Subgraph(Box::new(s))));
            }
            _ => {
                let node = self.node();
                let s = Schedule {
                    term: term(self),
                    round: self.round(),
                    node: node.clone(),
                    peers: Some(vec![]),
                    full_every_rounds: 0,
                };
                return (self.keys.schedule(&node), wire::encode(&Message::Schedule(s)));
            }
        };
        let key = match &msg {
            Message::Plan(_) => self.keys.plan(),
            _ => self.keys.poses(),
        };
        (key, wire::encode(&msg))
    }
}
