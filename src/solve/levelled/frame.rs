use super::prelude::*;

/// Node `i`'s world yaw from its own bearings of placed peers (`None` without any).
pub(super) fn wahba_yaw(bearings: &[Obs], own: &[usize], leveling: &[Mat3], est: &Estimate, i: usize) -> Option<f64> {
    let xi = est.x[i]?;
    let pairs: Vec<BearingPair> = own
        .iter()
        .filter_map(|&k| {
            let b = &bearings[k];
            let d = est.x[b.j]? - xi;
            let dn = d.norm();
            (dn > 1e-6).then(|| BearingPair {
                u_body: b.u_body,
                d_world: d / dn,
                weight: 1.0 / (b.std_rad * b.std_rad),
            })
        })
        .collect();
    wahba(&pairs, Some(&leveling[i])).map(|r| yaw_of(&r, &leveling[i]))
}

/// The yaw of a rotation `Rz(yaw)·leveling`.
pub(super) fn yaw_of(r: &Mat3, leveling: &Mat3) -> f64 {
    let m = r * leveling.transpose();
    m[(1, 0)].atan2(m[(0, 0)])
}

/// Moves each grown component onto its anchors (yaw and translation, each anchor weighed by
/// its survey σ: a hard one as if to a tenth of a millimetre); returns which components are
/// anchored (two or more anchors placed). Hard anchors are held from now on; soft ones stay
/// free, held to their surveyed position by a prior in the refinement.
pub(super) fn anchor_gauge(net: &Network, comp: &[usize], ncomp: usize, est: &mut Estimate) -> Vec<bool> {
    // (from, to, weight) per component
    let mut pairs: Vec<(Vec<Vec3>, Vec<Vec3>, Vec<f64>)> = vec![(Vec::new(), Vec::new(), Vec::new()); ncomp];
    let mut hard: Vec<Vec<usize>> = vec![Vec::new(); ncomp];
    // in node order (the map's order varies between processes, and so would Kabsch's sums)
    let mut anchors: Vec<(&usize, &crate::model::network::Anchor)> = net.anchors.iter().collect();
    anchors.sort_by_key(|(&i, _)| i);
    for (&i, a) in anchors {
        if comp[i] == usize::MAX {
            continue;
        }
        if let Some(x) = est.x[i] {
            pairs[comp[i]].0.push(x);
            pairs[comp[i]].1.push(a.position);
            pairs[comp[i]].2.push(1.0 / a.std_m.max(1e-4).powi(2));
            if a.std_m == 0.0 {
                hard[comp[i]].push(i);
            }
        }
    }
    let motion: Vec<Option<crate::model::geometry::RigidMotion>> = pairs
        .iter()
        .zip(&hard)
        .map(|((from, to, w), hard)| {
            // hard anchors alone weigh alike
            let weights = (w.len() > hard.len()).then_some(&w[..]);
            (from.len() >= 2).then(|| kabsch(from, to, weights, true))
        })
        .collect();
    for i in 0..net.node_count() {
        let c = comp[i];
        if c == usize::MAX {
            continue;
        }
        let Some(m) = &motion[c] else { continue };
        if let Some(x) = est.x[i] {
            est.x[i] = Some(m.apply(&x));
        }
        let dyaw = m.rotation[(1, 0)].atan2(m.rotation[(0, 0)]);
        if let Some(y) = est.yaw[i] {
            est.yaw[i] = Some(crate::model::geometry::wrap_angle(y + dyaw));
        }
    }
    // the gauge of the others: their first placed node (and its yaw, when it has one)
    let mut held = vec![false; ncomp];
    for i in 0..net.node_count() {
        est.hold_x[i] = false;
        est.hold_yaw[i] = false;
        let c = comp[i];
        if c != usize::MAX && motion[c].is_none() && !held[c] && est.x[i].is_some() && est.yaw[i].is_some() {
            est.hold_x[i] = true;
            est.hold_yaw[i] = true;
            held[c] = true;
        }
    }
    for i in 0..net.node_count() {
        let c = comp[i];
        if c != usize::MAX && motion[c].is_none() && !held[c] && est.x[i].is_some() {
            est.hold_x[i] = true;
            held[c] = true;
        }
    }
    for (c, hs) in hard.iter().enumerate() {
        if motion[c].is_some() {
            for &i in hs {
                est.x[i] = Some(net.anchors[&i].position);
                est.hold_x[i] = true;
            }
        }
    }
    motion.iter().map(Option::is_some).collect()
}
