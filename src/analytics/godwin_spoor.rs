//! Godwin & Spoor's (1977) narrow tine ("Soil failure with narrow tines", J. Agric. Engng
//! Res. 22:213-228): above a critical depth the soil fails as a crescent, moving forward,
//! sideways and up; below it the soil flows sideways around the tine in horizontal planes.
//!
//! # Crescent (0 <= z <= d_cr, d_cr = min(d, d_c))
//! Reece's wedge ([`reece`](mod@super::reece)) with the effective width of the crescent
//! (Godwin, Spoor & Soomro 1984): w_eff = w + d_cr (m - (m - 1) / 3), m = r / d_cr,
//! r = d_cr (cot a + cot b) the forward rupture distance; the speed term uses
//! w + 0.6 d_cr (Wheeler & Godwin 1996):
//! F_cr = (gamma d_cr^2 N_gamma + c d_cr N_c + c_a d_cr N_ca + q d_cr N_q) w_eff
//!        + (gamma v^2 / g) N_a d_cr (w + 0.6 d_cr),
//! b minimising F_cr. Draft F_cr sin(a + delta), vertical F_cr cos(a + delta) (positive
//! downward, as in [`reece`](mod@super::reece)).
//!
//! # Lateral failure (d_c < z <= d)
//! Each slice dz of the tine face pushes the soil sideways as a plane-strain bearing-capacity
//! problem in the horizontal plane, with the overburden gamma z + q as its confining stress:
//! horizontal force per unit depth w [(gamma z + q) N_q,L + c N_c,L], with Prandtl's factors
//! N_q,L = e^(pi tan phi) tan^2(45 deg + phi / 2), N_c,L = (N_q,L - 1) cot phi (pi + 2 at
//! phi = 0). Tine-soil friction and adhesion are left out of this part, and it adds no
//! vertical force. Integrated from d_c to d.
//!
//! # The critical depth
//! `critical_depth_m` sets d_c directly. Left out, `critical_depth_rule` gives it:
//! - `aspect_ratio` (default): d_c = `critical_aspect_ratio` x w, default 6. Godwin & Spoor
//!   (1977) and Spoor & Godwin (1978) observed critical depths of about 5 to 7 tine widths
//!   for near-vertical tines in friable soil, deeper for lower rake angles and shallower in
//!   wet, plastic soil; 6 is our reading of that range, not a fitted value: set the ratio or
//!   d_c for other rakes and soils.
//! - `equal_rate`: OUR analytic stand-in for Godwin & Spoor's criterion (equal force per unit
//!   depth of the two mechanisms), computed with this module's Prandtl lateral factors
//!   rather than their deep-foundation ones: the depth where the rate of growth with depth
//!   of the crescent's static draft, dH_cr/dd, reaches the lateral failure's force per unit
//!   depth. Below it a deeper slice is cheaper to fail sideways, which gives a force
//!   plateau. With Prandtl's (surface, hence low) factors it gives much shallower critical
//!   depths than were observed (about 0.6 w for the study's soil), so it is a lower bound
//!   for d_c. If the rates never meet below 100 m there is no lateral failure.

use super::reece::{GRAVITY_M_S2, ReeceInput, WedgeFactors, minimise_beta, no_wedge, reece};
use crate::scenario::FieldError;
use crate::scenario::error::{in_range, in_range_open_low};
use crate::scenario::tools::field_path;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A narrow tine problem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NarrowTineInput {
    /// The soil, the tine (width, rake), its depth and speed (defaults of [`ReeceInput`]).
    pub wedge: ReeceInput,
    /// Critical depth d_c [m] (0 to 100); `None` (default): from `critical_depth_rule`.
    pub critical_depth_m: Option<f64>,
    /// How d_c is found when `critical_depth_m` is not set (default `aspect_ratio`).
    pub critical_depth_rule: CriticalDepthRule,
    /// d_c / w for the `aspect_ratio` rule [-] (default 6; 0 < x <= 1000).
    pub critical_aspect_ratio: f64,
}

impl Default for NarrowTineInput {
    fn default() -> Self {
        Self {
            wedge: ReeceInput::default(),
            critical_depth_m: None,
            critical_depth_rule: CriticalDepthRule::AspectRatio,
            critical_aspect_ratio: 6.0,
        }
    }
}

/// The rule for the critical depth when it is not set (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticalDepthRule {
    /// d_c = critical_aspect_ratio x w.
    #[default]
    AspectRatio,
    /// The depth where the crescent's draft grows as fast as lateral failure costs.
    EqualRate,
}

/// Where the critical depth of a result came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticalDepthSource {
    /// Given as `critical_depth_m`.
    Set,
    /// The `aspect_ratio` rule.
    AspectRatio,
    /// The `equal_rate` rule.
    EqualRate,
    /// The `equal_rate` rule, but the rates never meet (below 100 m): crescent failure at
    /// every depth.
    NotReached,
}

/// The result of [`narrow_tine`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NarrowTineResult {
    /// Critical depth d_c [m]; `None` when never reached.
    pub critical_depth_m: Option<f64>,
    /// How d_c was found.
    pub critical_depth_source: CriticalDepthSource,
    /// Depth of the crescent, min(d, d_c) [m].
    pub crescent_depth_m: f64,
    /// Failure-plane angle b of the crescent [deg].
    pub beta_deg: f64,
    /// m = r / d_cr = cot a + cot b [-].
    pub m: f64,
    /// Forward rupture distance r = d_cr (cot a + cot b) [m].
    pub rupture_distance_m: f64,
    /// Effective width w + d_cr (m - (m - 1) / 3) [m].
    pub effective_width_m: f64,
    /// Reece's factors at b.
    pub factors: WedgeFactors,
    /// Speed term on the crescent (gamma v^2 / g) N_a d_cr (w + 0.6 d_cr) [N].
    pub speed_term_n: f64,
    /// Total crescent force F_cr (static + speed) [N].
    pub crescent_force_n: f64,
    /// Crescent draft F_cr sin(a + delta) [N].
    pub crescent_draft_n: f64,
    /// Lateral-failure draft below d_c [N].
    pub lateral_draft_n: f64,
    /// N_q,L of the lateral failure [-].
    pub lateral_n_q: f64,
    /// N_c,L of the lateral failure [-].
    pub lateral_n_c: f64,
    /// Total draft, crescent + lateral [N], positive against travel.
    pub draft_n: f64,
    /// Vertical force F_cr cos(a + delta) [N], positive DOWNWARD on the tine.
    pub vertical_n: f64,
}

impl NarrowTineInput {
    /// Check every field; errors name the field as `field_prefix.name`.
    pub fn validate(&self, field_prefix: &str) -> Result<(), FieldError> {
        self.wedge.validate(&field_path(field_prefix, "wedge"))?;
        if let Some(dc) = self.critical_depth_m {
            in_range(
                &field_path(field_prefix, "critical_depth_m"),
                dc,
                0.0,
                100.0,
                "m",
            )?;
        }
        in_range_open_low(
            &field_path(field_prefix, "critical_aspect_ratio"),
            self.critical_aspect_ratio,
            0.0,
            1000.0,
            "",
        )?;
        Ok(())
    }
}

/// Prandtl's plane-strain bearing capacity factors (N_q, N_c) at friction `phi` [rad].
pub fn lateral_factors(phi: f64) -> (f64, f64) {
    if phi < 1e-9 {
        return (1.0, PI + 2.0);
    }
    let nq = (PI * phi.tan()).exp() * (0.25 * PI + 0.5 * phi).tan().powi(2);
    (nq, (nq - 1.0) / phi.tan())
}

/// The crescent's effective width [m] for tine width `w`, depth `d` and m = r / d.
pub fn effective_width_m(w: f64, d: f64, m: f64) -> f64 {
    w + d * (m - (m - 1.0) / 3.0)
}

/// The crescent at depth `d` (static part only when `with_speed` is false): the minimising
/// b [rad], its factors, m, and the force [N].
fn crescent(input: &ReeceInput, d: f64, with_speed: bool) -> Option<(f64, WedgeFactors, f64, f64)> {
    let cot_a = 1.0 / input.rake_deg.to_radians().tan();
    let w = input.width_m;
    let speed = if with_speed {
        input.inertia_n_m3()
    } else {
        0.0
    };
    let force = |b: f64| {
        input.factors(b).map(|n| {
            let m = cot_a + 1.0 / b.tan();
            input.static_force_per_width(&n, d) * effective_width_m(w, d, m)
                + speed * n.n_a * d * (w + 0.6 * d)
        })
    };
    let (b, f) = minimise_beta(force)?;
    let n = input.factors(b)?;
    Some((b, n, cot_a + 1.0 / b.tan(), f))
}

/// d(static crescent draft)/dd minus the lateral force per unit depth, at depth `d` [N/m].
fn rate_gap(input: &ReeceInput, d: f64, nq_l: f64, nc_l: f64) -> Option<f64> {
    let (_, n, m, _) = crescent(input, d, false)?;
    let w = input.width_m;
    let k = m - (m - 1.0) / 3.0;
    let s = input.static_force_per_width(&n, d);
    let s_d = 2.0 * input.gamma_n_m3 * d * n.n_gamma
        + input.cohesion_pa * n.n_c
        + input.adhesion_pa * n.n_ca
        + input.surcharge_pa * n.n_q;
    // Envelope theorem: at the minimising b the derivative is the partial at fixed b.
    let dh = (s_d * (w + d * k) + s * k) * (input.rake_deg + input.delta_deg).to_radians().sin();
    let lateral =
        w * ((input.gamma_n_m3 * d + input.surcharge_pa) * nq_l + input.cohesion_pa * nc_l);
    Some(dh - lateral)
}

/// The critical depth by the equal-rate rule [m]; `None` when not reached below 100 m.
fn critical_depth(input: &ReeceInput, nq_l: f64, nc_l: f64) -> Option<f64> {
    let mut lo = 1e-6;
    if rate_gap(input, lo, nq_l, nc_l)? >= 0.0 {
        return Some(0.0);
    }
    let mut hi = lo;
    loop {
        hi *= 1.5;
        if hi > 100.0 {
            return None;
        }
        if rate_gap(input, hi, nq_l, nc_l)? >= 0.0 {
            break;
        }
        lo = hi;
    }
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if rate_gap(input, mid, nq_l, nc_l)? >= 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
        if hi - lo < 1e-10 * hi {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

/// Solve the narrow tine: see the module docs.
///
/// Errors: an out-of-range input (named field), or no admissible failure plane.
pub fn narrow_tine(input: &NarrowTineInput) -> Result<NarrowTineResult, FieldError> {
    input.validate("")?;
    let t = &input.wedge;
    let (nq_l, nc_l) = lateral_factors(t.phi_deg.to_radians());
    let (dc, source) = match (input.critical_depth_m, input.critical_depth_rule) {
        (Some(dc), _) => (Some(dc), CriticalDepthSource::Set),
        (None, CriticalDepthRule::AspectRatio) => (
            Some(input.critical_aspect_ratio * t.width_m),
            CriticalDepthSource::AspectRatio,
        ),
        (None, CriticalDepthRule::EqualRate) => match critical_depth(t, nq_l, nc_l) {
            Some(dc) => (Some(dc), CriticalDepthSource::EqualRate),
            None => (None, CriticalDepthSource::NotReached),
        },
    };
    let d = t.depth_m;
    let d_cr = dc.map_or(d, |dc| dc.min(d));
    let w = t.width_m;
    let ad = (t.rake_deg + t.delta_deg).to_radians();
    let (beta, factors, m, f_cr, speed) = if d_cr > 0.0 {
        let (b, n, m, f) = crescent(t, d_cr, true).ok_or_else(|| no_wedge("wedge.rake_deg", t))?;
        let speed =
            t.gamma_n_m3 * t.speed_m_s.powi(2) / GRAVITY_M_S2 * n.n_a * d_cr * (w + 0.6 * d_cr);
        (b, n, m, f, speed)
    } else {
        // No crescent: report the wide-blade wedge's angle for reference.
        let r = reece(t).map_err(|_| no_wedge("wedge.rake_deg", t))?;
        let b = r.beta_deg.to_radians();
        let n = t.factors(b).ok_or_else(|| no_wedge("wedge.rake_deg", t))?;
        let m = 1.0 / t.rake_deg.to_radians().tan() + 1.0 / b.tan();
        (b, n, m, 0.0, 0.0)
    };
    let lateral = match dc {
        Some(dc) if d > dc => {
            w * (0.5 * t.gamma_n_m3 * nq_l * (d * d - dc * dc)
                + (t.surcharge_pa * nq_l + t.cohesion_pa * nc_l) * (d - dc))
        }
        _ => 0.0,
    };
    let crescent_draft = f_cr * ad.sin();
    Ok(NarrowTineResult {
        critical_depth_m: dc,
        critical_depth_source: source,
        crescent_depth_m: d_cr,
        beta_deg: beta.to_degrees(),
        m,
        rupture_distance_m: m * d_cr,
        effective_width_m: effective_width_m(w, d_cr, m),
        factors,
        speed_term_n: speed,
        crescent_force_n: f_cr,
        crescent_draft_n: crescent_draft,
        lateral_draft_n: lateral,
        lateral_n_q: nq_l,
        lateral_n_c: nc_l,
        draft_n: crescent_draft + lateral,
        vertical_n: f_cr * ad.cos(),
    })
}
