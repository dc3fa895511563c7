//! Frames, rotations and directions, exactly as `SPEC.md` defines them.
//!
//! * World frame: right-handed, metres, z up.
//! * Body frame: x along the array's boresight, y to its left, z up.
//! * Orientation `R = Rz(yaw) · Ry(pitch) · Rx(roll)` maps body vectors to world vectors.
//! * Direction of peer j seen by node i, in i's body frame:
//!   `u = Rᵢᵀ (pⱼ − pᵢ) / |pⱼ − pᵢ|`, `azimuth = atan2(u_y, u_x)` ∈ (−π, π],
//!   `elevation = asin(u_z)` ∈ [−π/2, π/2].

use nalgebra::{Matrix3, Rotation3, Vector3};
use std::f64::consts::PI;

pub type Vec3 = Vector3<f64>;
pub type Mat3 = Matrix3<f64>;

/// `Rz(yaw) · Ry(pitch) · Rx(roll)`.
pub fn rotation_from_ypr(yaw_rad: f64, pitch_rad: f64, roll_rad: f64) -> Mat3 {
    *Rotation3::from_euler_angles(roll_rad, pitch_rad, yaw_rad).matrix()
}

/// Inverse of [`rotation_from_ypr`]: returns `(yaw, pitch, roll)` in radians.
pub fn ypr_from_rotation(r: &Mat3) -> (f64, f64, f64) {
    let rot = Rotation3::from_matrix_unchecked(*r);
    let (roll, pitch, yaw) = rot.euler_angles();
    (yaw, pitch, roll)
}

/// `Rz(yaw)`.
pub fn rot_z(yaw_rad: f64) -> Mat3 {
    rotation_from_ypr(yaw_rad, 0.0, 0.0)
}

/// Unit vector of an azimuth/elevation pair (body frame).
pub fn direction_from_angles(azimuth_rad: f64, elevation_rad: f64) -> Vec3 {
    let (se, ce) = elevation_rad.sin_cos();
    let (sa, ca) = azimuth_rad.sin_cos();
    Vec3::new(ce * ca, ce * sa, se)
}

/// Azimuth in (−π, π] and elevation in [−π/2, π/2] of a (not necessarily unit) vector.
pub fn angles_from_direction(u: &Vec3) -> (f64, f64) {
    let n = u.norm();
    if n == 0.0 {
        return (0.0, 0.0);
    }
    let az = wrap_angle(u.y.atan2(u.x));
    let el = (u.z / n).clamp(-1.0, 1.0).asin();
    (az, el)
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut x = a.rem_euclid(2.0 * PI);
    if x > PI {
        x -= 2.0 * PI;
    }
    // rem_euclid maps −π to π already; guard the open end of the interval.
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// The closest rotation to `m` (polar decomposition via SVD), with det = +1.
pub fn nearest_rotation(m: &Mat3) -> Mat3 {
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Mat3::identity();
    };
    let mut d = Mat3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    u * d * v_t
}

/// A rigid motion `x ↦ R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidMotion {
    pub rotation: Mat3,
    pub translation: Vec3,
}

impl RigidMotion {
    pub fn identity() -> Self {
        Self { rotation: Mat3::identity(), translation: Vec3::zeros() }
    }
    pub fn apply(&self, p: &Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }
}

/// Kabsch: the rigid motion (no scale) that best maps `from` onto `to` in least squares.
/// With `yaw_only` the rotation is restricted to rotations about z.
/// Returns the identity translation-only fit for fewer than 2 points.
pub fn kabsch(from: &[Vec3], to: &[Vec3], weights: Option<&[f64]>, yaw_only: bool) -> RigidMotion {
    let n = from.len().min(to.len());
    if n == 0 {
        return RigidMotion::identity();
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let wsum: f64 = (0..n).map(w).sum();
    if wsum <= 0.0 {
        return RigidMotion::identity();
    }
    let cf = (0..n).map(|i| from[i] * w(i)).sum::<Vec3>() / wsum;
    let ct = (0..n).map(|i| to[i] * w(i)).sum::<Vec3>() / wsum;
    let mut h = Mat3::zeros();
    for i in 0..n {
        h += w(i) * (from[i] - cf) * (to[i] - ct).transpose();
    }
    let rotation = if n < 2 {
        Mat3::identity()
    } else if yaw_only {
        // maximise tr(Rz(θ)ᵀ-weighted cross-covariance) in the horizontal plane
        let s = h[(0, 1)] - h[(1, 0)];
        let c = h[(0, 0)] + h[(1, 1)];
        rot_z(s.atan2(c))
    } else {
        let svd = h.svd(true, true);
        match (svd.u, svd.v_t) {
            (Some(u), Some(v_t)) => {
                let mut d = Mat3::identity();
                if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
                    d[(2, 2)] = -1.0;
                }
                v_t.transpose() * d * u.transpose()
            }
            _ => Mat3::identity(),
        }
    };
    RigidMotion { rotation, translation: ct - rotation * cf }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ypr_round_trip() {
        for &(y, p, r) in &[(0.3, -0.2, 0.1), (-2.9, 0.5, -0.4), (1.0, 0.0, 0.0)] {
            let m = rotation_from_ypr(y, p, r);
            let (y2, p2, r2) = ypr_from_rotation(&m);
            assert!((y - y2).abs() < 1e-12 && (p - p2).abs() < 1e-12 && (r - r2).abs() < 1e-12);
        }
    }

    #[test]
    fn rotation_order_is_z_then_y_then_x() {
        let (y, p, r) = (0.4, 0.3, -0.2);
        let rz = Rotation3::from_axis_angle(&Vec3::z_axis(), y);
        let ry = Rotation3::from_axis_angle(&Vec3::y_axis(), p);
        let rx = Rotation3::from_axis_angle(&Vec3::x_axis(), r);
        let m = (rz * ry * rx).into_inner();
        assert!((m - rotation_from_ypr(y, p, r)).norm() < 1e-12);
    }

    /// SPEC's conventions on a hand-made example: node at the origin facing +y (yaw 90°),
    /// a peer at (0, 5, 5) is dead ahead and 45° up; a peer at (−3, 0, 0) is on its left.
    #[test]
    fn hand_made_angles() {
        let r = rotation_from_ypr(PI / 2.0, 0.0, 0.0);
        let u = r.transpose() * Vec3::new(0.0, 5.0, 5.0).normalize();
        let (az, el) = angles_from_direction(&u);
        assert!(az.abs() < 1e-12);
        assert!((el - PI / 4.0).abs() < 1e-12);
        let u = r.transpose() * Vec3::new(-3.0, 0.0, 0.0).normalize();
        let (az, el) = angles_from_direction(&u);
        assert!((az - PI / 2.0).abs() < 1e-12, "left is +azimuth, got {az}");
        assert!(el.abs() < 1e-12);
        let back = direction_from_angles(az, el);
        assert!((back - u).norm() < 1e-12);
    }

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn kabsch_recovers_motion() {
        let pts: Vec<Vec3> = (0..6).map(|i| Vec3::new(i as f64, (i * i) as f64 * 0.3, (i % 3) as f64)).collect();
        let m = RigidMotion { rotation: rotation_from_ypr(0.7, 0.2, -0.1), translation: Vec3::new(1.0, -2.0, 3.0) };
        let moved: Vec<Vec3> = pts.iter().map(|p| m.apply(p)).collect();
        let fit = kabsch(&pts, &moved, None, false);
        assert!((fit.rotation - m.rotation).norm() < 1e-9);
        assert!((fit.translation - m.translation).norm() < 1e-9);
        let m2 = RigidMotion { rotation: rot_z(-2.0), translation: Vec3::new(0.5, 0.0, 1.0) };
        let moved: Vec<Vec3> = pts.iter().map(|p| m2.apply(p)).collect();
        let fit = kabsch(&pts, &moved, None, true);
        assert!((fit.rotation - m2.rotation).norm() < 1e-9);
    }
}
