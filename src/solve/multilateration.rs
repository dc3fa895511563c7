/// Gauss–Newton multilateration from `(neighbour position, range, σ)`: starts at the
/// weighted centroid offset up and down (the mirror ambiguity of near-planar neighbours) and
/// sideways; returns the best position and its RMS whitened residual.
use crate::model::geometry::{Mat3, Vec3};

pub(crate) fn multilaterate(nb: &[(Vec3, f64, f64)]) -> (Vec3, f64) {
    let c = nb.iter().map(|p| p.0).sum::<Vec3>() / nb.len().max(1) as f64;
    let spread = nb.iter().map(|p| p.1).sum::<f64>() / nb.len().max(1) as f64;
    let mut best = (c, f64::INFINITY);
    for off in
        [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0), Vec3::new(1.0, 0.0, 0.2), Vec3::new(-0.5, 0.8, -0.2)]
    {
        let mut x = c + off * (0.5 * spread);
        for _ in 0..30 {
            let mut h = Mat3::identity() * 1e-9;
            let mut g = Vec3::zeros();
            for (p, r, s) in nb {
                let v = x - p;
                let d = v.norm().max(1e-9);
                let u = v / d;
                let w = 1.0 / (s * s);
                h += w * u * u.transpose();
                g += w * u * (d - r);
            }
            let Some(hi) = (h + Mat3::identity() * (1e-6 * h.trace())).try_inverse() else { break };
            let step = hi * g;
            x -= step;
            if step.norm() < 1e-7 {
                break;
            }
        }
        let rms = (nb.iter().map(|(p, r, s)| (((x - p).norm() - r) / s).powi(2)).sum::<f64>() / nb.len().max(1) as f64)
            .sqrt();
        if rms < best.1 {
            best = (x, rms);
        }
    }
    best
}
