//! Robust kernels for iteratively reweighted least squares.
//!
//! For a whitened residual norm `s` (in standard deviations) a kernel ρ(s) replaces s²/2;
//! IRLS uses the weight `w(s) = ρ'(s)/s`:
//! * Huber: ρ = s²/2 for s ≤ δ, δ(s − δ/2) beyond; w = min(1, δ/s).
//! * Pseudo-Huber (as in Fang et al.): ρ = δ²(√(1 + (s/δ)²) − 1); w = 1/√(1 + (s/δ)²).
//! * Cauchy (redescending: an outlier's pull ψ(s) = s·w(s) falls to zero as s grows):
//!   ρ = (δ²/2) ln(1 + (s/δ)²); w = 1/(1 + (s/δ)²).

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobustKernel {
    #[default]
    None,
    Huber,
    PseudoHuber,
    Cauchy,
}

impl std::str::FromStr for RobustKernel {
    type Err = String;

    /// `none`, `huber` or `pseudo-huber` (the names of the solver config).
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Self::None),
            "huber" => Ok(Self::Huber),
            "pseudo-huber" => Ok(Self::PseudoHuber),
            "cauchy" => Ok(Self::Cauchy),
            _ => Err(format!("unknown robust kernel '{s}' (known: none, huber, pseudo-huber, cauchy)")),
        }
    }
}

impl RobustKernel {
    /// IRLS weight for a whitened residual norm `s` with threshold `delta`.
    pub fn weight(self, s: f64, delta: f64) -> f64 {
        match self {
            Self::None => 1.0,
            Self::Huber => {
                if s <= delta {
                    1.0
                } else {
                    delta / s
                }
            }
            Self::PseudoHuber => 1.0 / (1.0 + (s / delta).powi(2)).sqrt(),
            Self::Cauchy => 1.0 / (1.0 + (s / delta).powi(2)),
        }
    }
    /// ρ and IRLS weight of a whitened range residual `res` = (predicted − measured)/σ. With
    /// `one_sided = Some(κ)` (an NLOS range: the distance plus a positive bias, exponential a
    /// priori with mean μ, κ = σ/μ) a range measured longer than predicted by more than κσ
    /// costs linearly, κ(−res) − κ²/2: the MAP cost once the bias is minimised out. Otherwise,
    /// and on the short side, the kernel.
    pub fn range(self, res: f64, delta: f64, one_sided: Option<f64>) -> (f64, f64) {
        match one_sided {
            Some(k) if -res > k => (k * (-res) - 0.5 * k * k, k / (-res)),
            _ => (self.cost(res.abs(), delta), self.weight(res.abs(), delta)),
        }
    }
    /// ρ(s), the cost that replaces s²/2.
    pub fn cost(self, s: f64, delta: f64) -> f64 {
        match self {
            Self::None => 0.5 * s * s,
            Self::Huber => {
                if s <= delta {
                    0.5 * s * s
                } else {
                    delta * (s - 0.5 * delta)
                }
            }
            Self::PseudoHuber => delta * delta * ((1.0 + (s / delta).powi(2)).sqrt() - 1.0),
            Self::Cauchy => 0.5 * delta * delta * (1.0 + (s / delta).powi(2)).ln(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_one_sided_range_cost_is_continuous_and_its_weight_its_slope() {
        let k = RobustKernel::Huber;
        for res in [-5.0, -1.3, -0.61, -0.2, 0.4, 3.0] {
            let h = 1e-6;
            let c = |r: f64| k.range(r, 2.0, Some(0.6)).0;
            let slope = (c(res + h) - c(res - h)) / (2.0 * h);
            assert!((slope / res - k.range(res, 2.0, Some(0.6)).1).abs() < 1e-6, "at {res}");
        }
        // continuous at the threshold, and gentler than the kernel on the long side only
        assert!((k.range(-0.6 - 1e-9, 2.0, Some(0.6)).0 - k.range(-0.6 + 1e-9, 2.0, Some(0.6)).0).abs() < 1e-6);
        assert!(k.range(-3.0, 2.0, Some(0.6)).0 < k.range(-3.0, 2.0, None).0);
        assert_eq!(k.range(3.0, 2.0, Some(0.6)), k.range(3.0, 2.0, None));
    }

    #[test]
    fn weight_is_derivative_over_s() {
        for k in [RobustKernel::None, RobustKernel::Huber, RobustKernel::PseudoHuber, RobustKernel::Cauchy] {
            for s in [0.3, 1.0, 2.5, 9.0] {
                let h = 1e-6;
                let d = (k.cost(s + h, 1.5) - k.cost(s - h, 1.5)) / (2.0 * h);
                assert!((d / s - k.weight(s, 1.5)).abs() < 1e-6, "{k:?} at {s}");
            }
        }
    }
}
