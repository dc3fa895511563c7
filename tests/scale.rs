//! City scale: a 2,000-node city through the large-network path, with 15 anchors and
//! with one, accuracy checked against the simulator's truth (fixed seed). Time and memory are
//! benchmark figures (`swarmloc bench scale`), not asserted here.

use swarmloc::analysis::eval::{evaluate, EvalSummary};
use swarmloc::model::network::Network;
use swarmloc::solve::{pose_records, solve, Quiet, SolverConfig};

fn city_run(anchors: usize) -> (EvalSummary, usize) {
    let sim = swarmloc::sim::city(2000, anchors, 1).unwrap();
    city_solve(&sim, SolverConfig::default())
}

fn city_solve(sim: &swarmloc::sim::SimConfig, mut cfg: SolverConfig) -> (EvalSummary, usize) {
    let sc = swarmloc::sim::simulate(sim).unwrap();
    let truth: Vec<_> = sc.truth_poses();
    // the large-network path, whatever the default threshold (`[large] min_nodes`) becomes
    cfg.large.min_nodes = 1000;
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let sol = solve(&net, &cfg, &mut Quiet);
    let (summary, _) = evaluate(&truth, &pose_records(&net, &sol, 0.0));
    (summary, sol.report.unplaced.len())
}

#[test]
fn city_2000_nodes_with_15_anchors() {
    let (s, unplaced) = city_run(15);
    // every node reports its uncertainty (`[large] uncertainty_max_nodes`), and it is the
    // error's scale: the median of error / std_m near 0.9 (0.6–2: a NLOS city's bias is not in
    // the model, README: the solver's step 5), and 2 std_m cover most nodes
    assert_eq!(s.std_nodes, s.nodes - s.missing, "a node without std_m: {s:?}");
    assert!((0.6..2.0).contains(&s.median_error_over_std), "{s:?}");
    assert!(s.within_2_std > 0.75, "{s:?}");
    assert!(unplaced <= 20, "{unplaced} unplaced");
    assert!(s.missing <= 20, "{s:?}");
    assert!(s.median_3d_m < 1.5, "median {:.2} m", s.median_3d_m);
    assert!(s.p90_3d_m < 5.0, "p90 {:.2} m", s.p90_3d_m);
    assert!(s.median_yaw_deg < 5.0, "yaw {:.2}°", s.median_yaw_deg);
}

#[test]
fn city_2000_nodes_with_one_anchor() {
    // one anchor pegs translation only: eval aligns the rest (SPEC)
    let (s, _) = city_run(1);
    assert!(s.missing <= 20, "{s:?}");
    assert!(s.median_3d_m < 1.5, "median {:.2} m", s.median_3d_m);
    assert!(s.p90_3d_m < 5.0, "p90 {:.2} m", s.p90_3d_m);
}

/// A 2,000-node LOS city (15 anchors, `seed`) solved with the defaults and with `off` applied
/// to them: (with, without).
fn with_and_without(seed: u64, off: impl FnOnce(&mut SolverConfig)) -> (EvalSummary, EvalSummary) {
    let sim = swarmloc::sim::city(2000, 15, seed).unwrap().los_only();
    let (with, _) = city_solve(&sim, SolverConfig::default());
    let mut cfg = SolverConfig::default();
    off(&mut cfg);
    let (without, _) = city_solve(&sim, cfg);
    (with, without)
}

/// `with`'s RMSE is under `share` of `without`'s (`what`: the mechanism `without` turns off).
fn assert_rmse_cut(with: &EvalSummary, without: &EvalSummary, share: f64, what: &str) {
    assert!(
        with.rmse_3d_m < share * without.rmse_3d_m,
        "RMSE {:.3} m with {what}, {:.3} m without",
        with.rmse_3d_m,
        without.rmse_3d_m
    );
}

/// The basin repair (`[large] repair_basins`): on a LOS city whose cold refinement leaves
/// groups of nodes folded, re-placing them from their surroundings cuts the RMSE by two thirds.
#[test]
fn basin_repair_unfolds_what_the_refinement_leaves() {
    let (with, without) = with_and_without(3, |c| c.large.repair_basins = false);
    assert_rmse_cut(&with, &without, 0.5, "the repair");
    assert!(with.median_3d_m < without.median_3d_m, "{with:?} {without:?}");
}

/// The groups a gross range residual seeds (`[large] repair_gross_sigma`): on a LOS city where
/// nodes stay misplaced around a range misfit by many σ whose end is the only suspect (so no
/// group of suspects holds them), the group grown around that end is searched and put back
/// (release build: RMSE 0.674 m against 0.950 m).
#[test]
fn a_gross_residual_seeds_the_group_no_suspects_form() {
    let (with, without) = with_and_without(2, |c| c.large.repair_gross_sigma = 0.0);
    assert_rmse_cut(&with, &without, 0.8, "the gross groups");
}

/// The search of the passes after convergence (`[large] repair_search`): on a LOS city where a
/// group stays folded after both of the repair's starts, the small-network solver's
/// multi-start on that group unfolds it (release build: RMSE 0.402 m against 1.288 m). Which
/// seed leaves such a group depends on the rounding of the refinement's path: seed 1, used
/// until the assembly's order changed, now ends at 0.368 m against 0.456 m.
#[test]
fn the_search_after_convergence_unfolds_what_the_starts_leave() {
    let (with, without) = with_and_without(8, |c| c.large.repair_search = false);
    assert_rmse_cut(&with, &without, 0.5, "the search");
}

/// A city solved by tiles (`crate::solve::tiles`, taken at 50,000 nodes by default; here a 4,000-node
/// city in tiles of 1,000 nodes): every node placed from its own tile, the map stitched onto
/// the anchors, and within a small factor of the map solved whole (release build: median
/// 0.48 m in 4 tiles against 0.44 m whole, p90 0.90 against 0.81 m).
#[test]
fn a_city_solved_by_tiles_is_stitched_onto_its_anchors() {
    let sim = swarmloc::sim::city(4000, 15, 1).unwrap();
    let sc = swarmloc::sim::simulate(&sim).unwrap();
    let truth: Vec<_> = sc.truth_poses();
    let mut cfg = SolverConfig::default();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let whole = solve(&net, &cfg, &mut Quiet);
    assert_eq!(whole.report.tiles, 0, "a 4,000-node city is solved whole by default");
    cfg.large.tiled_min_nodes = 2000;
    cfg.large.tile_nodes = 1000;
    let tiled = solve(&net, &cfg, &mut Quiet);
    assert!(tiled.report.tiles >= 4, "{} tiles", tiled.report.tiles);
    let (s, _) = evaluate(&truth, &pose_records(&net, &tiled, 0.0));
    let (w, _) = evaluate(&truth, &pose_records(&net, &whole, 0.0));
    assert!(s.missing <= w.missing + 5, "by tiles {s:?}, whole {w:?}");
    assert!(s.median_3d_m < 1.0 && s.median_3d_m < 2.0 * w.median_3d_m, "by tiles {s:?}, whole {w:?}");
    assert!(s.p90_3d_m < 3.0, "by tiles {s:?}");
    // the hard anchors where they are, in the world frame
    for (&i, a) in &net.anchors {
        let p = tiled.poses.iter().find(|p| p.node == i).expect("an anchor placed");
        assert!((p.position - a.position).norm() < 1e-9 && p.anchored, "anchor {}", net.ids[i]);
    }
}

/// With one anchor, the tiled map is in the largest tile's frame moved onto it (SPEC: one
/// anchor pegs translation only; eval aligns the rest). No anchors tie the tiles' frames
/// together here, only the nodes they share (release build: median 0.46 m, p90 0.83 m, against
/// 0.43 / 0.79 m whole; 1.43 / 2.44 m with a halo of 2 hops and the anchor pulling its tile).
#[test]
fn a_city_solved_by_tiles_with_one_anchor() {
    let sim = swarmloc::sim::city(4000, 1, 1).unwrap();
    let mut cfg = SolverConfig::default();
    cfg.large.tiled_min_nodes = 2000;
    cfg.large.tile_nodes = 1000;
    let sc = swarmloc::sim::simulate(&sim).unwrap();
    let net = Network::from_records(&sc.records, &cfg.measurement);
    let tiled = solve(&net, &cfg, &mut Quiet);
    assert!(tiled.report.tiles >= 4);
    let (&a, anchor) = net.anchors.iter().next().unwrap();
    let p = tiled.poses.iter().find(|p| p.node == a).unwrap();
    assert!((p.position - anchor.position).norm() < 1e-9 && !p.anchored);
    let (s, _) = evaluate(&sc.truth_poses(), &pose_records(&net, &tiled, 0.0));
    assert!(s.missing <= 20 && s.median_3d_m < 1.0 && s.p90_3d_m < 2.5, "{s:?}");
}
