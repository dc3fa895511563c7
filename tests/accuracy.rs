//! Accuracy on data the presets do not cover: anchors surveyed to a few centimetres (soft), and
//! wrong angles inside the field of view (pinned in a band at its edge, folded front to back).
//! Fixed seeds; each case compared with its clean twin, so that what is measured is what the
//! defect costs.

use swarmloc::analysis::eval::{evaluate, EvalSummary};
use swarmloc::model::format::Record;
use swarmloc::model::network::Network;
use swarmloc::sim::{simulate, SimConfig};
use swarmloc::solve::{pose_records, solve, Quiet, SolverConfig};

fn solve_records(records: &[Record], truth: &[swarmloc::model::format::TruthRecord]) -> EvalSummary {
    solve_with_config(records, truth, &SolverConfig::default())
}

fn solve_with_config(
    records: &[Record],
    truth: &[swarmloc::model::format::TruthRecord],
    cfg: &SolverConfig,
) -> EvalSummary {
    let net = Network::from_records(records, &cfg.measurement);
    let sol = solve(&net, cfg, &mut Quiet);
    evaluate(truth, &pose_records(&net, &sol, 0.0)).0
}

#[test]
fn soft_anchors_peg_the_campus_like_hard_ones() {
    let hard = SimConfig::preset("campus").unwrap();
    let soft = SimConfig { anchor_std_m: 0.02, ..hard.clone() };
    let (h, s) = (simulate(&hard).unwrap(), simulate(&soft).unwrap());
    let anchors = |recs: &[Record]| -> Vec<Option<f64>> {
        recs.iter().filter_map(|r| if let Record::Anchor(a) = r { Some(a.std_m) } else { None }).collect()
    };
    assert!(anchors(&s.records).iter().all(|&x| x == Some(0.02)), "the soft log's anchors say their σ");
    assert!(anchors(&h.records).iter().all(Option::is_none));
    let (eh, es) = (solve_records(&h.records, &h.truth_poses()), solve_records(&s.records, &s.truth_poses()));
    println!("hard {:.3} m, soft {:.3} m", eh.median_3d_m, es.median_3d_m);
    assert!(eh.median_3d_m < 0.4, "hard: {eh:?}");
    // the soft map is in the anchors' frame (eval does not align a map with ≥ 3 anchors) and
    // within 5 % of the hard one, give or take the anchors' 2 cm
    assert!(
        es.median_3d_m <= 1.05 * eh.median_3d_m + 0.02,
        "soft {:.3} m against hard {:.3} m",
        es.median_3d_m,
        eh.median_3d_m
    );
    assert!(es.missing <= eh.missing + 5, "soft {es:?}\nhard {eh:?}");
}

#[test]
fn wrong_angles_inside_the_view_cost_little() {
    // a 40-node volume whose arrays see every peer: no angle is wrong to begin with; and the
    // solver is told so, so that no field-of-view threshold can catch what follows
    let clean_cfg = SimConfig {
        nodes: 40,
        area_m: [30.0, 30.0, 8.0],
        radio_range_m: 40.0,
        max_neighbors: 5,
        fov_deg: 180.0,
        packet_loss: 0.0,
        random_nlos_prob: 0.0,
        seed: 7,
        ..SimConfig::default()
    };
    let sc = simulate(&clean_cfg).unwrap();
    let truth = sc.truth_poses();
    let mut cfg = SolverConfig::default();
    cfg.measurement.fov_deg = 180.0;
    // 20 % of the angles made wrong the way real arrays make them: every other one pinned in
    // a band at the edge of a 60° view (50°–66° off boresight, the side kept), the rest
    // folded front to back (azimuth → π − azimuth)
    let mut wrong = sc.records.clone();
    let mut k = 0usize;
    let mut changed = 0usize;
    for r in &mut wrong {
        let Record::Range(m) = r else { continue };
        let (Some(az), Some(el)) = (m.azimuth_rad, m.elevation_rad) else { continue };
        k += 1;
        if !k.is_multiple_of(5) {
            continue;
        }
        let pi = std::f64::consts::PI;
        let a = if (k / 5).is_multiple_of(2) {
            let off = (50.0 + 16.0 * ((k * 37) % 100) as f64 / 100.0).to_radians();
            off.copysign(az)
        } else {
            let folded = pi - az;
            if folded > pi {
                folded - 2.0 * pi
            } else {
                folded
            }
        };
        m.azimuth_rad = Some(a);
        m.elevation_rad = Some(el);
        changed += 1;
    }
    assert!(changed * 6 >= k, "{changed} of {k} angles changed");
    let clean = solve_with_config(&sc.records, &truth, &cfg);
    let bad = solve_with_config(&wrong, &truth, &cfg);
    println!("clean {:.3} m, 20 % wrong {:.3} m", clean.median_3d_m, bad.median_3d_m);
    assert!(clean.median_3d_m < 0.3, "clean: {clean:?}");
    assert!(
        bad.median_3d_m <= 1.5 * clean.median_3d_m,
        "with 20 % wrong angles {:.3} m against {:.3} m clean",
        bad.median_3d_m,
        clean.median_3d_m
    );
}
