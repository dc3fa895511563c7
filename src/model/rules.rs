//! The rules every measured value obeys, wherever it comes from: the interchange parser
//! ([`super::format`]) and the wire decoder ([`crate::protocol::validate`]) both apply these, so a
//! value a file may not carry cannot arrive over the network either.

use super::format::RecordErrorKind;
use std::f64::consts::{FRAC_PI_2, PI};

/// The smallest standard deviation a measurement may claim (m or rad): a σ below it would give
/// its residual a weight (1/σ²) beyond what a double holds once squared again in the normal
/// equations (`range_std_m: 1e-200` made an infinite weight and a NaN edge).
pub const MIN_STD: f64 = 1e-6;
/// The largest coordinate or range accepted (m): 10,000 km.
pub const MAX_METRES: f64 = 1e7;
/// How far past ±π/2 an elevation may be and still be read, clamped (a device rounding ±π/2 to
/// ±1.5708); beyond, it is an error.
pub const ANGLE_ROUNDING_RAD: f64 = 1e-5;

/// A finite number.
pub fn finite(v: f64) -> Result<f64, RecordErrorKind> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(RecordErrorKind::NonFinite)
    }
}

/// A coordinate or a time: finite, within ±[`MAX_METRES`].
pub fn coordinate(v: f64) -> Result<f64, RecordErrorKind> {
    let v = finite(v)?;
    if v.abs() > MAX_METRES {
        return Err(RecordErrorKind::TooLarge { max: MAX_METRES, value: v });
    }
    Ok(v)
}

/// A measured distance: finite, > 0, at most [`MAX_METRES`].
pub fn range_m(v: f64) -> Result<f64, RecordErrorKind> {
    let v = finite(v)?;
    if v <= 0.0 {
        return Err(RecordErrorKind::NotPositive(v));
    }
    coordinate(v)
}

/// A measurement's standard deviation: finite, > 0 and at least [`MIN_STD`].
pub fn std(v: f64) -> Result<f64, RecordErrorKind> {
    let v = finite(v)?;
    if v <= 0.0 {
        return Err(RecordErrorKind::NotPositive(v));
    }
    if v < MIN_STD {
        return Err(RecordErrorKind::TooSmall { min: MIN_STD, value: v });
    }
    coordinate(v)
}

/// An anchor's standard deviation: 0 (a hard anchor) or a measurement's [`std`].
pub fn anchor_std(v: f64) -> Result<f64, RecordErrorKind> {
    let v = finite(v)?;
    if v < 0.0 {
        return Err(RecordErrorKind::Negative(v));
    }
    if v == 0.0 {
        return Ok(0.0);
    }
    std(v)
}

/// An azimuth, roll or yaw: in (−π, π].
pub fn azimuth(v: f64) -> Result<f64, RecordErrorKind> {
    let v = finite(v)?;
    if !(v > -PI && v <= PI) {
        return Err(RecordErrorKind::OutOfInterval { interval: "(-pi, pi]", value: v });
    }
    Ok(v)
}

/// An elevation or pitch: in [−π/2, π/2]; a value within [`ANGLE_ROUNDING_RAD`] past either end
/// is clamped to it (`true` with the value when it was).
pub fn elevation(v: f64) -> Result<(f64, bool), RecordErrorKind> {
    let v = finite(v)?;
    if (-FRAC_PI_2..=FRAC_PI_2).contains(&v) {
        return Ok((v, false));
    }
    if v.abs() <= FRAC_PI_2 + ANGLE_ROUNDING_RAD {
        return Ok((v.signum() * FRAC_PI_2, true));
    }
    Err(RecordErrorKind::OutOfInterval { interval: "[-pi/2, pi/2]", value: v })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rule_takes_the_good_and_names_the_bad() {
        assert_eq!(range_m(3.0), Ok(3.0));
        assert_eq!(range_m(0.0), Err(RecordErrorKind::NotPositive(0.0)));
        assert_eq!(range_m(f64::NAN), Err(RecordErrorKind::NonFinite));
        assert!(matches!(range_m(1e9), Err(RecordErrorKind::TooLarge { .. })));
        assert!(matches!(std(1e-200), Err(RecordErrorKind::TooSmall { .. })));
        assert_eq!(std(0.01), Ok(0.01));
        assert_eq!(anchor_std(0.0), Ok(0.0));
        assert!(anchor_std(-0.1).is_err() && anchor_std(1e-300).is_err());
        assert_eq!(azimuth(PI), Ok(PI));
        assert!(azimuth(-PI).is_err() && azimuth(f64::INFINITY).is_err());
        assert_eq!(elevation(FRAC_PI_2 + 4e-6), Ok((FRAC_PI_2, true)));
        assert_eq!(elevation(-0.3), Ok((-0.3, false)));
        assert!(elevation(1.6).is_err());
    }
}
