//! The whole agent → leader → aggregator pipeline in one process, over the in-memory transport
//! with a scripted clock (`common/swarm.rs`): accuracy against the offline solver, failover,
//! edge selection, late joiners, bad messages and lost agents.

mod common;

use common::swarm::Swarm;
use std::sync::Arc;
use swarmloc::analysis::eval::evaluate;
use swarmloc::model::format::{Record, TruthRecord};
use swarmloc::model::network::Network;
use swarmloc::protocol::wire;
use swarmloc::sim::{SimConfig, World};
use swarmloc::solve::clock::ScriptedClock;
use swarmloc::solve::{pose_records, solve, solve_with, Options, Quiet, Solution};
use swarmloc_agent::{AgentConfig, AgentCore, Source};
use swarmloc_leader::{LeaderConfig, LeaderCore};

fn truth(world: &World) -> Vec<TruthRecord> {
    world.truth().into_iter().filter_map(|r| if let Record::Truth(t) = r { Some(t) } else { None }).collect()
}

/// The building preset's 32 nodes, `leaders` leaders, agents hosting `per_agent` nodes each,
/// 50 ms rounds; the agents in `held` join later.
fn building(leaders: usize, per_agent: usize, held: &[usize]) -> (Swarm, Arc<World>) {
    building_with(leaders, per_agent, held, |_| 0)
}

/// [`building`], the clock of agent `k` running `offset_us(k)` ahead of the others'.
fn building_with(
    leaders: usize,
    per_agent: usize,
    held: &[usize],
    offset_us: impl Fn(usize) -> u64,
) -> (Swarm, Arc<World>) {
    let world = Arc::new(World::new(&SimConfig::preset("building").unwrap()).unwrap());
    let cfg = LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() };
    // each leader times its solves on a scripted clock: the counters repeat from run to run
    let leaders = (0..leaders)
        .map(|k| {
            let core = LeaderCore::new(&format!("leader-{k}"), cfg.clone()).unwrap();
            core.with_clock(Arc::new(ScriptedClock::new(1e-3)))
        })
        .collect();
    let acfg = AgentConfig { swarm: "t".into(), round_period_ms: 50, epoch_unix_us: 3_000_000 };
    let nodes: Vec<usize> = (0..world.node_count()).collect();
    let agents = nodes
        .chunks(per_agent)
        .enumerate()
        .map(|(k, hosted)| {
            let src = Source::Sim { world: world.clone(), nodes: hosted.to_vec() };
            // an agent whose clock is ahead began its rounds earlier
            let cfg = AgentConfig { epoch_unix_us: acfg.epoch_unix_us - offset_us(k), ..acfg.clone() };
            AgentCore::new(cfg, hosted.iter().map(|&i| world.ids[i].clone()).collect(), src).unwrap()
        })
        .collect();
    (Swarm::new_holding(leaders, agents, 3_000_000, held), world)
}

/// 1.5 s (30 rounds); the last table places every node, median under 1.6 m.
fn run_until_settled(swarm: &mut Swarm, world: &World) {
    for _ in 0..300 {
        swarm.step(5_000);
    }
    let (_, table) = swarm.tables.last().expect("pose tables flow");
    assert_eq!(table.poses.len(), world.node_count(), "every node is localized");
    let (e, _) = evaluate(&truth(world), &table.poses.iter().map(|p| p.record(table.t)).collect::<Vec<_>>());
    assert!(e.median_3d_m < 1.6, "median {} m", e.median_3d_m);
}

/// The measurements of the `window` rounds up to `round`, as the live leaders fused them.
fn window_records(swarm: &Swarm, round: u64, window: u64) -> Vec<Record> {
    let from = (round + 1).saturating_sub(window);
    swarm.measured.iter().filter(|b| (from..=round).contains(&b.round)).flat_map(|b| b.records()).collect()
}

fn cost(s: &Solution) -> f64 {
    s.report.components.iter().map(|c| c.final_cost).sum()
}

/// Agents hosting several nodes publish one bundle a round: the leader takes every batch in
/// it; a bundle under another host's key is dropped and counted.
#[test]
fn bundles_of_several_nodes_feed_the_pipeline() {
    let (mut swarm, world) = building(1, 8, &[]);
    let first = swarm.agent(0).host_id();
    assert_eq!(first, format!("host-{}", world.ids[0]));
    run_until_settled(&mut swarm, &world);
    let published: u64 = swarm.agents.iter().flatten().map(|a| a.core().published).sum();
    let l = swarm.leader(0);
    assert_eq!(l.counters.batches, published, "every batch of every bundle is taken");
    let (batches, stale) = (l.counters.batches, l.stats.stale);
    let stray = wire::Message::MeasBundle(wire::MeasBundle { host: first, batches: Vec::new() });
    swarm.inject("swarmloc/t/meas/host-somebody-else", &wire::encode(&stray));
    let l = swarm.leader(0);
    assert_eq!((l.counters.batches, l.stats.stale), (batches, stale));
    assert_eq!(l.stats.refused.get("bundle under another host's key"), Some(&1), "{:?}", l.stats.refused);
}

/// The last table against the same measurements solved offline, whole (one objective for both:
/// the cold solve's second pass, which drops the bearings its first solution disagrees with and
/// weighs the rest by another kernel, is off): the cost of the live map refined on them over the
/// offline optimum's, and both maps' median errors.
fn live_against_offline(swarm: &Swarm, world: &World) -> (f64, f64, f64) {
    let (_, table) = swarm.tables.last().expect("pose tables flow").clone();
    let mut cfg = LeaderConfig::default().fused_solver();
    cfg.bearings.residual_sigma = 0.0;
    cfg.bearings.final_kernel = cfg.angle_robust;
    let net = Network::from_records(&window_records(swarm, table.round, 10), &cfg.measurement);
    let offline = solve(&net, &cfg, &mut Quiet);
    let prior: Vec<_> = net.ids.iter().map(|id| table.poses.iter().find(|p| &p.id == id).map(|p| p.prior())).collect();
    let live_refined = solve_with(&net, &cfg, Options::warm(&prior), &mut Quiet);
    let live: Vec<_> = table.poses.iter().map(|p| p.record(table.t)).collect();
    let (e_live, _) = evaluate(&truth(world), &live);
    let (e_off, _) = evaluate(&truth(world), &pose_records(&net, &offline, 0.0));
    (cost(&live_refined) / cost(&offline), e_live.median_3d_m, e_off.median_3d_m)
}

/// Three leaders, three subgraphs stitched: every node localized, the live map as accurate as
/// the same measurements solved offline as a whole (a stitched map is not the whole map's
/// optimum: its cost on the whole window runs 0-40 % above, yet its error is no larger — the
/// NLOS-biased objective's minimum is not the truth), and through the aggregator's death.
#[test]
fn the_pipeline_matches_the_offline_solver_and_survives_a_leader() {
    let (mut swarm, world) = building(3, 1, &[]);
    for _ in 0..360 {
        swarm.step(5_000); // 1.8 s: 36 rounds (the leaders listen 0.3 s before one aggregates)
    }
    let (_, table) = swarm.tables.last().expect("pose tables flow").clone();
    assert_eq!(table.poses.len(), world.node_count(), "every node is localized");
    assert_eq!(swarm.leader(0).plan().map(|p| p.core.len()), Some(3), "one subgraph per leader");
    // the round's schedule under the latency model, from that round's batches
    assert!(
        swarm.tables.iter().all(|(_, t)| t.edges > 0 && t.round_latency_ms > 0.0),
        "a table without its round's edges"
    );
    let (_, e_live, e_off) = live_against_offline(&swarm, &world);
    assert!(e_live < 1.6 && e_live <= 1.1 * e_off + 0.1, "live median {e_live} m (offline {e_off} m)");

    // the aggregator (leader-0) dies: leader-1 takes over, every subgraph is served again
    let before = swarm.tables.len();
    let killed_at = swarm.now_us;
    swarm.kill_leader(0);
    for _ in 0..40 {
        swarm.step(5_000);
    }
    let resumed = swarm.tables[before..].iter().find(|(_, t)| t.term.leader == "leader-1").expect("tables resume");
    assert!(resumed.0 - killed_at <= 2_000_000, "resumed after {} µs", resumed.0 - killed_at);
    let (_, last) = swarm.tables.last().unwrap();
    assert_eq!(last.poses.len(), world.node_count());
    let (e_after, _) = evaluate(&truth(&world), &last.poses.iter().map(|p| p.record(last.t)).collect::<Vec<_>>());
    assert!(e_after.median_3d_m < 1.6, "after failover {} m", e_after.median_3d_m);
}

/// 100 rounds with 3 leaders, edges selected: every table from round 10 on stays within 2 m
/// median error (near-equal minima of the NLOS-biased objective once made tables jump to
/// 5-8 m; the aggregator keeps its map's basin unless the stitched map is 5 % cheaper).
#[test]
fn the_stitched_map_stays_accurate_over_many_rounds() {
    let (mut swarm, world) = building(3, 1, &[]);
    for _ in 0..1000 {
        swarm.step(5_000);
    }
    let truth = truth(&world);
    let worst = swarm
        .tables
        .iter()
        .filter(|(_, t)| t.round >= 10)
        .map(|(_, t)| {
            (evaluate(&truth, &t.poses.iter().map(|p| p.record(t.t)).collect::<Vec<_>>()).0.median_3d_m, t.round)
        })
        .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
    assert!(swarm.tables.len() > 80, "{} tables", swarm.tables.len());
    assert!(worst.0 < 2.0, "median {:.2} m in round {}", worst.0, worst.1);
}

/// Leaders send their nodes the edges Algorithm 1 selects: between full rounds (every
/// `full_round_every`) nodes measure only those, rounds are far shorter under the latency
/// model, and the map stays as accurate (`run_until_settled`).
#[test]
fn leaders_schedule_the_selected_edges_between_full_rounds() {
    let (mut swarm, world) = building(3, 1, &[]);
    run_until_settled(&mut swarm, &world);
    let schedules: u64 = swarm.leaders.iter().flatten().map(|l| l.core().counters.schedules).sum();
    assert!(schedules >= world.node_count() as u64, "{schedules} schedules sent");
    let every = LeaderConfig::default().full_round_every;
    let reports = |r: u64| swarm.measured.iter().filter(|b| b.round == r).map(|b| b.ranges.len()).sum::<usize>();
    let newest = swarm.tables.last().map(|(_, t)| t.round).unwrap();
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
        let v: Vec<f64> = swarm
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

/// Agents that start after the first plan (processes come up at different moments) join the
/// next plan, also when the leader is saturated: their nodes get a leader, a schedule, and
/// tables carry them.
#[test]
fn nodes_that_join_after_the_plan_are_planned_and_scheduled() {
    // the last agent process (8 nodes) is not up yet
    let (mut swarm, world) = building(1, 8, &[3]);
    for _ in 0..200 {
        swarm.step(5_000); // 1 s: the plan is made over 24 nodes
    }
    let planned = |s: &Swarm| s.leader(0).plan().map_or(0, |p| p.core.concat().len());
    assert_eq!(planned(&swarm), 24);
    swarm.start_agent(3);
    // a leader busy solving sees each round's first batch only when it ticks next (here: in
    // the same step): the newest round always "just arrived"
    for _ in 0..60 {
        swarm.step(50_000); // 3 s: 60 rounds
    }
    assert_eq!(planned(&swarm), world.node_count(), "the late nodes are planned");
    let a = swarm.agent(3);
    assert!(a.nodes.iter().all(|n| a.scheduled_peers(n).is_some()), "the late nodes follow a selection");
    let (_, last) = swarm.tables.last().unwrap();
    assert_eq!(last.poses.len(), world.node_count());
    let whole = swarm.tables.iter().filter(|(_, t)| t.poses.len() == world.node_count()).count();
    assert!(whole >= 10, "{whole} tables place every node");
}

/// One leader: its single subgraph over every node is the whole map; the stitch of one
/// solution is that solution, and each table is timed.
#[test]
fn one_leader_publishes_its_whole_map_solve() {
    let (mut swarm, world) = building(1, 1, &[]);
    run_until_settled(&mut swarm, &world);
    let c = &swarm.leader(0).counters;
    assert!(c.tables > 0 && c.stitch_us.len() as u64 == c.tables, "{c:?}");
    assert!(c.basin_agreed + c.basin_adopted > 0, "basin checks ran: {c:?}");
    // one subgraph is the whole map: the live map is as good an optimum of the objective as the
    // offline solve of the same measurements, and as accurate
    let (ratio, e_live, e_off) = live_against_offline(&swarm, &world);
    assert!(ratio <= 1.05, "live cost {ratio:.3}x the offline optimum's");
    assert!(e_live < 1.6, "live median {e_live} m (offline {e_off} m)");
}

#[test]
fn garbage_is_dropped_and_counted_and_lost_agents_are_reported() {
    let (mut swarm, world) = building(3, 1, &[]);
    for _ in 0..60 {
        swarm.step(5_000);
    }
    swarm.inject("swarmloc/t/meas/n00", b"not bincode");
    let mut v9 = wire::encode(&wire::Message::Plan(wire::Plan {
        term: Default::default(),
        round: 0,
        core: vec![],
        halo: vec![],
    }));
    v9[5] = 9; // version byte
    swarm.inject("swarmloc/t/plan", &v9);
    let l = swarm.leader(0);
    assert_eq!((l.stats.malformed + l.stats.bad_header, l.stats.unknown_version), (1, 1));
    swarm.kill_agent(5);
    for _ in 0..20 {
        swarm.step(5_000);
    }
    let (_, last) = swarm.tables.last().unwrap();
    assert!(last.lost.contains(&world.ids[5]), "lost: {:?}", last.lost);
    assert!(last.poses.len() >= world.node_count() - 1);
}

/// The leader whose term the last table carries.
fn aggregator(swarm: &Swarm) -> String {
    swarm.tables.last().expect("pose tables flow").1.term.leader.clone()
}

/// The longest wait between two tables from `from_us` on (µs), up to now.
fn longest_gap_us(swarm: &Swarm, from_us: u64) -> u64 {
    let mut times: Vec<u64> = swarm.tables.iter().map(|(t, _)| *t).filter(|&t| t >= from_us).collect();
    times.insert(0, from_us);
    times.push(swarm.now_us);
    times.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
}

/// Once planned, each leader hears its subgraphs' cores and halos, not the swarm: its inbound
/// measurement bytes are its cores' own batches and its halos' copies (bundle framing aside),
/// and together the leaders hear each batch about once per subgraph that solves it.
#[test]
fn leaders_hear_only_their_subgraphs() {
    let (mut swarm, world) = building(3, 1, &[]);
    run_until_settled(&mut swarm, &world);
    for _ in 0..200 {
        swarm.step(5_000);
    }
    let plan = swarm.leader(0).plan().expect("planned").clone();
    assert_eq!(plan.core.len(), 3);
    let n = world.node_count() as u64;
    let mut cores = 0;
    for k in 0..3 {
        let c = &swarm.leader(k).counters;
        assert!(c.core_batch_bytes > 0 && c.inbound_to_round > c.inbound_from_round + 20, "leader {k}: {c:?}");
        let share = c.inbound_meas_bytes as f64 / c.core_batch_bytes as f64;
        let members = (c.served_core_nodes + c.served_halo_nodes) as f64 / c.served_core_nodes as f64;
        assert!(
            share >= 0.95 && share <= 1.25 * members,
            "leader {k}: {share:.2}× its cores' bytes ({members:.2}× their nodes)"
        );
        assert!(c.served_core_nodes < n, "leader {k} serves a part");
        cores += c.served_core_nodes;
    }
    assert_eq!(cores, n, "every node is some leader's");
    assert_eq!(swarm.tables.last().unwrap().1.poses.len(), world.node_count());
}

/// An aggregator stopped while it holds its token (SIGSTOP) is passed over within 3 s; resumed,
/// it finds the newer term and yields instead of fighting for the map.
#[test]
fn a_stopped_aggregator_is_passed_over_and_yields_when_it_resumes() {
    let (mut swarm, world) = building(3, 1, &[]);
    run_until_settled(&mut swarm, &world);
    let stopped = aggregator(&swarm);
    let k: usize = stopped.trim_start_matches("leader-").parse().unwrap();
    let at = swarm.now_us;
    swarm.pause_leader(k, true);
    for _ in 0..800 {
        swarm.step(5_000);
    }
    let took_over = swarm.tables.iter().find(|(t, tab)| *t > at && tab.term.leader != stopped).map(|(t, _)| t - at);
    let took_over = took_over.expect("another leader took over");
    assert!(took_over <= 3_000_000, "take-over after {} ms", took_over / 1000);
    swarm.pause_leader(k, false);
    for _ in 0..200 {
        swarm.step(5_000);
    }
    let (_, last) = swarm.tables.last().unwrap();
    assert_ne!(last.term.leader, stopped, "the resumed aggregator yielded");
    assert_eq!(last.poses.len(), world.node_count());
    assert!(!swarm.leader(k).is_aggregator());
}

/// A killed aggregator restarted under its id listens first: it takes over again at an epoch
/// above its successor's, which every leader accepts, and the tables go on.
#[test]
fn a_restarted_aggregator_learns_the_epoch_before_it_takes_over() {
    let (mut swarm, world) = building(3, 1, &[]);
    run_until_settled(&mut swarm, &world);
    assert_eq!(aggregator(&swarm), "leader-0");
    swarm.kill_leader(0);
    for _ in 0..200 {
        swarm.step(5_000);
    }
    let successor = swarm.tables.last().unwrap().1.term.clone();
    assert_eq!(successor.leader, "leader-1");
    let cfg = LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() };
    swarm.restart_leader(0, LeaderCore::new("leader-0", cfg).unwrap());
    let at = swarm.now_us;
    for _ in 0..300 {
        swarm.step(5_000);
    }
    let last = &swarm.tables.last().unwrap().1;
    assert_eq!(last.term.leader, "leader-0");
    assert!(last.term.epoch > successor.epoch, "{:?} after {successor:?}", last.term);
    assert_eq!(last.poses.len(), world.node_count());
    assert!(longest_gap_us(&swarm, at) <= 1_000_000, "gap {} ms", longest_gap_us(&swarm, at) / 1000);
}

/// One agent whose clock runs 2 s ahead: its rounds are re-stamped to the leaders' and its
/// node is localized like the rest, not lost.
#[test]
fn an_agent_whose_clock_is_2_s_off_loses_no_node() {
    let (mut swarm, world) = building_with(1, 1, &[], |k| if k == 7 { 2_000_000 } else { 0 });
    run_until_settled(&mut swarm, &world);
    let (_, last) = swarm.tables.last().unwrap();
    assert!(last.lost.is_empty(), "lost: {:?}", last.lost);
    let l = swarm.leader(0);
    assert!(l.stats.refused.get("round ahead of the leader's clock").is_some_and(|&n| n <= 5), "{:?}", l.stats.refused);
}

mod hostile {
    use super::*;
    use proptest::prelude::*;
    use swarmloc::model::network::RangeReport;
    use swarmloc::protocol::wire::{
        MeasBatch, MeasBundle, Message, Plan, PoseTable, Schedule, SubgraphSolution, Term, WirePose, WireRange,
    };

    /// One hostile message: raw bytes, or a valid encoding with extreme fields, on a key of
    /// the type it claims.
    #[derive(Clone, Debug)]
    enum Attack {
        Garbage(String, Vec<u8>),
        Batch { node: usize, round: u64, range_m: f64 },
        Bundle { host: usize, nodes: Vec<usize>, round: u64 },
        Plan { leader: usize, epoch: u64, cores: usize, halos: usize },
        Table { leader: usize, epoch: u64, x: f64 },
        Solution { leader: usize, epoch: u64, subgraph: u32, round: u64 },
        Schedule { node: usize, epoch: u64 },
    }

    fn extreme_u64() -> impl Strategy<Value = u64> {
        prop_oneof![Just(0u64), Just(u64::MAX), Just(u64::MAX / 2), 0u64..2000, any::<u64>()]
    }

    fn extreme_f64() -> impl Strategy<Value = f64> {
        prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1.0), Just(1e-300), Just(1e300), 0.1f64..100.0]
    }

    fn attack() -> impl Strategy<Value = Attack> {
        let key = prop_oneof![
            Just("swarmloc/t/meas/n00".to_string()),
            Just("swarmloc/t/plan".to_string()),
            Just("swarmloc/t/poses".to_string()),
            Just("swarmloc/t/subgraph/0000".to_string()),
            Just("swarmloc/t/schedule/n01".to_string())
        ];
        prop_oneof![
            (key, proptest::collection::vec(any::<u8>(), 0..64)).prop_map(|(k, b)| Attack::Garbage(k, b)),
            (0usize..40, extreme_u64(), extreme_f64()).prop_map(|(node, round, range_m)| Attack::Batch {
                node,
                round,
                range_m
            }),
            (0usize..40, proptest::collection::vec(0usize..40, 0..6), extreme_u64())
                .prop_map(|(host, nodes, round)| Attack::Bundle { host, nodes, round }),
            (0usize..4, extreme_u64(), 0usize..4, 0usize..4).prop_map(|(leader, epoch, cores, halos)| Attack::Plan {
                leader,
                epoch,
                cores,
                halos
            }),
            (0usize..4, extreme_u64(), extreme_f64()).prop_map(|(leader, epoch, x)| Attack::Table { leader, epoch, x }),
            (0usize..4, extreme_u64(), 0u32..5, extreme_u64())
                .prop_map(|(leader, epoch, subgraph, round)| Attack::Solution { leader, epoch, subgraph, round }),
            (0usize..40, extreme_u64()).prop_map(|(node, epoch)| Attack::Schedule { node, epoch }),
        ]
    }

    fn node(world: &World, i: usize) -> String {
        world.ids.get(i).cloned().unwrap_or_else(|| format!("ghost{i}"))
    }

    fn pose(id: String, x: f64) -> WirePose {
        WirePose::at(id, [x, 0.0, 0.0])
    }

    fn message(world: &World, a: &Attack) -> (String, Vec<u8>) {
        let leader = |k: usize| format!("leader-{k}");
        let term = |k: usize, epoch: u64| Term { epoch, leader: leader(k) };
        let batch = |n: String, round: u64, range_m: f64| MeasBatch {
            ranges: vec![WireRange {
                to: node(world, 0),
                report: RangeReport {
                    range_m,
                    range_std_m: None,
                    azimuth_rad: Some(0.1),
                    elevation_rad: None,
                    angle_std_rad: None,
                    los: None,
                },
            }],
            node: n,
            round,
            t: 1.0,
            sent_unix_us: 0,
            attitude: None,
            anchor: None,
        };
        let k = |topic: &str, last: &str| format!("swarmloc/t/{topic}/{last}");
        let (key, m) = match a.clone() {
            Attack::Garbage(key, bytes) => return (key, bytes),
            Attack::Batch { node: i, round, range_m } => {
                (k("meas", &node(world, i)), Message::Measurements(batch(node(world, i), round, range_m)))
            }
            Attack::Bundle { host, nodes, round } => {
                let host = format!("host-{}", node(world, host));
                let batches = nodes.iter().map(|&i| batch(node(world, i), round, 2.0)).collect();
                (k("meas", &host), Message::MeasBundle(MeasBundle { host, batches }))
            }
            Attack::Plan { leader: l, epoch, cores, halos } => {
                let ids = |n: usize| (0..n).map(|c| vec![node(world, c)]).collect();
                let plan = Plan { term: term(l, epoch), round: epoch, core: ids(cores), halo: ids(halos) };
                ("swarmloc/t/plan".into(), Message::Plan(plan))
            }
            Attack::Table { leader: l, epoch, x } => {
                let t = PoseTable {
                    term: term(l, epoch),
                    round: epoch,
                    t: 1.0,
                    oldest_sent_unix_us: 0,
                    published_unix_us: 0,
                    poses: (0..world.node_count()).map(|i| pose(node(world, i), x)).collect(),
                    lost: vec![],
                    round_latency_ms: 0.0,
                    edges: 0,
                };
                ("swarmloc/t/poses".into(), Message::Poses(t))
            }
            Attack::Solution { leader: l, epoch, subgraph, round } => {
                let s = SubgraphSolution {
                    plan: term(l, epoch),
                    leader: leader(l),
                    subgraph,
                    round,
                    poses: (0..world.node_count()).map(|i| pose(node(world, i), 1e6)).collect(),
                    ..Default::default()
                };
                (k("subgraph", &format!("{subgraph:04}")), Message::Subgraph(Box::new(s)))
            }
            Attack::Schedule { node: i, epoch } => {
                let s = Schedule {
                    term: term(0, epoch),
                    round: epoch,
                    node: node(world, i),
                    peers: Some(vec![]),
                    full_every_rounds: 0,
                };
                (k("schedule", &node(world, i)), Message::Schedule(s))
            }
        };
        (key, wire::encode(&m))
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 6,
            failure_persistence: None,
            rng_seed: proptest::test_runner::RngSeed::Fixed(
                std::env::var("HOSTILE_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(20261222),
            ),
            ..ProptestConfig::default()
        })]

        /// Arbitrary and adversarial messages, two per 5 ms for 1.5 s, into a running building
        /// swarm of three leaders: no panic, the tables keep coming, every pose is finite.
        #[test]
        fn hostile_messages_never_stop_the_tables(attacks in proptest::collection::vec(attack(), 600)) {
            let (mut swarm, world) = building(3, 1, &[]);
            for _ in 0..200 {
                swarm.step(5_000);
            }
            prop_assert!(!swarm.tables.is_empty());
            let at = swarm.now_us;
            for pair in attacks.chunks(2) {
                for a in pair {
                    let (key, bytes) = message(&world, a);
                    swarm.inject(&key, &bytes);
                }
                swarm.step(5_000);
            }
            let gap = longest_gap_us(&swarm, at);
            prop_assert!(gap <= 500_000, "no table for {} ms", gap / 1000);
            for (_, t) in &swarm.tables {
                prop_assert!(!t.poses.is_empty(), "an empty table at round {}", t.round);
                prop_assert!(t.poses.iter().all(|p| p.position.iter().all(|v| v.is_finite())));
            }
            let (_, last) = swarm.tables.last().unwrap();
            prop_assert_eq!(last.poses.len(), world.node_count());
        }
    }
}
