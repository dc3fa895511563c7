use super::objective::Accum;
use super::*;
use crate::model::network::MeasurementDefaults;
use crate::sim::{simulate, SimConfig};
use crate::solve::{pose_records, solve, Quiet};

fn clean(preset: &str) -> SimConfig {
    SimConfig {
        los_range_std_m: 1e-4,
        aoa_std_deg: 1e-4,
        packet_loss: 0.0,
        imu_std_deg: 0.0,
        roll_pitch_std_deg: 0.0,
        wrong_angle_pin_std_deg: 0.0,
        nlos_bias_mean_m: 1e-9,
        nlos_range_std_m: 1e-4,
        nlos_aoa_std_deg: 1e-4,
        ..SimConfig::preset(preset).unwrap()
    }
}

/// Max error of the placed nodes after rigid alignment, and how many were placed.
fn init_error(cfg: &SimConfig) -> (f64, usize) {
    let sc = simulate(cfg).unwrap();
    let d = MeasurementDefaults { fov_tolerance_deg: 0.5, ..Default::default() };
    let net = Network::from_records(&sc.records, &d);
    let lp = LocalProblem::new(&net, &(0..net.node_count()).collect::<Vec<_>>());
    let cl = yaw_clusters(&lp.net);
    let st = lp.init_linear(&cl, 0, true).unwrap();
    let idx: Vec<usize> = (0..net.node_count()).filter(|&i| st.placed[i]).collect();
    let truth_of = |i: usize| sc.positions[sc.ids.iter().position(|s| *s == net.ids[i]).unwrap()];
    let from: Vec<Vec3> = idx.iter().map(|&i| st.x[i]).collect();
    let to: Vec<Vec3> = idx.iter().map(|&i| truth_of(i)).collect();
    let m = crate::model::geometry::kabsch(&from, &to, None, false);
    let err = idx.iter().map(|&i| (m.apply(&st.x[i]) - truth_of(i)).norm()).fold(0.0, f64::max);
    (err, idx.len())
}

#[test]
fn linear_init_is_exact_without_noise() {
    for preset in ["room", "field50", "building"] {
        let (err, placed) = init_error(&clean(preset));
        assert!(placed >= 3, "{preset}: placed {placed}");
        assert!(err < 1e-2, "{preset}: max init error {err} m over {placed} nodes");
    }
}

/// The assembled gradient equals the numerical gradient of the cost (robust kernel off),
/// for positions, yaw-only and full SO(3) rotation variables.
#[test]
fn jacobians_match_numerical_differentiation() {
    let mut cfg = SimConfig::preset("room").unwrap();
    cfg.imu_fraction = 0.5;
    cfg.seed = 4;
    let sc = simulate(&cfg).unwrap();
    let net = Network::from_records(&sc.records, &MeasurementDefaults { filter_angles: false, ..Default::default() });
    let lp = LocalProblem::new(&net, &(0..net.node_count()).collect::<Vec<_>>());
    let scfg = SolverConfig {
        robust: crate::model::robust::RobustKernel::None,
        angle_robust: crate::model::robust::RobustKernel::None,
        ..Default::default()
    };
    // a state near (not at) the truth
    let n = net.node_count();
    let mut st = State {
        x: (0..n).map(|i| sc.positions[i] + Vec3::new(0.1 * i as f64, -0.05, 0.07)).collect(),
        rot: sc.rotations.iter().map(|r| Some(rot_z(0.05) * r)).collect(),
        placed: vec![true; n],
    };
    let mut hold = vec![false; n];
    hold[0] = true;
    let lay = lp.layout(&st, &hold);
    assert!(lay.rot_full.iter().any(|&f| f) && lay.rot.iter().zip(&lay.rot_full).any(|(&r, &f)| r != usize::MAX && !f));
    let mut acc = Accum::new(lay.nv, n, net.edges.len());
    lp.assemble(&st, &lay, &scfg, Some(&mut acc));
    let h = 1e-6;
    for v in 0..lay.nv {
        let mut step = vec![0.0; lay.nv];
        step[v] = h;
        let mut plus = State { x: st.x.clone(), rot: st.rot.clone(), placed: st.placed.clone() };
        lp.apply_step(&mut plus, &lay, &step);
        step[v] = -h;
        lp.apply_step(&mut st, &lay, &step);
        let num = (lp.assemble(&plus, &lay, &scfg, None) - lp.assemble(&st, &lay, &scfg, None)) / (2.0 * h);
        step[v] = h;
        lp.apply_step(&mut st, &lay, &step);
        let ana = acc.g[v];
        assert!((num - ana).abs() <= 1e-4 * (1.0 + ana.abs()), "variable {v}: numerical {num} vs analytic {ana}");
    }
}

fn range(from: &str, to: &str, r: f64) -> crate::model::format::Record {
    crate::model::format::Record::Range(crate::model::format::RangeRecord {
        t: 0.0,
        from: from.into(),
        to: to.into(),
        range_m: r,
        range_std_m: Some(0.01),
        azimuth_rad: None,
        elevation_rad: None,
        angle_std_rad: None,
        los: None,
    })
}

/// Two separate triangles-plus and a lone node: two subgraphs, each localised in its own
/// frame; the lone node and a node with two ranges are reported, never put at the origin.
#[test]
fn disconnected_graphs_are_reported() {
    let sq = |p: &str| {
        let v = [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)];
        let mut recs = Vec::new();
        for i in 0..4 {
            for j in i + 1..4 {
                let d = f64::hypot(v[i].0 - v[j].0, v[i].1 - v[j].1);
                recs.push(range(&format!("{p}{i}"), &format!("{p}{j}"), d));
            }
        }
        recs
    };
    let mut recs = sq("a");
    recs.extend(sq("b"));
    recs.push(range("a0", "c", 2.0)); // c: one range only
    recs.push(range("a1", "c", 3.0));
    recs.push(crate::model::format::Record::Attitude(crate::model::format::AttitudeRecord {
        t: 0.0,
        node: "lonely".into(),
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: None,
    }));
    let net = Network::from_records(&recs, &MeasurementDefaults::default());
    let sol = solve(&net, &SolverConfig { range_only: true, ..Default::default() }, &mut Quiet);
    assert_eq!(sol.report.components.len(), 2);
    assert_eq!(sol.poses.len(), 8);
    let why: HashMap<&str, &UnplacedReason> =
        sol.report.unplaced.iter().map(|(i, w)| (net.ids[*i].as_str(), w)).collect();
    assert_eq!(why["lonely"], &UnplacedReason::NoUsableEdge);
    assert_eq!(why["c"], &UnplacedReason::Underdetermined { ranges: 2 });
    let subgraphs: std::collections::BTreeSet<usize> = sol.poses.iter().map(|p| p.subgraph).collect();
    assert_eq!(subgraphs.len(), 2);
}

/// The report says how the refinement ended, on both paths (a 12-node room: the
/// small-network solver; a 400-node city: the large-network path): converged with the
/// defaults; at the cap, with how far its last step still moved the median node, when one
/// or two iterations are all it gets and no relocation or repair extends them.
#[test]
fn the_report_says_whether_the_refinement_converged() {
    let room = SimConfig { nodes: 12, max_neighbors: 11, radio_range_m: 50.0, ..SimConfig::preset("room").unwrap() };
    let mut capped =
        SolverConfig { max_iterations: 1, screen_iterations: 1, relocation_sweeps: 0, ..Default::default() };
    capped.large.iterations = 2;
    capped.large.repair_basins = false;
    // one refinement: the second solve after the checks would continue where the cap stopped
    capped.bearings.resolve_max_nodes = 0;
    for (sim, cap) in [(room, 1), (crate::sim::city(400, 6, 5).unwrap(), 2)] {
        let sc = simulate(&sim).unwrap();
        let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
        let end = |cfg: &SolverConfig| {
            let sol = solve(&net, cfg, &mut Quiet);
            sol.report.components.iter().max_by_key(|c| c.nodes).and_then(|c| c.refinement)
        };
        assert_eq!(end(&SolverConfig::default()), Some(RefinementEnd::Converged), "{} nodes", sim.nodes);
        match end(&capped) {
            Some(RefinementEnd::IterationCap { iterations, median_step_m }) if iterations == cap => {
                assert!(median_step_m > 0.0 && median_step_m.is_finite(), "{median_step_m}")
            }
            other => panic!("{} nodes, {cap} iteration(s) allowed, ended {other:?}", sim.nodes),
        }
    }
}

/// Orientation recovery: with IMU roll/pitch the solver's yaw matches the truth.
#[test]
fn recovers_orientation_on_a_small_network() {
    let cfg = SimConfig { nodes: 12, max_neighbors: 11, radio_range_m: 50.0, ..SimConfig::preset("room").unwrap() };
    let sc = simulate(&cfg).unwrap();
    let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
    let sol = solve(&net, &SolverConfig::default(), &mut Quiet);
    let poses = pose_records(&net, &sol, 0.0);
    let truth: Vec<_> = sc
        .truth()
        .into_iter()
        .filter_map(|r| if let crate::model::format::Record::Truth(t) = r { Some(t) } else { None })
        .collect();
    let (s, _) = crate::analysis::eval::evaluate(&truth, &poses);
    assert!(s.yaw_nodes >= 8, "{s:?}");
    assert!(s.median_yaw_deg < 3.0, "{s:?}");
    assert!(s.median_3d_m < 0.3, "{s:?}");
}

#[test]
fn nlos_bias_prior_lowers_the_building_error() {
    // the NLOS-heavy building (78 % of its links cross a wall or a slab): the biased
    // ranges, taken at face value, set the optimum; with the exponential bias prior they
    // only bound the distances from above
    let sc = simulate(&SimConfig { seed: 3, ..SimConfig::preset("building").unwrap() }).unwrap();
    let truth = sc.truth_poses();
    let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
    let median = |cfg: &SolverConfig| {
        let sol = solve(&net, cfg, &mut Quiet);
        crate::analysis::eval::evaluate(&truth, &pose_records(&net, &sol, 0.0)).0.median_3d_m
    };
    let plain = median(&SolverConfig { nlos_bias_prior_m: 0.0, ..Default::default() });
    let prior = median(&SolverConfig::default());
    assert!(prior < 0.85 * plain, "median {prior:.2} m with the bias prior, {plain:.2} m without");
}

#[test]
fn nlos_bias_prior_applies_only_where_nlos_is_common() {
    let cfg = SolverConfig { nlos_bias_prior_m: 1.0, ..Default::default() };
    let share_of = |preset: &str| {
        let sc = simulate(&SimConfig::preset(preset).unwrap()).unwrap();
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let flagged = net.edges.iter().filter(|e| e.los == Some(false)).count() as f64 / net.edges.len() as f64;
        (flagged, cfg.for_network(&net).nlos_bias_prior_m)
    };
    // the building: most links cross a wall or a slab; campus: 10 % of its links NLOS, and
    // wrong flags (the radios' 90 %) on about as many LOS links
    let (building, on) = share_of("building");
    let (campus, off) = share_of("campus");
    assert!(building > 0.6 && on == 1.0, "building: {building:.2} flagged, prior {on}");
    assert!(campus < 0.35 && off == 0.0, "campus: {campus:.2} flagged, prior {off}");
}

#[test]
fn repeated_solves_are_bit_identical() {
    let sc = simulate(&SimConfig::preset("field50").unwrap()).unwrap();
    let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
    let a = solve(&net, &SolverConfig::default(), &mut Quiet);
    let b = solve(&net, &SolverConfig::default(), &mut Quiet);
    assert_eq!(a.poses, b.poses);
}
