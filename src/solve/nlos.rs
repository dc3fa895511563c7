//! Which ranges are NLOS, learnt from the data rather than taken from the radios' flags.
//!
//! A range measured through an obstruction is longer than the distance by a positive bias; where
//! most links are NLOS and the radios' LOS flags are right only part of the time, neither the
//! flags nor the σ they imply can be trusted. After a first solve the residuals `e = r − d`
//! (measured less solved distance) of the edges are modelled as a mixture: LOS `N(0, σ_L²)` and
//! NLOS `N(0, σ_N²) ⊛ Exp(μ)` (an exponentially distributed bias, the exponentially modified
//! Gaussian), with the share `q` of NLOS links. The radios' flags enter as evidence whose
//! reliability is learnt too: `P(flag NLOS | NLOS)` and `P(flag LOS | LOS)` are fitted with the
//! rest, so flags that are right half the time carry no weight. EM fits `q, σ_L, σ_N, μ` and the
//! flags' reliability; each edge's posterior `w` then says which model it follows in the next
//! solve: NLOS edges get `σ_N` and the one-sided cost of a bias of mean `μ` (see
//! `RobustKernel::range`), LOS edges `σ_L`.

use crate::model::network::Network;
use crate::solve::report::PriorPose;
use serde::{Deserialize, Serialize};

/// Settings of the NLOS model (`[nlos]` in the solver config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct NlosModelConfig {
    /// Fit the model after a cold solve and solve again with it.
    pub fit: bool,
    /// Networks with fewer edges than this are left as they are (too few to fit).
    pub min_edges: usize,
    /// The model is used only where it finds at least this share of NLOS links...
    pub min_share: f64,
    /// ...whose bias mean is at least this many LOS σ (a mixture that does not separate is
    /// noise, not NLOS)...
    pub min_separation: f64,
    /// ...and where the radios' flags are not already right this often, both ways (where they
    /// are, the flags and the σ the radios report are the better evidence).
    pub trusted_flags: f64,
}

impl Default for NlosModelConfig {
    fn default() -> Self {
        Self { fit: false, min_edges: 30, min_share: 0.1, min_separation: 1.5, trusted_flags: 0.85 }
    }
}

/// The fitted mixture.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NlosModel {
    /// Share of the links that are NLOS.
    pub share: f64,
    pub los_std_m: f64,
    pub nlos_std_m: f64,
    pub bias_mean_m: f64,
    /// `P(flag NLOS | NLOS)`, `P(flag LOS | LOS)`: how far the radios' flags are to be believed.
    pub flag_nlos_right: f64,
    pub flag_los_right: f64,
    /// Per edge, the posterior probability that it is NLOS (NaN where an end was not solved).
    #[serde(skip)]
    pub posterior: Vec<f64>,
}

/// The standard normal density and distribution.
fn phi(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

fn big_phi(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

/// The complementary error function, to ~1.2e-7 (Numerical Recipes' Chebyshev fit).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The density of `N(0, σ²) ⊛ Exp(μ)` at `e`.
fn exgauss(e: f64, s: f64, mu: f64) -> f64 {
    let lambda = 1.0 / mu;
    let arg = 0.5 * (s * lambda).powi(2) - e * lambda;
    // for a large exponent the product underflows: use the normal tail's asymptote
    let z = e / s - s * lambda;
    if arg > 600.0 {
        return phi(e / s) / s * (1.0 / (-z)).min(1e300) * lambda;
    }
    lambda * arg.exp() * big_phi(z)
}

/// Fits the mixture to the residuals of `net`'s edges at `poses` (indexed like `net.ids`).
pub fn fit(net: &Network, poses: &[Option<PriorPose>], cfg: &NlosModelConfig) -> Option<NlosModel> {
    let residual: Vec<Option<f64>> = net
        .edges
        .iter()
        .map(|e| {
            let (a, b) = (poses.get(e.a).copied().flatten()?, poses.get(e.b).copied().flatten()?);
            Some(e.range_m - (b.position - a.position).norm())
        })
        .collect();
    let used: Vec<(usize, f64, Option<bool>)> =
        residual.iter().enumerate().filter_map(|(k, r)| r.map(|r| (k, r, net.edges[k].los.map(|los| !los)))).collect();
    if used.len() < cfg.min_edges {
        return None;
    }
    // a start: the LOS spread from the residuals' lower half, the bias from the upper
    let mut sorted: Vec<f64> = used.iter().map(|u| u.1).collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let mad = {
        let mut d: Vec<f64> = sorted.iter().map(|e| (e - median).abs()).collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2] / 0.6745
    };
    let (mut q, mut sl, mut sn, mut mu) =
        (0.5, mad.max(1e-3), mad.max(1e-3), (sorted[3 * sorted.len() / 4] - median).max(mad).max(1e-3));
    let (mut fn_right, mut fl_right) = (0.7, 0.7);
    let mut w = vec![0.5; used.len()];
    for _ in 0..50 {
        // E: each edge's posterior, the flag as evidence of learnt reliability
        for (k, &(_, e, flag_nlos)) in used.iter().enumerate() {
            let (mut ln, mut ll) = (q * exgauss(e, sn, mu), (1.0 - q) * phi(e / sl) / sl);
            match flag_nlos {
                Some(true) => {
                    ln *= fn_right;
                    ll *= 1.0 - fl_right;
                }
                Some(false) => {
                    ln *= 1.0 - fn_right;
                    ll *= fl_right;
                }
                None => {}
            }
            w[k] = if ln + ll > 0.0 {
                ln / (ln + ll)
            } else if e > 0.0 {
                1.0
            } else {
                0.0
            };
        }
        // M: the share, the spreads and the bias, and the flags' reliability
        let wn: f64 = w.iter().sum();
        let wl = used.len() as f64 - wn;
        if wn < 1.0 || wl < 1.0 {
            break;
        }
        q = (wn / used.len() as f64).clamp(0.01, 0.99);
        sl = (used.iter().zip(&w).map(|(u, w)| (1.0 - w) * u.1 * u.1).sum::<f64>() / wl).sqrt().max(1e-3);
        let mean_n = used.iter().zip(&w).map(|(u, w)| w * u.1).sum::<f64>() / wn;
        let var_n = used.iter().zip(&w).map(|(u, w)| w * (u.1 - mean_n).powi(2)).sum::<f64>() / wn;
        mu = mean_n.max(0.5 * sl).max(1e-3);
        sn = (var_n - mu * mu).max((0.5 * sl).powi(2)).sqrt();
        let flagged = |want: bool, weight: &dyn Fn(f64) -> f64| {
            let (mut right, mut all) = (0.0, 0.0);
            for (u, &wk) in used.iter().zip(&w) {
                if let Some(f) = u.2 {
                    all += weight(wk);
                    right += if f == want { weight(wk) } else { 0.0 };
                }
            }
            if all > 0.0 {
                (right / all).clamp(0.05, 0.95)
            } else {
                0.5
            }
        };
        fn_right = flagged(true, &|wk| wk);
        fl_right = flagged(false, &|wk| 1.0 - wk);
    }
    let mut posterior = vec![f64::NAN; net.edges.len()];
    for (k, &(e, ..)) in used.iter().enumerate() {
        posterior[e] = w[k];
    }
    let model = NlosModel {
        share: q,
        los_std_m: sl,
        nlos_std_m: sn,
        bias_mean_m: mu,
        flag_nlos_right: fn_right,
        flag_los_right: fl_right,
        posterior,
    };
    let flags_trusted = model.flag_nlos_right >= cfg.trusted_flags && model.flag_los_right >= cfg.trusted_flags;
    (model.share >= cfg.min_share && model.bias_mean_m >= cfg.min_separation * model.los_std_m && !flags_trusted)
        .then_some(model)
}

/// `net` as the model sees it: each solved edge's σ the spread of the model it follows, and an
/// edge whose posterior is over a half marked NLOS in every report (what the one-sided cost of
/// `nlos_bias_prior_m` keys on); the rest unflagged. Edges the fit did not see keep theirs.
pub fn apply(net: &mut Network, model: &NlosModel) {
    for (e, &w) in net.edges.iter_mut().zip(&model.posterior) {
        if w.is_nan() {
            continue;
        }
        if w > 0.5 {
            e.range_std_m = model.nlos_std_m;
            e.nlos_reports = e.reports.max(1);
        } else {
            e.range_std_m = model.los_std_m;
            e.nlos_reports = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exgaussian_integrates_to_one_and_erfc_is_right() {
        let (s, mu) = (0.3, 0.5);
        let de = 0.001;
        let total: f64 = (-3000..12000).map(|k| exgauss(k as f64 * de, s, mu) * de).sum();
        assert!((total - 1.0).abs() < 1e-3, "{total}");
        assert!((erfc(0.5) - 0.479_500_122).abs() < 1e-6);
        assert!((erfc(-1.0) - 1.842_700_793).abs() < 1e-6);
        assert!((big_phi(0.0) - 0.5).abs() < 1e-7);
    }
}
