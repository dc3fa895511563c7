use crate::aggregation::*;
use crate::basin::*;
use crate::config::LeaderConfig;
use crate::core::*;
use crate::solving::*;
use std::collections::HashMap;
use swarmloc::model::geometry::{Mat3, Vec3};
use swarmloc::model::network::Network;
use swarmloc::protocol::wire::{MeasBatch, MeasBundle, Message, Plan, PoseTable, Term, WirePose};
use swarmloc::solve::PriorPose;

use swarmloc::protocol::wire::{encode, WireRange};

#[test]
fn a_basin_check_is_adopted_only_when_it_is_cheaper_by_the_margin() {
    let pose = |x: f64| PriorPose { position: Vec3::new(x, 0.0, 0.0), rotation: None };
    let map: HashMap<String, PriorPose> = (0..5).map(|i| (format!("n{i}"), pose(i as f64))).collect();
    let result = |poses: &HashMap<String, PriorPose>, cost: f64| BasinResult {
        subgraph: 0,
        round: 1,
        poses: poses.clone(),
        cost,
        map_cost: 100.0,
    };
    let adopted = |r: &BasinResult, map: &HashMap<String, PriorPose>| adopts(r, map, 0.02, 2.0);
    assert!(!adopted(&result(&map, 100.0), &map), "the map itself");
    let mut moved = map.clone();
    moved.insert("n1".into(), pose(6.0));
    assert!(adopted(&result(&moved, 90.0), &map), "10 % cheaper with a node 5 m away: another basin");
    assert!(!adopted(&result(&moved, 99.0), &map), "1 % cheaper is noise");
    let mut near = map.clone();
    near.insert("n2".into(), pose(2.5));
    assert!(!adopted(&result(&near, 90.0), &map), "cheaper, but half a metre is the same basin");
    let turn = |p: PriorPose, yaw: f64| PriorPose { rotation: Some(swarmloc::model::geometry::rot_z(yaw)), ..p };
    let facing: HashMap<String, PriorPose> = map.iter().map(|(id, p)| (id.clone(), turn(*p, 0.0))).collect();
    let mut flipped = facing.clone();
    flipped.insert("n3".into(), turn(facing["n3"], 3.0));
    assert!(adopted(&result(&flipped, 90.0), &facing), "a node turned round in the same place: another basin");
    let mut fewer = map.clone();
    fewer.remove("n4");
    assert!(!adopted(&result(&fewer, 100.0), &map), "a node that joined after the check does not count");
    let mut more = map.clone();
    more.insert("n9".into(), pose(0.0));
    assert!(adopted(&result(&more, 100.0), &map), "a node the map lacks is news");
    assert!(adopted(&result(&map, 100.0), &HashMap::new()), "no map yet: adopt");
    // the whole map's check, adopted, keeps the map's frame
    let turned: HashMap<String, PriorPose> = map
        .iter()
        .map(|(id, p)| (id.clone(), PriorPose { position: Vec3::new(3.0, 1.0 + p.position.x, 0.5), rotation: None }))
        .collect();
    let back = onto_map(&turned, &map);
    assert!(back.iter().all(|(id, p)| (p.position - map[id].position).norm() < 1e-9), "{back:?}");
}

/// Agreeing checks space a subgraph's next ones out (×2 up to the maximum); an adopted one
/// starts again from the first interval, and its map is the start of the subgraph's next solve.
#[test]
fn basin_checks_back_off_while_they_agree() {
    let cfg =
        LeaderConfig { swarm: "t".into(), basin_check_rounds: 10, basin_check_max_rounds: 40, ..Default::default() };
    let serving = |l: &mut LeaderCore| {
        let nodes = (0..3).map(|i| format!("n{i}")).collect();
        l.plan =
            Some(std::sync::Arc::new(Plan { term: Term::default(), round: 0, core: vec![nodes], halo: vec![vec![]] }));
        l.basins.insert(0, BasinState::default());
    };
    let mut l = LeaderCore::new("leader-0", cfg).unwrap();
    serving(&mut l);
    let pose = |x: f64| PriorPose { position: Vec3::new(x, 0.0, 0.0), rotation: None };
    l.prior = (0..3).map(|i| (format!("n{i}"), pose(i as f64))).collect();
    let agree = BasinResult { subgraph: 0, round: 1, poses: l.prior.clone(), cost: 10.0, map_cost: 10.0 };
    let mut intervals = Vec::new();
    for _ in 0..4 {
        l.on_basin_result(agree.clone());
        intervals.push(l.basins[&0].interval);
    }
    assert_eq!(intervals, [20, 40, 40, 40]);
    let mut moved = l.prior.clone();
    moved.insert("n1".into(), pose(9.0));
    l.on_basin_result(BasinResult { subgraph: 0, round: 2, poses: moved.clone(), cost: 8.0, map_cost: 10.0 });
    assert_eq!((l.basins[&0].interval, l.counters.basin_adopted, l.counters.basin_agreed), (10, 1, 4));
    assert_eq!(l.basins[&0].found.as_ref(), Some(&moved), "the next solve starts from it");
    // a check of a subgraph this process no longer serves is dropped
    l.plan = None;
    l.on_basin_result(BasinResult { subgraph: 0, round: 3, poses: l.prior.clone(), cost: 1.0, map_cost: 10.0 });
    assert_eq!((l.counters.basin_adopted, l.counters.basin_agreed), (1, 4));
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
            report: swarmloc::model::network::RangeReport {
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
    let unrotated: HashMap<String, PriorPose> = [("a".into(), pose(0.0, None)), ("b".into(), pose(-5.0, None))].into();
    assert_eq!(drop_impossible_bearings(&mut fresh(), &unrotated, 70f64.to_radians()), 0);
}

/// The large-path `std_m` of a subgraph's solve (its nodes' part of the map) is computed on
/// every `uncertainty_every_tables`-th solve of the subgraph (1: every solve, 0: never), and
/// the tables between carry each node's last one; the small path's exact marginals come with
/// every solve.
#[test]
fn the_final_maps_std_is_computed_every_few_tables_and_carried_between() {
    let mut l = LeaderCore::new("leader-0", LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() }).unwrap();
    let full = l.cfg.solver.large.uncertainty_max_nodes;
    let every = l.cfg.uncertainty_every_tables;
    assert!(every > 1 && full > 0);
    let with_std: Vec<bool> = (0..2 * every).map(|n| l.uncertainty_due(n)).collect();
    assert_eq!(with_std.iter().filter(|&&w| w).count(), 2, "{with_std:?}");
    assert!(with_std[0] && with_std[every as usize]);
    assert_eq!(l.warm_cfg(true).large.uncertainty_max_nodes, full);
    assert_eq!(l.warm_cfg(false).large.uncertainty_max_nodes, 0);
    assert_eq!(l.warm_cfg(false).exact_std_max_nodes, l.cfg.solver.exact_std_max_nodes);
    l.cfg.uncertainty_every_tables = 1;
    assert!((0..5).all(|n| l.uncertainty_due(n)));
    l.cfg.uncertainty_every_tables = 0;
    assert!(!(0..5).any(|n| l.uncertainty_due(n)));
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
    announce(&mut l, &["a", "b", "c"]);
    for round in 1..=3 {
        for (a, b) in [("a", "b"), ("b", "c"), ("c", "b")] {
            l.on_message(&keys.meas(a), &encode(&Message::Measurements(batch(a, b, round))), round * 50_000);
        }
    }
    // round 4 measures only a–b
    l.on_message(&keys.meas("a"), &encode(&Message::Measurements(batch("a", "b", 4))), 4 * 50_000);
    let all: std::collections::HashSet<&str> = ["a", "b", "c"].into();
    assert_eq!(round_edges(&l.window, 2, &all, 50.0).0, 2, "round 2 had a–b and b–c");
    assert_eq!(round_edges(&l.window, 4, &all, 50.0).0, 1);
    // a subgraph of a alone counts a–b (a has the lower id); one of b alone counts b–c only
    assert_eq!(round_edges(&l.window, 2, &["a"].into(), 50.0).0, 1);
    assert_eq!(round_edges(&l.window, 2, &["b"].into(), 50.0).0, 1);
    assert_eq!(round_edges(&l.window, 2, &["c"].into(), 50.0).0, 0);
}

/// The agents' tokens, as the transport reports them.
fn announce(l: &mut LeaderCore, nodes: &[&str]) {
    for n in nodes {
        l.on_liveliness(&swarmloc::protocol::Liveliness {
            role: swarmloc::protocol::keys::Role::Agent,
            id: n.to_string(),
            alive: true,
        });
    }
}

/// What a stranger on the network can send a leader, each refused and counted, none of it
/// reaching the state: a plan whose halo is shorter than its core (it indexed out of bounds),
/// plans and tables at epoch `u64::MAX` or from no live leader, rounds far ahead of the clock,
/// NaNs, a node spoken for by a second host, a node without a token.
#[test]
fn hostile_messages_are_refused_and_counted() {
    let mut l = LeaderCore::new("leader-0", LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() }).unwrap();
    let keys = l.keys().clone();
    announce(&mut l, &["a", "b"]);
    l.on_liveliness(&swarmloc::protocol::Liveliness {
        role: swarmloc::protocol::keys::Role::Leader,
        id: "leader-1".into(),
        alive: true,
    });
    let t0 = 1_000_000_000u64;
    let at = |r: u64| t0 + r * 50_000;
    for r in 0..5 {
        l.on_message(&keys.meas("a"), &encode(&Message::Measurements(batch("a", "b", r))), at(r));
    }
    assert_eq!((l.counters.batches, l.newest_round), (5, 4));
    let plan = |epoch: u64, leader: &str, core: usize, halo: usize| {
        let v = |n: usize| vec![vec!["a".to_string()]; n];
        Message::Plan(Plan { term: Term { epoch, leader: leader.into() }, round: 4, core: v(core), halo: v(halo) })
    };
    let before = l.stats.dropped();
    l.on_message(&keys.plan(), &encode(&plan(9, "leader-0", 3, 1)), at(5));
    assert_eq!(l.stats.dropped(), before + 1, "a short halo is invalid");
    l.on_message(&keys.plan(), &encode(&plan(u64::MAX, "leader-1", 1, 1)), at(5));
    l.on_message(&keys.plan(), &encode(&plan(3, "leader-x", 1, 1)), at(5));
    l.on_message(&keys.plan(), &encode(&plan(3, "leader-0", 1, 1)), at(5));
    assert!(l.plan().is_none(), "no forged plan became the plan");
    // a round far ahead (u64::MAX) and a NaN: neither moves the rounds or the window
    l.on_message(&keys.meas("a"), &encode(&Message::Measurements(batch("a", "b", u64::MAX))), at(5));
    let mut nan = batch("a", "b", 5);
    nan.ranges[0].report.range_m = f64::NAN;
    l.on_message(&keys.meas("a"), &encode(&Message::Measurements(nan)), at(5));
    assert_eq!(l.newest_round, 4);
    // a second host speaking for a, and a node nobody announced
    let bundle = |host: &str, node: &str| {
        Message::MeasBundle(MeasBundle { host: host.into(), batches: vec![batch(node, "b", 5)] })
    };
    l.on_message(&keys.meas("host-evil"), &encode(&bundle("host-evil", "a")), at(5));
    l.on_message(&keys.meas("host-evil"), &encode(&bundle("host-evil", "ghost")), at(5));
    assert_eq!(l.counters.batches, 5);
    let table = |epoch: u64| {
        Message::Poses(PoseTable {
            term: Term { epoch, leader: "leader-0".into() },
            round: 4,
            t: 0.2,
            oldest_sent_unix_us: 0,
            published_unix_us: 0,
            poses: vec![],
            lost: vec![],
            round_latency_ms: 0.0,
            edges: 0,
        })
    };
    l.on_message(&keys.poses(), &encode(&table(u64::MAX)), at(5));
    assert_eq!(l.max_epoch, 0, "a far epoch is not learned");
    let r = &l.stats.refused;
    for cause in [
        "plan from no live leader, or at a far epoch",
        "plan in this leader's name",
        "round ahead of the leader's clock",
        "node in a bundle of a host without its token",
        "node without a liveliness token",
        "table from no live leader, or at a far epoch",
    ] {
        assert!(r.get(cause).is_some_and(|&n| n >= 1), "{cause}: {r:?}");
    }
    assert!(l.stats.invalid.contains_key("measurements.range_m: non-finite number"), "{:?}", l.stats.invalid);
    // the leader goes on: the next real batch is taken, and a tick does not panic
    l.on_message(&keys.meas("a"), &encode(&Message::Measurements(batch("a", "b", 5))), at(5));
    assert_eq!(l.counters.batches, 6);
    let _ = l.tick(at(6));
}

/// A map that put every node on one point (a forged table) is no start: the solves place the
/// nodes as if it were absent, and every pose and cost is finite.
#[test]
fn a_map_collapsed_to_one_point_does_not_poison_the_solves() {
    let world = swarmloc::sim::World::new(&swarmloc::sim::SimConfig::preset("building").unwrap()).unwrap();
    let mut recs: Vec<swarmloc::model::format::Record> = world.truth();
    recs.retain(|r| !matches!(r, swarmloc::model::format::Record::Truth(_)));
    for i in 0..world.node_count() {
        recs.extend(world.measure(i, 0, 0.0, None).into_iter().map(swarmloc::model::format::Record::Range));
    }
    let cfg = LeaderConfig { swarm: "t".into(), ..LeaderConfig::default() };
    let l = LeaderCore::new("leader-0", cfg).unwrap();
    let net = Network::from_records(&recs, &l.cfg.solver.measurement);
    let prior: HashMap<String, PriorPose> = net
        .ids
        .iter()
        .map(|id| (id.clone(), PriorPose { position: Vec3::new(97.8, 0.0, 0.0), rotation: None }))
        .collect();
    for std_due in [false, true] {
        let c = l.warm_cfg(std_due);
        let (poses, cost) = solve_network(&net, &prior, &c, Some(0), Start::Warm, None);
        assert_eq!(poses.len(), net.node_count());
        assert!(cost.is_finite() && poses.iter().all(|p| p.position.iter().all(|v| v.is_finite())), "cost {cost}");
    }
}
