//! The direct shear box: the DEM soil's own cohesion c and friction angle phi.
//!
//! A square box of side L (by default 10 largest ball diameters, the smallest ratio ASTM
//! D3080 allows; [`DirectShearConfig::side_diameters`]) holds a sample of height
//! `height_ratio * L`. It is split at mid-height into a fixed lower half (floor and four
//! walls) and an upper half (four walls) that moves sideways (+x) at a constant slow speed;
//! the walls are slabs (closed box meshes) thicker than the shear displacement, so the upper
//! walls' bottom faces close the lower box's top where it is uncovered, and the lower walls'
//! tops carry what rides over them. A rough rigid platen on top moves sideways with the upper
//! half and holds a constant normal stress (see "The platen").
//!
//! The sample is made by random placement in a tall box and settling under gravity
//! ([`prepare_shear_sample`]). In the split box it is loaded under the platen to each normal
//! stress in increasing order (with the settling damping), and at each a copy is bonded, when
//! the soil has bonds (or bonded before loading, `bond_before_loading`), and sheared to
//! `max_displacement_ratio * L` (with the test damping).
//!
//! Measured per record interval (averages of every step): the shear force T needed to move
//! the upper half (the x force of the balls on the upper walls and the platen, sign
//! reversed), and the normal force N across the soil's shear plane: the platen force plus
//! the weight of the balls above the plane, less what the lower walls' tops carry (the walls
//! are frictionless by default, so their sides carry no vertical load). Both are divided by
//! the current contact area L (L - s) at shear displacement s. The peak is the largest
//! moving average of the shear stress (over a tenth of the curve); the residual is the mean
//! over the last `residual_fraction` of the displacement. tau = c + sigma tan(phi) is fitted
//! by least squares to the peaks and to the residuals.
//!
//! Quasi-static criterion: the inertial number I = gamma_dot d_mean sqrt(rho / sigma_n),
//! gamma_dot = v / h, h = min(sample height, 10 d_mean) (the usual shear-band thickness; the
//! thinner band is the conservative choice), is at most `inertial_number` (default 1e-3, the
//! quasi-static limit of GDR MiDi 2004) at the smallest normal stress, unless a speed is
//! given; each test reports its own I. In the mu(I) law of Jop, Forterre & Pouliquen (2006),
//! mu = mu_s + (mu_2 - mu_s) I / (I_0 + I) with I_0 about 0.28 and mu_2 - mu_s about 0.26, I
//! = 1e-3 adds about 0.001 to tan(phi) and I = 1e-2 about 0.009 (half a degree).
//!
//! The platen: a rigid plate of mass M (one layer of soil by default) under the target load
//! sigma A, its vertical velocity integrated every step from M dv/dt = F_balls - sigma A -
//! c v with a dashpot c of ratio `platen_damping_ratio` against its contacts' stiffness, and
//! capped. The engine's tool motion is a closed form of absolute time (changing the velocity
//! alone would move the tool retroactively), so each step the platen's travel so far is
//! folded into its plane's position and its motion restarts at the present time with the
//! pivot carrying the travelled distance (see `set_platen_velocity`): the engine's
//! neighbour-list tracking of how far the tool moved stays exact and nothing is rebuilt.

use super::{
    FixedBalls, MohrCoulombFit, SoilSpec, SoilTestError, check_pos, err, fit_mohr_coulomb,
    random_placement, settle, step, unbalanced_ratio,
};
use crate::engine::contact::series;
use crate::engine::geometry::{Plane, TriMesh};
use crate::engine::{Motion, Shape, SimParams, Tool, ToolMaterial, ToolPart, World};
use crate::scenario::build::box_mesh;
use crate::scenario::rng::Rng;
use glam::{DQuat, DVec3};

/// How a direct shear test is set up and run. Defaults in [`Default`].
#[derive(Clone, Debug, PartialEq)]
pub struct DirectShearConfig {
    /// Box side over the largest ball diameter [-] (default 10).
    pub side_diameters: f64,
    /// Sample height over box side [-] (default 0.5).
    pub height_ratio: f64,
    /// Normal stresses on the platen, one test each [Pa] (default 1, 2 and 4 kPa: the
    /// overburden of about 75, 150 and 300 mm of soil, tillage depths).
    pub normal_stresses_pa: Vec<f64>,
    /// Largest inertial number the shear speed is chosen for [-] (default 1e-3).
    pub inertial_number: f64,
    /// Shear speed [m/s]; `None`: from `inertial_number`.
    pub shear_speed_m_s: Option<f64>,
    /// Shear displacement at the end over the box side [-] (default 0.15).
    pub max_displacement_ratio: f64,
    /// Last fraction of the displacement averaged for the residual strength [-] (default 0.25).
    pub residual_fraction: f64,
    /// Gap between the two halves' walls over the smallest ball diameter [-] (default 0.5;
    /// below 1 no ball escapes). Without a gap the trailing upper wall's bottom edge ploughs
    /// the lower balls that straddle the shear plane (about 2 deg more phi measured).
    pub gap_diameters: f64,
    /// Friction of the box walls [-] (default 0: frictionless walls carry no vertical load).
    pub wall_mu: f64,
    /// Wall and platen normal and shear stiffness over the ball kn [-] (default 100; in
    /// series with the ball's, so the contact is about the ball's own stiffness).
    pub wall_stiffness_factor: f64,
    /// Platen friction [-]; `None`: the ball friction (a rough top cap).
    pub platen_mu: Option<f64>,
    /// Local damping while the sample settles under gravity and consolidates under the platen
    /// [-] (default 0.3).
    pub settle_damping: f64,
    /// Local damping while shearing [-] (default 0.3: it damps the stick-slip bursts of a
    /// small sample; 0.1 to 0.7 changed phi by under 1 deg).
    pub test_damping: f64,
    /// Settled when the unbalanced-force ratio (sum of |F| over the sum of the weights) is
    /// below this [-] (default 1e-3).
    pub settle_tol: f64,
    /// Step limit of settling [-] (default 400,000).
    pub max_settle_steps: u64,
    /// Step limit of each consolidation under the platen [-] (default 200,000).
    pub max_consolidation_steps: u64,
    /// Step limit of each shear stage [-] (default 3,000,000).
    pub max_shear_steps: u64,
    /// Mass of the platen [kg]; `None`: one layer of soil, 0.6 rho L^2 d_mean.
    pub platen_mass_kg: Option<f64>,
    /// Damping ratio of the platen's dashpot against the stiffness of its contacts [-]
    /// (default 0.2: a stiffer dashpot resists dilation and lifts the stress).
    pub platen_damping_ratio: f64,
    /// Relative platen-stress error that ends consolidation [-] (default 0.02).
    pub stress_tol: f64,
    /// Install the bonds in the gravity-settled sample, before it is loaded under the platen
    /// (default false: each sample is bonded once consolidated at its normal stress; a loose
    /// sample compresses by some per cent under the platen, which breaks brittle bonds
    /// before any shearing).
    pub bond_before_loading: bool,
    /// Points recorded per shear curve [-] (default 150).
    pub record_points: usize,
    /// Solid fraction the settled sample is assumed to reach when the ball count is chosen
    /// [-] (default 0.6).
    pub assumed_solid_fraction: f64,
}

impl Default for DirectShearConfig {
    fn default() -> Self {
        Self {
            side_diameters: 10.0,
            height_ratio: 0.5,
            normal_stresses_pa: vec![1e3, 2e3, 4e3],
            inertial_number: 1e-3,
            shear_speed_m_s: None,
            max_displacement_ratio: 0.15,
            residual_fraction: 0.25,
            gap_diameters: 0.5,
            wall_mu: 0.0,
            wall_stiffness_factor: 100.0,
            platen_mu: None,
            settle_damping: 0.3,
            test_damping: 0.3,
            settle_tol: 1e-3,
            max_settle_steps: 400_000,
            max_consolidation_steps: 200_000,
            max_shear_steps: 3_000_000,
            platen_mass_kg: None,
            platen_damping_ratio: 0.2,
            stress_tol: 0.02,
            bond_before_loading: false,
            record_points: 150,
            assumed_solid_fraction: 0.6,
        }
    }
}

impl DirectShearConfig {
    /// Check every field; the message names the field.
    pub fn validate(&self) -> Result<(), SoilTestError> {
        check_pos(
            "direct_shear.side_diameters",
            self.side_diameters,
            "",
            false,
        )?;
        if self.side_diameters < 3.0 {
            return err(format!(
                "direct_shear.side_diameters must be >= 3 (10 recommended), got {}",
                self.side_diameters
            ));
        }
        check_pos("direct_shear.height_ratio", self.height_ratio, "", false)?;
        if self.normal_stresses_pa.len() < 2 {
            return err(format!(
                "direct_shear.normal_stresses_pa needs at least 2 stresses for a fit, got {}",
                self.normal_stresses_pa.len()
            ));
        }
        for (k, s) in self.normal_stresses_pa.iter().enumerate() {
            check_pos(
                &format!("direct_shear.normal_stresses_pa[{k}]"),
                *s,
                "Pa",
                false,
            )?;
        }
        let mut s = self.normal_stresses_pa.clone();
        s.sort_by(f64::total_cmp);
        if s.windows(2).all(|w| w[0] == w[1]) {
            return err("direct_shear.normal_stresses_pa must not all be equal");
        }
        check_pos(
            "direct_shear.inertial_number",
            self.inertial_number,
            "",
            false,
        )?;
        if let Some(v) = self.shear_speed_m_s {
            check_pos("direct_shear.shear_speed_m_s", v, "m/s", false)?;
        }
        check_pos(
            "direct_shear.max_displacement_ratio",
            self.max_displacement_ratio,
            "",
            false,
        )?;
        if self.max_displacement_ratio > 0.5 {
            return err(format!(
                "direct_shear.max_displacement_ratio must be <= 0.5, got {}",
                self.max_displacement_ratio
            ));
        }
        if !(self.residual_fraction > 0.0 && self.residual_fraction < 1.0) {
            return err(format!(
                "direct_shear.residual_fraction must be in (0, 1), got {}",
                self.residual_fraction
            ));
        }
        if !(self.gap_diameters >= 0.0 && self.gap_diameters < 1.0) {
            return err(format!(
                "direct_shear.gap_diameters must be in [0, 1), got {}",
                self.gap_diameters
            ));
        }
        check_pos("direct_shear.wall_mu", self.wall_mu, "", true)?;
        check_pos(
            "direct_shear.wall_stiffness_factor",
            self.wall_stiffness_factor,
            "",
            false,
        )?;
        if let Some(m) = self.platen_mu {
            check_pos("direct_shear.platen_mu", m, "", true)?;
        }
        for (name, a) in [
            ("direct_shear.settle_damping", self.settle_damping),
            ("direct_shear.test_damping", self.test_damping),
        ] {
            if !(0.0..1.0).contains(&a) {
                return err(format!("{name} must be in [0, 1), got {a}"));
            }
        }
        check_pos("direct_shear.settle_tol", self.settle_tol, "", false)?;
        for (name, n) in [
            ("direct_shear.max_settle_steps", self.max_settle_steps),
            (
                "direct_shear.max_consolidation_steps",
                self.max_consolidation_steps,
            ),
            ("direct_shear.max_shear_steps", self.max_shear_steps),
        ] {
            if n == 0 {
                return err(format!("{name} must be >= 1"));
            }
        }
        if let Some(m) = self.platen_mass_kg {
            check_pos("direct_shear.platen_mass_kg", m, "kg", false)?;
        }
        check_pos(
            "direct_shear.platen_damping_ratio",
            self.platen_damping_ratio,
            "",
            true,
        )?;
        check_pos("direct_shear.stress_tol", self.stress_tol, "", false)?;
        if self.record_points < 10 {
            return err(format!(
                "direct_shear.record_points must be >= 10, got {}",
                self.record_points
            ));
        }
        if !(self.assumed_solid_fraction > 0.1 && self.assumed_solid_fraction < 0.75) {
            return err(format!(
                "direct_shear.assumed_solid_fraction must be in (0.1, 0.75), got {}",
                self.assumed_solid_fraction
            ));
        }
        Ok(())
    }
}

/// A settled sample in the box, ready to be tested (possibly with several soil laws).
#[derive(Clone, Debug, PartialEq)]
pub struct PreparedShearSample {
    /// Ball centres and radii [m].
    pub balls: Vec<(DVec3, f64)>,
    /// Box side L [m].
    pub side_m: f64,
    /// Sample height: the mean of the highest ball tops over columns one diameter wide [m].
    pub height_m: f64,
    /// Porosity of the settled sample, 1 - ball volume / (L^2 height) [-].
    pub porosity: f64,
    /// Steps the settling took.
    pub settle_steps: u64,
    /// Largest ball radius [m].
    pub radius_max_m: f64,
}

/// One recorded point of a shear curve (averages over its record interval).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ShearPoint {
    /// Shear displacement of the upper half [m].
    pub displacement_m: f64,
    /// Shear stress T / (L (L - s)) [Pa].
    pub shear_stress_pa: f64,
    /// Normal stress on the shear plane, (N_platen + W_upper - N_lower_wall_tops) /
    /// (L (L - s)) [Pa].
    pub normal_stress_pa: f64,
    /// Platen stress N_platen / L^2, what the platen's force balance holds [Pa].
    pub platen_stress_pa: f64,
    /// Platen rise since shearing began (dilation positive) [m].
    pub platen_rise_m: f64,
}

/// One test at one normal stress.
#[derive(Clone, Debug, PartialEq)]
pub struct ShearTestCurve {
    /// Platen stress held by the load-controlled platen [Pa].
    pub normal_stress_target_pa: f64,
    /// Shear speed [m/s].
    pub shear_speed_m_s: f64,
    /// Inertial number gamma_dot d_mean sqrt(rho / sigma_target) [-].
    pub inertial_number: f64,
    /// The curve: displacement, shear stress, normal stress, platen stress, platen rise.
    pub points: Vec<ShearPoint>,
    /// The point of largest moving-average shear stress (averages over the window).
    pub peak: ShearPoint,
    /// Mean shear stress over the last `residual_fraction` of the displacement [Pa].
    pub residual_shear_stress_pa: f64,
    /// Mean normal stress over the same stretch [Pa].
    pub residual_normal_stress_pa: f64,
    /// Steps of consolidation under the platen.
    pub consolidation_steps: u64,
    /// Steps of shearing.
    pub shear_steps: u64,
    /// Time step at the start of shearing [s].
    pub dt_s: f64,
    /// Intact bonds when shearing began.
    pub intact_bonds_at_start: usize,
    /// Bonds broken while shearing.
    pub broken_bonds: usize,
}

/// The result: the curves and the Mohr-Coulomb fits.
#[derive(Clone, Debug, PartialEq)]
pub struct DirectShearResult {
    /// Box side L [m].
    pub side_m: f64,
    /// Sample height [m].
    pub height_m: f64,
    /// Height of the shear plane above the floor [m].
    pub split_z_m: f64,
    /// Balls.
    pub ball_count: usize,
    /// Porosity of the settled sample [-].
    pub porosity: f64,
    /// Bonds installed.
    pub bonds: usize,
    /// One curve per normal stress, in the order given.
    pub tests: Vec<ShearTestCurve>,
    /// Fit to the peak strengths.
    pub peak_fit: MohrCoulombFit,
    /// Fit to the residual strengths.
    pub residual_fit: MohrCoulombFit,
    /// Largest inertial number among the tests [-].
    pub max_inertial_number: f64,
}

fn params(soil: &SoilSpec, damping: f64) -> SimParams {
    SimParams {
        local_damping: damping,
        law: soil.law,
        skin: 0.2 * soil.mean_radius(),
        max_speed: 100.0,
        ..SimParams::default()
    }
}

fn wall_material(soil: &SoilSpec, cfg: &DirectShearConfig, mu: f64) -> ToolMaterial {
    ToolMaterial::new(
        cfg.wall_stiffness_factor * soil.kn_n_m,
        cfg.wall_stiffness_factor * soil.ks_n_m.max(soil.kn_n_m * 1e-6),
        mu,
    )
}

/// Random placement in a tall box of side L and settling under gravity between frictionless
/// planes (or `wall_mu`). The ball count is chosen so that the sample reaches about
/// `height_ratio * L` at `assumed_solid_fraction`.
pub fn prepare_shear_sample(
    soil: &SoilSpec,
    cfg: &DirectShearConfig,
) -> Result<PreparedShearSample, SoilTestError> {
    soil.validate()?;
    cfg.validate()?;
    let dmax = 2.0 * soil.radius_max_m;
    let side = cfg.side_diameters * dmax;
    let height = cfg.height_ratio * side;
    let volume = cfg.assumed_solid_fraction * side * side * height;
    // Random sequential placement jams near 0.38 of solid: fill a box to 0.3.
    let fill_h = volume / (0.3 * side * side);
    let expected = (volume / soil.mean_ball_volume()).ceil() as usize;
    if expected > 200_000 {
        return err(format!(
            "direct_shear: about {expected} balls (> 200000): lower direct_shear.side_diameters \
             or height_ratio, or raise soil.radius_min_m"
        ));
    }
    let mut rng = Rng::new(soil.seed);
    let placed = random_placement(
        soil,
        &mut rng,
        DVec3::ZERO,
        DVec3::new(side, side, fill_h),
        volume,
        400 * expected.max(10),
        |_, _| true,
    );
    let placed_vol: f64 = placed
        .iter()
        .map(|(_, r)| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
        .sum();
    if placed_vol < 0.98 * volume {
        return err(format!(
            "direct_shear: random placement reached only {:.1}% of the ball volume; \
             lower direct_shear.assumed_solid_fraction",
            100.0 * placed_vol / volume
        ));
    }
    let specs: Vec<_> = placed.iter().map(|(p, r)| soil.ball(*p, *r)).collect();
    let mat = wall_material(soil, cfg, cfg.wall_mu);
    let plane = |name: &str, p: DVec3, n: DVec3| ToolPart {
        name: name.into(),
        shape: Shape::Plane(Plane::new(p, n)),
        material: mat,
    };
    let container = Tool {
        name: "container".into(),
        parts: vec![
            plane("floor", DVec3::ZERO, DVec3::Z),
            plane("x_lo", DVec3::ZERO, DVec3::X),
            plane("x_hi", DVec3::splat(side), -DVec3::X),
            plane("y_lo", DVec3::ZERO, DVec3::Y),
            plane("y_hi", DVec3::splat(side), -DVec3::Y),
        ],
        motion: Motion::fixed(),
        reference: DVec3::ZERO,
    };
    let mut w = World::new(
        params(soil, cfg.settle_damping),
        &specs,
        vec![container],
        None,
    )
    .map_err(|e| SoilTestError(format!("direct_shear: {e}")))?;
    let free = vec![true; w.balls.len()];
    let steps = settle(
        &mut w,
        &FixedBalls::default(),
        &free,
        cfg.settle_tol,
        2000,
        cfg.max_settle_steps,
        "direct_shear.max_settle_steps",
        "direct_shear settling",
    )?;
    let balls: Vec<(DVec3, f64)> = (0..w.balls.len())
        .map(|k| (w.balls.pos[k], w.balls.radius[k]))
        .collect();
    let h = surface_height(&balls, side, dmax);
    let vb: f64 = balls
        .iter()
        .map(|(_, r)| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
        .sum();
    Ok(PreparedShearSample {
        balls,
        side_m: side,
        height_m: h,
        porosity: 1.0 - vb / (side * side * h),
        settle_steps: steps,
        radius_max_m: soil.radius_max_m,
    })
}

/// Mean over square columns of width `cell` of the highest ball top [m].
fn surface_height(balls: &[(DVec3, f64)], side: f64, cell: f64) -> f64 {
    let n = ((side / cell).floor() as usize).max(1);
    let mut top = vec![f64::NEG_INFINITY; n * n];
    for (p, r) in balls {
        let ix = ((p.x / side * n as f64).max(0.0) as usize).min(n - 1);
        let iy = ((p.y / side * n as f64).max(0.0) as usize).min(n - 1);
        let t = &mut top[iy * n + ix];
        *t = t.max(p.z + r);
    }
    let got: Vec<f64> = top.into_iter().filter(|t| t.is_finite()).collect();
    got.iter().sum::<f64>() / got.len().max(1) as f64
}

fn slab(name: &str, lo: DVec3, hi: DVec3, cell: f64, mat: ToolMaterial) -> ToolPart {
    let (v, t) = box_mesh(0.5 * (lo + hi), hi - lo, DQuat::IDENTITY);
    ToolPart {
        name: name.into(),
        shape: Shape::Mesh(TriMesh::new(v, t, cell)),
        material: mat,
    }
}

/// The four walls of one half of the box, between heights `z0` and `z1`, each a slab of
/// thickness `t` outside the square [0, L]^2.
fn walls(side: f64, t: f64, z0: f64, z1: f64, cell: f64, mat: ToolMaterial) -> Vec<ToolPart> {
    let l = side;
    vec![
        slab(
            "x_lo",
            DVec3::new(-t, -t, z0),
            DVec3::new(0.0, l + t, z1),
            cell,
            mat,
        ),
        slab(
            "x_hi",
            DVec3::new(l, -t, z0),
            DVec3::new(l + t, l + t, z1),
            cell,
            mat,
        ),
        slab(
            "y_lo",
            DVec3::new(-t, -t, z0),
            DVec3::new(l + t, 0.0, z1),
            cell,
            mat,
        ),
        slab(
            "y_hi",
            DVec3::new(-t, l, z0),
            DVec3::new(l + t, l + t, z1),
            cell,
            mat,
        ),
    ]
}

const LOWER: usize = 0;
const UPPER: usize = 1;
const PLATEN: usize = 2;

/// Set the platen's velocity from now on without a neighbour rebuild: fold its travel so far
/// into its plane and reference point, and restart its motion now with the pivot at the
/// travelled position. With no rotation the pivot only carries the displacement, so the
/// engine's own tracking of how far the tool moved since the last neighbour build (pivot
/// against pivot) stays continuous.
fn set_platen_velocity(w: &mut World, v: DVec3) {
    let pose = *w.pose(PLATEN);
    let tool = &mut w.tools[PLATEN];
    let moved = pose.pivot - tool.motion.pivot;
    for part in &mut tool.parts {
        if let Shape::Plane(p) = &mut part.shape {
            p.point += moved;
        }
    }
    tool.reference += moved;
    tool.motion = Motion {
        velocity: v,
        start_s: w.time,
        pivot: pose.pivot,
        ..Motion::fixed()
    };
}

/// Height of the platen plane now [m].
fn platen_z(w: &World) -> f64 {
    // From the motion itself: the engine's pose is refreshed only at the next step.
    let pose = w.tools[PLATEN].motion.pose(w.time);
    match &w.tools[PLATEN].parts[0].shape {
        Shape::Plane(p) => pose.to_world(p.point).z,
        _ => f64::NAN,
    }
}

/// The load-controlled platen: a rigid plate of mass M under the target load sigma A, with a
/// dashpot of ratio zeta against the stiffness of its contacts, N_c K (K the series
/// ball-platen stiffness). Its vertical velocity is integrated every step,
/// M dv/dt = F_balls - sigma A - c v, c = 2 zeta sqrt(N_c K M), and capped.
#[derive(Clone, Debug)]
struct Platen {
    mass: f64,
    zeta: f64,
    k_contact: f64,
    load: f64,
    v: f64,
    v_cap: f64,
}

impl Platen {
    /// Advance the vertical velocity by one step with the balls' force `fz` [N] on
    /// `contacts` contacts; returns the new velocity [m/s].
    fn advance(&mut self, fz: f64, contacts: u32, dt: f64) -> f64 {
        let k = f64::from(contacts.max(1)) * self.k_contact;
        let c = 2.0 * self.zeta * (k * self.mass).sqrt();
        // Semi-implicit in the dashpot: stable for any c.
        self.v = (self.v + (fz - self.load) * dt / self.mass) / (1.0 + c * dt / self.mass);
        self.v = self.v.clamp(-self.v_cap, self.v_cap);
        self.v
    }
}

/// What every stage of a test needs to know of the rig.
struct Rig {
    /// Box side [m].
    side: f64,
    /// Shear-plane height [m].
    split: f64,
    /// Smallest radius [m].
    rmin: f64,
    /// Mean diameter [m].
    dmean: f64,
    /// Shear-band thickness used in the inertial number [m].
    h_band: f64,
    /// Final shear displacement [m].
    s_max: f64,
    /// Shear speed [m/s].
    speed: f64,
    /// Particle density [kg/m^3].
    rho: f64,
}

impl Rig {
    /// The platen's speed cap at `target` [Pa]: 0.4% of the smallest diameter per step and
    /// 0.05 sqrt(sigma / rho) (an inertial stress rho v^2 of 0.25% of the target), never
    /// below twice the shear speed [m/s].
    fn v_cap(&self, target: f64, dt: f64) -> f64 {
        let v_inertial = 0.05 * (target / self.rho).sqrt();
        (0.008 * self.rmin / dt)
            .min(v_inertial)
            .max(2.0 * self.speed)
    }
}

/// One step with the platen driven by its force balance.
fn platen_step(
    w: &mut World,
    rig: &Rig,
    platen: &mut Platen,
    target: f64,
    vx: f64,
    stage: &str,
) -> Result<(), SoilTestError> {
    step(w, &FixedBalls::default(), stage)?;
    let l = w.part_loads[PLATEN][0];
    platen.v_cap = rig.v_cap(target, w.dt_info.dt);
    let vz = platen.advance(l.force.z, l.contacts, w.dt_info.dt);
    set_platen_velocity(w, DVec3::new(vx, 0.0, vz));
    Ok(())
}

/// Load the sample to `target` [Pa] under the platen: done when the platen stress averaged
/// over 200 steps is within `stress_tol` of the target three windows running and the
/// unbalanced-force ratio is below `settle_tol`. Returns the steps taken.
fn consolidate(
    w: &mut World,
    rig: &Rig,
    platen: &mut Platen,
    target: f64,
    cfg: &DirectShearConfig,
) -> Result<u64, SoilTestError> {
    let stage = format!("direct_shear consolidation at {target} Pa");
    let area = rig.side * rig.side;
    let free = vec![true; w.balls.len()];
    let g = w.params.gravity.length();
    platen.load = target * area;
    w.params.local_damping = cfg.settle_damping;
    let window = 200u64;
    let mut n = 0u64;
    let mut good = 0u32;
    loop {
        let mut fz = 0.0;
        for _ in 0..window {
            platen_step(w, rig, platen, target, 0.0, &stage)?;
            fz += w.part_loads[PLATEN][0].force.z;
        }
        n += window;
        let sigma = fz / (window as f64 * area);
        good = if (sigma - target).abs() <= cfg.stress_tol * target {
            good + 1
        } else {
            0
        };
        if good >= 3 && unbalanced_ratio(w, &free, g) < cfg.settle_tol {
            return Ok(n);
        }
        if n >= cfg.max_consolidation_steps {
            return err(format!(
                "{stage}: the platen stress did not settle within {n} steps (last {sigma:.1} \
                 Pa); raise direct_shear.max_consolidation_steps"
            ));
        }
    }
}

/// Shear a consolidated sample to `s_max` under `target` [Pa].
fn shear(
    w: &mut World,
    rig: &Rig,
    platen: &mut Platen,
    target: f64,
    cfg: &DirectShearConfig,
) -> Result<ShearTestCurve, SoilTestError> {
    let stage = format!("direct_shear shearing at {target} Pa");
    let area = rig.side * rig.side;
    let g = w.params.gravity;
    let speed = rig.speed;
    let t0 = w.time;
    let dt0 = w.dt_info.dt;
    let z0 = platen_z(w);
    w.params.local_damping = cfg.test_damping;
    let broken0 = w.breaks.len();
    let intact0 = w.intact_bonds();
    w.tools[UPPER].motion = Motion {
        velocity: DVec3::new(speed, 0.0, 0.0),
        start_s: t0,
        ..Motion::fixed()
    };
    set_platen_velocity(w, DVec3::new(speed, 0.0, platen.v));
    let est_steps = (rig.s_max / (speed * dt0)).ceil() as u64;
    if est_steps > cfg.max_shear_steps {
        return err(format!(
            "{stage}: shearing {:.4} m at {speed:.3e} m/s needs about {est_steps} steps \
             (> direct_shear.max_shear_steps = {}); raise it, the shear speed or \
             direct_shear.inertial_number",
            rig.s_max, cfg.max_shear_steps
        ));
    }
    let rec_every = (est_steps / cfg.record_points as u64).max(1);
    let mut points = Vec::new();
    let (mut sum_t, mut sum_n, mut sum_p, mut cnt) = (0.0, 0.0, 0.0, 0u64);
    let mut steps = 0u64;
    loop {
        platen_step(w, rig, platen, target, speed, &stage)?;
        steps += 1;
        let mut fx = w.part_loads[PLATEN][0].force.x;
        for l in &w.part_loads[UPPER] {
            fx += l.force.x;
        }
        sum_t -= fx;
        sum_p += w.part_loads[PLATEN][0].force.z;
        // Upper-half balls that ride over the lower walls' tops rest there, not on the
        // soil below the shear plane (the floor, part 0, carries everything).
        let mut on_walls = 0.0;
        for l in &w.part_loads[LOWER][1..] {
            on_walls += l.force.z;
        }
        sum_n += w.part_loads[PLATEN][0].force.z + on_walls;
        cnt += 1;
        let s = speed * (w.time - t0);
        if cnt >= rec_every || s >= rig.s_max {
            let ac = rig.side * (rig.side - s);
            let mut weight = 0.0;
            for k in 0..w.balls.len() {
                if w.balls.pos[k].z > rig.split {
                    weight -= w.balls.mat[k].mass * g.z;
                }
            }
            let c = cnt as f64;
            points.push(ShearPoint {
                displacement_m: s,
                shear_stress_pa: sum_t / c / ac,
                normal_stress_pa: (sum_n / c + weight) / ac,
                platen_stress_pa: sum_p / c / area,
                platen_rise_m: platen_z(w) - z0,
            });
            (sum_t, sum_n, sum_p, cnt) = (0.0, 0.0, 0.0, 0);
        }
        if s >= rig.s_max {
            break;
        }
        if steps >= cfg.max_shear_steps {
            return err(format!(
                "{stage}: stopped at {steps} steps before reaching {:.4} m; raise \
                 direct_shear.max_shear_steps",
                rig.s_max
            ));
        }
    }
    // Peak: the largest moving average over a window of 1/10 of the curve (at least 3): the
    // largest of a noisy curve is biased high.
    let win = (points.len() / 10).max(3).min(points.len());
    let mut peak = ShearPoint::default();
    let mut best = f64::NEG_INFINITY;
    for k in 0..=(points.len() - win) {
        let slice = &points[k..k + win];
        let m = |f: fn(&ShearPoint) -> f64| slice.iter().map(f).sum::<f64>() / win as f64;
        let tau = m(|p| p.shear_stress_pa);
        if tau > best {
            best = tau;
            peak = ShearPoint {
                displacement_m: m(|p| p.displacement_m),
                shear_stress_pa: tau,
                normal_stress_pa: m(|p| p.normal_stress_pa),
                platen_stress_pa: m(|p| p.platen_stress_pa),
                platen_rise_m: m(|p| p.platen_rise_m),
            };
        }
    }
    let s_res = (1.0 - cfg.residual_fraction) * rig.s_max;
    let res: Vec<&ShearPoint> = points
        .iter()
        .filter(|p| p.displacement_m >= s_res)
        .collect();
    let nr = res.len().max(1) as f64;
    Ok(ShearTestCurve {
        normal_stress_target_pa: target,
        shear_speed_m_s: speed,
        inertial_number: speed / rig.h_band * rig.dmean * (rig.rho / target).sqrt(),
        residual_shear_stress_pa: res.iter().map(|p| p.shear_stress_pa).sum::<f64>() / nr,
        residual_normal_stress_pa: res.iter().map(|p| p.normal_stress_pa).sum::<f64>() / nr,
        points,
        peak,
        consolidation_steps: 0,
        shear_steps: steps,
        dt_s: dt0,
        intact_bonds_at_start: intact0,
        broken_bonds: w.breaks.len() - broken0,
    })
}

/// Run the direct shear tests of `cfg` on a prepared sample with the soil `soil` (its
/// contact law, friction and bonds; the radii are the sample's).
///
/// The sample is built into the split box and loaded under the platen to each normal stress
/// in increasing order; at each stress a copy is bonded (if the soil has bonds) and sheared.
pub fn direct_shear(
    soil: &SoilSpec,
    sample: &PreparedShearSample,
    cfg: &DirectShearConfig,
) -> Result<DirectShearResult, SoilTestError> {
    soil.validate()?;
    cfg.validate()?;
    if sample.balls.is_empty() {
        return err("sample: the prepared sample has no balls");
    }
    let side = sample.side_m;
    let dmax = 2.0 * sample.radius_max_m;
    let n = sample.balls.len() as f64;
    let rmin = sample
        .balls
        .iter()
        .map(|b| b.1)
        .fold(f64::INFINITY, f64::min);
    let dmean = 2.0 * sample.balls.iter().map(|b| b.1).sum::<f64>() / n;
    let split = 0.5 * sample.height_m;
    let s_max = cfg.max_displacement_ratio * side;
    let t = s_max + 2.0 * dmax;
    let top = sample
        .balls
        .iter()
        .map(|(p, r)| p.z + r)
        .fold(f64::NEG_INFINITY, f64::max);
    let wall_top = top + 4.0 * dmax;
    let wall = wall_material(soil, cfg, cfg.wall_mu);
    let mut lower_parts = vec![ToolPart {
        name: "floor".into(),
        shape: Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
        material: wall,
    }];
    let half_gap = 0.5 * cfg.gap_diameters * 2.0 * rmin;
    lower_parts.extend(walls(side, t, -t, split - half_gap, dmax, wall));
    let tools = vec![
        Tool {
            name: "lower".into(),
            parts: lower_parts,
            motion: Motion::fixed(),
            reference: DVec3::ZERO,
        },
        Tool {
            name: "upper".into(),
            parts: walls(side, t, split + half_gap, wall_top, dmax, wall),
            motion: Motion::fixed(),
            reference: DVec3::ZERO,
        },
        Tool {
            name: "platen".into(),
            parts: vec![ToolPart {
                name: "platen".into(),
                // Starts at the sample's mean surface: the load presses it into the rough top.
                shape: Shape::Plane(Plane::new(
                    DVec3::new(0.0, 0.0, sample.height_m.min(top)),
                    -DVec3::Z,
                )),
                material: wall_material(soil, cfg, cfg.platen_mu.unwrap_or(soil.mu)),
            }],
            motion: Motion::fixed(),
            reference: DVec3::ZERO,
        },
    ];
    let specs: Vec<_> = sample
        .balls
        .iter()
        .map(|(p, r)| soil.ball(*p, *r))
        .collect();
    let mut base = World::new(params(soil, cfg.test_damping), &specs, tools, None)
        .map_err(|e| SoilTestError(format!("direct_shear: {e}")))?;
    if let (Some(b), true) = (soil.bonds, cfg.bond_before_loading) {
        base.install_parallel_bonds(soil.gap_tol(), |_| b);
    }
    let mut nbonds = base.bonds.len();
    let h_band = sample.height_m.min(10.0 * dmean);
    let rho = soil.density_kg_m3;
    let mut order: Vec<usize> = (0..cfg.normal_stresses_pa.len()).collect();
    order.sort_by(|&a, &b| cfg.normal_stresses_pa[a].total_cmp(&cfg.normal_stresses_pa[b]));
    let sigma_min = cfg.normal_stresses_pa[order[0]];
    let speed = cfg
        .shear_speed_m_s
        .unwrap_or(cfg.inertial_number * h_band / (dmean * (rho / sigma_min).sqrt()));
    let rig = Rig {
        side,
        split,
        rmin,
        dmean,
        h_band,
        s_max,
        speed,
        rho,
    };
    let area = side * side;
    let mut platen = Platen {
        mass: cfg.platen_mass_kg.unwrap_or(0.6 * rho * area * dmean),
        zeta: cfg.platen_damping_ratio,
        k_contact: series(cfg.wall_stiffness_factor * soil.kn_n_m, soil.kn_n_m),
        load: 0.0,
        v: 0.0,
        v_cap: 0.0,
    };
    let mut tests: Vec<Option<ShearTestCurve>> = vec![None; order.len()];
    for &k in &order {
        let target = cfg.normal_stresses_pa[k];
        let cons = consolidate(&mut base, &rig, &mut platen, target, cfg)?;
        let mut w = base.clone();
        if let (Some(b), false) = (soil.bonds, cfg.bond_before_loading) {
            w.install_parallel_bonds(soil.gap_tol(), |_| b);
            nbonds = nbonds.max(w.bonds.len());
        }
        let mut p = platen.clone();
        let mut curve = shear(&mut w, &rig, &mut p, target, cfg)?;
        curve.consolidation_steps = cons;
        tests[k] = Some(curve);
    }
    let tests: Vec<ShearTestCurve> = tests.into_iter().flatten().collect();
    let peak_pts: Vec<(f64, f64)> = tests
        .iter()
        .map(|c| (c.peak.normal_stress_pa, c.peak.shear_stress_pa))
        .collect();
    let res_pts: Vec<(f64, f64)> = tests
        .iter()
        .map(|c| (c.residual_normal_stress_pa, c.residual_shear_stress_pa))
        .collect();
    let max_i = tests.iter().map(|c| c.inertial_number).fold(0.0, f64::max);
    Ok(DirectShearResult {
        side_m: side,
        height_m: sample.height_m,
        split_z_m: split,
        ball_count: sample.balls.len(),
        porosity: sample.porosity,
        bonds: nbonds,
        peak_fit: fit_mohr_coulomb(&peak_pts)?,
        residual_fit: fit_mohr_coulomb(&res_pts)?,
        tests,
        max_inertial_number: max_i,
    })
}
