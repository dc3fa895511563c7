use crate::aggregation::*;
use crate::basin::*;
use crate::config::LeaderConfig;
use crate::core::*;
use crate::solving::*;
use std::collections::HashMap;
use swarmloc::model::geometry::{Mat3, Vec3};
use swarmloc::model::network::Network;
use swarmloc::protocol::wire::{MeasBatch, Message, Term, WirePose};
use swarmloc::solve::PriorPose;

use swarmloc::protocol::wire::{encode, WireRange};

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
    let mut cfg =
        LeaderConfig { swarm: "t".into(), basin_check_rounds: 10, basin_check_max_rounds: 40, ..Default::default() };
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
