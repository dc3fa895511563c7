//! Model-free tag tracking by sliding-window graph optimisation (after Fang et al., "Model-free
//! Approach for Sensor Network Localization with Noisy Distance Measurement").
//!
//! A tag ranges one anchor at a time (round-robin); every range creates a pose node `xₖ`.
//! Factors in the window:
//! * range: `(‖xₖ − aⱼ‖ − d̂)/σ`, Pseudo-Huber loss, σ from the range variance;
//! * smoothness (the translation part of an SE(3) between-edge with zero motion): `(xₖ₊₁ −
//!   xₖ)/(v_max Δt)` — the speed bound — and a constant-velocity term on `xₖ₊₁ − 2xₖ + xₖ₋₁`
//!   with the variance of white acceleration noise, `⅔ q Δt³`, `q = a_max² · 1 s`;
//! * a prior on the oldest pose when it leaves the window (its last estimate, its marginal σ).
//!
//! The rotation part of the SE(3) edges is the IMU's relative rotation. No other factor sees
//! the tag's rotation (ranges are to its antenna origin), so its MAP estimate is the integrated
//! IMU chain, kept alongside each pose; only positions enter the least squares. Each update
//! runs a fixed number of damped Gauss–Newton iterations on a window of fixed size: bounded
//! work per update.
//!
//! Reported: `graph`, the trajectory — each pose's estimate when it leaves the window (a
//! fixed-lag smoother, lag = window); `graph-online`, the latest pose after each update (causal,
//! like the EKF).
//!
//! Baselines in the same run: an EKF (constant-velocity, range updates) and multilateration on
//! the last range to each anchor. Range calibration `d = a·r + b` is a least-squares line fit.

use crate::model::geometry::{Mat3, Vec3};
use crate::model::robust::RobustKernel;
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use std::collections::VecDeque;

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    pub window: usize,
    pub iterations: usize,
    pub range_std_m: f64,
    pub pseudo_huber_delta: f64,
    pub max_speed_mps: f64,
    pub max_accel_mps2: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            window: 40,
            iterations: 4,
            range_std_m: 0.05,
            pseudo_huber_delta: 2.0,
            max_speed_mps: 3.0,
            max_accel_mps2: 0.5,
        }
    }
}

/// A range to one anchor at time `t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeObs {
    pub t: f64,
    pub anchor: usize,
    pub range_m: f64,
}

/// Online tracker: feed IMU rotations and ranges one at a time.
pub struct GraphTracker {
    anchors: Vec<Vec3>,
    cfg: TrackerConfig,
    poses: VecDeque<(f64, Vec3, RangeObs)>,
    /// Prior on the oldest pose in the window and on its velocity: (position, velocity).
    prior: Option<(Vec3, Vec3)>,
    /// Bootstrap: latest range per anchor until every anchor was heard once.
    boot: Multilateration,
    booted: bool,
    rotation: Mat3,
    /// Poses that left the window with their final (smoothed) estimate.
    finalized: Vec<(f64, Vec3)>,
}

impl GraphTracker {
    pub fn new(anchors: Vec<Vec3>, cfg: TrackerConfig) -> Self {
        let boot = Multilateration::new(anchors.clone());
        Self {
            anchors,
            cfg,
            poses: VecDeque::new(),
            prior: None,
            boot,
            booted: false,
            rotation: Mat3::identity(),
            finalized: Vec::new(),
        }
    }

    /// Integrates one IMU relative rotation (body k → body k+1).
    pub fn push_imu(&mut self, delta: &Mat3) {
        self.rotation *= delta;
    }

    /// Current orientation (integrated IMU).
    pub fn rotation(&self) -> Mat3 {
        self.rotation
    }

    /// Adds a range, optimises the window and returns the latest position.
    pub fn push_range(&mut self, obs: RangeObs) -> Vec3 {
        if !self.booted {
            // until every anchor has been heard, poses start at the multilateration fix
            if let Some(p) = self.boot.push_range(obs) {
                self.booted = true;
                for pose in self.poses.iter_mut() {
                    pose.1 = p;
                }
            }
        }
        let guess = match self.poses.len() {
            0 => self.anchors.iter().sum::<Vec3>() / self.anchors.len().max(1) as f64,
            1 => self.poses[0].1,
            k => {
                // constant-velocity prediction
                let (t1, p1, _) = self.poses[k - 1];
                let (t0, p0, _) = self.poses[k - 2];
                let dt = (t1 - t0).max(1e-6);
                p1 + (p1 - p0) * ((obs.t - t1) / dt)
            }
        };
        self.poses.push_back((obs.t, guess, obs));
        if self.poses.len() > self.cfg.window {
            if let Some((t, p, _)) = self.poses.pop_front() {
                self.finalized.push((t, p));
            }
            // the departing end's estimate becomes a prior on the new oldest pose and its
            // velocity (a simple stand-in for marginalisation)
            let (t0, p0, _) = self.poses[0];
            let (t1, p1, _) = self.poses[1];
            self.prior = Some((p0, (p1 - p0) / (t1 - t0).max(1e-4)));
        }
        let iters = if self.poses.len() < 8 { self.cfg.iterations * 5 } else { self.cfg.iterations };
        self.optimise(iters);
        self.poses.back().map_or(guess, |p| p.1)
    }

    /// Poses that left the window since the last call: `(t, final estimate)` — the fixed-lag
    /// smoothed trajectory (lag = the window).
    pub fn take_finalized(&mut self) -> Vec<(f64, Vec3)> {
        std::mem::take(&mut self.finalized)
    }

    /// Current estimates of the poses still in the window.
    pub fn window_estimates(&self) -> Vec<(f64, Vec3)> {
        self.poses.iter().map(|(t, p, _)| (*t, *p)).collect()
    }

    /// Window cost with the current robust weights (for LM step acceptance).
    fn cost(&self, robust: bool) -> f64 {
        let m = self.poses.len();
        let sig_r = self.cfg.range_std_m;
        let mut c = 0.0;
        for (_, p, o) in &self.poses {
            let res = ((p - self.anchors[o.anchor]).norm() - o.range_m) / sig_r;
            c += if robust {
                RobustKernel::PseudoHuber.cost(res.abs(), self.cfg.pseudo_huber_delta)
            } else {
                0.5 * res * res
            };
        }
        for k in 0..m.saturating_sub(1) {
            let (w, d) = self.speed_factor(k);
            c += 0.5 * w * d.norm_squared();
        }
        for k in 1..m.saturating_sub(1) {
            let (w, e) = self.accel_factor(k);
            c += 0.5 * w * e.norm_squared();
        }
        if let Some(((w, e), (wv, ev))) = self.prior_factors() {
            c += 0.5 * w * e.norm_squared() + 0.5 * wv * ev.norm_squared();
        }
        c
    }

    /// Speed bound between poses k and k+1: weight and residual `xₖ₊₁ − xₖ`.
    fn speed_factor(&self, k: usize) -> (f64, Vec3) {
        let dt = (self.poses[k + 1].0 - self.poses[k].0).max(1e-4);
        (1.0 / (self.cfg.max_speed_mps * dt).powi(2), self.poses[k + 1].1 - self.poses[k].1)
    }

    /// Constant velocity around pose k: weight and residual `xₖ₊₁ − 2xₖ + xₖ₋₁`, with white
    /// acceleration noise of PSD q = a²·τ (τ = 1 s): Var(Δ²x) ≈ ⅔ q Δt³.
    fn accel_factor(&self, k: usize) -> (f64, Vec3) {
        let dt = 0.5 * (self.poses[k + 1].0 - self.poses[k - 1].0).max(1e-4);
        let w = 1.0 / (self.cfg.max_accel_mps2.powi(2) * (2.0 / 3.0) * dt.powi(3));
        (w, self.poses[k + 1].1 - 2.0 * self.poses[k].1 + self.poses[k - 1].1)
    }

    /// The departed end's prior: on the oldest pose (σ = range σ / √window) and on its
    /// velocity, as the residual `(x₁ − x₀) − v Δt` (σ = max accel × window span × Δt).
    fn prior_factors(&self) -> Option<((f64, Vec3), (f64, Vec3))> {
        let m = self.poses.len();
        let (mean, vel) = self.prior.filter(|_| m >= 2)?;
        let w = self.cfg.window as f64 / (self.cfg.range_std_m * self.cfg.range_std_m);
        let dt = (self.poses[1].0 - self.poses[0].0).max(1e-4);
        let span = (self.poses[m - 1].0 - self.poses[0].0).max(dt);
        let wv = 1.0 / (self.cfg.max_accel_mps2 * span * dt).powi(2);
        Some(((w, self.poses[0].1 - mean), (wv, (self.poses[1].1 - self.poses[0].1) - vel * dt)))
    }

    /// Levenberg–Marquardt on the window's positions: a step is kept only if it lowers the
    /// cost; λ adapts (÷3 on success, ×10 on failure).
    fn optimise(&mut self, iterations: usize) {
        let m = self.poses.len();
        let nv = 3 * m;
        let sig_r = self.cfg.range_std_m;
        let delta = self.cfg.pseudo_huber_delta;
        let mut lambda = 1e-3;
        for it in 0..iterations {
            let mut h = DMatrix::<f64>::zeros(nv, nv);
            let mut g = DVector::<f64>::zeros(nv);
            let add3 = |h: &mut DMatrix<f64>, i: usize, j: usize, m3: &Mat3| {
                for r in 0..3 {
                    for c in 0..3 {
                        h[(3 * i + r, 3 * j + c)] += m3[(r, c)];
                    }
                }
            };
            for (k, (_, p, o)) in self.poses.iter().enumerate() {
                let a = self.anchors[o.anchor];
                let v = p - a;
                let d = v.norm().max(1e-9);
                let u = v / d;
                let res = (d - o.range_m) / sig_r;
                // plain least squares on the first iteration: a lagging window must not mistake
                // its own lag for outliers and ignore the ranges that would correct it
                let robust = if it == 0 { 1.0 } else { RobustKernel::PseudoHuber.weight(res.abs(), delta) };
                let w = robust / (sig_r * sig_r);
                add3(&mut h, k, k, &(w * u * u.transpose()));
                for r in 0..3 {
                    g[3 * k + r] += w * u[r] * (d - o.range_m);
                }
            }
            // first-order (speed) and second-order (constant velocity) smoothness
            for k in 0..m.saturating_sub(1) {
                let (w, d) = self.speed_factor(k);
                let i3 = Mat3::identity() * w;
                add3(&mut h, k, k, &i3);
                add3(&mut h, k + 1, k + 1, &i3);
                add3(&mut h, k, k + 1, &-i3);
                add3(&mut h, k + 1, k, &-i3);
                for r in 0..3 {
                    g[3 * k + r] -= w * d[r];
                    g[3 * (k + 1) + r] += w * d[r];
                }
            }
            for k in 1..m.saturating_sub(1) {
                let (w, e) = self.accel_factor(k);
                let coef = [(k - 1, 1.0), (k, -2.0), (k + 1, 1.0)];
                for &(i, ci) in &coef {
                    for &(j, cj) in &coef {
                        add3(&mut h, i, j, &(Mat3::identity() * (w * ci * cj)));
                    }
                    for r in 0..3 {
                        g[3 * i + r] += w * ci * e[r];
                    }
                }
            }
            if let Some(((w, e), (wv, ev))) = self.prior_factors() {
                add3(&mut h, 0, 0, &(Mat3::identity() * w));
                for r in 0..3 {
                    g[r] += w * e[r];
                }
                for &(i, ci) in &[(0usize, -1.0), (1usize, 1.0)] {
                    for &(j, cj) in &[(0usize, -1.0), (1usize, 1.0)] {
                        add3(&mut h, i, j, &(Mat3::identity() * (wv * ci * cj)));
                    }
                    for r in 0..3 {
                        g[3 * i + r] += wv * ci * ev[r];
                    }
                }
            }
            let robust = it > 0;
            let before = self.cost(robust);
            let mut accepted = false;
            for _ in 0..4 {
                let mut hd = h.clone();
                for v in 0..nv {
                    hd[(v, v)] += 1e-9 + lambda * h[(v, v)];
                }
                let Some(ch) = hd.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let step = ch.solve(&(-&g));
                let old: Vec<Vec3> = self.poses.iter().map(|p| p.1).collect();
                for (k, pose) in self.poses.iter_mut().enumerate() {
                    pose.1 += Vec3::new(step[3 * k], step[3 * k + 1], step[3 * k + 2]);
                }
                if self.cost(robust) <= before {
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = step.norm() > 1e-7;
                    break;
                }
                for (pose, o) in self.poses.iter_mut().zip(old) {
                    pose.1 = o;
                }
                lambda *= 10.0;
            }
            if !accepted {
                break;
            }
        }
    }
}

/// Constant-velocity EKF with range updates.
pub struct Ekf {
    anchors: Vec<Vec3>,
    x: Vector6<f64>,
    p: Matrix6<f64>,
    t: Option<f64>,
    accel_psd: f64,
    range_std_m: f64,
}

impl Ekf {
    pub fn new(anchors: Vec<Vec3>, accel_psd: f64, range_std_m: f64) -> Self {
        let c = anchors.iter().sum::<Vec3>() / anchors.len().max(1) as f64;
        let mut x = Vector6::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&c);
        Self { anchors, x, p: Matrix6::identity() * 4.0, t: None, accel_psd, range_std_m }
    }
    pub fn push_range(&mut self, o: RangeObs) -> Vec3 {
        if let Some(t0) = self.t {
            let dt = (o.t - t0).max(0.0);
            let mut f = Matrix6::identity();
            for i in 0..3 {
                f[(i, i + 3)] = dt;
            }
            let q = self.accel_psd;
            let mut qm = Matrix6::zeros();
            for i in 0..3 {
                qm[(i, i)] = q * dt.powi(3) / 3.0;
                qm[(i, i + 3)] = q * dt.powi(2) / 2.0;
                qm[(i + 3, i)] = q * dt.powi(2) / 2.0;
                qm[(i + 3, i + 3)] = q * dt;
            }
            self.x = f * self.x;
            self.p = f * self.p * f.transpose() + qm;
        }
        self.t = Some(o.t);
        let pos: Vec3 = self.x.fixed_rows::<3>(0).into();
        let v = pos - self.anchors[o.anchor];
        let d = v.norm().max(1e-9);
        let mut hrow = nalgebra::RowVector6::<f64>::zeros();
        for i in 0..3 {
            hrow[i] = v[i] / d;
        }
        let s = (hrow * self.p * hrow.transpose())[(0, 0)] + self.range_std_m.powi(2);
        let k = self.p * hrow.transpose() / s;
        self.x += k * (o.range_m - d);
        self.p = (Matrix6::identity() - k * hrow) * self.p;
        self.x.fixed_rows::<3>(0).into()
    }
}

/// Multilateration (Gauss–Newton) from the latest range to each anchor; `None` until every
/// anchor has been heard.
pub struct Multilateration {
    anchors: Vec<Vec3>,
    last: Vec<Option<f64>>,
    x: Vec3,
}

impl Multilateration {
    pub fn new(anchors: Vec<Vec3>) -> Self {
        let c = anchors.iter().sum::<Vec3>() / anchors.len().max(1) as f64;
        let n = anchors.len();
        Self { anchors, last: vec![None; n], x: c }
    }
    pub fn push_range(&mut self, o: RangeObs) -> Option<Vec3> {
        self.last[o.anchor] = Some(o.range_m);
        if self.last.iter().any(Option::is_none) {
            return None;
        }
        for _ in 0..10 {
            let mut h = Mat3::identity() * 1e-9;
            let mut g = Vec3::zeros();
            for (a, r) in self.anchors.iter().zip(&self.last) {
                let v = self.x - a;
                let d = v.norm().max(1e-9);
                let u = v / d;
                h += u * u.transpose();
                g += u * (d - r.unwrap_or(d));
            }
            let step = h.try_inverse()? * g;
            self.x -= step;
            if step.norm() < 1e-9 {
                break;
            }
        }
        Some(self.x)
    }
}

/// Least-squares fit of `d = a·r + b` from (raw range, true distance) pairs.
pub fn fit_calibration(pairs: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = pairs.len() as f64;
    if pairs.len() < 2 {
        return None;
    }
    let (sr, sd) = pairs.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mr, md) = (sr / n, sd / n);
    let srr: f64 = pairs.iter().map(|p| (p.0 - mr).powi(2)).sum();
    if srr <= 0.0 {
        return None;
    }
    let srd: f64 = pairs.iter().map(|p| (p.0 - mr) * (p.1 - md)).sum();
    let a = srd / srr;
    Some((a, md - a * mr))
}

/// The simulated UAV scenario of Fang et al.: a 6 × 6 × 3 m room, 4 non-coplanar anchors.
#[derive(Clone, Debug)]
pub struct TrackScenario {
    pub anchors: Vec<Vec3>,
    pub ranges: Vec<RangeObs>,
    /// Truth at each range's time.
    pub truth: Vec<Vec3>,
    /// IMU relative rotations between consecutive range times.
    pub imu: Vec<Mat3>,
    /// Calibration samples (raw range, true distance) from a survey before the flight.
    pub calibration: Vec<(f64, f64)>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackPreset {
    UavCircle,
    UavRectangle,
}

impl TrackPreset {
    pub const ALL: [(&'static str, TrackPreset); 2] =
        [("uav-circle", TrackPreset::UavCircle), ("uav-rectangle", TrackPreset::UavRectangle)];
}

impl std::str::FromStr for TrackPreset {
    type Err = String;

    /// `uav-circle` or `uav-rectangle`.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .find(|(n, _)| *n == s)
            .map(|(_, p)| *p)
            .ok_or_else(|| format!("unknown track preset '{s}' (known: {})", Self::ALL.map(|(n, _)| n).join(", ")))
    }
}

/// Simulates `duration_s` of flight: ranges round-robin at `rate_hz` with Gaussian noise
/// `range_std_m` after an affine radio error `r = (d − b)/a`.
pub fn simulate_track(
    preset: TrackPreset,
    seed: u64,
    duration_s: f64,
    rate_hz: f64,
    range_std_m: f64,
) -> TrackScenario {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, range_std_m).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero-σ normal"));
    let anchors =
        vec![Vec3::new(0.2, 0.2, 0.3), Vec3::new(5.8, 0.2, 2.7), Vec3::new(5.8, 5.8, 0.4), Vec3::new(0.2, 5.8, 2.6)];
    let (cal_a, cal_b) = (1.015, -0.04);
    let raw = |d: f64, n: f64| (d - cal_b) / cal_a + n;
    let pos = |t: f64| -> Vec3 {
        match preset {
            TrackPreset::UavCircle => {
                let w = 2.0 * std::f64::consts::PI / 12.0; // one lap in 12 s, 1.0 m/s
                Vec3::new(3.0 + 2.0 * (w * t).cos(), 3.0 + 2.0 * (w * t).sin(), 1.5 + 0.3 * (0.5 * w * t).sin())
            }
            TrackPreset::UavRectangle => {
                // 4 m × 3 m rectangle at 1.5 m, 0.8 m/s
                let per = 14.0;
                let mut s = (t * 0.8).rem_euclid(per);
                let corners: [(f64, f64); 5] = [(1.0, 1.5), (5.0, 1.5), (5.0, 4.5), (1.0, 4.5), (1.0, 1.5)];
                let mut k = 0;
                loop {
                    let (a, b) = (corners[k], corners[k + 1]);
                    let len = f64::hypot(b.0 - a.0, b.1 - a.1);
                    if s <= len || k == 3 {
                        let f = (s / len).min(1.0);
                        return Vec3::new(a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f, 1.5);
                    }
                    s -= len;
                    k += 1;
                }
            }
        }
    };
    let n = (duration_s * rate_hz) as usize;
    let mut ranges = Vec::with_capacity(n);
    let mut truth = Vec::with_capacity(n);
    let mut imu = Vec::with_capacity(n);
    let mut prev_yaw = 0.0;
    for k in 0..n {
        let t = k as f64 / rate_hz;
        let p = pos(t);
        let anchor = k % anchors.len();
        ranges.push(RangeObs { t, anchor, range_m: raw((p - anchors[anchor]).norm(), noise.sample(&mut rng)) });
        truth.push(p);
        let v = pos(t + 1e-3) - p;
        let yaw = v.y.atan2(v.x);
        imu.push(crate::model::geometry::rot_z(yaw - prev_yaw));
        prev_yaw = yaw;
    }
    // calibration survey: 40 static points, 20 samples each, to a random anchor
    let mut calibration = Vec::new();
    for k in 0..40 {
        let p = Vec3::new(0.5 + (k % 8) as f64 * 0.7, 0.5 + (k / 8) as f64 * 1.2, 0.5 + (k % 3) as f64);
        let a = anchors[k % 4];
        for _ in 0..20 {
            let d = (p - a).norm();
            calibration.push((raw(d, noise.sample(&mut rng)), d));
        }
    }
    TrackScenario { anchors, ranges, truth, imu, calibration }
}

/// Per-method error summary.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackMethod {
    pub name: String,
    pub mean_abs_x_m: f64,
    pub mean_abs_y_m: f64,
    pub mean_abs_z_m: f64,
    pub p75_3d_m: f64,
    pub estimates: usize,
}

fn summarize(name: &str, pairs: &[(Vec3, Vec3)]) -> TrackMethod {
    let n = pairs.len().max(1) as f64;
    let mean = |c: usize| pairs.iter().map(|(e, t)| (e[c] - t[c]).abs()).sum::<f64>() / n;
    let mut e3: Vec<f64> = pairs.iter().map(|(e, t)| (e - t).norm()).collect();
    e3.sort_by(f64::total_cmp);
    TrackMethod {
        name: name.into(),
        mean_abs_x_m: mean(0),
        mean_abs_y_m: mean(1),
        mean_abs_z_m: mean(2),
        p75_3d_m: crate::analysis::eval::percentile(&e3, 0.75),
        estimates: pairs.len(),
    }
}

/// Runs the three methods online over a scenario (calibrated ranges), skipping the first
/// `warmup_s` seconds in the statistics.
pub fn run_track(sc: &TrackScenario, cfg: &TrackerConfig, warmup_s: f64) -> (Vec<TrackMethod>, (f64, f64)) {
    let (a, b) = fit_calibration(&sc.calibration).unwrap_or((1.0, 0.0));
    let mut graph = GraphTracker::new(sc.anchors.clone(), cfg.clone());
    let mut ekf = Ekf::new(sc.anchors.clone(), 4.0, cfg.range_std_m);
    let mut ml = Multilateration::new(sc.anchors.clone());
    let (mut g, mut go, mut e, mut m) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let index: std::collections::HashMap<u64, usize> =
        sc.ranges.iter().enumerate().map(|(k, o)| (o.t.to_bits(), k)).collect();
    let mut smoothed = Vec::new();
    for (k, o) in sc.ranges.iter().enumerate() {
        let o = RangeObs { range_m: a * o.range_m + b, ..*o };
        graph.push_imu(&sc.imu[k]);
        let pg = graph.push_range(o);
        smoothed.extend(graph.take_finalized());
        let pe = ekf.push_range(o);
        let pm = ml.push_range(o);
        if o.t >= warmup_s {
            go.push((pg, sc.truth[k]));
            e.push((pe, sc.truth[k]));
            if let Some(pm) = pm {
                m.push((pm, sc.truth[k]));
            }
        }
    }
    smoothed.extend(graph.window_estimates());
    for (t, p) in smoothed {
        if let Some(&k) = index.get(&t.to_bits()) {
            if t >= warmup_s {
                g.push((p, sc.truth[k]));
            }
        }
    }
    (
        vec![
            summarize("graph", &g),
            summarize("ekf", &e),
            summarize("multilateration", &m),
            summarize("graph-online", &go),
        ],
        (a, b),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_recovers_the_line() {
        let pairs: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, 1.02 * i as f64 - 0.05)).collect();
        let (a, b) = fit_calibration(&pairs).unwrap();
        assert!((a - 1.02).abs() < 1e-12 && (b + 0.05).abs() < 1e-12);
    }

    #[test]
    fn graph_tracker_beats_the_ekf_on_the_circle() {
        let sc = simulate_track(TrackPreset::UavCircle, 7, 24.0, 33.0, 0.05);
        let (m, _) = run_track(&sc, &TrackerConfig::default(), 2.0);
        let (g, e, online) = (&m[0], &m[1], &m[3]);
        assert_eq!((g.name.as_str(), e.name.as_str(), m[2].name.as_str()), ("graph", "ekf", "multilateration"));
        // the tracking targets: 3 / 3 / 8 cm
        assert!(g.mean_abs_x_m <= 0.03 && g.mean_abs_y_m <= 0.03 && g.mean_abs_z_m <= 0.08, "{g:?}");
        for (a, b) in [(g, e), (online, e)] {
            assert!(
                a.mean_abs_x_m < b.mean_abs_x_m && a.mean_abs_z_m < b.mean_abs_z_m && a.p75_3d_m < b.p75_3d_m,
                "{a:?} vs ekf {b:?}"
            );
        }
    }
}
