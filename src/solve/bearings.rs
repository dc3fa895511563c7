//! Which bearings to believe. A radio's angle of arrival can be wrong while looking plausible: a
//! peer outside the array's field of view reported near or inside its edge, a peer behind
//! folded to the front, a multipath angle tens of degrees off. A threshold on the angle cannot
//! tell those from good ones; their consistency with the ranges can.
//!
//! **Triangles.** Two bearings of one observer `i`, to `j` and `k`, make an angle `α = acos(uᵢⱼ ·
//! uᵢₖ)` in `i`'s own body frame: no rotation is needed to compare it with the angle the three
//! ranges of the triangle give, `cos α_r = (r²ᵢⱼ + r²ᵢₖ − r²ⱼₖ) / (2 rᵢⱼ rᵢₖ)`. The two agree
//! within `k_σ √(σ²ⱼ + σ²ₖ + σ²_r) + floor` (`σ_r` propagated from the three ranges' σ) for two
//! good bearings; a wrong bearing disagrees with most of the triangles it is in. Per observer,
//! the bearing that agrees with the smallest share of its partners is dropped while that share
//! is under `min_agreement`, and the shares are counted again without it. A bearing in no
//! triangle is kept.

use crate::model::network::Network;
use crate::solve::report::PriorPose;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Settings of the bearing checks (`[bearings]` in the solver config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct BearingChecks {
    /// Check every observer's bearings against the triangles of ranges they span.
    pub triangles: bool,
    /// Agreement within this many standard deviations...
    pub sigma: f64,
    /// ...plus this much (degrees), for what σ does not model (array calibration).
    pub floor_deg: f64,
    /// A bearing that agrees with less than this share of the partners it was tested with is
    /// dropped (the worst first, one at a time).
    pub min_agreement: f64,
    /// A bearing needs this many tests for a verdict.
    pub min_tests: usize,
    /// After a cold solve, bearings whose residual against the solution exceeds this many σ
    /// (and `residual_floor_deg`) are dropped and the network solved again from that solution;
    /// 0: never.
    pub residual_sigma: f64,
    pub residual_floor_deg: f64,
    /// Rounds of that check and solve: each checks every bearing the triangle test kept against
    /// the latest map (a bearing dropped against an earlier, wronger map may come back).
    pub residual_passes: usize,
    /// That second solve weighs the bearings left (all within `residual_sigma`) with this
    /// kernel: where the first, redescending one (`angle_robust`) keeps wrong angles from
    /// pulling the map into their basin, this one loses less of the good angles' information.
    pub final_kernel: crate::model::robust::RobustKernel,
    pub final_delta: f64,
    /// Networks up to this many nodes get the second solve (beyond, it costs seconds).
    pub resolve_max_nodes: usize,
    /// After a cold solve, also solve each subgraph its anchors leave free to be reflected from
    /// its mirror image, and keep the cheaper map ([`crate::solve::mirror`]).
    pub mirror: bool,
}

impl Default for BearingChecks {
    fn default() -> Self {
        Self {
            triangles: true,
            sigma: 3.0,
            floor_deg: 2.0,
            min_agreement: 0.5,
            min_tests: 2,
            residual_sigma: 4.0,
            residual_floor_deg: 5.0,
            residual_passes: 3,
            final_kernel: crate::model::robust::RobustKernel::Huber,
            final_delta: 2.0,
            resolve_max_nodes: 20_000,
            mirror: true,
        }
    }
}

/// What the checks did with a network's bearings.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct BearingCounts {
    /// Bearings the solve used.
    pub used: usize,
    /// ...of which the final solve's robust kernel down-weighted (residual beyond its threshold).
    pub downweighted: usize,
    /// Dropped while the network was built: outside the field of view less its tolerance.
    pub outside_fov: usize,
    /// Dropped by the triangle test.
    pub inconsistent: usize,
    /// Dropped after a first solve: their residual was beyond `[bearings] residual_sigma`.
    pub residual: usize,
    /// Subgraphs whose mirror image was the cheaper map ([`crate::solve::mirror`]).
    pub mirrored_subgraphs: usize,
}

/// The triangle test (module docs): drops the bearings it finds wrong from `net`; returns how
/// many.
pub fn drop_inconsistent(net: &mut Network, checks: &BearingChecks) -> usize {
    if !checks.triangles {
        return 0;
    }
    let n = net.node_count();
    let edge_of: HashMap<(usize, usize), usize> =
        net.edges.iter().enumerate().map(|(k, e)| ((e.a.min(e.b), e.a.max(e.b)), k)).collect();
    // each observer's bearings: (edge, peer)
    let mut own: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for (k, e) in net.edges.iter().enumerate() {
        if e.bearing_ab.is_some() {
            own[e.a].push((k, e.b));
        }
        if e.bearing_ba.is_some() {
            own[e.b].push((k, e.a));
        }
    }
    let floor = checks.floor_deg.to_radians();
    let mut drop: Vec<(usize, usize)> = Vec::new(); // (edge, observer)
    for i in 0..n {
        let list = &own[i];
        let m = list.len();
        if m < 2 {
            continue;
        }
        // verdict[p][q]: Some(agrees) when bearings p and q of i share a measured triangle
        let mut verdict = vec![vec![None; m]; m];
        for p in 0..m {
            for q in p + 1..m {
                let (ep, j) = list[p];
                let (eq, k) = list[q];
                let Some(&ejk) = edge_of.get(&(j.min(k), j.max(k))) else { continue };
                let (e1, e2, e3) = (&net.edges[ep], &net.edges[eq], &net.edges[ejk]);
                let (Some(b1), Some(b2)) = (e1.bearing_from(i), e2.bearing_from(i)) else { continue };
                let measured = b1.u_body.dot(&b2.u_body).clamp(-1.0, 1.0).acos();
                let (predicted, spread) = triangle_angle(
                    (e1.range_m, e1.range_std_m),
                    (e2.range_m, e2.range_std_m),
                    (e3.range_m, e3.range_std_m),
                );
                let tolerance =
                    checks.sigma * (b1.std_rad.powi(2) + b2.std_rad.powi(2) + spread.powi(2)).sqrt() + floor;
                let agrees = (measured - predicted).abs() <= tolerance;
                verdict[p][q] = Some(agrees);
                verdict[q][p] = Some(agrees);
            }
        }
        let mut alive = vec![true; m];
        loop {
            let mut worst: Option<(f64, usize)> = None;
            for p in (0..m).filter(|&p| alive[p]) {
                let (mut tests, mut agree) = (0usize, 0usize);
                for q in (0..m).filter(|&q| alive[q] && q != p) {
                    if let Some(a) = verdict[p][q] {
                        tests += 1;
                        agree += usize::from(a);
                    }
                }
                if tests >= checks.min_tests {
                    let share = agree as f64 / tests as f64;
                    if share < checks.min_agreement && worst.is_none_or(|(s, _)| share < s) {
                        worst = Some((share, p));
                    }
                }
            }
            let Some((_, p)) = worst else { break };
            alive[p] = false;
            drop.push((list[p].0, i));
        }
    }
    for &(k, i) in &drop {
        let e = &mut net.edges[k];
        if e.a == i {
            e.bearing_ab = None;
        } else {
            e.bearing_ba = None;
        }
    }
    drop.len()
}

/// The residual check (`[bearings] residual_sigma`): drops from `net` the bearings whose
/// direction, turned by their observer's rotation in `poses` (a solution, indexed like
/// `net.ids`), is farther from the direction to the peer than the check allows; returns how
/// many. A bearing of an observer without a rotation is kept.
pub fn drop_by_residual(net: &mut Network, poses: &[Option<PriorPose>], checks: &BearingChecks) -> usize {
    if checks.residual_sigma <= 0.0 {
        return 0;
    }
    let floor = checks.residual_floor_deg.to_radians();
    let mut dropped = 0;
    for e in &mut net.edges {
        for (i, j, ab) in [(e.a, e.b, true), (e.b, e.a, false)] {
            let slot = if ab { &mut e.bearing_ab } else { &mut e.bearing_ba };
            let Some(b) = *slot else { continue };
            let (Some(pi), Some(pj)) = (poses[i], poses[j]) else { continue };
            let Some(ri) = pi.rotation else { continue };
            let (xi, xj) = (pi.position, pj.position);
            let d = xj - xi;
            if d.norm() < 1e-9 {
                continue;
            }
            let error = bearing_error(&ri, &b.u_body, &d.normalize());
            if error > (checks.residual_sigma * b.std_rad).max(floor) {
                *slot = None;
                dropped += 1;
            }
        }
    }
    dropped
}

/// How far (rad) a bearing `u_body`, turned by its observer's `rotation`, is from the unit
/// direction `toward` the peer: the residual check's and the subgraph health's measure.
pub(crate) fn bearing_error(
    rotation: &crate::model::geometry::Mat3,
    u_body: &crate::model::geometry::Vec3,
    toward: &crate::model::geometry::Vec3,
) -> f64 {
    (rotation * u_body).dot(toward).clamp(-1.0, 1.0).acos()
}

/// The angle at the observer of a triangle with sides `a` and `b` from it and `c` opposite,
/// each (length, σ), and that angle's σ propagated from the three σ.
pub(crate) fn triangle_angle((a, sa): (f64, f64), (b, sb): (f64, f64), (c, sc): (f64, f64)) -> (f64, f64) {
    let (a, b) = (a.max(1e-6), b.max(1e-6));
    let cos = (a * a + b * b - c * c) / (2.0 * a * b);
    let angle = cos.clamp(-1.0, 1.0).acos();
    let dcos_da = (a * a - b * b + c * c) / (2.0 * a * a * b);
    let dcos_db = (b * b - a * a + c * c) / (2.0 * a * b * b);
    let dcos_dc = -c / (a * b);
    let spread_cos = ((dcos_da * sa).powi(2) + (dcos_db * sb).powi(2) + (dcos_dc * sc).powi(2)).sqrt();
    // dα/dcos = −1/sin α, bounded where the triangle is flat
    let sin = (1.0 - cos.clamp(-1.0, 1.0).powi(2)).sqrt().max(0.05);
    (angle, (spread_cos / sin).min(std::f64::consts::PI))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::format::{RangeRecord, Record};
    use crate::model::geometry::{angles_from_direction, Vec3};
    use crate::model::network::MeasurementDefaults;

    /// Four nodes on a plane, node 0 observing the other three: one of its bearings turned by
    /// 30° inside the field of view is the one dropped, the others are kept.
    #[test]
    fn the_wrong_bearing_of_a_triangle_fan_is_dropped() {
        let p = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(10.0, 2.0, 0.0),
            Vec3::new(9.0, -6.0, 0.0),
            Vec3::new(7.0, 7.0, 0.0),
            Vec3::new(12.0, -1.0, 0.0),
        ];
        let mut recs = Vec::new();
        for a in 0..p.len() {
            for b in a + 1..p.len() {
                let d = (p[b] - p[a]).norm();
                let (az, el) = angles_from_direction(&((p[b] - p[a]) / d));
                let az = if (a, b) == (0, 3) { az - 30f64.to_radians() } else { az };
                recs.push(Record::Range(RangeRecord {
                    t: 0.0,
                    from: format!("n{a}"),
                    to: format!("n{b}"),
                    range_m: d,
                    range_std_m: Some(0.05),
                    azimuth_rad: (a == 0).then_some(az),
                    elevation_rad: (a == 0).then_some(el),
                    angle_std_rad: Some(1f64.to_radians()),
                    los: None,
                }));
            }
        }
        let mut net = Network::from_records(&recs, &MeasurementDefaults { fov_deg: 89.0, ..Default::default() });
        assert_eq!(net.edges.iter().filter(|e| e.bearing_ab.is_some()).count(), 4);
        assert_eq!(drop_inconsistent(&mut net, &BearingChecks::default()), 1);
        let kept: Vec<usize> = net.edges.iter().filter(|e| e.bearing_ab.is_some()).map(|e| e.b).collect();
        assert!(!kept.contains(&3) && kept.len() == 3, "kept {kept:?}");
    }

    #[test]
    fn a_triangles_angle_and_its_spread() {
        let (angle, spread) = triangle_angle((3.0, 0.01), (4.0, 0.01), (5.0, 0.01));
        assert!((angle - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(spread > 0.0 && spread < 0.01, "{spread}");
    }
}
