//! Measurement simulator: node layouts, obstructions, UWB range and AoA noise, packet loss.
//!
//! Presets (`configs/presets/*.toml`, embedded; every field can be overridden by a file or flag):
//! * `room` — 6 nodes in 6 m × 8 m, LOS.
//! * `building` — 32 nodes on 3 floors 4 m apart in 60 m × 30 m; interior walls and floors make
//!   links NLOS (positive range bias per obstruction, more spread, noisier angles); no anchors.
//! * `campus` — 1,000 nodes in 200 m × 200 m × 50 m, 5 anchors.
//! * `field50` — 50 nodes in 100 m × 100 m (edges-versus-accuracy study).
//! * `city` — N nodes (default 100,000) at 100,000 per 1,500 m × 1,500 m, 15 anchors.
//!
//! Radio model: each node ranges with its `max_neighbors` nearest peers within `radio_range_m`;
//! both ends of an exchange report independently (each record lost with `packet_loss`). A peer
//! inside the array's field of view gives azimuth/elevation with Gaussian noise; outside it the
//! radio reports a wrong angle pinned near the FOV edge (SPEC). Orientations: uniform yaw, small
//! roll/pitch; `attitude` records give roll/pitch with IMU noise.

mod config;
mod scenario;
pub mod scenes;
pub use config::{city, SimConfig, SimError, WrongAngles, PRESETS};
pub use scenario::ScenarioArgs;

use crate::model::format::{AnchorRecord, AttitudeRecord, RangeRecord, Record, TruthRecord};
use crate::model::geometry::{angles_from_direction, rotation_from_ypr, wrap_angle, Mat3, Vec3};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Exp, Normal};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// A simulated world and its measurements.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub ids: Vec<String>,
    pub positions: Vec<Vec3>,
    pub rotations: Vec<Mat3>,
    pub ypr: Vec<(f64, f64, f64)>,
    pub is_anchor: Vec<bool>,
    pub records: Vec<Record>,
    /// The same measurements as they truly are, for a Cramér–Rao bound of what they carry:
    /// every range and angle with the σ it was drawn with (not the σ the radio reported), and
    /// no angle where the peer was out of view (its reported angle carries no information).
    /// Filled by [`simulate_for_bound`] only.
    pub informative: Vec<Record>,
    pub los_links: usize,
    pub nlos_links: usize,
}

impl Scenario {
    pub fn truth(&self) -> Vec<Record> {
        truth_records(&self.ids, &self.positions, &self.ypr, &self.is_anchor)
    }
    /// The truth as typed records, for [`crate::analysis::eval::evaluate`].
    pub fn truth_poses(&self) -> Vec<TruthRecord> {
        self.truth().into_iter().filter_map(|r| if let Record::Truth(t) = r { Some(t) } else { None }).collect()
    }
}

/// Node layout only (positions), deterministic in `seed`.
pub fn layout(cfg: &SimConfig, rng: &mut impl rand::Rng) -> Vec<Vec3> {
    let [ax, ay, az] = cfg.area_m;
    let mut pos: Vec<Vec3> = (0..cfg.nodes)
        .map(|k| {
            let x = rng.random::<f64>() * ax;
            let y = rng.random::<f64>() * ay;
            let z = if cfg.floors > 0 {
                let f = k % cfg.floors;
                f as f64 * cfg.floor_height_m + cfg.node_height_m + (rng.random::<f64>() - 0.5) * 0.6
            } else {
                cfg.node_height_m.min(az) + rng.random::<f64>() * (az - cfg.node_height_m.min(az))
            };
            Vec3::new(x, y, z)
        })
        .collect();
    if cfg.anchors_on_hull && cfg.anchors > 0 {
        // anchors: corners of the area then its centre, at varied heights
        let corners = [
            (0.02, 0.02),
            (0.98, 0.98),
            (0.98, 0.02),
            (0.02, 0.98),
            (0.5, 0.5),
            (0.5, 0.02),
            (0.5, 0.98),
            (0.02, 0.5),
            (0.98, 0.5),
        ];
        for k in 0..cfg.anchors {
            let (fx, fy) = if k < corners.len() { corners[k] } else { (rng.random(), rng.random()) };
            pos[k].x = fx * ax;
            pos[k].y = fy * ay;
            if cfg.floors == 0 && az > 0.0 {
                pos[k].z = az * (0.2 + 0.6 * ((k * 7) % 5) as f64 / 4.0);
            }
        }
    }
    pos
}

fn obstructions(cfg: &SimConfig, a: &Vec3, b: &Vec3) -> usize {
    let crosses = |p: f64, q: f64, c: f64| (p - c) * (q - c) < 0.0;
    let mut k = 0;
    for &w in &cfg.walls_x_m {
        k += usize::from(crosses(a.x, b.x, w));
    }
    for &w in &cfg.walls_y_m {
        k += usize::from(crosses(a.y, b.y, w));
    }
    if cfg.floors > 0 && cfg.slabs_obstruct {
        let fa = (a.z / cfg.floor_height_m).floor();
        let fb = (b.z / cfg.floor_height_m).floor();
        k += 2 * (fa - fb).abs() as usize; // a slab counts as two walls
    }
    k
}

/// Simulates one snapshot of measurements ([`Scenario::informative`] left empty).
pub fn simulate(cfg: &SimConfig) -> Result<Scenario, SimError> {
    simulate_inner(cfg, false)
}

/// [`simulate`], with [`Scenario::informative`] filled for a Cramér–Rao bound: a second copy
/// of the log, so only on demand (at 100,000 nodes it is 130 MiB).
pub fn simulate_for_bound(cfg: &SimConfig) -> Result<Scenario, SimError> {
    simulate_inner(cfg, true)
}

fn simulate_inner(cfg: &SimConfig, keep_informative: bool) -> Result<Scenario, SimError> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let Nodes { ids, positions, rotations, ypr, is_anchor, attitude } = draw_nodes(cfg, &mut rng)?;
    let n = cfg.nodes;
    let pairs = neighbour_pairs(&positions, cfg.radio_range_m, cfg.max_neighbors);
    let unit = Normal::new(0.0, 1.0).map_err(|e| SimError::Invalid(e.to_string()))?;
    let bias = Exp::new(1.0 / cfg.nlos_bias_mean_m.max(1e-9)).map_err(|e| SimError::Invalid(e.to_string()))?;
    let mut records = Vec::with_capacity(pairs.len() * 2 + 2 * n);
    records.extend((0..n).filter_map(|i| anchor_record(cfg, &ids, &positions, &is_anchor, i)).map(Record::Anchor));
    records.extend(attitude.iter().flatten().cloned().map(Record::Attitude));
    let mut informative: Vec<Record> = if keep_informative { records.clone() } else { Vec::new() };
    let mut equivalent: std::collections::HashMap<usize, f64> = std::collections::HashMap::new();
    let (mut los_links, mut nlos_links) = (0, 0);
    let radio = Radio { cfg, ids: &ids, positions: &positions, rotations: &rotations, unit };
    for (k, &(a, b)) in pairs.iter().enumerate() {
        let (nlos, link_bias) = draw_link(cfg, &positions, a, b, &bias, &mut rng);
        if nlos {
            nlos_links += 1;
        } else {
            los_links += 1;
        }
        let d = (positions[b] - positions[a]).norm();
        // the bias sums one exponential per obstruction (one for a link NLOS at random)
        let terms = obstructions(cfg, &positions[a], &positions[b]).max(1);
        let range_std = if nlos {
            *equivalent
                .entry(terms)
                .or_insert_with(|| biased_range_std(cfg.nlos_range_std_m, cfg.nlos_bias_mean_m, terms))
        } else {
            cfg.los_range_std_m
        };
        for (i, j) in [(a, b), (b, a)] {
            if let Some(r) = radio.report(i, j, d, nlos, link_bias, k as f64 * 1e-3, &mut rng) {
                if keep_informative {
                    informative.push(Record::Range(radio.informative(i, j, d, (nlos, range_std), &r)));
                }
                records.push(Record::Range(r));
            }
        }
    }
    Ok(Scenario { ids, positions, rotations, ypr, is_anchor, records, informative, los_links, nlos_links })
}

/// Nodes of a simulated world: ids, poses, anchors and the IMU reports.
struct Nodes {
    ids: Vec<String>,
    positions: Vec<Vec3>,
    rotations: Vec<Mat3>,
    ypr: Vec<(f64, f64, f64)>,
    is_anchor: Vec<bool>,
    attitude: Vec<Option<AttitudeRecord>>,
}

fn draw_nodes(cfg: &SimConfig, rng: &mut impl rand::Rng) -> Result<Nodes, SimError> {
    cfg.validate()?;
    let n = cfg.nodes;
    let positions = layout(cfg, rng);
    let rp = Normal::new(0.0, cfg.roll_pitch_std_deg.to_radians()).map_err(|e| SimError::Invalid(e.to_string()))?;
    let ypr: Vec<(f64, f64, f64)> = (0..n)
        .map(|_| {
            let yaw = wrap_angle((rng.random::<f64>() * 2.0 - 1.0) * std::f64::consts::PI);
            (yaw, rp.sample(rng), rp.sample(rng))
        })
        .collect();
    let rotations: Vec<Mat3> = ypr.iter().map(|&(y, p, r)| rotation_from_ypr(y, p, r)).collect();
    let width = (n.max(2) - 1).to_string().len();
    let ids: Vec<String> = (0..n).map(|i| format!("n{i:0width$}")).collect();
    let is_anchor: Vec<bool> = (0..n).map(|i| i < cfg.anchors).collect();
    let unit = Normal::new(0.0, 1.0).map_err(|e| SimError::Invalid(e.to_string()))?;
    let imu_std = cfg.imu_std_deg.to_radians();
    let attitude = (0..n)
        .map(|i| {
            (rng.random::<f64>() < cfg.imu_fraction).then(|| {
                let (_, p, r) = ypr[i];
                AttitudeRecord {
                    t: 0.0,
                    node: ids[i].clone(),
                    roll_rad: wrap_angle(r + imu_std * unit.sample(rng)),
                    pitch_rad: (p + imu_std * unit.sample(rng)).clamp(-1.5, 1.5),
                    yaw_rad: None,
                }
            })
        })
        .collect();
    Ok(Nodes { ids, positions, rotations, ypr, is_anchor, attitude })
}

/// The σ of a Gaussian range with the Fisher information (about the distance) of an NLOS range
/// `d + b + n`: `n ~ N(0, spread²)`, `b` the sum of `terms` exponentials of mean `bias_mean`
/// (a Gamma). The information `∫ p′²/p` of that convolution is integrated numerically.
pub fn biased_range_std(spread: f64, bias_mean: f64, terms: usize) -> f64 {
    let (s, mu, k) = (spread.max(1e-4), bias_mean.max(1e-6), terms.max(1) as i32);
    // the bias density on a grid (Gamma(k, mu)), normalised on the grid
    let nb = 600;
    let bmax = mu * (12.0 + 4.0 * k as f64);
    let db = bmax / nb as f64;
    let mut g: Vec<f64> = (0..nb)
        .map(|q| {
            let b = (q as f64 + 0.5) * db;
            b.powi(k - 1) * (-b / mu).exp()
        })
        .collect();
    let total: f64 = g.iter().sum::<f64>() * db;
    g.iter_mut().for_each(|v| *v /= total);
    let (lo, hi) = (-7.0 * s, bmax + 7.0 * s);
    let nx = 1200;
    let dx = (hi - lo) / nx as f64;
    let norm = 1.0 / ((2.0 * std::f64::consts::PI).sqrt() * s);
    let density = |x: f64| -> (f64, f64) {
        let (mut p, mut dp) = (0.0, 0.0);
        for (q, w) in g.iter().enumerate() {
            let z = (x - (q as f64 + 0.5) * db) / s;
            let phi = norm * (-0.5 * z * z).exp();
            p += w * phi;
            dp += w * phi * (-z / s);
        }
        (p * db, dp * db)
    };
    let mut info = 0.0;
    for q in 0..nx {
        let (p, dp) = density(lo + (q as f64 + 0.5) * dx);
        if p > 1e-300 {
            info += dp * dp / p * dx;
        }
    }
    1.0 / info.max(1e-12).sqrt()
}

/// A link's propagation: NLOS (obstructed, or at random) and its range bias.
fn draw_link(
    cfg: &SimConfig,
    positions: &[Vec3],
    a: usize,
    b: usize,
    bias: &Exp<f64>,
    rng: &mut impl rand::Rng,
) -> (bool, f64) {
    let walls = obstructions(cfg, &positions[a], &positions[b]);
    let nlos = walls > 0 || rng.random::<f64>() < cfg.random_nlos_prob;
    let link_bias: f64 = if nlos { (0..walls.max(1)).map(|_| bias.sample(rng)).sum() } else { 0.0 };
    (nlos, link_bias)
}

/// Anchor `i`'s record: its surveyed position (off the truth by `anchor_std_m` per axis, drawn
/// from a stream of its own, so every process that builds the world agrees) and that σ.
fn anchor_record(
    cfg: &SimConfig,
    ids: &[String],
    positions: &[Vec3],
    is_anchor: &[bool],
    i: usize,
) -> Option<AnchorRecord> {
    let s = cfg.anchor_std_m;
    let offset = if s > 0.0 {
        let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0xA5A5_5A5A ^ (i as u64).wrapping_mul(0x9E37_79B9));
        let unit = Normal::new(0.0, s).ok()?;
        Vec3::new(unit.sample(&mut rng), unit.sample(&mut rng), unit.sample(&mut rng))
    } else {
        Vec3::zeros()
    };
    is_anchor[i].then(|| AnchorRecord {
        id: ids[i].clone(),
        x: positions[i].x + offset.x,
        y: positions[i].y + offset.y,
        z: positions[i].z + offset.z,
        std_m: (s > 0.0).then_some(s),
    })
}

fn truth_records(ids: &[String], positions: &[Vec3], ypr: &[(f64, f64, f64)], is_anchor: &[bool]) -> Vec<Record> {
    (0..ids.len())
        .map(|i| {
            let (yaw, pitch, roll) = ypr[i];
            Record::Truth(TruthRecord {
                id: ids[i].clone(),
                x: positions[i].x,
                y: positions[i].y,
                z: positions[i].z,
                roll_rad: roll,
                pitch_rad: pitch,
                yaw_rad: yaw,
                anchor: is_anchor[i],
            })
        })
        .collect()
}

/// A static world for live runs. Every process that builds it from the same config gets the
/// same nodes, orientations and links (with their NLOS bias); [`World::measure`] draws one
/// node's reports of one round from a stream seeded by (seed, round, node), so each agent
/// process produces its own nodes' measurements and any process can reproduce them.
pub struct World {
    pub cfg: SimConfig,
    pub ids: Vec<String>,
    pub positions: Vec<Vec3>,
    pub rotations: Vec<Mat3>,
    pub is_anchor: Vec<bool>,
    /// The IMU report of each node that has one.
    pub attitude: Vec<Option<AttitudeRecord>>,
    ypr: Vec<(f64, f64, f64)>,
    /// (peer, distance, nlos, bias) per node.
    links: Vec<Vec<(usize, f64, bool, f64)>>,
    unit: Normal<f64>,
}

impl World {
    pub fn new(cfg: &SimConfig) -> Result<Self, SimError> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
        let Nodes { ids, positions, rotations, ypr, is_anchor, attitude } = draw_nodes(cfg, &mut rng)?;
        let bias = Exp::new(1.0 / cfg.nlos_bias_mean_m.max(1e-9)).map_err(|e| SimError::Invalid(e.to_string()))?;
        let mut links = vec![Vec::new(); cfg.nodes];
        for (a, b) in neighbour_pairs(&positions, cfg.radio_range_m, cfg.max_neighbors) {
            let (nlos, link_bias) = draw_link(cfg, &positions, a, b, &bias, &mut rng);
            let d = (positions[b] - positions[a]).norm();
            links[a].push((b, d, nlos, link_bias));
            links[b].push((a, d, nlos, link_bias));
        }
        let unit = Normal::new(0.0, 1.0).map_err(|e| SimError::Invalid(e.to_string()))?;
        Ok(Self { cfg: cfg.clone(), ids, positions, rotations, is_anchor, attitude, ypr, links, unit })
    }

    pub fn node_count(&self) -> usize {
        self.ids.len()
    }

    /// Node `i`'s reports of round `round` (time `t`), ranging with `peers` (all reachable
    /// peers when `None`; unreachable ones are skipped).
    pub fn measure(&self, i: usize, round: u64, t: f64, peers: Option<&[usize]>) -> Vec<RangeRecord> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(
            self.cfg.seed ^ round.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (i as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
        );
        let radio = Radio {
            cfg: &self.cfg,
            ids: &self.ids,
            positions: &self.positions,
            rotations: &self.rotations,
            unit: self.unit,
        };
        self.links[i]
            .iter()
            .filter(|l| peers.is_none_or(|p| p.contains(&l.0)))
            .filter_map(|&(j, d, nlos, bias)| radio.report(i, j, d, nlos, bias, t, &mut rng))
            .collect()
    }

    pub fn anchor(&self, i: usize) -> Option<AnchorRecord> {
        anchor_record(&self.cfg, &self.ids, &self.positions, &self.is_anchor, i)
    }

    pub fn truth(&self) -> Vec<Record> {
        truth_records(&self.ids, &self.positions, &self.ypr, &self.is_anchor)
    }
}

/// How nodes move over the rounds of a multi-round simulation: random waypoints at
/// pedestrian speed with pauses; anchors and the rest of the nodes stay put.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// Fraction of the non-anchor nodes that walk (0: a static swarm).
    pub mobile_fraction: f64,
    pub speed_mps: f64,
    /// Each leg's speed is drawn uniformly within ± this of `speed_mps`.
    pub speed_spread_mps: f64,
    /// Pause at each waypoint, uniform in [0, this].
    pub pause_max_s: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self { mobile_fraction: 0.0, speed_mps: 1.4, speed_spread_mps: 0.4, pause_max_s: 5.0 }
    }
}

impl MotionConfig {
    /// Half of the nodes walking, the rest static.
    pub fn walking() -> Self {
        Self { mobile_fraction: 0.5, ..Self::default() }
    }
}

/// One leg of a random-waypoint walk: leave `from` at `t0`, reach `to` at `t1`, pause to `t2`.
#[derive(Clone, Copy, Debug)]
struct Leg {
    t0: f64,
    t1: f64,
    t2: f64,
    from: Vec3,
    to: Vec3,
}

/// A world whose nodes move: positions are a function of time, links (NLOS, bias) follow the
/// positions, and each round's reports come from a stream seeded by (seed, round, pair), so
/// any two runs over the same world — different edge selections included — see the same
/// motion and the same noise on every edge they both measure.
pub struct MobileWorld {
    pub cfg: SimConfig,
    pub motion: MotionConfig,
    pub ids: Vec<String>,
    pub rotations: Vec<Mat3>,
    pub is_anchor: Vec<bool>,
    pub attitude: Vec<Option<AttitudeRecord>>,
    pub mobile: Vec<bool>,
    ypr: Vec<(f64, f64, f64)>,
    start: Vec<Vec3>,
    legs: Vec<Vec<Leg>>,
    unit: Normal<f64>,
    bias: Exp<f64>,
}

impl MobileWorld {
    /// Walks are drawn up to `horizon_s`; after it nodes stay where they are.
    pub fn new(cfg: &SimConfig, motion: &MotionConfig, horizon_s: f64) -> Result<Self, SimError> {
        if !(0.0..=1.0).contains(&motion.mobile_fraction) || motion.speed_mps <= 0.0 || motion.pause_max_s < 0.0 {
            return Err(SimError::Invalid("motion: mobile_fraction in [0, 1], speed_mps > 0, pause_max_s >= 0".into()));
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
        let Nodes { ids, positions, rotations, ypr, is_anchor, attitude } = draw_nodes(cfg, &mut rng)?;
        let [ax, ay, az] = cfg.area_m;
        let mut walk = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ 0x3A1C_5EED_0000_0001);
        let mobile: Vec<bool> =
            (0..cfg.nodes).map(|i| !is_anchor[i] && walk.random::<f64>() < motion.mobile_fraction).collect();
        let legs = (0..cfg.nodes)
            .map(|i| {
                let mut out = Vec::new();
                if !mobile[i] {
                    return out;
                }
                let (mut t, mut at) = (0.0, positions[i]);
                while t < horizon_s {
                    let z = if cfg.floors > 0 {
                        at.z
                    } else {
                        cfg.node_height_m.min(az) + walk.random::<f64>() * (az - cfg.node_height_m.min(az))
                    };
                    let to = Vec3::new(walk.random::<f64>() * ax, walk.random::<f64>() * ay, z);
                    let v = (motion.speed_mps + (walk.random::<f64>() * 2.0 - 1.0) * motion.speed_spread_mps).max(0.2);
                    let t1 = t + (to - at).norm() / v;
                    let t2 = t1 + walk.random::<f64>() * motion.pause_max_s;
                    out.push(Leg { t0: t, t1, t2, from: at, to });
                    (t, at) = (t2, to);
                }
                out
            })
            .collect();
        let unit = Normal::new(0.0, 1.0).map_err(|e| SimError::Invalid(e.to_string()))?;
        let bias = Exp::new(1.0 / cfg.nlos_bias_mean_m.max(1e-9)).map_err(|e| SimError::Invalid(e.to_string()))?;
        Ok(Self {
            cfg: cfg.clone(),
            motion: motion.clone(),
            ids,
            rotations,
            is_anchor,
            attitude,
            mobile,
            ypr,
            start: positions,
            legs,
            unit,
            bias,
        })
    }

    pub fn node_count(&self) -> usize {
        self.ids.len()
    }

    pub fn positions_at(&self, t: f64) -> Vec<Vec3> {
        (0..self.node_count())
            .map(|i| {
                let legs = &self.legs[i];
                let k = legs.partition_point(|l| l.t2 <= t);
                match legs.get(k) {
                    None => legs.last().map_or(self.start[i], |l| l.to),
                    Some(l) if t <= l.t0 => l.from,
                    Some(l) if t < l.t1 => l.from + (l.to - l.from) * ((t - l.t0) / (l.t1 - l.t0)),
                    Some(l) => l.to,
                }
            })
            .collect()
    }

    /// Truth at time `t`.
    pub fn truth_at(&self, t: f64) -> Vec<TruthRecord> {
        truth_records(&self.ids, &self.positions_at(t), &self.ypr, &self.is_anchor)
            .into_iter()
            .filter_map(|r| match r {
                Record::Truth(t) => Some(t),
                _ => None,
            })
            .collect()
    }

    /// The records that do not change from round to round: anchors and IMU attitude.
    pub fn static_records(&self) -> Vec<Record> {
        let positions = self.positions_at(0.0);
        let mut out: Vec<Record> = (0..self.node_count())
            .filter_map(|i| anchor_record(&self.cfg, &self.ids, &positions, &self.is_anchor, i))
            .map(Record::Anchor)
            .collect();
        out.extend(self.attitude.iter().flatten().cloned().map(Record::Attitude));
        out
    }

    /// The pairs the radios reach at time `t`: each node's `max_neighbors` nearest within range.
    pub fn reachable(&self, t: f64) -> Vec<(usize, usize)> {
        neighbour_pairs(&self.positions_at(t), self.cfg.radio_range_m, self.cfg.max_neighbors)
    }

    /// Both ends' reports of each exchange in `pairs` (out-of-range pairs give nothing) at
    /// round `round`, time `t`.
    pub fn measure(&self, round: u64, t: f64, pairs: &[(usize, usize)]) -> Vec<RangeRecord> {
        let pos = self.positions_at(t);
        let n = self.node_count() as u64;
        let radio =
            Radio { cfg: &self.cfg, ids: &self.ids, positions: &pos, rotations: &self.rotations, unit: self.unit };
        let mut out = Vec::with_capacity(2 * pairs.len());
        for &(a, b) in pairs {
            let (a, b) = (a.min(b), a.max(b));
            let d = (pos[b] - pos[a]).norm();
            if a == b || d > self.cfg.radio_range_m || d < 1e-6 {
                continue;
            }
            let pair = a as u64 * n + b as u64;
            // the link's own draws (random NLOS, bias per obstruction) stay with the pair
            let mut link =
                rand::rngs::StdRng::seed_from_u64(self.cfg.seed ^ pair.wrapping_mul(0xA24B_AED4_963E_E407) ^ 0x11);
            let walls = obstructions(&self.cfg, &pos[a], &pos[b]);
            let nlos = walls > 0 || link.random::<f64>() < self.cfg.random_nlos_prob;
            let link_bias: f64 = if nlos { (0..walls.max(1)).map(|_| self.bias.sample(&mut link)).sum() } else { 0.0 };
            let mut rng = rand::rngs::StdRng::seed_from_u64(
                self.cfg.seed ^ round.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ pair.wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
            );
            for (i, j) in [(a, b), (b, a)] {
                if let Some(r) = radio.report(i, j, d, nlos, link_bias, t, &mut rng) {
                    out.push(r);
                }
            }
        }
        out
    }
}

/// One radio exchange's report, shared by the snapshot simulator and the live [`World`].
struct Radio<'a> {
    cfg: &'a SimConfig,
    ids: &'a [String],
    positions: &'a [Vec3],
    rotations: &'a [Mat3],
    unit: Normal<f64>,
}

impl Radio<'_> {
    /// What node `i` reports of its exchange with `j` (at distance `d`), or `None` if lost.
    #[allow(clippy::too_many_arguments)]
    fn report(
        &self,
        i: usize,
        j: usize,
        d: f64,
        nlos: bool,
        link_bias: f64,
        t: f64,
        rng: &mut impl rand::Rng,
    ) -> Option<RangeRecord> {
        let fov = self.cfg.fov_deg.to_radians();
        if rng.random::<f64>() < self.cfg.packet_loss {
            return None;
        }
        let spread = if nlos { self.cfg.nlos_range_std_m } else { self.cfg.los_range_std_m };
        let range = (d + link_bias + spread * self.unit.sample(rng)).max(0.05);
        let u = self.rotations[i].transpose() * (self.positions[j] - self.positions[i]) / d;
        let (az, el) = angles_from_direction(&u);
        let (az_m, el_m) = if az.abs() <= fov && el.abs() <= fov {
            let s = if nlos { self.cfg.nlos_aoa_std_deg } else { self.cfg.aoa_std_deg }.to_radians();
            (wrap_angle(az + s * self.unit.sample(rng)), (el + s * self.unit.sample(rng)).clamp(-1.5, 1.5))
        } else {
            // outside the field of view: a wrong angle, as the config's radios give one
            let (n1, n2) = (self.unit.sample(rng), self.unit.sample(rng));
            self.wrong_angle(az, el, (n1, n2), nlos, rng)
        };
        let los_report = if rng.random::<f64>() < self.cfg.los_detection_accuracy { !nlos } else { nlos };
        Some(RangeRecord {
            t,
            from: self.ids[i].clone(),
            to: self.ids[j].clone(),
            range_m: (range * 1e4).round() / 1e4,
            range_std_m: Some(
                if los_report {
                    self.cfg.los_range_std_m
                } else {
                    self.cfg.nlos_range_std_m.max(self.cfg.los_range_std_m) * 2.0
                }
                .max(1e-3),
            ),
            azimuth_rad: Some(az_m),
            elevation_rad: Some(el_m),
            angle_std_rad: Some(
                if los_report { self.cfg.aoa_std_deg } else { self.cfg.nlos_aoa_std_deg }.max(0.01).to_radians(),
            ),
            los: Some(los_report),
        })
    }
}

impl Radio<'_> {
    /// Report `r` (of `i` on `j`, at distance `d`) as it truly is: the σ of its range (for an
    /// NLOS link, the σ whose information equals that of its biased range, see
    /// [`biased_range_std`]) and of its angle, and no angle for a peer out of view (see
    /// [`Scenario::informative`]).
    fn informative(&self, i: usize, j: usize, d: f64, (nlos, range_std): (bool, f64), r: &RangeRecord) -> RangeRecord {
        let fov = self.cfg.fov_deg.to_radians();
        let (az, el) =
            angles_from_direction(&(self.rotations[i].transpose() * (self.positions[j] - self.positions[i]) / d));
        let in_view = az.abs() <= fov && el.abs() <= fov;
        let angle_std = if nlos { self.cfg.nlos_aoa_std_deg } else { self.cfg.aoa_std_deg }.max(0.01).to_radians();
        RangeRecord {
            range_std_m: Some(range_std.max(1e-3)),
            azimuth_rad: r.azimuth_rad.filter(|_| in_view),
            elevation_rad: r.elevation_rad.filter(|_| in_view),
            angle_std_rad: Some(angle_std),
            ..r.clone()
        }
    }

    /// The angles an array reports for a peer at (`az`, `el`) outside its field of view, with
    /// two standard normal draws `n` (see [`WrongAngles`]).
    fn wrong_angle(&self, az: f64, el: f64, n: (f64, f64), nlos: bool, rng: &mut impl rand::Rng) -> (f64, f64) {
        let fov = self.cfg.fov_deg.to_radians();
        let (n1, n2) = n;
        let [inside, outside] = self.cfg.wrong_angle_band_deg.map(f64::to_radians);
        let mut band = |x: f64| x.signum() * (fov - inside + (inside + outside) * rng.random::<f64>());
        match self.cfg.wrong_angles {
            WrongAngles::Pinned => {
                let pin = |x: f64, g: f64| {
                    x.signum() * (fov - (self.cfg.wrong_angle_pin_std_deg.to_radians() * g).abs()).max(0.0)
                };
                let az_w = if az.abs() > fov { pin(az, n1) } else { az + 10f64.to_radians() * n1 };
                let el_w = if el.abs() > fov { pin(el, n2) } else { el };
                (wrap_angle(az_w.clamp(-fov, fov)), el_w.clamp(-fov, fov))
            }
            WrongAngles::Band => {
                let az_w = if az.abs() > fov { band(az) } else { az + 10f64.to_radians() * n1 };
                let el_w = if el.abs() > fov { band(el) } else { el };
                (wrap_angle(az_w), el_w.clamp(-FRAC_PI_2, FRAC_PI_2))
            }
            WrongAngles::Folded => {
                // a peer behind is seen in front, mirrored about the array's axis
                let folded = if az.abs() > FRAC_PI_2 { az.signum() * (PI - az.abs()) } else { az };
                if folded.abs() <= fov && el.abs() <= fov {
                    let s = if nlos { self.cfg.nlos_aoa_std_deg } else { self.cfg.aoa_std_deg }.to_radians();
                    (wrap_angle(folded + s * n1), (el + s * n2).clamp(-FRAC_PI_2, FRAC_PI_2))
                } else {
                    let az_w = if folded.abs() > fov { band(folded) } else { folded };
                    let el_w = if el.abs() > fov { band(el) } else { el };
                    (wrap_angle(az_w), el_w.clamp(-FRAC_PI_2, FRAC_PI_2))
                }
            }
            WrongAngles::Uniform => {
                let mut u = || fov * (2.0 * rng.random::<f64>() - 1.0);
                (u(), u())
            }
        }
    }
}

/// Unordered pairs: each node with its `k` nearest peers within `range` (grid-bucketed, O(n k)).
pub fn neighbour_pairs(pos: &[Vec3], range: f64, k: usize) -> Vec<(usize, usize)> {
    let cell = range.max(1e-6);
    let key = |p: &Vec3| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64, i64), Vec<usize>> = std::collections::HashMap::new();
    for (i, p) in pos.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    let mut set = std::collections::BTreeSet::new();
    for (i, p) in pos.iter().enumerate() {
        let (cx, cy, cz) = key(p);
        let mut cand: Vec<(f64, usize)> = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(v) = grid.get(&(cx + dx, cy + dy, cz + dz)) {
                        for &j in v {
                            let d = (pos[j] - p).norm();
                            if j != i && d <= range {
                                cand.push((d, j));
                            }
                        }
                    }
                }
            }
        }
        cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, j) in cand.iter().take(k) {
            set.insert((i.min(j), i.max(j)));
        }
    }
    set.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::biased_range_std;

    /// The information of a biased range, against a direct integration (σ 0.3 m and an
    /// exponential bias of mean 0.4 m: 0.429 m; three of mean 1 m with σ 0.4 m: 1.330 m), and
    /// without a bias it is the Gaussian's own.
    #[test]
    fn a_biased_range_carries_the_information_of_a_wider_gaussian() {
        for (s, mu, k, want) in [(0.3, 0.4, 1, 0.429), (0.3, 1.0, 1, 0.616), (0.4, 1.0, 3, 1.330)] {
            let got = biased_range_std(s, mu, k);
            assert!((got - want).abs() < 0.01 * want, "σ {s} μ {mu} k {k}: {got} against {want}");
        }
        let s = biased_range_std(0.3, 1e-6, 1);
        assert!((s - 0.3).abs() < 0.01, "{s}");
    }
}
