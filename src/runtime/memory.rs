//! An in-memory transport with a scripted clock: the whole runtime in one process, for tests.
//!
//! Every published message is delivered to every process whose subscriptions match its key
//! (including the publisher, as zenoh does), in publication order; liveliness changes reach
//! every process at once.

use super::agent::AgentCore;
use super::keys::{Keys, Role};
use super::leader::LeaderCore;
use super::wire::PoseTable;
use super::{Liveliness, Output};
use std::collections::VecDeque;

/// Does `key` match the key expression `pattern` (`*` one chunk, `**` any number)?
pub fn key_matches(pattern: &str, key: &str) -> bool {
    fn go(p: &[&str], k: &[&str]) -> bool {
        match (p.first(), k.first()) {
            (None, None) => true,
            (Some(&"**"), _) => go(&p[1..], k) || (!k.is_empty() && go(p, &k[1..])),
            (Some(&"*"), Some(_)) => go(&p[1..], &k[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &k[1..]),
            _ => false,
        }
    }
    let p: Vec<&str> = pattern.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    go(&p, &k)
}

pub struct MemoryBus {
    pub now_us: u64,
    /// `None` once killed.
    pub leaders: Vec<Option<LeaderCore>>,
    pub agents: Vec<Option<AgentCore>>,
    /// Pose tables the aggregators produced, in order, with the time they became readable.
    pub tables: Vec<(u64, PoseTable)>,
    /// Every measurement batch published, in order (what the leaders fused).
    pub measured: Vec<super::wire::MeasBatch>,
    queue: VecDeque<(String, Vec<u8>)>,
    jobs: Vec<super::leader::BasinJob>,
    /// Each process's subscriptions (fixed for its life), by index.
    leader_subs: Vec<Vec<String>>,
    agent_subs: Vec<Vec<String>>,
}

impl MemoryBus {
    pub fn new(leaders: Vec<LeaderCore>, agents: Vec<AgentCore>, start_us: u64) -> Self {
        let leader_subs = leaders.iter().map(LeaderCore::subscriptions).collect();
        let agent_subs = agents.iter().map(AgentCore::subscriptions).collect();
        let mut bus = Self {
            now_us: start_us,
            leaders: leaders.into_iter().map(Some).collect(),
            agents: agents.into_iter().map(Some).collect(),
            tables: Vec::new(),
            measured: Vec::new(),
            queue: VecDeque::new(),
            jobs: Vec::new(),
            leader_subs,
            agent_subs,
        };
        let ids: Vec<String> = bus.leaders.iter().flatten().map(|l| l.id.clone()).collect();
        let nodes: Vec<String> = bus.agents.iter().flatten().flat_map(|a| a.nodes.clone()).collect();
        for id in ids {
            bus.liveliness(Liveliness { role: Role::Leader, id, alive: true });
        }
        for id in nodes {
            bus.liveliness(Liveliness { role: Role::Agent, id, alive: true });
        }
        bus
    }

    fn liveliness(&mut self, l: Liveliness) {
        for x in self.leaders.iter_mut().flatten() {
            x.on_liveliness(&l);
        }
    }

    /// Kills leader `i` (its token disappears).
    pub fn kill_leader(&mut self, i: usize) {
        if let Some(l) = self.leaders[i].take() {
            self.liveliness(Liveliness { role: Role::Leader, id: l.id, alive: false });
        }
    }

    /// Kills agent process `i`: its nodes' tokens disappear.
    pub fn kill_agent(&mut self, i: usize) {
        if let Some(a) = self.agents[i].take() {
            for id in a.nodes {
                self.liveliness(Liveliness { role: Role::Agent, id, alive: false });
            }
        }
    }

    /// Puts raw bytes on `key`, as any zenoh peer could.
    pub fn inject(&mut self, key: &str, bytes: Vec<u8>) {
        self.queue.push_back((key.to_string(), bytes));
        self.deliver();
    }

    fn take(&mut self, outs: Vec<Output>) {
        for o in outs {
            match o {
                Output::Publish { key, bytes } => {
                    // the measurements (only those keys are decoded): the tests' record of what
                    // the leaders fused
                    let decoded =
                        if Keys::topic(&key) == Some("meas") { super::wire::decode(&bytes).ok() } else { None };
                    match decoded {
                        Some((super::wire::Message::Measurements(b), _)) => self.measured.push(b),
                        Some((super::wire::Message::MeasBundle(m), _)) => self.measured.extend(m.batches),
                        _ => {}
                    }
                    self.queue.push_back((key, bytes))
                }
                Output::Table(t) => self.tables.push((self.now_us, t)),
                Output::Handled(_) | Output::OwnPose(_) | Output::DriverSchedule { .. } => {}
                // run at once: the scripted clock does not move while it runs
                Output::Job(job) => self.jobs.push(*job),
            }
        }
    }

    fn run_jobs(&mut self, leader: usize) {
        for job in std::mem::take(&mut self.jobs) {
            let r = job.run();
            if let Some(l) = self.leaders[leader].as_mut() {
                l.on_basin_result(r);
            }
        }
    }

    fn deliver(&mut self) {
        let now = self.now_us;
        while let Some((key, bytes)) = self.queue.pop_front() {
            let mut outs = Vec::new();
            let wants = |subs: &[String]| subs.iter().any(|p| key_matches(p, &key));
            for (l, subs) in self.leaders.iter_mut().zip(&self.leader_subs) {
                if let (Some(l), true) = (l.as_mut(), wants(subs)) {
                    outs.extend(l.on_message(&key, &bytes, now));
                }
            }
            for (a, subs) in self.agents.iter_mut().zip(&self.agent_subs) {
                if let (Some(a), true) = (a.as_mut(), wants(subs)) {
                    outs.extend(a.on_message(&key, &bytes));
                }
            }
            self.take(outs);
        }
    }

    /// Advances the clock by `dt_us` and runs every process until nothing is left to deliver.
    pub fn step(&mut self, dt_us: u64) {
        self.now_us += dt_us;
        let now = self.now_us;
        let outs: Vec<Output> = self.agents.iter_mut().flatten().flat_map(|a| a.tick(now)).collect();
        self.take(outs);
        self.deliver();
        for k in 0..self.leaders.len() {
            let outs = self.leaders[k].as_mut().map(|l| l.tick(now)).unwrap_or_default();
            self.take(outs);
            self.run_jobs(k);
            self.deliver();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::agent::{AgentConfig, Source};
    use super::super::leader::LeaderConfig;
    use super::super::wire;
    use super::*;
    use crate::eval::evaluate;
    use crate::format::{Record, TruthRecord};
    use crate::network::Network;
    use crate::sim::{SimConfig, World};
    use crate::solver::{pose_records, solve, Quiet};
    use std::sync::Arc;

    #[test]
    fn patterns_match_like_zenoh() {
        assert!(key_matches("a/meas/*", "a/meas/n1"));
        assert!(!key_matches("a/meas/*", "a/meas/n1/x"));
        assert!(key_matches("a/**", "a/b/c"));
        assert!(key_matches("a/**", "a"));
        assert!(!key_matches("a/b", "a/c"));
    }

    fn truth(world: &World) -> Vec<TruthRecord> {
        world.truth().into_iter().filter_map(|r| if let Record::Truth(t) = r { Some(t) } else { None }).collect()
    }

    /// Building preset, 32 nodes, 3 leaders over the in-memory bus with a 5 ms scripted clock.
    fn building_bus() -> (MemoryBus, Arc<World>) {
        bus_with_leaders(3)
    }

    fn bus_with_leaders(count: usize) -> (MemoryBus, Arc<World>) {
        bus_with(count, 1)
    }

    /// `leaders` leaders; agents hosting `per_agent` nodes each.
    fn bus_with(leaders: usize, per_agent: usize) -> (MemoryBus, Arc<World>) {
        let world = Arc::new(World::new(&SimConfig::preset("building").unwrap()).unwrap());
        let cfg = LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() };
        let leaders = (0..leaders).map(|k| LeaderCore::new(&format!("leader-{k}"), cfg.clone()).unwrap()).collect();
        let acfg = AgentConfig { swarm: "t".into(), round_period_ms: 50, epoch_unix_us: 1_000_000 };
        let nodes: Vec<usize> = (0..world.node_count()).collect();
        let agents = nodes
            .chunks(per_agent)
            .map(|hosted| {
                let src = Source::Sim { world: world.clone(), nodes: hosted.to_vec() };
                AgentCore::new(acfg.clone(), hosted.iter().map(|&i| world.ids[i].clone()).collect(), src).unwrap()
            })
            .collect();
        (MemoryBus::new(leaders, agents, 1_000_000), world)
    }

    /// 1.5 s (30 rounds) of the bus; its last table places every node, median under 1.6 m.
    fn run_until_settled(bus: &mut MemoryBus, world: &World) {
        for _ in 0..300 {
            bus.step(5_000);
        }
        let (_, table) = bus.tables.last().expect("pose tables flow");
        assert_eq!(table.poses.len(), world.node_count(), "every node is localized");
        let (e, _) = evaluate(&truth(world), &table.poses.iter().map(|p| p.record(table.t)).collect::<Vec<_>>());
        assert!(e.median_3d_m < 1.6, "median {} m", e.median_3d_m);
    }

    /// Agents hosting several nodes publish one bundle a round: the leader takes every batch
    /// in it; a bundle under another host's key is dropped and counted.
    #[test]
    fn bundles_of_several_nodes_feed_the_pipeline() {
        let (mut bus, world) = bus_with(1, 8);
        let first = bus.agents[0].as_ref().unwrap().host_id();
        assert_eq!(first, format!("host-{}", world.ids[0]));
        run_until_settled(&mut bus, &world);
        let published: u64 = bus.agents.iter().flatten().map(|a| a.published).sum();
        let l = bus.leaders[0].as_ref().unwrap();
        assert_eq!(l.counters.batches, published, "every batch of every bundle is taken");
        let (batches, stale) = (l.counters.batches, l.stats.stale);
        let stray = wire::Message::MeasBundle(wire::MeasBundle { host: first, batches: Vec::new() });
        bus.inject("swarmloc/t/meas/host-somebody-else", wire::encode(&stray));
        let l = bus.leaders[0].as_ref().unwrap();
        assert_eq!((l.counters.batches, l.stats.stale), (batches, stale + 1));
    }

    /// The measurements of the `window` rounds up to `round`, as the live leaders fused them.
    fn window_records(bus: &MemoryBus, round: u64, window: u64) -> Vec<Record> {
        let from = (round + 1).saturating_sub(window);
        bus.measured.iter().filter(|b| (from..=round).contains(&b.round)).flat_map(|b| b.records()).collect()
    }

    fn cost(s: &crate::solver::Solution) -> f64 {
        s.report.components.iter().map(|c| c.final_cost).sum()
    }

    #[test]
    fn the_pipeline_matches_the_offline_solver_and_survives_a_leader() {
        let (mut bus, world) = building_bus();
        for _ in 0..300 {
            bus.step(5_000); // 1.5 s: 30 rounds
        }
        let (_, table) = bus.tables.last().expect("pose tables flow").clone();
        assert_eq!(table.poses.len(), world.node_count(), "every node is localized");
        // the round's schedule under the latency model, from that round's batches
        assert!(
            bus.tables.iter().all(|(_, t)| t.edges > 0 && t.round_latency_ms > 0.0),
            "a table without its round's edges"
        );
        // the same measurements solved offline: the live map is as good an optimum of the
        // objective (cost) and as accurate
        let cfg = LeaderConfig::default().fused_solver();
        let net = Network::from_records(&window_records(&bus, table.round, 10), &cfg.measurement);
        let offline = solve(&net, &cfg, &mut Quiet);
        let prior: Vec<_> =
            net.ids.iter().map(|id| table.poses.iter().find(|p| &p.id == id).map(|p| p.prior())).collect();
        let live_refined = crate::solver::solve_warm(&net, &cfg, &prior, &mut Quiet);
        assert!(
            cost(&live_refined) <= cost(&offline) * 1.05,
            "live {} vs offline {}",
            cost(&live_refined),
            cost(&offline)
        );
        let live: Vec<_> = table.poses.iter().map(|p| p.record(table.t)).collect();
        let (e_live, _) = evaluate(&truth(&world), &live);
        let (e_off, _) = evaluate(&truth(&world), &pose_records(&net, &offline, 0.0));
        assert!(e_live.median_3d_m < 1.6, "live median {} m (offline {} m)", e_live.median_3d_m, e_off.median_3d_m);

        // the aggregator (leader-0) dies: leader-1 takes over, every subgraph is served again
        let before = bus.tables.len();
        let killed_at = bus.now_us;
        bus.kill_leader(0);
        for _ in 0..40 {
            bus.step(5_000);
        }
        let resumed = bus.tables[before..].iter().find(|(_, t)| t.term.leader == "leader-1").expect("tables resume");
        assert!(resumed.0 - killed_at <= 2_000_000, "resumed after {} µs", resumed.0 - killed_at);
        let (_, last) = bus.tables.last().unwrap();
        assert_eq!(last.poses.len(), world.node_count());
        let (e_after, _) = evaluate(&truth(&world), &last.poses.iter().map(|p| p.record(last.t)).collect::<Vec<_>>());
        assert!(e_after.median_3d_m < 1.6, "after failover {} m", e_after.median_3d_m);
    }

    /// 100 rounds with 3 leaders, edges selected: every table from round 10 on stays within
    /// 2 m median error. (Before the aggregator kept its map's basin unless the stitched map was
    /// 5 % cheaper, tables jumped to 5-8 m: near-equal minima of the NLOS-biased objective.)
    #[test]
    fn the_stitched_map_stays_accurate_over_many_rounds() {
        let (mut bus, world) = building_bus();
        for _ in 0..1000 {
            bus.step(5_000);
        }
        let truth = truth(&world);
        let worst = bus
            .tables
            .iter()
            .filter(|(_, t)| t.round >= 10)
            .map(|(_, t)| {
                (evaluate(&truth, &t.poses.iter().map(|p| p.record(t.t)).collect::<Vec<_>>()).0.median_3d_m, t.round)
            })
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
        assert!(bus.tables.len() > 80, "{} tables", bus.tables.len());
        assert!(worst.0 < 2.0, "median {:.2} m in round {}", worst.0, worst.1);
    }

    /// Leaders send their nodes the edges Algorithm 1 selects: between full rounds (every
    /// `full_round_every`) nodes measure only those, rounds are far shorter under the latency
    /// model, and the map stays as accurate (`run_until_settled`).
    #[test]
    fn leaders_schedule_the_selected_edges_between_full_rounds() {
        let (mut bus, world) = building_bus();
        run_until_settled(&mut bus, &world);
        let schedules: u64 = bus.leaders.iter().flatten().map(|l| l.counters.schedules).sum();
        assert!(schedules >= world.node_count() as u64, "{schedules} schedules sent");
        let every = LeaderConfig::default().full_round_every;
        let reports = |r: u64| bus.measured.iter().filter(|b| b.round == r).map(|b| b.ranges.len()).sum::<usize>();
        let (newest, _) = bus.tables.last().map(|(_, t)| (t.round, ())).unwrap();
        let full = newest - newest % every;
        assert!(full > every, "a selection ran before the last full round");
        for r in [full - 1, full + 1] {
            assert!(
                2 * reports(r) < reports(full),
                "round {r}: {} reports vs {} in full round {full}",
                reports(r),
                reports(full)
            );
        }
        let latency = |full: bool| {
            let v: Vec<f64> = bus
                .tables
                .iter()
                .filter(|(_, t)| t.round > every && t.round.is_multiple_of(every) == full)
                .map(|(_, t)| t.round_latency_ms)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        assert!(
            latency(false) < 0.5 * latency(true),
            "tree rounds {} ms vs full rounds {} ms",
            latency(false),
            latency(true)
        );
    }

    /// Agents that start after the first plan (processes come up at different moments) join
    /// the next plan, also when the leader is saturated: their nodes get a leader, a schedule,
    /// and the single leader's whole-map tables resume.
    #[test]
    fn nodes_that_join_after_the_plan_are_planned_and_scheduled() {
        let (mut bus, world) = bus_with(1, 8);
        // the last agent process (8 nodes) is not up yet
        let late = bus.agents[3].take();
        for _ in 0..200 {
            bus.step(5_000); // 1 s: the plan is made over 24 nodes
        }
        let planned = |bus: &MemoryBus| bus.leaders[0].as_ref().unwrap().plan().map_or(0, |p| p.core.concat().len());
        assert_eq!(planned(&bus), 24);
        bus.agents[3] = late;
        // a leader busy solving sees each round's first batch only when it ticks next (here:
        // in the same step): the newest round always "just arrived"
        for _ in 0..60 {
            bus.step(50_000); // 3 s: 60 rounds
        }
        assert_eq!(planned(&bus), world.node_count(), "the late nodes are planned");
        let a = bus.agents[3].as_ref().unwrap();
        assert!(a.nodes.iter().all(|n| a.scheduled_peers(n).is_some()), "the late nodes follow a selection");
        let c = &bus.leaders[0].as_ref().unwrap().counters;
        let (_, last) = bus.tables.last().unwrap();
        assert_eq!(last.poses.len(), world.node_count());
        assert!(c.whole_map_tables * 2 > c.tables, "{c:?}");
    }

    /// One leader: its single subgraph over every node is the whole map, published without a
    /// second refinement (only a basin check that found another basin gets one).
    #[test]
    fn one_leader_publishes_its_whole_map_solve() {
        let (mut bus, world) = bus_with_leaders(1);
        run_until_settled(&mut bus, &world);
        let c = &bus.leaders[0].as_ref().unwrap().counters;
        assert!(c.whole_map_tables > 0 && c.whole_map_tables <= c.tables, "{c:?}");
        assert!(c.basin_agreed + c.basin_adopted > 0, "basin checks ran: {c:?}");
        // every table is the whole-map solve except those refining an adopted check (and the
        // first ones, before the plan covers every node)
        assert!(c.tables - c.whole_map_tables <= c.basin_adopted + 3, "{c:?}");
    }

    #[test]
    fn garbage_is_dropped_and_counted_and_lost_agents_are_reported() {
        let (mut bus, world) = building_bus();
        for _ in 0..60 {
            bus.step(5_000);
        }
        bus.inject("swarmloc/t/meas/n00", b"not bincode".to_vec());
        let mut v9 = wire::encode(&wire::Message::Plan(wire::Plan {
            term: Default::default(),
            round: 0,
            core: vec![],
            halo: vec![],
        }));
        v9[5] = 9; // version byte
        bus.inject("swarmloc/t/plan", v9);
        let l = bus.leaders[0].as_ref().unwrap();
        assert_eq!((l.stats.malformed + l.stats.bad_header, l.stats.unknown_version), (1, 1));
        bus.kill_agent(5);
        for _ in 0..20 {
            bus.step(5_000);
        }
        let (_, last) = bus.tables.last().unwrap();
        assert!(last.lost.contains(&world.ids[5]), "lost: {:?}", last.lost);
        assert!(last.poses.len() >= world.node_count() - 1);
    }
}
