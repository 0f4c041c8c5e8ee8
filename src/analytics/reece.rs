//! Reece's (1964) wedge ("universal earthmoving equation") for a wide blade, in the form of
//! physics.md ("Analytical cross-checks", after McKyes 1985), with the speed (inertia) term.
//!
//! Symbols: a rake angle from the horizontal, b failure-plane angle from the horizontal,
//! phi soil internal friction angle, delta soil-metal friction angle, gamma bulk unit weight,
//! c cohesion, c_a adhesion, q surcharge, d depth, w width, v speed, g gravity.
//!
//! F = (gamma d^2 N_gamma + c d N_c + c_a d N_ca + q d N_q + (gamma v^2 / g) d N_a) w, with
//! D = cos(a + delta) + sin(a + delta) cot(b + phi) and
//! - N_gamma = (cot a + cot b) / (2 D)
//! - N_c = (1 + cot b cot(b + phi)) / D
//! - N_ca = (1 - cot a cot(b + phi)) / D
//! - N_q = (cot a + cot b) / D
//! - N_a = (tan b + cot(b + phi)) / (D (1 + tan b cot a))
//!
//! b is the angle that minimises the whole F, speed term included (the mechanism that needs
//! the least force; at v = 0 it is Reece's static b), over the admissible range: b in
//! (0, 90 deg) with D > 0, cot a + cot b > 0 and 1 + tan b cot a > 0. For a + delta >= 90 deg,
//! D > 0 already means b < 90 deg - phi; a low-rake blade may find its minimum beyond. It is
//! found by a scan over 1000 angles refined by a golden-section search.
//!
//! F acts on the blade face at delta to its normal, so the draft (horizontal, against travel)
//! is F sin(a + delta) and the vertical component is F cos(a + delta), POSITIVE DOWNWARD (a
//! forward blade with a + delta < 90 deg is pulled into the soil; a vertical tine with
//! delta > 0 gets a negative value: the soil lifts it). In the engine's convention
//! (vertical = F . z, positive up) the same force reads -vertical_n.

use crate::scenario::FieldError;
use crate::scenario::error::{field_err, in_range, in_range_open_low};
use crate::scenario::tools::field_path;
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// Gravity in the speed term's gamma v^2 / g [m/s^2].
pub const GRAVITY_M_S2: f64 = 9.81;

/// One wedge problem (defaults: the study's soil and a 50 mm vertical tine at 0.15 m and
/// 0.4 m/s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReeceInput {
    /// Rake angle a of the blade face from the horizontal [deg] (default 90, vertical;
    /// 1 to 135).
    pub rake_deg: f64,
    /// Soil internal friction angle phi [deg] (default 28, the study's; 0 to 60).
    pub phi_deg: f64,
    /// Soil-metal friction angle delta [deg] (default atan(0.42) = 22.78, the study's tool
    /// friction; 0 to 60).
    pub delta_deg: f64,
    /// Bulk unit weight gamma [N/m^3] (default 1500 x 9.81 = 14715; 0 to 1e6).
    pub gamma_n_m3: f64,
    /// Cohesion c [Pa] (default 2000, the study's; 0 to 1e9).
    pub cohesion_pa: f64,
    /// Soil-tool adhesion c_a [Pa] (default 0; 0 to 1e9).
    pub adhesion_pa: f64,
    /// Surcharge q on the soil surface [Pa] (default 0; 0 to 1e9).
    pub surcharge_pa: f64,
    /// Working depth d [m] (default 0.15; 0 < d <= 100).
    pub depth_m: f64,
    /// Blade width w [m] (default 0.05; 0 < w <= 100).
    pub width_m: f64,
    /// Travel speed v [m/s] (default 0.4; 0 to 1000).
    pub speed_m_s: f64,
}

impl Default for ReeceInput {
    fn default() -> Self {
        Self {
            rake_deg: 90.0,
            phi_deg: 28.0,
            delta_deg: 0.42f64.atan().to_degrees(),
            gamma_n_m3: 1500.0 * GRAVITY_M_S2,
            cohesion_pa: 2000.0,
            adhesion_pa: 0.0,
            surcharge_pa: 0.0,
            depth_m: 0.15,
            width_m: 0.05,
            speed_m_s: 0.4,
        }
    }
}

impl ReeceInput {
    /// Check every field; errors name the field as `field_prefix.name`.
    pub fn validate(&self, field_prefix: &str) -> Result<(), FieldError> {
        let f = |n: &str| field_path(field_prefix, n);
        in_range(&f("rake_deg"), self.rake_deg, 1.0, 135.0, "deg")?;
        in_range(&f("phi_deg"), self.phi_deg, 0.0, 60.0, "deg")?;
        in_range(&f("delta_deg"), self.delta_deg, 0.0, 60.0, "deg")?;
        in_range(&f("gamma_n_m3"), self.gamma_n_m3, 0.0, 1e6, "N/m^3")?;
        in_range(&f("cohesion_pa"), self.cohesion_pa, 0.0, 1e9, "Pa")?;
        in_range(&f("adhesion_pa"), self.adhesion_pa, 0.0, 1e9, "Pa")?;
        in_range(&f("surcharge_pa"), self.surcharge_pa, 0.0, 1e9, "Pa")?;
        in_range_open_low(&f("depth_m"), self.depth_m, 0.0, 100.0, "m")?;
        in_range_open_low(&f("width_m"), self.width_m, 0.0, 100.0, "m")?;
        in_range(&f("speed_m_s"), self.speed_m_s, 0.0, 1000.0, "m/s")?;
        Ok(())
    }

    /// The inertia coefficient gamma v^2 / g [N/m^3]: the bulk density times v^2.
    pub fn inertia_n_m3(&self) -> f64 {
        self.gamma_n_m3 * self.speed_m_s * self.speed_m_s / GRAVITY_M_S2
    }

    /// The force per unit width [N/m] without the speed term, for given factors at depth
    /// `d` [m]: gamma d^2 N_gamma + c d N_c + c_a d N_ca + q d N_q.
    pub fn static_force_per_width(&self, n: &WedgeFactors, d: f64) -> f64 {
        self.gamma_n_m3 * d * d * n.n_gamma
            + d * (self.cohesion_pa * n.n_c + self.adhesion_pa * n.n_ca + self.surcharge_pa * n.n_q)
    }

    /// The wedge factors of this input's angles at failure-plane angle `beta_rad`.
    pub fn factors(&self, beta_rad: f64) -> Option<WedgeFactors> {
        wedge_factors(
            self.rake_deg.to_radians(),
            beta_rad,
            self.phi_deg.to_radians(),
            self.delta_deg.to_radians(),
        )
    }
}

/// Reece's dimensionless factors at one failure-plane angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WedgeFactors {
    /// N_gamma (soil weight) [-].
    pub n_gamma: f64,
    /// N_c (cohesion) [-].
    pub n_c: f64,
    /// N_ca (adhesion) [-].
    pub n_ca: f64,
    /// N_q (surcharge) [-].
    pub n_q: f64,
    /// N_a (inertia) [-].
    pub n_a: f64,
}

/// The factors for rake `a`, failure plane `b`, friction `phi` and soil-metal friction
/// `delta` [rad]; `None` where the wedge is not admissible there (D <= 0,
/// cot a + cot b <= 0 or 1 + tan b cot a <= 0, or b outside (0, 90 deg)).
pub fn wedge_factors(a: f64, b: f64, phi: f64, delta: f64) -> Option<WedgeFactors> {
    if !(b > 0.0 && b < FRAC_PI_2) {
        return None;
    }
    let cot = |x: f64| x.cos() / x.sin();
    let (cot_a, cot_b, cot_bp) = (cot(a), cot(b), cot(b + phi));
    let d = (a + delta).cos() + (a + delta).sin() * cot_bp;
    let geom = cot_a + cot_b;
    let lift = 1.0 + b.tan() * cot_a;
    if !(d > 0.0 && geom > 0.0 && lift > 0.0) {
        return None;
    }
    let n = WedgeFactors {
        n_gamma: geom / (2.0 * d),
        n_c: (1.0 + cot_b * cot_bp) / d,
        n_ca: (1.0 - cot_a * cot_bp) / d,
        n_q: geom / d,
        n_a: (b.tan() + cot_bp) / (d * lift),
    };
    let ok = [n.n_gamma, n.n_c, n.n_ca, n.n_q, n.n_a]
        .iter()
        .all(|x| x.is_finite());
    ok.then_some(n)
}

/// The speed (inertia) term [N]: (gamma v^2 / g) N_a d w_eff, with gamma [N/m^3], v [m/s],
/// d [m] and w_eff [m] (w for a wide blade, w + 0.6 d for a narrow tine).
pub fn speed_term_n(gamma_n_m3: f64, speed_m_s: f64, n_a: f64, depth_m: f64, width_m: f64) -> f64 {
    gamma_n_m3 * speed_m_s * speed_m_s / GRAVITY_M_S2 * n_a * depth_m * width_m
}

/// The result of [`reece`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReeceResult {
    /// Failure-plane angle b from the horizontal that minimises F [deg].
    pub beta_deg: f64,
    /// N_gamma at b [-].
    pub n_gamma: f64,
    /// N_c at b [-].
    pub n_c: f64,
    /// N_ca at b [-].
    pub n_ca: f64,
    /// N_q at b [-].
    pub n_q: f64,
    /// N_a at b [-].
    pub n_a: f64,
    /// Static part of F (weight, cohesion, adhesion, surcharge) [N].
    pub static_force_n: f64,
    /// Speed term (gamma v^2 / g) N_a d w [N].
    pub speed_term_n: f64,
    /// Total soil force F on the blade face, static + speed term [N].
    pub force_n: f64,
    /// Draft H = F sin(a + delta) [N], positive against travel.
    pub draft_n: f64,
    /// Vertical V = F cos(a + delta) [N], positive DOWNWARD on the blade.
    pub vertical_n: f64,
}

/// Solve Reece's wedge for a wide blade (no edge effects): see the module docs.
///
/// Errors: an out-of-range input (named field), or no admissible failure plane for these
/// angles (reported on `rake_deg`).
pub fn reece(input: &ReeceInput) -> Result<ReeceResult, FieldError> {
    input.validate("")?;
    let (d, w) = (input.depth_m, input.width_m);
    let force = |b: f64| {
        input
            .factors(b)
            .map(|n| (input.static_force_per_width(&n, d) + input.inertia_n_m3() * d * n.n_a) * w)
    };
    let (b, _) = minimise_beta(force).ok_or_else(|| no_wedge("rake_deg", input))?;
    let n = input
        .factors(b)
        .ok_or_else(|| no_wedge("rake_deg", input))?;
    let static_force_n = input.static_force_per_width(&n, d) * w;
    let speed = speed_term_n(input.gamma_n_m3, input.speed_m_s, n.n_a, d, w);
    let f = static_force_n + speed;
    let ad = (input.rake_deg + input.delta_deg).to_radians();
    Ok(ReeceResult {
        beta_deg: b.to_degrees(),
        n_gamma: n.n_gamma,
        n_c: n.n_c,
        n_ca: n.n_ca,
        n_q: n.n_q,
        n_a: n.n_a,
        static_force_n,
        speed_term_n: speed,
        force_n: f,
        draft_n: f * ad.sin(),
        vertical_n: f * ad.cos(),
    })
}

pub(crate) fn no_wedge(field: &str, input: &ReeceInput) -> FieldError {
    field_err(
        field,
        format!(
            "no admissible failure plane for rake {} deg, phi {} deg, delta {} deg",
            input.rake_deg, input.phi_deg, input.delta_deg
        ),
    )
}

/// The failure-plane angle b [rad] in (0, 90 deg) minimising `f` (`None` where not
/// admissible), and the minimum: a scan over 1000 angles, then a golden-section search
/// between the neighbours of the best one, to 1e-12 rad.
pub(crate) fn minimise_beta(f: impl Fn(f64) -> Option<f64>) -> Option<(f64, f64)> {
    const N: usize = 1000;
    let hi = FRAC_PI_2;
    let val = |b: f64| f(b).filter(|x| x.is_finite()).unwrap_or(f64::INFINITY);
    let step = hi / N as f64;
    let (mut best_k, mut best) = (usize::MAX, f64::INFINITY);
    for k in 0..N {
        let v = val((k as f64 + 0.5) * step);
        if v < best {
            (best_k, best) = (k, v);
        }
    }
    if best_k == usize::MAX {
        return None;
    }
    let b_best = (best_k as f64 + 0.5) * step;
    let (mut lo, mut up) = (
        (b_best - step).max(1e-12 * hi),
        (b_best + step).min(hi * (1.0 - 1e-12)),
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (up - g * (up - lo), lo + g * (up - lo));
    let (mut f1, mut f2) = (val(x1), val(x2));
    for _ in 0..200 {
        if up - lo < 1e-12 {
            break;
        }
        if f1 <= f2 {
            up = x2;
            (x2, f2) = (x1, f1);
            x1 = up - g * (up - lo);
            f1 = val(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + g * (up - lo);
            f2 = val(x2);
        }
    }
    let (b, fb) = if f1 <= f2 { (x1, f1) } else { (x2, f2) };
    if fb <= best {
        Some((b, fb))
    } else {
        Some((b_best, best))
    }
}
