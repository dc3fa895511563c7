//! How well a map agrees with its own measurements, per subgraph: what a user without the truth
//! can read of a solve. Every range between two placed nodes of one subgraph gives the residual
//! `|‖xᵢ − xⱼ‖ − r| / σ`, every bearing whose observer has a rotation the angle between its
//! turned direction and the direction to the peer, over its σ. A map in its right basin has a
//! median near 0.7 (the median of |N(0, 1)|) and few residuals beyond 3 σ (0.3 % of Gaussian
//! ones, more where NLOS ranges or wrong angles remain); a fold, a mirrored group or a twisted
//! subgraph shows as a median well above 1 and a large share beyond 3 σ.

use crate::model::network::Network;
use crate::solve::report::Solution;
use serde::Serialize;

/// One subgraph's residuals over their σ (ranges and bearings together).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Health {
    /// How many residuals were measured.
    pub residuals: usize,
    /// Their median, in σ (0 where there are none).
    pub median_sigma: f64,
    /// The share of them beyond 3 σ.
    pub beyond_3_sigma: f64,
}

impl Health {
    /// Of normalised residuals (each already over its σ).
    pub fn of_residuals(mut r: Vec<f64>) -> Self {
        if r.is_empty() {
            return Self::default();
        }
        r.sort_by(f64::total_cmp);
        let beyond = r.iter().filter(|&&x| x > 3.0).count();
        Self { residuals: r.len(), median_sigma: r[(r.len() - 1) / 2], beyond_3_sigma: beyond as f64 / r.len() as f64 }
    }
}

/// Fills each component report's `health` from `sol`'s poses and `net`'s measurements (the
/// ones the solve used: after the bearing checks); returns how many bearings are beyond
/// `downweight_sigma` (those the robust kernel of that threshold down-weights).
pub fn assess(net: &Network, sol: &mut Solution, downweight_sigma: f64) -> usize {
    let mut downweighted = 0;
    let n = net.node_count();
    let mut at = vec![None; n];
    for p in &sol.poses {
        if p.node < n {
            at[p.node] = Some(p);
        }
    }
    let mut by_subgraph: std::collections::HashMap<usize, Vec<f64>> = std::collections::HashMap::new();
    for e in &net.edges {
        let (Some(pa), Some(pb)) = (at[e.a], at[e.b]) else { continue };
        if pa.subgraph != pb.subgraph {
            continue;
        }
        let r = by_subgraph.entry(pa.subgraph).or_default();
        let d = pb.position - pa.position;
        let dist = d.norm();
        if e.range_std_m > 0.0 {
            r.push((dist - e.range_m).abs() / e.range_std_m);
        }
        if dist < 1e-9 {
            continue;
        }
        for (p, b, toward) in [(pa, e.bearing_ab, d), (pb, e.bearing_ba, -d)] {
            let (Some(rot), Some(b)) = (p.rotation, b) else { continue };
            if b.std_rad > 0.0 {
                let error = crate::solve::bearings::bearing_error(&rot, &b.u_body, &(toward / dist));
                r.push(error / b.std_rad);
                downweighted += usize::from(error / b.std_rad > downweight_sigma);
            }
        }
    }
    for c in &mut sol.report.components {
        c.health = by_subgraph.remove(&c.id).map(Health::of_residuals).unwrap_or_default();
    }
    downweighted
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_of_residuals() {
        let h = Health::of_residuals(vec![0.5, 4.0, 0.2, 1.0, 10.0]);
        assert_eq!(h.residuals, 5);
        assert_eq!(h.median_sigma, 1.0);
        assert!((h.beyond_3_sigma - 0.4).abs() < 1e-12);
        assert_eq!(Health::of_residuals(vec![]), Health::default());
    }
}
