//! The large-network refinement of swarmloc against factrs 0.3 on the same problem: the same
//! network, the same start (swarmloc's large-path start, refined 0 iterations), the same
//! objective (ranges `‖xⱼ − xᵢ‖ − r̂` over σᵣ; bearings `xⱼ − xᵢ − r̂ Rz(ψᵢ) Lᵢ uᵢⱼ` over r̂σ_θ,
//! `Lᵢ` the IMU leveling; Huber δ = 2 in whitened units), the same stopping rule (20
//! iterations at most, stop under a 0.2 % gain). Hard anchors are priors of 1 mm in factrs
//! (it has no fixed variables); without two of them the first placed node is held by priors,
//! as swarmloc holds it.
//!
//! Prints one row per scenario and solver: refinement wall time, iterations, the factrs
//! graph's error at the result (one yardstick for both), median and p90 3D error against the
//! simulator's truth. `--json` prints one JSON object.

use anyhow::{Context, Result};
use factrs::core::{Graph, Huber, LevenMarquardt, PriorResidual, Values, VectorVar3, SO2};
use factrs::linalg::{Const, ForwardProp, Numeric, VectorX};
use factrs::optimizers::{LevenParams, OptObserver, Optimizer};
use factrs::residuals::{Residual2, Residual3};
use factrs::variables::MatrixLieGroup;
use factrs::{assign_symbols, fac};
use std::time::Instant;
use swarmloc::model::geometry::{rot_z, Mat3, Vec3};
use swarmloc::model::network::Network;
use swarmloc::solve::{pose_records, Solution, SolverConfig, Stage};

assign_symbols!(P: VectorVar3; Y: SO2);

/// `‖xⱼ − xᵢ‖ − r̂`.
#[derive(Clone, Debug)]
struct RangeResidual {
    range: f64,
}

#[factrs::mark]
impl Residual2 for RangeResidual {
    type Differ = ForwardProp<Const<6>>;
    type V1 = VectorVar3;
    type V2 = VectorVar3;
    type DimIn = Const<6>;
    type DimOut = Const<1>;

    fn residual2<T: Numeric>(&self, a: VectorVar3<T>, b: VectorVar3<T>) -> VectorX<T> {
        let d = b.0 - a.0;
        VectorX::from_element(1, d.norm() - T::from_subset(&self.range))
    }
}

/// `xⱼ − xᵢ − r̂ Rz(ψᵢ) v`, with `v = Lᵢ uᵢⱼ` the bearing leveled by the IMU.
#[derive(Clone, Debug)]
struct BearingResidual {
    range: f64,
    leveled: [f64; 3],
}

#[factrs::mark]
impl Residual3 for BearingResidual {
    type Differ = ForwardProp<Const<7>>;
    type V1 = VectorVar3;
    type V2 = VectorVar3;
    type V3 = SO2;
    type DimIn = Const<7>;
    type DimOut = Const<3>;

    fn residual3<T: Numeric>(&self, a: VectorVar3<T>, b: VectorVar3<T>, yaw: SO2<T>) -> VectorX<T> {
        let r = T::from_subset(&self.range);
        let (vx, vy, vz) =
            (T::from_subset(&self.leveled[0]), T::from_subset(&self.leveled[1]), T::from_subset(&self.leveled[2]));
        let m = yaw.to_matrix();
        let d = b.0 - a.0;
        VectorX::from_vec(vec![
            d[0] - r * (m[(0, 0)] * vx + m[(0, 1)] * vy),
            d[1] - r * (m[(1, 0)] * vx + m[(1, 1)] * vy),
            d[2] - r * vz,
        ])
    }
}

/// apex-solver: `‖xⱼ − xᵢ‖ − r̂` over two ℝ³ variables, Jacobian by hand.
struct ApexRange {
    range: f64,
}

impl apex_solver::Factor for ApexRange {
    fn linearize(&self, params: &[&[f64]], residual: &mut [f64], jacobian: Option<faer::MatMut<'_, f64>>) {
        let (a, b) = (params[0], params[1]);
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let dn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
        residual[0] = dn - self.range;
        if let Some(mut j) = jacobian {
            for k in 0..3 {
                j[(0, k)] = -d[k] / dn;
                j[(0, 3 + k)] = d[k] / dn;
            }
        }
    }
    fn residual_dim(&self) -> usize {
        1
    }
    fn jacobian_shape(&self) -> (usize, usize) {
        (1, 6)
    }
}

/// apex-solver: `xⱼ − xᵢ − r̂ Rz(ψᵢ) v` over ℝ³, ℝ³ and SO(2).
struct ApexBearing {
    range: f64,
    leveled: [f64; 3],
}

impl apex_solver::Factor for ApexBearing {
    fn linearize(&self, params: &[&[f64]], residual: &mut [f64], jacobian: Option<faer::MatMut<'_, f64>>) {
        let (a, b, psi) = (params[0], params[1], params[2][0]);
        let (s, c) = psi.sin_cos();
        let v = self.leveled;
        let m = [self.range * (c * v[0] - s * v[1]), self.range * (s * v[0] + c * v[1]), self.range * v[2]];
        for k in 0..3 {
            residual[k] = b[k] - a[k] - m[k];
        }
        if let Some(mut j) = jacobian {
            for r in 0..3 {
                for k in 0..3 {
                    let e = if r == k { 1.0 } else { 0.0 };
                    j[(r, k)] = -e;
                    j[(r, 3 + k)] = e;
                }
            }
            // ∂(−m)/∂ψ = −ẑ × m
            j[(0, 6)] = m[1];
            j[(1, 6)] = -m[0];
            j[(2, 6)] = 0.0;
        }
    }
    fn residual_dim(&self) -> usize {
        3
    }
    fn jacobian_shape(&self) -> (usize, usize) {
        (3, 7)
    }
}

/// apex-solver's LM on the same problem; anchors (and, without two, the first node) fixed
/// exactly. Returns the solution, iterations, the seconds of the optimisation, its status.
fn run_apex(net: &Network, cfg: &SolverConfig, start: &Solution) -> Result<(Solution, usize, f64, String)> {
    use apex_solver::core::loss_functions::HuberLoss;
    use apex_solver::core::problem::Problem;
    use apex_solver::optimizer::levenberg_marquardt::LevenbergMarquardtConfig;
    use apex_solver::{JacobianMode, ManifoldType, NoiseModel};
    let n = net.node_count();
    let (x, yaw) = state(net, start);
    let mut problem = Problem::new(JacobianMode::Sparse);
    let mut pk = vec![None; n];
    let mut yk = vec![None; n];
    let huber = || -> Result<Option<Box<dyn apex_solver::core::loss_functions::LossFunction + Send + Sync>>> {
        Ok(Some(Box::new(HuberLoss::new(cfg.robust_delta).map_err(|e| anyhow::anyhow!("{e:?}"))?)))
    };
    let noise = |s: f64, k: usize| NoiseModel::from_sigmas(&vec![s; k]).map_err(|e| anyhow::anyhow!("{e:?}"));
    let mut key = |problem: &mut Problem, i: usize| {
        *pk[i].get_or_insert_with(|| {
            let p = x[i].unwrap_or_default();
            problem.add_variable(ManifoldType::RN, nalgebra::dvector![p.x, p.y, p.z])
        })
    };
    let mut uf: Vec<usize> = (0..n).collect();
    for e in &net.edges {
        let (Some(_), Some(_)) = (x[e.a], x[e.b]) else { continue };
        let (ka, kb) = (key(&mut problem, e.a), key(&mut problem, e.b));
        problem.add_residual_block_with_noise(
            &[ka, kb],
            Box::new(ApexRange { range: e.range_m }),
            huber()?,
            noise(e.range_std_m, 1)?,
        );
        let (ra, rb) = (root(&mut uf, e.a), root(&mut uf, e.b));
        uf[ra] = rb;
        for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
            let (Some(b), Some(y)) = (b, yaw[i]) else { continue };
            let ky = *yk[i].get_or_insert_with(|| problem.add_variable(ManifoldType::SO2, nalgebra::dvector![y]));
            let v = net.leveling(i) * b.u_body;
            let sd = (e.range_m * b.std_rad).max(1e-3) / cfg.angle_weight.sqrt();
            let (ki, kj) = (key(&mut problem, i), key(&mut problem, j));
            problem.add_residual_block_with_noise(
                &[ki, kj, ky],
                Box::new(ApexBearing { range: e.range_m, leveled: [v.x, v.y, v.z] }),
                huber()?,
                noise(sd, 3)?,
            );
        }
    }
    let mut anchors_in = std::collections::HashMap::<usize, usize>::new();
    let mut anchors: Vec<usize> =
        net.anchors.iter().filter(|(&i, a)| pk[i].is_some() && a.std_m == 0.0).map(|(&i, _)| i).collect();
    anchors.sort_unstable();
    for &i in &anchors {
        *anchors_in.entry(root(&mut uf, i)).or_default() += 1;
    }
    // the anchors move onto their positions (the start is in their frame) and are fixed
    let mut held = std::collections::HashSet::new();
    for i in 0..n {
        let Some(k) = pk[i] else { continue };
        let r = root(&mut uf, i);
        let anchored = anchors_in.get(&r).copied().unwrap_or(0) >= 2;
        if anchored && anchors.binary_search(&i).is_ok() || !anchored && held.insert(r) {
            for c in 0..3 {
                problem.fix_variable(k, c);
            }
            if let (false, Some(ky)) = (anchored, yk[i]) {
                problem.fix_variable(ky, 0);
            }
        }
    }
    let config = LevenbergMarquardtConfig::new()
        .with_max_iterations(cfg.large.iterations)
        .with_cost_tolerance(cfg.large.relative_tolerance);
    let mut solver = apex_solver::LevenbergMarquardt::with_config(config);
    let t = Instant::now();
    let result = solver.optimize(&mut problem).map_err(|e| anyhow::anyhow!("apex-solver: {e}"))?;
    let secs = t.elapsed().as_secs_f64();
    let mut out = start.clone();
    for p in &mut out.poses {
        if let Some(v) = pk[p.node].and_then(|k| result.parameters.get(k)) {
            let s = v.as_param_slice();
            p.position = Vec3::new(s[0], s[1], s[2]);
        }
        if let Some(v) = yk[p.node].and_then(|k| result.parameters.get(k)) {
            p.rotation = Some(rot_z(v.as_param_slice()[0]) * net.leveling(p.node));
        }
    }
    Ok((out, result.iterations, secs, format!("{:?}", result.status)))
}

struct Scenario {
    name: &'static str,
    sim: swarmloc::sim::SimConfig,
}

fn scenarios(names: &[String]) -> Result<Vec<Scenario>> {
    names
        .iter()
        .map(|n| {
            let sim = match n.as_str() {
                "building" => swarmloc::sim::SimConfig::preset("building")?,
                "campus" => swarmloc::sim::SimConfig::preset("campus")?,
                "city10k" => swarmloc::sim::city(10_000, 15, 1)?,
                "city100k" => swarmloc::sim::city(100_000, 15, 1)?,
                other => anyhow::bail!("unknown scenario {other:?} (building, campus, city10k, city100k)"),
            };
            let name: &'static str = Box::leak(n.clone().into_boxed_str());
            Ok(Scenario { name, sim })
        })
        .collect()
}

#[derive(serde::Serialize)]
struct Row {
    scenario: String,
    solver: String,
    nodes: usize,
    unknowns: usize,
    factors: usize,
    refine_s: f64,
    iterations: usize,
    factrs_error: f64,
    median_error_m: f64,
    p90_error_m: f64,
}

/// Counts factrs's iterations.
struct Count(std::rc::Rc<std::cell::Cell<usize>>);
impl OptObserver for Count {
    fn on_step(&self, _values: &Values, idx: i64) {
        self.0.set(idx as usize);
    }
}

/// Positions and world yaws by node, as `sol` places them.
fn state(net: &Network, sol: &Solution) -> (Vec<Option<Vec3>>, Vec<Option<f64>>) {
    let n = net.node_count();
    let mut x: Vec<Option<Vec3>> = vec![None; n];
    let mut yaw: Vec<Option<f64>> = vec![None; n];
    for p in &sol.poses {
        x[p.node] = Some(p.position);
        yaw[p.node] = p.rotation.map(|r| yaw_of(&r, &net.leveling(p.node)));
    }
    (x, yaw)
}

/// The root of `i` in a union-find forest (path halving).
fn root(uf: &mut [usize], mut i: usize) -> usize {
    while uf[i] != i {
        uf[i] = uf[uf[i]];
        i = uf[i];
    }
    i
}

fn yaw_of(r: &Mat3, leveling: &Mat3) -> f64 {
    let m = r * leveling.transpose();
    m[(1, 0)].atan2(m[(0, 0)])
}

/// The factor graph of `net` at the start `sol`: (graph, values, yaw variables). With `weak`,
/// every variable also gets a prior at its start (100 m, 10 rad): factrs's LM starts with
/// λ = 1e-10 and panics when the Cholesky fails, which a node with a single range (free to
/// turn about its peer) makes it do.
fn build(net: &Network, cfg: &SolverConfig, sol: &Solution, weak: bool) -> (Graph, Values, usize) {
    let n = net.node_count();
    let (x, yaw) = state(net, sol);
    let huber = || Huber::new(cfg.robust_delta);
    let mut graph = Graph::new();
    let mut has_yaw_factor = vec![false; n];
    let mut touched = vec![false; n];
    let mut uf: Vec<usize> = (0..n).collect();
    for e in &net.edges {
        let (Some(_), Some(_)) = (x[e.a], x[e.b]) else { continue };
        graph.add_factor(fac![
            RangeResidual { range: e.range_m },
            (P(e.a as u32), P(e.b as u32)),
            e.range_std_m as std,
            huber()
        ]);
        touched[e.a] = true;
        touched[e.b] = true;
        let (ra, rb) = (root(&mut uf, e.a), root(&mut uf, e.b));
        uf[ra] = rb;
        for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
            let (Some(b), Some(_)) = (b, yaw[i]) else { continue };
            let v = net.leveling(i) * b.u_body;
            let sd = (e.range_m * b.std_rad).max(1e-3) / cfg.angle_weight.sqrt();
            graph.add_factor(fac![
                BearingResidual { range: e.range_m, leveled: [v.x, v.y, v.z] },
                (P(i as u32), P(j as u32), Y(i as u32)),
                sd as std,
                huber()
            ]);
            has_yaw_factor[i] = true;
        }
    }
    let mut values = Values::new();
    let mut yaws = 0;
    for i in 0..n {
        if let (Some(p), true) = (x[i], touched[i]) {
            values.insert(P(i as u32), VectorVar3::new(p.x, p.y, p.z));
        }
        if let (Some(y), true) = (yaw[i], has_yaw_factor[i]) {
            values.insert(Y(i as u32), SO2::from_theta(y));
            yaws += 1;
        }
    }
    if weak {
        for i in 0..n {
            if let (Some(p), true) = (x[i], touched[i]) {
                graph.add_factor(fac![PriorResidual::new(VectorVar3::new(p.x, p.y, p.z)), P(i as u32), 100.0 as std]);
            }
            if let (Some(y), true) = (yaw[i], has_yaw_factor[i]) {
                graph.add_factor(fac![PriorResidual::new(SO2::from_theta(y)), Y(i as u32), 10.0 as std]);
            }
        }
    }
    // gauge: hard anchors (1 mm priors); components with fewer than two, their first node
    let mut anchors_in = std::collections::HashMap::<usize, usize>::new();
    let mut anchors: Vec<_> = net.anchors.iter().filter(|(&i, a)| touched[i] && a.std_m == 0.0).collect();
    anchors.sort_by_key(|(&i, _)| i);
    for (&i, a) in &anchors {
        *anchors_in.entry(root(&mut uf, i)).or_default() += 1;
        let p = a.position;
        graph.add_factor(fac![PriorResidual::new(VectorVar3::new(p.x, p.y, p.z)), P(i as u32), 1e-3 as std]);
    }
    let mut held = std::collections::HashSet::new();
    for i in 0..n {
        if !touched[i] {
            continue;
        }
        let r = root(&mut uf, i);
        if anchors_in.get(&r).copied().unwrap_or(0) >= 2 || !held.insert(r) {
            continue;
        }
        let p = x[i].unwrap_or_default();
        graph.add_factor(fac![PriorResidual::new(VectorVar3::new(p.x, p.y, p.z)), P(i as u32), 1e-3 as std]);
        if let (Some(y), true) = (yaw[i], has_yaw_factor[i]) {
            graph.add_factor(fac![PriorResidual::new(SO2::from_theta(y)), Y(i as u32), 1e-4 as std]);
        }
    }
    (graph, values, yaws)
}

/// `sol` with the positions and yaws of `values`.
fn apply(net: &Network, sol: &Solution, values: &Values) -> Solution {
    let mut out = sol.clone();
    for p in &mut out.poses {
        if let Some(v) = values.get::<_, VectorVar3>(P(p.node as u32)) {
            p.position = Vec3::new(v.0[0], v.0[1], v.0[2]);
        }
        if let Some(y) = values.get::<_, SO2>(Y(p.node as u32)) {
            p.rotation = Some(rot_z(y.to_theta()) * net.leveling(p.node));
        }
    }
    out
}

fn score(net: &Network, sol: &Solution, truth: &[swarmloc::model::format::TruthRecord]) -> (f64, f64) {
    let (s, _) = swarmloc::analysis::eval::evaluate(truth, &pose_records(net, sol, 0.0));
    (s.median_3d_m, s.p90_3d_m)
}

fn run(sc: &Scenario) -> Result<Vec<Row>> {
    let world = swarmloc::sim::simulate(&sc.sim).context("simulating")?;
    let truth = world.truth_poses();
    let mut cfg = SolverConfig::default();
    cfg.large.min_nodes = 0; // the building too takes the large path
    let net = Network::from_records(&world.records, &cfg.measurement);
    let mut start_cfg = cfg.clone();
    start_cfg.large.iterations = 0;
    let start = swarmloc::solve::levelled::solve(&net, &start_cfg, &mut swarmloc::solve::Quiet);
    let (graph, values, yaws) = build(&net, &cfg, &start, false);
    let (unknowns, factors) = (3 * (values.len() - yaws) + yaws, graph.len());
    let yardstick = build(&net, &cfg, &start, false).0;
    let mut rows = Vec::new();

    let (m0, p0) = score(&net, &start, &truth);
    rows.push(Row {
        scenario: sc.name.into(),
        solver: "start".into(),
        nodes: start.poses.len(),
        unknowns,
        factors,
        refine_s: 0.0,
        iterations: 0,
        factrs_error: yardstick.error(&values),
        median_error_m: m0,
        p90_error_m: p0,
    });

    let mut timer = swarmloc::cli::StageTimer::new();
    let ours = swarmloc::solve::levelled::solve(&net, &cfg, &mut timer);
    let (mo, po) = score(&net, &ours, &truth);
    let values_of = |sol: &Solution| {
        let (_, mut v, _) = build(&net, &cfg, &start, false);
        for p in &sol.poses {
            if v.get::<_, VectorVar3>(P(p.node as u32)).is_some() {
                v.insert(P(p.node as u32), VectorVar3::new(p.position.x, p.position.y, p.position.z));
            }
            if let Some(r) = p.rotation {
                if v.get::<_, SO2>(Y(p.node as u32)).is_some() {
                    v.insert(Y(p.node as u32), SO2::from_theta(yaw_of(&r, &net.leveling(p.node))));
                }
            }
        }
        v
    };
    let ours_values = values_of(&ours);
    rows.push(Row {
        scenario: sc.name.into(),
        solver: "swarmloc".into(),
        nodes: ours.poses.len(),
        unknowns,
        factors,
        refine_s: timer.ms(Stage::Refine) / 1e3,
        iterations: ours.report.components.iter().map(|c| c.lm_iterations).max().unwrap_or(0),
        factrs_error: yardstick.error(&ours_values),
        median_error_m: mo,
        p90_error_m: po,
    });

    for weak in [false, true] {
        let (graph, values, _) = build(&net, &cfg, &start, weak);
        let mut params = LevenParams::default();
        params.base.max_iterations = cfg.large.iterations;
        params.base.error_tol_relative = cfg.large.relative_tolerance;
        let count = std::rc::Rc::new(std::cell::Cell::new(0));
        let t = Instant::now();
        let mut opt = LevenMarquardt::new(params, graph);
        opt.observers_mut().add(Count(count.clone()));
        // factrs panics when a factorisation fails; that is a result here, not a crash
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| opt.optimize(values)));
        std::panic::set_hook(hook);
        let refine_s = t.elapsed().as_secs_f64();
        let label = if weak { "factrs +weak" } else { "factrs" };
        let (solver, fin, med, p90) = match result {
            Ok(Ok(v)) => {
                let s = apply(&net, &start, &v);
                let (m, p) = score(&net, &s, &truth);
                (label.to_string(), yardstick.error(&v), m, p)
            }
            Ok(Err(factrs::optimizers::OptError::MaxIterations(v))) => {
                let s = apply(&net, &start, &v);
                let (m, p) = score(&net, &s, &truth);
                (format!("{label} (at max)"), yardstick.error(&v), m, p)
            }
            Ok(Err(e)) => {
                let what = match e {
                    factrs::optimizers::OptError::InvalidSystem => "invalid system",
                    factrs::optimizers::OptError::FailedToStep => "failed to step",
                    factrs::optimizers::OptError::MaxIterations(_) => "max iterations",
                };
                (format!("{label} ({what})"), f64::NAN, f64::NAN, f64::NAN)
            }
            Err(payload) => {
                let msg = payload
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                eprintln!("{}: {label} panicked after {} iterations: {msg}", sc.name, count.get());
                (format!("{label} (panicked)"), f64::NAN, f64::NAN, f64::NAN)
            }
        };
        rows.push(Row {
            scenario: sc.name.into(),
            solver,
            nodes: start.poses.len(),
            unknowns,
            factors,
            refine_s,
            iterations: count.get(),
            factrs_error: fin,
            median_error_m: med,
            p90_error_m: p90,
        });
    }
    match run_apex(&net, &cfg, &start) {
        Ok((sol, iterations, secs, status)) => {
            let (m, p) = score(&net, &sol, &truth);
            eprintln!("{}: apex-solver status {status}", sc.name);
            rows.push(Row {
                scenario: sc.name.into(),
                solver: "apex-solver 1.5 LM".into(),
                nodes: start.poses.len(),
                unknowns,
                factors,
                refine_s: secs,
                iterations,
                factrs_error: yardstick.error(&values_of(&sol)),
                median_error_m: m,
                p90_error_m: p,
            });
        }
        Err(e) => eprintln!("{}: apex-solver failed: {e:#}", sc.name),
    }
    Ok(rows)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let json = args.iter().any(|a| a == "--json");
    let names: Vec<String> = args
        .iter()
        .position(|a| a == "--scenarios")
        .and_then(|k| args.get(k + 1))
        .map_or("building,campus,city10k", String::as_str)
        .split(',')
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for sc in scenarios(&names)? {
        eprintln!("{} ...", sc.name);
        rows.extend(run(&sc)?);
    }
    if json {
        println!("{}", serde_json::json!({ "rows": rows }));
        return Ok(());
    }
    println!(
        "{:<10} {:<22} {:>7} {:>9} {:>9} {:>9} {:>6} {:>13} {:>9} {:>7}",
        "scenario", "solver", "nodes", "unknowns", "factors", "refine s", "iter", "factrs error", "median m", "p90 m"
    );
    for r in &rows {
        println!(
            "{:<10} {:<22} {:>7} {:>9} {:>9} {:>9.3} {:>6} {:>13.1} {:>9.3} {:>7.3}",
            r.scenario,
            r.solver,
            r.nodes,
            r.unknowns,
            r.factors,
            r.refine_s,
            r.iterations,
            r.factrs_error,
            r.median_error_m,
            r.p90_error_m
        );
    }
    Ok(())
}
