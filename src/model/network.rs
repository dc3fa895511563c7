//! The measurement graph a solver works on, built from interchange records.
//!
//! Nodes are indexed in order of first appearance (the first node fixes the frame when there
//! are fewer than two anchors). Every unordered pair `{a, b}` becomes one [`Edge`]: the range
//! is the inverse-variance weighted mean of every report from either end, and each end keeps
//! its own direction observation ([`Bearing`], body frame of the observer), averaged over
//! repeated reports. Angles outside `fov − tolerance` are flagged wrong (SPEC: outside the field
//! of view a radio reports angles pinned near the edge) and dropped, leaving a range-only edge.

use crate::model::format::{AnchorRecord, RangeRecord, Record};
use crate::model::geometry::{direction_from_angles, rotation_from_ypr, Mat3, Vec3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Defaults for fields a log may omit, and the angle filter.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MeasurementDefaults {
    /// Range standard deviation when a record has none.
    pub range_std_m: f64,
    /// Range standard deviation assumed for records flagged `los: false` without their own.
    pub nlos_range_std_m: f64,
    /// Angle standard deviation when a record has none.
    pub angle_std_rad: f64,
    /// Half field of view of the arrays, azimuth and elevation.
    pub fov_deg: f64,
    /// Angles within this margin of the field-of-view edge (or beyond it) are wrong.
    pub fov_tolerance_deg: f64,
    /// Drop wrong angles (keep the range). Off only for ablations.
    pub filter_angles: bool,
    /// Expected positive bias of ranges the radio flags NLOS (`los: false`), subtracted.
    pub nlos_bias_m: f64,
    /// Their standard deviation is multiplied by this (the bias varies from link to link).
    pub nlos_std_scale: f64,
    /// Repeated range reports of an edge flagged NLOS are averaged but weigh as at most this
    /// many (0: no cap): their error is mostly the link's bias, which repeating does not
    /// average out (angles are not capped). Matters where some edges are reported far more often than others (the live
    /// leaders fuse a window of rounds in which the selected edges are measured every round).
    pub nlos_max_reports: usize,
}

impl Default for MeasurementDefaults {
    fn default() -> Self {
        Self {
            range_std_m: 0.10,
            nlos_range_std_m: 0.5,
            angle_std_rad: 3f64.to_radians(),
            fov_deg: 60.0,
            fov_tolerance_deg: 5.0,
            filter_angles: true,
            nlos_bias_m: 0.0,
            nlos_std_scale: 1.0,
            nlos_max_reports: 0,
        }
    }
}

/// One node's direction observation of a peer, in its own body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bearing {
    pub u_body: Vec3,
    pub std_rad: f64,
}

/// An undirected edge `a < b` (node indices).
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    pub a: usize,
    pub b: usize,
    pub range_m: f64,
    pub range_std_m: f64,
    /// `Some(false)` when any report flagged the link NLOS.
    pub los: Option<bool>,
    /// How many of its reports flagged it NLOS (of `reports`).
    pub nlos_reports: usize,
    /// `a`'s observation of `b`.
    pub bearing_ab: Option<Bearing>,
    /// `b`'s observation of `a`.
    pub bearing_ba: Option<Bearing>,
    pub reports: usize,
}

impl Edge {
    pub fn other(&self, i: usize) -> usize {
        if i == self.a {
            self.b
        } else {
            self.a
        }
    }
    /// The bearing observed by `i` of the other end.
    pub fn bearing_from(&self, i: usize) -> Option<Bearing> {
        if i == self.a {
            self.bearing_ab
        } else {
            self.bearing_ba
        }
    }
    pub fn has_angle(&self) -> bool {
        self.bearing_ab.is_some() || self.bearing_ba.is_some()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Anchor {
    pub position: Vec3,
    /// 0 = hard constraint.
    pub std_m: f64,
}

/// Counts of what was dropped while building the graph, for the summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BuildStats {
    pub range_records: usize,
    pub angles_total: usize,
    pub angles_outside_fov: usize,
    pub angles_incomplete: usize,
    pub camera_tracks_ignored: usize,
}

#[derive(Clone, Debug, Default)]
pub struct Network {
    pub ids: Vec<String>,
    pub index: HashMap<String, usize>,
    pub edges: Vec<Edge>,
    /// Anchor per node index.
    pub anchors: HashMap<usize, Anchor>,
    /// IMU (roll, pitch) per node index.
    pub attitude: HashMap<usize, (f64, f64)>,
    /// Known yaw per node index (attitude records with `yaw_rad`: a compass, or the previous
    /// round's estimate), circular mean of the reports.
    pub heading: HashMap<usize, f64>,
    pub stats: BuildStats,
}

#[derive(Default)]
struct EdgeAcc {
    w_sum: f64,
    wr_sum: f64,
    reports: usize,
    nlos: bool,
    nlos_reports: usize,
    los_seen: bool,
    dir: [Option<(Vec3, f64, usize)>; 2],
}

impl Network {
    pub fn node_count(&self) -> usize {
        self.ids.len()
    }

    /// The index of node `id`, added when it is new.
    pub fn intern(&mut self, id: &str) -> usize {
        if let Some(&i) = self.index.get(id) {
            return i;
        }
        let i = self.ids.len();
        self.ids.push(id.to_string());
        self.index.insert(id.to_string(), i);
        i
    }

    /// Adjacency: for each node, the indices of its edges.
    pub fn adjacency(&self) -> Vec<Vec<usize>> {
        let mut adj = vec![Vec::new(); self.node_count()];
        for (k, e) in self.edges.iter().enumerate() {
            adj[e.a].push(k);
            adj[e.b].push(k);
        }
        adj
    }

    /// The sub-network induced by `nodes` (network indices, each once): those nodes, in that
    /// order, with every edge between two of them, and their anchors, attitudes and headings.
    /// Node `k` of the result is `nodes[k]` here.
    pub fn induced(&self, nodes: &[usize]) -> Network {
        let mut local_of = vec![usize::MAX; self.node_count()];
        let mut sub = Network::default();
        for (k, &g) in nodes.iter().enumerate() {
            local_of[g] = k;
            sub.ids.push(self.ids[g].clone());
            sub.index.insert(self.ids[g].clone(), k);
        }
        let local = |g: usize| Some(local_of[g]).filter(|&l| l != usize::MAX);
        for e in &self.edges {
            if let (Some(a), Some(b)) = (local(e.a), local(e.b)) {
                sub.edges.push(Edge { a, b, ..e.clone() });
            }
        }
        sub.anchors = self.anchors.iter().filter_map(|(&g, a)| Some((local(g)?, a.clone()))).collect();
        sub.attitude = self.attitude.iter().filter_map(|(&g, &a)| Some((local(g)?, a))).collect();
        sub.heading = self.heading.iter().filter_map(|(&g, &h)| Some((local(g)?, h))).collect();
        sub
    }

    /// Leveling rotation `Ry(pitch)·Rx(roll)` from the IMU, identity when unknown.
    pub fn leveling(&self, i: usize) -> Mat3 {
        self.attitude.get(&i).map_or_else(Mat3::identity, |&(r, p)| rotation_from_ypr(0.0, p, r))
    }

    /// The prior angle filter: where node `i`'s roll/pitch are known (IMU) and `poses` gives
    /// its position and rotation and its peer's position, a bearing of `i` is wrong when the
    /// predicted direction to the peer in `i`'s body frame lies outside `limit_rad` (the field
    /// of view plus a margin for the prior's error) in azimuth or elevation. Wrong bearings are
    /// dropped, the range kept; returns how many.
    pub fn drop_bearings_outside_fov(&mut self, poses: &[Option<(Vec3, Mat3)>], limit_rad: f64) -> usize {
        let outside = |i: usize, j: usize| -> bool {
            match (poses.get(i).copied().flatten(), poses.get(j).copied().flatten()) {
                (Some((p, r)), Some((q, _))) if self.attitude.contains_key(&i) => {
                    let (az, el) = crate::model::geometry::angles_from_direction(&(r.transpose() * (q - p)));
                    az.abs() > limit_rad || el.abs() > limit_rad
                }
                _ => false,
            }
        };
        let mut dropped = 0;
        let flags: Vec<(bool, bool)> = self
            .edges
            .iter()
            .map(|e| (e.bearing_ab.is_some() && outside(e.a, e.b), e.bearing_ba.is_some() && outside(e.b, e.a)))
            .collect();
        for (e, (ab, ba)) in self.edges.iter_mut().zip(flags) {
            if ab {
                e.bearing_ab = None;
                dropped += 1;
            }
            if ba {
                e.bearing_ba = None;
                dropped += 1;
            }
        }
        dropped
    }

    pub fn from_records<'a>(recs: impl IntoIterator<Item = &'a Record>, d: &MeasurementDefaults) -> Self {
        let mut b = NetworkBuilder::new(d);
        for rec in recs {
            match rec {
                Record::Range(r) => {
                    let (i, j) = (b.node(&r.from), b.node(&r.to));
                    b.range(i, j, &RangeReport::from(r));
                }
                Record::Anchor(AnchorRecord { id, x, y, z, std_m }) => {
                    let i = b.node(id);
                    b.anchor(i, Anchor { position: Vec3::new(*x, *y, *z), std_m: std_m.unwrap_or(0.0) });
                }
                Record::Attitude(a) => {
                    let i = b.node(&a.node);
                    b.attitude(i, a.roll_rad, a.pitch_rad, a.yaw_rad);
                }
                Record::CameraTrack(_) => b.net.stats.camera_tracks_ignored += 1,
                Record::Pose(_) | Record::Truth(_) => {}
            }
        }
        b.finish()
    }
}

/// One range report of an observer toward a peer (a SPEC `range` record without its ids).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RangeReport {
    pub range_m: f64,
    pub range_std_m: Option<f64>,
    pub azimuth_rad: Option<f64>,
    pub elevation_rad: Option<f64>,
    pub angle_std_rad: Option<f64>,
    pub los: Option<bool>,
}

impl From<&RangeRecord> for RangeReport {
    fn from(r: &RangeRecord) -> Self {
        RangeReport {
            range_m: r.range_m,
            range_std_m: r.range_std_m,
            azimuth_rad: r.azimuth_rad,
            elevation_rad: r.elevation_rad,
            angle_std_rad: r.angle_std_rad,
            los: r.los,
        }
    }
}

impl RangeReport {
    /// The SPEC `range` record of this report, `from` → `to` at `t`.
    pub fn record(&self, t: f64, from: &str, to: &str) -> RangeRecord {
        RangeRecord {
            t,
            from: from.to_string(),
            to: to.to_string(),
            range_m: self.range_m,
            range_std_m: self.range_std_m,
            azimuth_rad: self.azimuth_rad,
            elevation_rad: self.elevation_rad,
            angle_std_rad: self.angle_std_rad,
            los: self.los,
        }
    }
}

/// A [`RangeReport`] with the work that depends only on itself and the defaults done: its
/// range corrected and weighted (NLOS), its angles judged against the field of view and turned
/// into a unit vector. A runtime that fuses each report into many networks (every round of its
/// window) prepares it once, when it arrives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreparedReport {
    range_m: f64,
    /// 1 / σ².
    w: f64,
    los: Option<bool>,
    angle: AngleReport,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum AngleReport {
    Missing,
    /// Only one of azimuth and elevation.
    Incomplete,
    /// Both; the direction and its weight unless the filter drops it.
    Pair {
        outside_fov: bool,
        kept: Option<(Vec3, f64)>,
    },
}

impl PreparedReport {
    pub fn new(r: &RangeReport, d: &MeasurementDefaults) -> Self {
        let nlos = r.los == Some(false);
        let mut std = r.range_std_m.unwrap_or(if nlos { d.nlos_range_std_m } else { d.range_std_m });
        let mut range_m = r.range_m;
        if nlos {
            std *= d.nlos_std_scale;
            range_m = (range_m - d.nlos_bias_m).max(0.5 * range_m);
        }
        let fov_limit = (d.fov_deg - d.fov_tolerance_deg).to_radians();
        let angle = match (r.azimuth_rad, r.elevation_rad) {
            (Some(az), Some(el)) => {
                let outside_fov = az.abs() > fov_limit || el.abs() > fov_limit;
                let kept = (!outside_fov || !d.filter_angles).then(|| {
                    let std = r.angle_std_rad.unwrap_or(d.angle_std_rad);
                    (direction_from_angles(az, el), 1.0 / (std * std))
                });
                AngleReport::Pair { outside_fov, kept }
            }
            (None, None) => AngleReport::Missing,
            _ => AngleReport::Incomplete,
        };
        Self { range_m, w: 1.0 / (std * std), los: r.los, angle }
    }
}

/// Builds a [`Network`] one report at a time, as [`Network::from_records`] does from records:
/// for callers that hold measurements in another shape (the runtime's batches) and should not
/// turn each into a record first. Nodes are indexed in the order [`Self::node`] first sees them.
pub struct NetworkBuilder<'d> {
    net: Network,
    /// Keyed by node pair: hashed once per report, so with the fast (not DoS-resistant) hash.
    acc: rustc_hash::FxHashMap<(usize, usize), EdgeAcc>,
    order: Vec<(usize, usize)>,
    att: HashMap<usize, (f64, f64, usize)>,
    yaw: HashMap<usize, (f64, f64)>,
    d: &'d MeasurementDefaults,
}

impl<'d> NetworkBuilder<'d> {
    pub fn new(d: &'d MeasurementDefaults) -> Self {
        Self {
            net: Network::default(),
            acc: rustc_hash::FxHashMap::default(),
            order: Vec::new(),
            att: HashMap::new(),
            yaw: HashMap::new(),
            d,
        }
    }

    /// The index of node `id` (a new one on first sight).
    pub fn node(&mut self, id: &str) -> usize {
        self.net.intern(id)
    }

    /// A range (and angles) reported by `i` of `j`.
    pub fn range(&mut self, i: usize, j: usize, r: &RangeReport) {
        let p = PreparedReport::new(r, self.d);
        self.add(i, j, &p);
    }

    /// A report of `i` of `j` prepared beforehand (with this builder's defaults).
    pub fn add(&mut self, i: usize, j: usize, p: &PreparedReport) {
        self.net.stats.range_records += 1;
        let key = (i.min(j), i.max(j));
        let order = &mut self.order;
        let e = self.acc.entry(key).or_insert_with(|| {
            order.push(key);
            EdgeAcc::default()
        });
        e.w_sum += p.w;
        e.wr_sum += p.w * p.range_m;
        e.reports += 1;
        match p.los {
            Some(false) => {
                e.nlos = true;
                e.nlos_reports += 1;
            }
            Some(true) => e.los_seen = true,
            None => {}
        }
        match p.angle {
            AngleReport::Missing => {}
            AngleReport::Incomplete => self.net.stats.angles_incomplete += 1,
            AngleReport::Pair { outside_fov, kept } => {
                self.net.stats.angles_total += 1;
                if outside_fov {
                    self.net.stats.angles_outside_fov += 1;
                }
                if let Some((u, w)) = kept {
                    let slot = usize::from(i != key.0);
                    let cur = e.dir[slot].get_or_insert((Vec3::zeros(), 0.0, 0));
                    cur.0 += u;
                    cur.1 += w;
                    cur.2 += 1;
                }
            }
        }
    }

    pub fn anchor(&mut self, i: usize, a: Anchor) {
        self.net.anchors.insert(i, a);
    }

    /// An IMU report of `i` (and its heading, when known).
    pub fn attitude(&mut self, i: usize, roll_rad: f64, pitch_rad: f64, yaw_rad: Option<f64>) {
        let s = self.att.entry(i).or_insert((0.0, 0.0, 0));
        s.0 += roll_rad;
        s.1 += pitch_rad;
        s.2 += 1;
        if let Some(y) = yaw_rad {
            let h = self.yaw.entry(i).or_insert((0.0, 0.0));
            h.0 += y.sin();
            h.1 += y.cos();
        }
    }

    pub fn finish(self) -> Network {
        let mut net = self.net;
        for (i, (r, p, n)) in self.att {
            net.attitude.insert(i, (r / n as f64, p / n as f64));
        }
        for (i, (s, c)) in self.yaw {
            net.heading.insert(i, s.atan2(c));
        }
        let cap = self.d.nlos_max_reports;
        for key in self.order {
            let e = &self.acc[&key];
            // range std × √(n / counted): an NLOS edge's reports count as at most `cap` (its
            // angles keep every report: their error is noise, not the link's bias)
            let inflate = |n: usize| if e.nlos && cap > 0 && n > cap { (n as f64 / cap as f64).sqrt() } else { 1.0 };
            let bearing = |slot: usize| {
                e.dir[slot].and_then(|(sum, w, n)| {
                    let norm = sum.norm();
                    // averaged unit vectors: std shrinks with the number of reports
                    (norm > 1e-9)
                        .then(|| Bearing { u_body: sum / norm, std_rad: (n as f64 / w).sqrt() / (n as f64).sqrt() })
                })
            };
            net.edges.push(Edge {
                a: key.0,
                b: key.1,
                range_m: e.wr_sum / e.w_sum,
                range_std_m: (1.0 / e.w_sum).sqrt() * inflate(e.reports),
                los: if e.nlos {
                    Some(false)
                } else if e.los_seen {
                    Some(true)
                } else {
                    None
                },
                nlos_reports: e.nlos_reports,
                bearing_ab: bearing(0),
                bearing_ba: bearing(1),
                reports: e.reports,
            });
        }
        net
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::format::RangeRecord;

    fn range(from: &str, to: &str, r: f64, az: Option<f64>) -> Record {
        Record::Range(RangeRecord {
            t: 0.0,
            from: from.into(),
            to: to.into(),
            range_m: r,
            range_std_m: Some(0.1),
            azimuth_rad: az,
            elevation_rad: az.map(|_| 0.0),
            angle_std_rad: None,
            los: None,
        })
    }

    #[test]
    fn both_ends_fuse_into_one_edge() {
        let recs =
            vec![range("a", "b", 1.0, Some(0.1)), range("b", "a", 1.2, Some(-0.2)), range("b", "c", 2.0, Some(1.2))];
        let net = Network::from_records(&recs, &MeasurementDefaults::default());
        assert_eq!(net.ids, vec!["a", "b", "c"]);
        assert_eq!(net.edges.len(), 2);
        let e = &net.edges[0];
        assert!((e.range_m - 1.1).abs() < 1e-12);
        assert!((e.range_std_m - 0.1 / 2f64.sqrt()).abs() < 1e-12);
        assert!((e.bearing_ab.unwrap().u_body - direction_from_angles(0.1, 0.0)).norm() < 1e-12);
        assert!((e.bearing_ba.unwrap().u_body - direction_from_angles(-0.2, 0.0)).norm() < 1e-12);
        // 1.2 rad ≈ 68.8° is outside the ±60° field of view: dropped, range kept
        assert!(net.edges[1].bearing_ab.is_none() && net.edges[1].bearing_ba.is_none());
        assert_eq!(net.stats.angles_outside_fov, 1);
    }

    #[test]
    fn prior_flags_angles_the_array_cannot_see() {
        // b sits behind a (a faces +x): a's reported angle is inside the field of view, so the
        // plain filter keeps it, but with a's attitude known and the prior, it is wrong
        let mut recs = vec![range("a", "b", 5.0, Some(0.3)), range("b", "a", 5.0, Some(0.1))];
        recs.push(Record::Attitude(crate::model::format::AttitudeRecord {
            t: 0.0,
            node: "a".into(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: None,
        }));
        let mut net = Network::from_records(&recs, &MeasurementDefaults::default());
        assert!(net.edges[0].bearing_ab.is_some() && net.stats.angles_outside_fov == 0);
        let poses = vec![Some((Vec3::zeros(), Mat3::identity())), Some((Vec3::new(-5.0, 0.0, 0.0), rot_z_pi()))];
        assert_eq!(net.drop_bearings_outside_fov(&poses, 70f64.to_radians()), 1);
        assert!(net.edges[0].bearing_ab.is_none(), "a's angle dropped, the range kept");
        assert!(net.edges[0].bearing_ba.is_some(), "b has no IMU attitude: not judged");
        assert!((net.edges[0].range_m - 5.0).abs() < 1e-12);
    }

    fn rot_z_pi() -> Mat3 {
        rotation_from_ypr(std::f64::consts::PI, 0.0, 0.0)
    }
}
