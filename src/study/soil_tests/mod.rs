//! Soil tests that give a DEM soil its own macroscopic strength: a direct shear box
//! ([`direct_shear`], cohesion c and friction angle phi from a Mohr-Coulomb fit) and an angle
//! of repose ([`angle_of_repose`]).
//!
//! Both drive the engine directly (no files): they generate a random packing, settle it under
//! gravity, and run the test with rigid tools. What is common lives here: the soil's
//! definition [`SoilSpec`], the error type, random placement, the settling criterion, balls
//! held fixed by hand, and the least-squares Mohr-Coulomb fit. SI units throughout.

pub mod angle_of_repose;
pub mod direct_shear;
pub mod spec;

pub use angle_of_repose::{AngleOfReposeConfig, AngleOfReposeResult, ProfileBin, angle_of_repose};
pub use direct_shear::{
    DirectShearConfig, DirectShearResult, PreparedShearSample, ShearPoint, ShearTestCurve,
    direct_shear, prepare_shear_sample,
};

use crate::engine::{BallSpec, BondProps, ContactLaw, Dashpot, World};
use crate::scenario::rng::Rng;
use glam::DVec3;
use std::f64::consts::PI;

/// A soil test refused its input or could not finish; the message names the parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct SoilTestError(pub String);

impl std::fmt::Display for SoilTestError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SoilTestError {}

pub(crate) fn err<T>(msg: impl Into<String>) -> Result<T, SoilTestError> {
    Err(SoilTestError(msg.into()))
}

/// Check that `v` is finite and `> 0` (or `>= 0` when `allow_zero`).
pub(crate) fn check_pos(
    name: &str,
    v: f64,
    unit: &str,
    allow_zero: bool,
) -> Result<(), SoilTestError> {
    let ok = v.is_finite() && if allow_zero { v >= 0.0 } else { v > 0.0 };
    if ok {
        Ok(())
    } else {
        let rel = if allow_zero { ">= 0" } else { "> 0" };
        err(format!("{name} must be finite and {rel} {unit}, got {v}"))
    }
}

/// What defines the DEM soil: its balls, their contacts and optional parallel bonds.
#[derive(Clone, Debug, PartialEq)]
pub struct SoilSpec {
    /// Smallest ball radius [m]; radii are drawn uniformly in [min, max].
    pub radius_min_m: f64,
    /// Largest ball radius [m].
    pub radius_max_m: f64,
    /// Particle density [kg/m^3].
    pub density_kg_m3: f64,
    /// Ball normal stiffness kn [N/m] (in series with the partner's).
    pub kn_n_m: f64,
    /// Ball shear stiffness ks [N/m].
    pub ks_n_m: f64,
    /// Ball friction coefficient mu [-].
    pub mu: f64,
    /// Contact law: dashpots, dashpot mode and the rolling-resistance coefficient
    /// `rolling_mu` [-] (0: none).
    pub law: ContactLaw,
    /// Parallel bonds installed once the sample has settled (kn_bar, ks_bar [Pa/m], tensile
    /// and shear strengths [Pa], radius multiplier); `None`: cohesionless.
    pub bonds: Option<BondProps>,
    /// Bonding gap tolerance [m]; `None`: 1e-3 of the smallest radius.
    pub bond_gap_tol_m: Option<f64>,
    /// Seed of the random packing.
    pub seed: u64,
}

impl SoilSpec {
    /// A cohesionless soil with a critical contact dashpot of ratio 0.2 (normal and shear,
    /// no-tension mode) and no rolling resistance.
    pub fn cohesionless(
        radius_min_m: f64,
        radius_max_m: f64,
        density_kg_m3: f64,
        kn_n_m: f64,
        mu: f64,
        seed: u64,
    ) -> Self {
        Self {
            radius_min_m,
            radius_max_m,
            density_kg_m3,
            kn_n_m,
            ks_n_m: kn_n_m,
            mu,
            law: ContactLaw {
                dashpot: Dashpot::Critical {
                    beta_n: 0.2,
                    beta_s: 0.2,
                },
                ..ContactLaw::default()
            },
            bonds: None,
            bond_gap_tol_m: None,
            seed,
        }
    }

    /// Check every field; the message names the field.
    pub fn validate(&self) -> Result<(), SoilTestError> {
        check_pos("soil.radius_min_m", self.radius_min_m, "m", false)?;
        check_pos("soil.radius_max_m", self.radius_max_m, "m", false)?;
        if self.radius_max_m < self.radius_min_m {
            return err(format!(
                "soil.radius_max_m ({}) must be >= soil.radius_min_m ({})",
                self.radius_max_m, self.radius_min_m
            ));
        }
        check_pos("soil.density_kg_m3", self.density_kg_m3, "kg/m^3", false)?;
        check_pos("soil.kn_n_m", self.kn_n_m, "N/m", false)?;
        check_pos("soil.ks_n_m", self.ks_n_m, "N/m", true)?;
        check_pos("soil.mu", self.mu, "", true)?;
        check_pos("soil.law.rolling_mu", self.law.rolling_mu, "", true)?;
        match self.law.dashpot {
            Dashpot::None => {}
            Dashpot::Critical { beta_n, beta_s } => {
                check_pos("soil.law.dashpot.beta_n", beta_n, "", true)?;
                check_pos("soil.law.dashpot.beta_s", beta_s, "", true)?;
            }
            Dashpot::Absolute { cn, cs } => {
                check_pos("soil.law.dashpot.cn", cn, "N s/m", true)?;
                check_pos("soil.law.dashpot.cs", cs, "N s/m", true)?;
            }
        }
        if let Some(b) = &self.bonds {
            check_pos("soil.bonds.kn", b.kn, "Pa/m", true)?;
            check_pos("soil.bonds.ks", b.ks, "Pa/m", true)?;
            check_pos("soil.bonds.tensile", b.tensile, "Pa", true)?;
            check_pos("soil.bonds.shear", b.shear, "Pa", true)?;
            check_pos("soil.bonds.radius_mult", b.radius_mult, "", false)?;
        }
        if let Some(g) = self.bond_gap_tol_m {
            check_pos("soil.bond_gap_tol_m", g, "m", true)?;
        }
        Ok(())
    }

    /// Mean radius of the uniform distribution [m].
    pub fn mean_radius(&self) -> f64 {
        0.5 * (self.radius_min_m + self.radius_max_m)
    }

    /// Mean ball volume of the uniform radius distribution, E[4/3 pi R^3] [m^3].
    pub fn mean_ball_volume(&self) -> f64 {
        let (a, b) = (self.radius_min_m, self.radius_max_m);
        let r3 = if b > a {
            (b.powi(4) - a.powi(4)) / (4.0 * (b - a))
        } else {
            a.powi(3)
        };
        4.0 / 3.0 * PI * r3
    }

    /// A ball of this soil at rest.
    pub fn ball(&self, pos: DVec3, radius: f64) -> BallSpec {
        BallSpec::new(
            pos,
            radius,
            self.density_kg_m3,
            self.kn_n_m,
            self.ks_n_m,
            self.mu,
        )
    }

    /// The bonding gap tolerance in use [m].
    pub fn gap_tol(&self) -> f64 {
        self.bond_gap_tol_m.unwrap_or(1e-3 * self.radius_min_m)
    }
}

/// A least-squares Mohr-Coulomb line tau = c + sigma tan(phi).
#[derive(Clone, Debug, PartialEq)]
pub struct MohrCoulombFit {
    /// Cohesion c, the intercept [Pa].
    pub cohesion_pa: f64,
    /// tan(phi), the slope [-].
    pub tan_phi: f64,
    /// Friction angle phi [deg].
    pub phi_deg: f64,
    /// Coefficient of determination R^2 of the fit [-] (1 for an exact line).
    pub r_squared: f64,
    /// The (sigma [Pa], tau [Pa]) points fitted.
    pub points: Vec<(f64, f64)>,
}

/// Fit tau = c + sigma tan(phi) by least squares to (sigma [Pa], tau [Pa]) points.
///
/// Needs at least two points with distinct, finite normal stresses.
pub fn fit_mohr_coulomb(points: &[(f64, f64)]) -> Result<MohrCoulombFit, SoilTestError> {
    let (c, slope, r2) = fit_line(points, "points (sigma, tau)")?;
    Ok(MohrCoulombFit {
        cohesion_pa: c,
        tan_phi: slope,
        phi_deg: slope.atan().to_degrees(),
        r_squared: r2,
        points: points.to_vec(),
    })
}

/// Least-squares line y = a + b x through (x, y) points: (a, b, R^2). `what` names the points
/// in messages.
pub fn fit_line(points: &[(f64, f64)], what: &str) -> Result<(f64, f64, f64), SoilTestError> {
    if points.len() < 2 {
        return err(format!(
            "{what}: a line fit needs at least 2 points, got {}",
            points.len()
        ));
    }
    if points
        .iter()
        .any(|(x, y)| !(x.is_finite() && y.is_finite()))
    {
        return err(format!("{what}: every coordinate must be finite"));
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my) * (p.1 - my)).sum();
    let scale = points.iter().map(|p| p.0 * p.0).sum::<f64>() / n;
    if sxx.is_nan() || sxx <= 1e-24 * scale {
        return err(format!("{what}: the x values must not all be equal"));
    }
    let b = sxy / sxx;
    let a = my - b * mx;
    let ss_res: f64 = points
        .iter()
        .map(|p| {
            let e = p.1 - (a + b * p.0);
            e * e
        })
        .sum();
    let r2 = if syy > 0.0 { 1.0 - ss_res / syy } else { 1.0 };
    Ok((a, b, r2))
}

/// Random sequential placement of non-overlapping balls with radii uniform in
/// [`SoilSpec::radius_min_m`, `radius_max_m`] inside the box `lo..hi` (each ball wholly
/// inside), until their volume reaches `volume` [m^3] or `max_attempts` candidates were
/// tried. `keep(centre, radius)` may reject a place. Returns (centre, radius) pairs.
pub(crate) fn random_placement(
    soil: &SoilSpec,
    rng: &mut Rng,
    lo: DVec3,
    hi: DVec3,
    volume: f64,
    max_attempts: usize,
    keep: impl Fn(DVec3, f64) -> bool,
) -> Vec<(DVec3, f64)> {
    let rmax = soil.radius_max_m;
    let cell = 2.0 * rmax;
    let ext = hi - lo;
    let dims = [
        ((ext.x / cell).floor() as usize).max(1),
        ((ext.y / cell).floor() as usize).max(1),
        ((ext.z / cell).floor() as usize).max(1),
    ];
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
    let cell_of = |p: DVec3| -> [usize; 3] {
        let q = (p - lo) / cell;
        [
            (q.x.max(0.0) as usize).min(dims[0] - 1),
            (q.y.max(0.0) as usize).min(dims[1] - 1),
            (q.z.max(0.0) as usize).min(dims[2] - 1),
        ]
    };
    let mut out: Vec<(DVec3, f64)> = Vec::new();
    let mut placed = 0.0;
    for _ in 0..max_attempts {
        if placed >= volume {
            break;
        }
        let r = rng.range(soil.radius_min_m, soil.radius_max_m);
        if ext.x < 2.0 * r || ext.y < 2.0 * r || ext.z < 2.0 * r {
            continue;
        }
        let p = DVec3::new(
            rng.range(lo.x + r, hi.x - r),
            rng.range(lo.y + r, hi.y - r),
            rng.range(lo.z + r, hi.z - r),
        );
        if !keep(p, r) {
            continue;
        }
        let c = cell_of(p);
        let mut free = true;
        'search: for z in c[2].saturating_sub(1)..=(c[2] + 1).min(dims[2] - 1) {
            for y in c[1].saturating_sub(1)..=(c[1] + 1).min(dims[1] - 1) {
                for x in c[0].saturating_sub(1)..=(c[0] + 1).min(dims[0] - 1) {
                    for &k in &grid[(z * dims[1] + y) * dims[0] + x] {
                        let (q, rq) = out[k as usize];
                        let s = r + rq;
                        if (q - p).length_squared() < s * s {
                            free = false;
                            break 'search;
                        }
                    }
                }
            }
        }
        if free {
            grid[(c[2] * dims[1] + c[1]) * dims[0] + c[0]].push(out.len() as u32);
            out.push((p, r));
            placed += 4.0 / 3.0 * PI * r * r * r;
        }
    }
    out
}

/// Balls held in place by hand: after every step their velocity, spin and force sums are
/// zeroed, so the next step's half-kick and drift leave them where they are (a rough floor of
/// glued balls, which the engine has no flag for).
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct FixedBalls {
    /// Indices of the held balls.
    pub idx: Vec<usize>,
}

impl FixedBalls {
    pub(crate) fn hold(&self, w: &mut World) {
        for &k in &self.idx {
            w.balls.vel[k] = DVec3::ZERO;
            w.balls.omega[k] = DVec3::ZERO;
            w.balls.force[k] = DVec3::ZERO;
            w.balls.torque[k] = DVec3::ZERO;
        }
    }
}

/// One step, then hold the fixed balls. An instability becomes an error naming `stage`.
pub(crate) fn step(w: &mut World, fixed: &FixedBalls, stage: &str) -> Result<(), SoilTestError> {
    w.step()
        .map_err(|e| SoilTestError(format!("{stage}: {e}")))?;
    fixed.hold(w);
    Ok(())
}

/// The settling measure (PFC's average unbalanced-force ratio, with the weight as the force
/// scale): the sum over the free balls of |F_i|, the total force on each (gravity and
/// damping included), over the sum of their weights m_i g [-]. Rattlers that spin or glide
/// freely carry no force and do not hold it up.
pub(crate) fn unbalanced_ratio(w: &World, free: &[bool], g: f64) -> f64 {
    let mut f = 0.0;
    let mut wt = 0.0;
    for ((force, mat), _) in w
        .balls
        .force
        .iter()
        .zip(&w.balls.mat)
        .zip(free)
        .filter(|(_, f)| **f)
    {
        f += force.length();
        wt += mat.mass * g;
    }
    if wt > 0.0 { f / wt } else { 0.0 }
}

/// Step until the settling criterion holds: after at least `min_steps`, the unbalanced-force
/// ratio ([`unbalanced_ratio`]) is below `tol`, checked every 50 steps. Returns the steps
/// taken; more than `max_steps` is an error naming `max_param`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn settle(
    w: &mut World,
    fixed: &FixedBalls,
    free: &[bool],
    tol: f64,
    min_steps: u64,
    max_steps: u64,
    max_param: &str,
    stage: &str,
) -> Result<u64, SoilTestError> {
    let g = w.params.gravity.length();
    let check_every = 50;
    let mut n = 0u64;
    loop {
        for _ in 0..check_every {
            step(w, fixed, stage)?;
        }
        n += check_every;
        if n >= min_steps && unbalanced_ratio(w, free, g) < tol {
            return Ok(n);
        }
        if n >= max_steps {
            return err(format!(
                "{stage}: not settled after {n} steps (unbalanced-force ratio {:.3e} against {tol:.1e}); \
                 raise {max_param}",
                unbalanced_ratio(w, free, g)
            ));
        }
    }
}
