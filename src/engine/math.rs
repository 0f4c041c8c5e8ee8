//! Small numerical helpers shared by the contact laws.

use glam::DVec3;

/// Sign with `sgn(0) = 0`, as local damping needs (Rust's `f64::signum(0.0)` is 1).
#[inline(always)]
pub fn sgn0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The rotation a contact plane undergoes in one step, applied to stored shear vectors.
///
/// Two steps, as PFC does: first the smallest rotation that takes the old normal onto the
/// new one, then a rotation about the new normal by the mean spin's normal component times dt.
/// Both rotations are exact (no small-angle approximation), so a rigid turn of 360 degrees
/// brings a stored vector back to where it started and keeps its length to round-off.
#[derive(Clone, Copy, Debug)]
pub struct PlaneRotation {
    /// `n_old x n_new` (its length is the sine of the tilt angle).
    c: DVec3,
    /// `1 / (1 + n_old . n_new)`; zero when there is no tilt.
    k: f64,
    /// `n_old . n_new`
    d: f64,
    /// New normal (unit).
    n: DVec3,
    /// cos and sin of the twist angle about `n`.
    cos_t: f64,
    sin_t: f64,
    tilt: bool,
    twist: bool,
}

impl PlaneRotation {
    /// The identity (first step of a contact).
    #[inline(always)]
    pub fn identity(n: DVec3) -> Self {
        Self {
            c: DVec3::ZERO,
            k: 0.0,
            d: 1.0,
            n,
            cos_t: 1.0,
            sin_t: 0.0,
            tilt: false,
            twist: false,
        }
    }

    /// Rotation from unit normal `n_old` to unit normal `n_new`, then a twist of `angle`
    /// radians about `n_new`.
    #[inline(always)]
    pub fn new(n_old: DVec3, n_new: DVec3, angle: f64) -> Self {
        let c = n_old.cross(n_new);
        let d = n_old.dot(n_new);
        let tilt = c != DVec3::ZERO && d > -1.0 + 1e-12;
        let (sin_t, cos_t) = small_sin_cos(angle);
        // 1 / (1 + d) = 0.5 / (1 - u) with u = (1 - d) / 2, by its series for small tilts.
        let u = 0.5 * (1.0 - d);
        let k = if !tilt {
            0.0
        } else if u < 1e-4 {
            0.5 * (1.0 + u * (1.0 + u * (1.0 + u * (1.0 + u))))
        } else {
            1.0 / (1.0 + d)
        };
        Self {
            c,
            k,
            d,
            n: n_new,
            cos_t,
            sin_t,
            tilt,
            twist: angle != 0.0,
        }
    }

    /// Apply both rotations to a vector.
    #[inline(always)]
    pub fn apply(&self, v: DVec3) -> DVec3 {
        let mut v = v;
        if self.tilt {
            // Rodrigues without trigonometry: R v = d v + c x v + c (c . v) / (1 + d).
            v = self.d * v + self.c.cross(v) + self.c * (self.c.dot(v) * self.k);
        }
        if self.twist {
            let n = self.n;
            let vn = n * n.dot(v);
            let vp = v - vn;
            v = vn + vp * self.cos_t + n.cross(vp) * self.sin_t;
        }
        v
    }

    /// Apply both rotations to a vector known to lie in the old contact plane, and return
    /// the result projected onto the new plane (the stored shear force and moments).
    #[inline(always)]
    pub fn apply_in_plane(&self, v: DVec3) -> DVec3 {
        let mut v = v;
        if self.tilt {
            v = self.d * v + self.c.cross(v) + self.c * (self.c.dot(v) * self.k);
        }
        let n = self.n;
        // Remove the round-off component along the new normal, then twist within the plane.
        v -= n * n.dot(v);
        if self.twist {
            v = v * self.cos_t + n.cross(v) * self.sin_t;
        }
        v
    }
}

/// `(sin x, cos x)`, by a short series for the small angles of one time step.
#[inline(always)]
pub fn small_sin_cos(x: f64) -> (f64, f64) {
    if x.abs() < 2e-3 {
        let x2 = x * x;
        // Truncation errors ~x^7/5040 and x^8/40320: below 1e-22 at |x| < 2e-3.
        let s =
            x * (1.0 - x2 * (1.0 / 6.0) * (1.0 - x2 * (1.0 / 20.0) * (1.0 - x2 * (1.0 / 42.0))));
        let c = 1.0 - x2 * 0.5 * (1.0 - x2 * (1.0 / 12.0) * (1.0 - x2 * (1.0 / 30.0)));
        (s, c)
    } else {
        x.sin_cos()
    }
}

/// Remove the component of `v` along unit `n`.
#[inline(always)]
pub fn tangential(v: DVec3, n: DVec3) -> DVec3 {
    v - n * n.dot(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sgn0_of_zero_is_zero() {
        assert_eq!(sgn0(0.0), 0.0);
        assert_eq!(sgn0(-0.0), 0.0);
        assert_eq!(sgn0(2.0), 1.0);
        assert_eq!(sgn0(-1e-300), -1.0);
    }

    #[test]
    fn small_sin_cos_matches_libm() {
        for &x in &[0.0, 1e-9, 1e-5, -3e-4, 1.9e-3, -1.99e-3] {
            let (s, c) = small_sin_cos(x);
            assert!((s - f64::sin(x)).abs() <= 1e-18, "{x}");
            assert!((c - f64::cos(x)).abs() <= 1e-16, "{x}");
        }
    }

    #[test]
    fn plane_rotation_takes_old_normal_to_new() {
        let a = DVec3::new(1.0, 2.0, 3.0).normalize();
        let b = DVec3::new(1.1, 1.9, 3.05).normalize();
        let r = PlaneRotation::new(a, b, 0.0);
        assert!((r.apply(a) - b).length() < 1e-15);
        let v = DVec3::new(0.3, -0.7, 0.2);
        assert!((r.apply(v).length() - v.length()).abs() < 1e-15);
    }
}
