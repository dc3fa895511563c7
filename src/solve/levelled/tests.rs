use super::system::NodeSystem;
use super::terms::{Block, Cols};
use super::*;
use crate::solve::clock::WallClock;

/// A cold solve on this path, on the system clock.
fn cold(net: &Network, cfg: &SolverConfig, obs: &mut dyn StageObserver) -> Solution {
    solve(net, cfg, None, obs, &WallClock::default(), &mut Analysis::default())
}

/// A solve started from `prior`, reusing and updating `analysis`.
fn warm(net: &Network, cfg: &SolverConfig, prior: &[Option<PriorPose>], analysis: &mut Analysis) -> Solution {
    solve(net, cfg, Some(prior), &mut crate::solve::Quiet, &WallClock::default(), analysis)
}

/// The node-block system gathers exactly `Jᵀ W J` and `Jᵀ W e`, and its factor solves it.
#[test]
fn node_system_matches_dense_normal_equations() {
    // 4 nodes: 0 and 2 with position and yaw, 1 position only, 3 yaw only (held position)
    let xv = [0, 4, 7, usize::MAX];
    let yv = [3, usize::MAX, 10, 11];
    let dim = 12;
    let mut rng = 7u64;
    let mut r = || {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((rng >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let col = |r: &mut dyn FnMut() -> f64| [r(), r(), r()];
    let mut bs = Vec::new();
    // range-like blocks between position nodes, bearing-like blocks with a yaw column
    for (a, b) in [(0, 1), (1, 2), (0, 2)] {
        let mut cols = Cols::new();
        for k in 0..3 {
            cols.push((xv[b] + k, [r(), 0.0, 0.0]));
            cols.push((xv[a] + k, [r(), 0.0, 0.0]));
        }
        bs.push(Block { rows: 1, e: [r(), 0.0, 0.0], one_sided: None, delta: 2.0, angle: false, cols });
    }
    for (i, j) in [(0, 1), (2, 0), (3, 1), (3, 2)] {
        let mut cols = Cols::new();
        for k in 0..3 {
            if xv[j] != usize::MAX {
                cols.push((xv[j] + k, col(&mut r)));
            }
            if xv[i] != usize::MAX {
                cols.push((xv[i] + k, col(&mut r)));
            }
        }
        cols.push((yv[i], col(&mut r)));
        bs.push(Block { rows: 3, e: [r(), r(), r()], one_sided: None, delta: 2.0, angle: true, cols });
    }
    let weight = |b: &Block| 1.0 / (1.0 + b.e[0].abs());
    let mut sys = NodeSystem::new(&[0, 1, 2, 3], dim, &xv, &yv, &bs, None, &WallClock::default()).unwrap();
    let (g, diag) = sys.assemble(&bs, weight);
    let values = sys.values.clone();
    let mut h = vec![vec![0.0; dim]; dim];
    let mut gd = vec![0.0; dim];
    for b in &bs {
        let w = weight(b);
        for &(vp, cp) in b.cols.iter() {
            gd[vp] += w * (0..b.rows).map(|r| cp[r] * b.e[r]).sum::<f64>();
            for &(vq, cq) in b.cols.iter() {
                h[vp][vq] += w * (0..b.rows).map(|r| cp[r] * cq[r]).sum::<f64>();
            }
        }
    }
    for k in 0..dim {
        assert!((g[k] - gd[k]).abs() < 1e-12, "gradient {k}");
        assert!((diag[k] - h[k][k]).abs() < 1e-12, "diagonal {k}");
    }
    // damped so it is positive definite; then solve and compare with the dense product
    let mut damped = values.clone();
    for k in 0..dim {
        damped[sys.diagonal[k]] += 1.0;
        h[k][k] += 1.0;
    }
    sys.pattern.factor(&damped).unwrap();
    let x = sys.pattern.solve_refined(&gd);
    for (p, row) in h.iter().enumerate() {
        let hx: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
        assert!((hx - gd[p]).abs() < 1e-9, "row {p}: {hx} vs {}", gd[p]);
    }
}

/// The heights from the elevations, on a city's noisy bearings (3°, NLOS, IMU roll and
/// pitch with 1° noise) with the true horizontal positions and every height at the start's
/// one guess: they come within a metre of the truth and the hard anchors keep theirs;
/// without any usable bearing, the ranges' pull keeps every height within the held ones.
#[test]
fn heights_come_from_the_bearings_elevations() {
    let sc = crate::sim::simulate(&crate::sim::city(1000, 6, 4).unwrap()).unwrap();
    let cfg = SolverConfig::default();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let truth: std::collections::HashMap<&str, Vec3> =
        sc.ids.iter().map(String::as_str).zip(sc.positions.iter().copied()).collect();
    let n = net.node_count();
    let start = |net: &Network| {
        let mut est = Estimate {
            x: (0..n).map(|i| truth.get(net.ids[i].as_str()).map(|p| Vec3::new(p.x, p.y, 15.0))).collect(),
            yaw: vec![None; n],
            hold_x: vec![false; n],
            hold_yaw: vec![false; n],
        };
        for (&i, a) in &net.anchors {
            est.x[i] = Some(a.position);
            est.hold_x[i] = true;
        }
        est
    };
    let error = |est: &Estimate| {
        let mut e: Vec<f64> =
            (0..n).filter_map(|i| Some((est.x[i]?.z - truth.get(net.ids[i].as_str())?.z).abs())).collect();
        e.sort_by(f64::total_cmp);
        (e[e.len() / 2], e[e.len() * 9 / 10])
    };
    let leveling: Vec<Mat3> = (0..n).map(|i| net.leveling(i)).collect();
    let bearings = bearing_obs(&net, &cfg);
    assert!(bearings.len() > n, "{} bearings", bearings.len());
    let mut est = start(&net);
    let before = error(&est);
    level_heights(&net, &cfg, (&bearings, &leveling), &mut est, &WallClock::default());
    let after = error(&est);
    assert!(before.0 > 5.0, "the start's heights are a guess: {before:?}");
    assert!(after.0 < 1.0 && after.1 < 2.5, "heights off by {after:?} (median, p90), from {before:?}");
    for (&i, a) in &net.anchors {
        assert_eq!(est.x[i], Some(a.position), "anchor {} moved", net.ids[i]);
    }
    // without bearings the ranges only pull peers together: each height becomes a weighted
    // mean of its peers', so none leaves the span of the held ones and the start's guess
    let mut flat = start(&net);
    level_heights(&net, &cfg, (&[], &leveling), &mut flat, &WallClock::default());
    let held = net.anchors.values().map(|a| a.position.z).chain([15.0]);
    let (lo, hi) = held.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| (lo.min(z), hi.max(z)));
    let span = (0..n)
        .filter(|&i| !flat.hold_x[i])
        .filter_map(|i| flat.x[i].map(|x| x.z))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(z), b.max(z)));
    assert!(span.0 >= lo - 1e-6 && span.1 <= hi + 1e-6, "heights {span:?} outside the held span {lo}..{hi}");
    assert!(span.1 - span.0 > 1.0, "the anchors pull their peers off the guess: {span:?}");
}

/// A time budget stops the refinement and says so: with none left, the start's map comes
/// back unrefined (every node still placed) and the report says `TimeBudget` after no
/// iteration; with more than enough, the solve is the one without a budget, to the bit.
#[test]
fn a_time_budget_stops_the_refinement_and_says_so() {
    let sc = crate::sim::simulate(&crate::sim::city(400, 6, 5).unwrap()).unwrap();
    let run = |budget: Option<f64>| {
        let mut cfg = SolverConfig::default();
        cfg.large.time_budget_s = budget;
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let sol = cold(&net, &cfg, &mut crate::solve::Quiet);
        let main = sol.report.components.iter().max_by_key(|c| c.nodes).unwrap().clone();
        let mut bits: Vec<(String, [u64; 3])> = sol
            .poses
            .iter()
            .map(|p| (net.ids[p.node].clone(), [p.position.x, p.position.y, p.position.z].map(f64::to_bits)))
            .collect();
        bits.sort();
        (main, bits)
    };
    let (free, free_poses) = run(None);
    let (none_left, start_poses) = run(Some(0.0));
    assert_eq!(none_left.refinement, Some(RefinementEnd::TimeBudget { iterations: 0, budget_s: 0.0 }));
    assert_eq!(none_left.lm_iterations, 0);
    assert_eq!(none_left.initial_cost, none_left.final_cost);
    assert!(none_left.final_cost > free.final_cost, "{} vs {}", none_left.final_cost, free.final_cost);
    assert_eq!(start_poses.len(), free_poses.len(), "a node lost to the budget");
    let (ample, ample_poses) = run(Some(1e6));
    assert_eq!(ample.refinement, free.refinement);
    assert!(ample_poses == free_poses, "an unused budget changed the solve");
}

/// A budgeted solve on a scripted clock replays: the same stop after the same iterations and
/// the same poses to the bit, and a tighter budget stops earlier.
#[test]
fn a_budgeted_solve_replays_on_a_scripted_clock() {
    let sc = crate::sim::simulate(&crate::sim::city(400, 6, 5).unwrap()).unwrap();
    let run = |budget_s: f64| {
        let mut cfg = SolverConfig::default();
        cfg.large.time_budget_s = Some(budget_s);
        let net = Network::from_records(&sc.records, &cfg.measurement);
        // 10 ms a reading: the budget runs out after a number of readings, not of microseconds
        let clock = crate::solve::clock::ScriptedClock::new(0.01);
        let sol = solve(&net, &cfg, None, &mut crate::solve::Quiet, &clock, &mut Analysis::default());
        let main = sol.report.components.iter().max_by_key(|c| c.nodes).unwrap().clone();
        let bits: Vec<[u64; 3]> =
            sol.poses.iter().map(|p| [p.position.x, p.position.y, p.position.z].map(f64::to_bits)).collect();
        (main.lm_iterations, main.refinement, bits, clock.readings())
    };
    let first = run(1.0);
    assert!(matches!(first.1, Some(RefinementEnd::TimeBudget { .. })), "{:?}", first.1);
    assert_eq!(first, run(1.0), "the replay differs");
    let tighter = run(0.5);
    assert!(tighter.0 < first.0, "{} iterations under 0.5 s against {} under 1 s", tighter.0, first.0);
}

/// The same measurements, built into two networks (whose hash maps iterate in different
/// orders), solve to the same bits: nothing sums in map or thread-scheduling order.
#[test]
fn a_solve_is_reproducible_bit_for_bit() {
    let sc = crate::sim::simulate(&crate::sim::city(400, 6, 5).unwrap()).unwrap();
    let cfg = SolverConfig::default();
    let run = || {
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let sol = cold(&net, &cfg, &mut crate::solve::Quiet);
        let mut poses: Vec<(String, [u64; 3])> = sol
            .poses
            .iter()
            .map(|p| {
                (net.ids[p.node].clone(), [p.position.x.to_bits(), p.position.y.to_bits(), p.position.z.to_bits()])
            })
            .collect();
        poses.sort();
        poses
    };
    let first = run();
    assert!(first.len() > 300, "placed {}", first.len());
    for _ in 0..3 {
        assert!(run() == first, "a second solve of the same measurements differs");
    }
}

/// The search after convergence is its own stage inside the refinement, and runs only in
/// networks up to `repair_passes_max_nodes` (`bench scale` takes it out of the growth ratio).
#[test]
fn the_search_after_convergence_is_a_stage_of_the_refinement() {
    #[derive(Default)]
    struct Events(Vec<(bool, Stage)>);
    impl StageObserver for Events {
        fn enter(&mut self, s: Stage) {
            self.0.push((true, s));
        }
        fn leave(&mut self, s: Stage) {
            self.0.push((false, s));
        }
    }
    let sc = crate::sim::simulate(&crate::sim::city(400, 6, 5).unwrap()).unwrap();
    let events = |max_nodes: usize| {
        let mut cfg = SolverConfig::default();
        cfg.large.repair_passes_max_nodes = max_nodes;
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let mut ev = Events::default();
        cold(&net, &cfg, &mut ev);
        ev.0
    };
    let ev = events(20_000);
    let at = |e: (bool, Stage)| ev.iter().position(|&x| x == e).unwrap_or_else(|| panic!("{e:?} in {ev:?}"));
    assert!(at((true, Stage::Refine)) < at((true, Stage::Search)), "{ev:?}");
    assert!(at((true, Stage::Search)) < at((false, Stage::Search)), "{ev:?}");
    assert!(at((false, Stage::Search)) < at((false, Stage::Refine)), "{ev:?}");
    assert_eq!(ev.iter().filter(|e| e.1 == Stage::Search).count(), 2, "{ev:?}");
    assert!(!events(100).iter().any(|e| e.1 == Stage::Search), "a 400-node network over the limit searched");
}

/// A leader's rounds: the solves of a sequence reuse the first one's analysis
/// although their network has bearings the first lacked (those entries compensated on the
/// diagonal: a damped Newton step, with the exact gradient), and, each warm from the last
/// (as a leader's rounds are), they converge to where a solve with its own analysis and a
/// tight tolerance ends.
#[test]
fn a_sequence_of_solves_reuses_its_analysis_and_converges_as_fresh_solves() {
    let sc = crate::sim::simulate(&crate::sim::city(400, 5, 3).unwrap()).unwrap();
    let cfg = SolverConfig::default();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let cold = cold(&net, &cfg, &mut crate::solve::Quiet);
    let prior_of = |s: &Solution, off: f64| {
        let mut prior: Vec<Option<PriorPose>> = vec![None; net.node_count()];
        for (k, p) in s.poses.iter().enumerate() {
            let d = Vec3::new((k as f64 * 0.7).sin(), (k as f64 * 1.3).cos(), 0.0) * off;
            prior[p.node] = Some(PriorPose { position: p.position + d, rotation: p.rotation });
        }
        prior
    };
    // the cold map, each node 0.5 m off: the warm solves have work to do
    let prior = prior_of(&cold, 0.5);
    let mut first = net.clone();
    // a few bearings, within the share of entries a reuse may lack (ANALYSIS_DROP)
    let lacking = first.edges.iter_mut().step_by(7).filter_map(|e| e.bearing_ab.take()).take(3).count();
    assert_eq!(lacking, 3);
    let mut analysis = Analysis::for_sequence();
    let mut last = warm(&first, &cfg, &prior, &mut analysis);
    for _ in 0..4 {
        last = warm(&net, &cfg, &prior_of(&last, 0.0), &mut analysis);
    }
    assert_eq!(analysis.counts(), (4, 1), "(reused, analysed)");
    let mut tight = cfg.clone();
    tight.large.relative_tolerance = 1e-7;
    tight.large.warm_iterations = 200;
    let best = warm(&net, &tight, &prior, &mut Analysis::default());
    let at: std::collections::HashMap<usize, Vec3> = best.poses.iter().map(|p| (p.node, p.position)).collect();
    let apart = |s: &Solution| {
        let mut d: Vec<f64> = s.poses.iter().map(|p| (p.position - at[&p.node]).norm()).collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    };
    let own = warm(&net, &cfg, &prior, &mut Analysis::default());
    assert_eq!(last.poses.len(), best.poses.len());
    assert!(
        apart(&last) <= apart(&own).max(0.01),
        "median {:.4} m from the optimum (own analysis: {:.4} m)",
        apart(&last),
        apart(&own)
    );
}

/// A warm solve from a perturbed prior stays in the prior's frame (no anchors: its shift
/// and turn against the truth are small) and takes the prior's 1 m noise down to the
/// measurements' (aligned, at least as good as a cold solve's).
#[test]
fn warm_start_keeps_the_prior_frame_and_refines() {
    let sc = crate::sim::simulate(&crate::sim::city(400, 0, 3).unwrap()).unwrap();
    let cfg = SolverConfig::default();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let truth: std::collections::HashMap<&str, usize> =
        sc.ids.iter().enumerate().map(|(k, id)| (id.as_str(), k)).collect();
    let mut rng = 11u64;
    let mut noise = || {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((rng >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let prior: Vec<Option<PriorPose>> = net
        .ids
        .iter()
        .map(|id| {
            let k = truth[id.as_str()];
            Some(PriorPose {
                position: sc.positions[k] + Vec3::new(noise(), noise(), 0.3 * noise()),
                rotation: Some(sc.rotations[k]),
            })
        })
        .collect();
    let sol = warm(&net, &cfg, &prior, &mut Analysis::default());
    assert!(sol.poses.len() + 10 >= net.node_count(), "placed {} of {}", sol.poses.len(), net.node_count());
    // the gauge is one node of the prior (position and yaw): the map may be shifted by that
    // node's prior error (≤ 1.5 m) and turned a little about it, but stays in the prior's
    // frame; aligned onto the truth, it has the measurements' accuracy
    let placed: Vec<Vec3> = sol.poses.iter().map(|p| p.position).collect();
    let true_of: Vec<Vec3> = sol.poses.iter().map(|p| sc.positions[truth[net.ids[p.node].as_str()]]).collect();
    let shift = placed.iter().zip(&true_of).map(|(p, t)| p - t).sum::<Vec3>() / placed.len() as f64;
    assert!(shift.norm() < 1.5, "shifted by {:.2} m", shift.norm());
    let aligned = |from: &[Vec3], to: &[Vec3]| {
        let m = kabsch(from, to, None, false);
        let mut err: Vec<f64> = from.iter().zip(to).map(|(f, t)| (m.apply(f) - t).norm()).collect();
        err.sort_by(f64::total_cmp);
        let turn = ((m.rotation.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        (err[err.len() / 2], turn)
    };
    let (median, turn) = aligned(&placed, &true_of);
    // (held by one node's yaw, seen through its few 3° bearings, it turns by about a degree;
    // a map that lost the prior's frame would be turned at random)
    assert!(turn < 3.0, "the warm map turned by {turn:.2}° from the prior's frame");
    // the cold solve of the same measurements, without the multi-start search after
    // convergence, which warm solves do not run
    let searchless = SolverConfig { large: LargeConfig { repair_search: false, ..cfg.large.clone() }, ..cfg.clone() };
    let cold = cold(&net, &searchless, &mut crate::solve::Quiet);
    let from: Vec<Vec3> = cold.poses.iter().map(|p| p.position).collect();
    let to: Vec<Vec3> = cold.poses.iter().map(|p| sc.positions[truth[net.ids[p.node].as_str()]]).collect();
    let (cold_median, _) = aligned(&from, &to);
    assert!(median < 1.1 * cold_median + 0.05, "warm median {median:.2} m vs cold {cold_median:.2} m");
}

/// The basin detector and its repair: in a map that is right but for one group of nodes,
/// misregistered (reflected about a vertical plane through the group's centre and moved 5 m,
/// its yaws kept), the group stands out in the node costs the repair reads, and one repair
/// pass puts it back where the measurements say.
#[test]
fn a_misregistered_group_is_flagged_and_repaired() {
    let sc = crate::sim::simulate(&crate::sim::city(400, 4, 5).unwrap().los_only()).unwrap();
    let cfg = SolverConfig::default();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let n = net.node_count();
    let index: std::collections::HashMap<&str, usize> =
        sc.ids.iter().enumerate().map(|(k, id)| (id.as_str(), k)).collect();
    let truth: Vec<Vec3> = net.ids.iter().map(|id| sc.positions[index[id.as_str()]]).collect();
    let leveling: Vec<Mat3> = (0..n).map(|i| net.leveling(i)).collect();
    let bearings = state::bearing_obs(&net, &cfg);
    let (comp, ncomp) = components(&net);
    // the truth as the estimate: yaw from the true rotation over the IMU's levelling
    let yaw: Vec<Option<f64>> = (0..n)
        .map(|i| {
            let r = sc.rotations[index[net.ids[i].as_str()]] * leveling[i].transpose();
            (comp[i] != usize::MAX).then(|| r[(1, 0)].atan2(r[(0, 0)]))
        })
        .collect();
    let x: Vec<Option<Vec3>> = (0..n).map(|i| (comp[i] != usize::MAX).then_some(truth[i])).collect();
    let mut est = state::Estimate { x, yaw, hold_x: vec![false; n], hold_yaw: vec![false; n] };
    anchor_gauge(&net, &comp, ncomp, &mut est);
    // the group: the free nodes within 12 m of a well-connected node in the middle
    let mut degree = vec![0usize; n];
    for e in &net.edges {
        degree[e.a] += 1;
        degree[e.b] += 1;
    }
    let centre = truth.iter().fold(Vec3::zeros(), |s, p| s + p) / n as f64;
    let c = (0..n)
        .filter(|&i| degree[i] >= 6 && !net.anchors.contains_key(&i))
        .min_by(|&a, &b| (truth[a] - centre).norm().total_cmp(&(truth[b] - centre).norm()))
        .unwrap();
    let group: Vec<usize> = (0..n)
        .filter(|&i| est.x[i].is_some() && !net.anchors.contains_key(&i) && (truth[i] - truth[c]).xy().norm() < 12.0)
        .collect();
    assert!((8..=60).contains(&group.len()), "a group of {}", group.len());
    for &i in &group {
        let p = truth[i];
        est.x[i] = Some(Vec3::new(2.0 * truth[c].x - p.x + 5.0, p.y, p.z));
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let costs = costs::node_costs(&net, &cfg, (&bearings, &leveling), &est);
    let placed: Vec<f64> = (0..n).filter(|&i| est.x[i].is_some()).map(|i| costs[i]).collect();
    let flagged = group.iter().filter(|&&i| costs[i] > cfg.large.repair_cost_factor * median(placed.clone())).count();
    assert!(2 * flagged >= group.len(), "{flagged} of the group's {} flagged", group.len());
    let search_solve = |sub: &Network, sub_cfg: &SolverConfig| {
        crate::solve::joint::solve(sub, &sub_cfg.for_network(sub), None, &mut crate::solve::Quiet)
    };
    let mut failed = vec![0u8; n];
    let moved = repair_pass(
        &net,
        &cfg,
        (&bearings, &leveling),
        &mut est,
        &mut failed,
        true,
        (&WallClock::default(), &search_solve),
    );
    assert!(moved >= 1, "no group moved");
    let errors: Vec<f64> = group.iter().map(|&i| (est.x[i].unwrap() - truth[i]).norm()).collect();
    assert!(median(errors.clone()) < 0.5, "the group's median error after the repair: {:.2} m", median(errors));
}
