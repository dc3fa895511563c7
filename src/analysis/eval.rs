//! Scoring poses against truth.
//!
//! Alignment (SPEC): with ≥ 3 anchors in the truth, anchored subgraphs are scored as they are;
//! every other subgraph (and every subgraph when there are fewer than 3 anchors) is aligned to
//! the truth with the least-squares rigid motion (rotation + translation, never a scale) over
//! its own nodes. Orientations are rotated by the same alignment before yaw errors are taken.
//! Anchors are excluded from the error statistics (their positions are given).

use crate::model::format::{PoseRecord, TruthRecord};
use crate::model::geometry::{kabsch, rotation_from_ypr, wrap_angle, ypr_from_rotation, RigidMotion, Vec3};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct EvalSummary {
    pub nodes: usize,
    pub missing: usize,
    pub median_3d_m: f64,
    pub p90_3d_m: f64,
    pub max_3d_m: f64,
    pub rmse_3d_m: f64,
    pub median_2d_m: f64,
    pub median_yaw_deg: f64,
    pub yaw_nodes: usize,
    pub subgraphs: usize,
    /// Scored nodes whose pose carries a `std_m` (> 0), and for them how the error compares
    /// with it: the median of error / `std_m` (≈ 0.9 for a calibrated 3D Gaussian) and the
    /// share within 2 `std_m` (both NaN without any).
    pub std_nodes: usize,
    pub median_error_over_std: f64,
    pub within_2_std: f64,
}

/// Per-node errors after alignment.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeError {
    pub id: String,
    pub error_3d_m: f64,
    pub error_2d_m: f64,
    pub yaw_error_deg: Option<f64>,
    /// The pose's own uncertainty, when it reports one.
    pub std_m: Option<f64>,
    /// The true position, and the estimate after the alignment.
    pub truth: Vec3,
    pub estimate: Vec3,
}

pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    percentile(&s, 0.5)
}

pub fn evaluate(truth: &[TruthRecord], poses: &[PoseRecord]) -> (EvalSummary, Vec<NodeError>) {
    let t: HashMap<&str, &TruthRecord> = truth.iter().map(|r| (r.id.as_str(), r)).collect();
    let anchors = truth.iter().filter(|r| r.anchor).count();
    let mut by_sub: BTreeMap<&str, Vec<&PoseRecord>> = BTreeMap::new();
    for p in poses {
        if t.contains_key(p.id.as_str()) {
            by_sub.entry(p.subgraph.as_str()).or_default().push(p);
        }
    }
    let tpos = |r: &TruthRecord| Vec3::new(r.x, r.y, r.z);
    let mut errors = Vec::new();
    for group in by_sub.values() {
        let align = if anchors >= 3 && group.iter().all(|p| p.anchored) {
            RigidMotion::identity()
        } else {
            let from: Vec<Vec3> = group.iter().map(|p| Vec3::new(p.x, p.y, p.z)).collect();
            let to: Vec<Vec3> = group.iter().map(|p| tpos(t[p.id.as_str()])).collect();
            kabsch(&from, &to, None, false)
        };
        for p in group {
            let tr = t[p.id.as_str()];
            if tr.anchor {
                continue;
            }
            let est = align.apply(&Vec3::new(p.x, p.y, p.z));
            let d = est - tpos(tr);
            let yaw_error_deg = match (p.yaw_rad, p.pitch_rad, p.roll_rad) {
                (Some(y), Some(pi), Some(r)) => {
                    let (ya, _, _) = ypr_from_rotation(&(align.rotation * rotation_from_ypr(y, pi, r)));
                    Some(wrap_angle(ya - tr.yaw_rad).abs().to_degrees())
                }
                _ => None,
            };
            errors.push(NodeError {
                id: p.id.clone(),
                error_3d_m: d.norm(),
                error_2d_m: d.xy().norm(),
                yaw_error_deg,
                std_m: p.std_m,
                truth: tpos(tr),
                estimate: est,
            });
        }
    }
    let nodes = truth.iter().filter(|r| !r.anchor).count();
    let mut e3: Vec<f64> = errors.iter().map(|e| e.error_3d_m).collect();
    e3.sort_by(f64::total_cmp);
    let e2: Vec<f64> = errors.iter().map(|e| e.error_2d_m).collect();
    let yaw: Vec<f64> = errors.iter().filter_map(|e| e.yaw_error_deg).collect();
    let mut over_std: Vec<f64> =
        errors.iter().filter_map(|e| e.std_m.filter(|s| *s > 0.0 && s.is_finite()).map(|s| e.error_3d_m / s)).collect();
    over_std.sort_by(f64::total_cmp);
    let summary = EvalSummary {
        nodes,
        missing: nodes.saturating_sub(errors.len()),
        median_3d_m: percentile(&e3, 0.5),
        p90_3d_m: percentile(&e3, 0.9),
        max_3d_m: e3.last().copied().unwrap_or(f64::NAN),
        rmse_3d_m: (e3.iter().map(|e| e * e).sum::<f64>() / e3.len().max(1) as f64).sqrt(),
        median_2d_m: median(&e2),
        median_yaw_deg: median(&yaw),
        yaw_nodes: yaw.len(),
        subgraphs: by_sub.len(),
        std_nodes: over_std.len(),
        median_error_over_std: percentile(&over_std, 0.5),
        within_2_std: if over_std.is_empty() {
            f64::NAN
        } else {
            over_std.iter().filter(|&&r| r < 2.0).count() as f64 / over_std.len() as f64
        },
    };
    (summary, errors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_errors_are_compared_with_the_poses_own_std() {
        let truth: Vec<TruthRecord> = (0..4)
            .map(|i| TruthRecord {
                id: format!("n{i}"),
                x: 10.0 * i as f64,
                y: 0.0,
                z: 0.0,
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: 0.0,
                anchor: i < 3,
            })
            .chain((0..4).map(|i| TruthRecord {
                id: format!("m{i}"),
                x: 5.0,
                y: 10.0 * i as f64,
                z: 0.0,
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: 0.0,
                anchor: false,
            }))
            .collect();
        // anchored: scored as placed; m0..m3 off by 1 m in x with std_m 1, 2, 0.25 and none
        let std = [Some(1.0), Some(2.0), Some(0.25), None];
        let poses: Vec<PoseRecord> = truth
            .iter()
            .map(|t| {
                let k = t.id[1..].parse::<usize>().unwrap();
                let (dx, std_m) = if t.anchor { (0.0, Some(0.0)) } else { (1.0, std[k]) };
                PoseRecord {
                    t: 0.0,
                    id: t.id.clone(),
                    x: t.x + dx,
                    y: t.y,
                    z: t.z,
                    roll_rad: None,
                    pitch_rad: None,
                    yaw_rad: None,
                    std_m,
                    subgraph: "0".into(),
                    anchored: true,
                }
            })
            .collect();
        let (s, per) = evaluate(&truth, &poses);
        assert_eq!((s.nodes, s.missing, s.std_nodes), (5, 0, 3), "{s:?}");
        assert_eq!(s.median_error_over_std, 1.0, "{s:?}");
        assert!((s.within_2_std - 2.0 / 3.0).abs() < 1e-12, "{s:?}");
        assert_eq!(per.iter().filter(|e| e.std_m.is_some()).count(), 3);
    }

    #[test]
    fn alignment_removes_rigid_motion_but_not_scale() {
        let truth: Vec<TruthRecord> = (0..5)
            .map(|i| TruthRecord {
                id: format!("n{i}"),
                x: i as f64,
                y: (i * i) as f64,
                z: 0.5 * i as f64,
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: 0.1 * i as f64,
                anchor: false,
            })
            .collect();
        let m = RigidMotion { rotation: rotation_from_ypr(1.0, 0.0, 0.0), translation: Vec3::new(5.0, -3.0, 1.0) };
        let pose = |s: f64| -> Vec<PoseRecord> {
            truth
                .iter()
                .map(|t| {
                    let p = m.apply(&(Vec3::new(t.x, t.y, t.z) * s));
                    PoseRecord {
                        t: 0.0,
                        id: t.id.clone(),
                        x: p.x,
                        y: p.y,
                        z: p.z,
                        roll_rad: Some(0.0),
                        pitch_rad: Some(0.0),
                        yaw_rad: Some(wrap_angle(t.yaw_rad + 1.0)),
                        std_m: None,
                        subgraph: "0".into(),
                        anchored: false,
                    }
                })
                .collect()
        };
        let (s, _) = evaluate(&truth, &pose(1.0));
        assert!(s.max_3d_m < 1e-9 && s.median_yaw_deg < 1e-9, "{s:?}");
        let (s, _) = evaluate(&truth, &pose(1.1));
        assert!(s.max_3d_m > 0.1, "a scale error must not be aligned away");
    }
}
