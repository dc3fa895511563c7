//! Invariants of the solver, checked with proptest.

use proptest::prelude::*;
use swarmloc::model::format::Record;
use swarmloc::model::geometry::{rot_z, Vec3};
use swarmloc::model::network::{MeasurementDefaults, Network};
use swarmloc::sim::{simulate, SimConfig};
use swarmloc::solve::{solve, Quiet, SolverConfig};

proptest! {
    // fixed seed: the suite is deterministic (failures found by other seeds are committed
    // under proptest-regressions/ and replayed first)
    #![proptest_config(ProptestConfig { cases: 8, rng_seed: proptest::test_runner::RngSeed::Fixed(20261212), ..ProptestConfig::default() })]

    /// Moving the whole scene rigidly (a yaw and a translation: z stays up, so IMU roll/pitch
    /// and every body-frame measurement are unchanged; only the anchors' world coordinates
    /// move) moves the solution the same way.
    #[test]
    fn rigid_motion_of_the_scene_moves_the_solution(yaw in -3.1f64..3.1, tx in -500.0f64..500.0, ty in -500.0f64..500.0, tz in -20.0f64..20.0, seed in 1u64..50) {
        let cfg = SimConfig { nodes: 10, anchors: 3, max_neighbors: 9, seed, ..SimConfig::preset("room").unwrap() };
        let sc = simulate(&cfg).unwrap();
        let r = rot_z(yaw);
        let t = Vec3::new(tx, ty, tz);
        let moved: Vec<Record> = sc.records.iter().map(|rec| match rec {
            Record::Anchor(a) => {
                let p = r * Vec3::new(a.x, a.y, a.z) + t;
                Record::Anchor(swarmloc::model::format::AnchorRecord { x: p.x, y: p.y, z: p.z, ..a.clone() })
            }
            other => other.clone(),
        }).collect();
        let d = MeasurementDefaults::default();
        let cfg = SolverConfig::default();
        let a = solve(&Network::from_records(&sc.records, &d), &cfg, &mut Quiet);
        let b = solve(&Network::from_records(&moved, &d), &cfg, &mut Quiet);
        prop_assert_eq!(a.poses.len(), b.poses.len());
        for (pa, pb) in a.poses.iter().zip(&b.poses) {
            let want = r * pa.position + t;
            prop_assert!((want - pb.position).norm() < 1e-3, "node {}: {:?} vs {:?}", pa.node, want, pb.position);
        }
    }

    /// Record order does not change the result beyond a quarter of its own uncertainty: edge
    /// order changes floating-point summation order, which can break a near-tie between
    /// candidate starts whose refined minima lie a fraction of a sigma apart along a weakly
    /// determined direction (heights in a flat room).
    #[test]
    fn input_order_does_not_change_the_result(seed in 1u64..50, rot in 1usize..40) {
        let cfg = SimConfig { nodes: 10, anchors: 3, max_neighbors: 9, seed, ..SimConfig::preset("room").unwrap() };
        let sc = simulate(&cfg).unwrap();
        // anchors first keeps node indices (and so the gauge) comparable
        let (anchors, mut rest): (Vec<Record>, Vec<Record>) = sc.records.iter().cloned().partition(|r| matches!(r, Record::Anchor(_)));
        let k = rot % rest.len();
        rest.rotate_left(k);
        let shuffled: Vec<Record> = anchors.into_iter().chain(rest).collect();
        let d = MeasurementDefaults::default();
        let cfg = SolverConfig::default();
        let a = solve(&Network::from_records(&sc.records, &d), &cfg, &mut Quiet);
        let nb = Network::from_records(&shuffled, &d);
        let b = solve(&nb, &cfg, &mut Quiet);
        let na = Network::from_records(&sc.records, &d);
        for pa in &a.poses {
            let id = &na.ids[pa.node];
            let pb = b.poses.iter().find(|p| &nb.ids[p.node] == id).unwrap();
            let tol = 1e-3 + 0.25 * pa.std_m.unwrap_or(0.0);
            prop_assert!((pa.position - pb.position).norm() < tol, "{}: {:?} vs {:?} (std {:?})", id, pa.position, pb.position, pa.std_m);
        }
    }
}
