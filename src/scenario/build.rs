//! Turning a validated scenario into an engine world.

use super::error::{FieldError, field_err};
use super::lammps::parse_granular_data;
use super::rng::Rng;
use super::validate::{MAX_BALLS, validate};
use super::*;
use crate::engine::geometry::{Plane, Revolved, TriMesh};
use crate::engine::{
    Adhesion, BallSpec, BondProps, ContactBondProps, ContactLaw, Dashpot, DashpotMode, DashpotRule,
    Motion, PeriodicBox, PropertyField, Shape, SimParams, TimeStep, Tool, ToolMaterial, ToolPart,
    World,
};
use glam::{DQuat, DVec3, EulerRot};
use std::path::Path;

/// What a tool reports besides its raw loads.
#[derive(Clone, Debug, PartialEq)]
pub struct ToolMeta {
    /// Unit travel direction, when the tool travels.
    pub travel: Option<DVec3>,
    /// Travel per pass [m].
    pub pass_length_m: f64,
    /// Travel speed [m/s].
    pub speed_m_s: f64,
    /// Motion as given (restored after settling).
    pub motion: Motion,
    /// When passes start counting [s] (default: the motion's start).
    pub pass_start_s: f64,
    /// Axis of the shaft torque (unit), for a turning tool.
    pub torque_axis: Option<DVec3>,
    /// Spacing of neighbouring tools for the draft per metre [m].
    pub spacing_m: Option<f64>,
    /// A cone penetrometer's facts, for the cone index.
    pub cone: Option<super::presets::ConeMeta>,
    /// Facts of a preset's placement, echoed in the result.
    pub facts: serde_json::Value,
}

impl ToolMeta {
    /// A tool that does not travel.
    pub fn fixed() -> Self {
        Self {
            travel: None,
            pass_length_m: 0.1,
            speed_m_s: 0.0,
            motion: Motion::fixed(),
            pass_start_s: 0.0,
            torque_axis: None,
            spacing_m: None,
            cone: None,
            facts: serde_json::Value::Null,
        }
    }
}

/// Bonds to install once the bed has settled.
#[derive(Clone, Debug, PartialEq)]
pub enum PendingBonds {
    /// Parallel bonds with their property fields.
    Parallel {
        /// kn_bar [Pa/m].
        kn: PropertyField,
        /// ks_bar [Pa/m].
        ks: PropertyField,
        /// sigma_bar [Pa].
        tensile: PropertyField,
        /// tau_bar [Pa].
        shear: PropertyField,
        /// lambda.
        radius_mult: f64,
        /// Gap tolerance [m].
        gap_tol: f64,
        /// How kn and ks are read.
        basis: StiffnessBasis,
    },
    /// Contact bonds.
    Contact {
        /// Strengths.
        props: ContactBondProps,
        /// Gap tolerance [m].
        gap_tol: f64,
    },
}

/// A world ready to run, with what the runner needs around it.
#[derive(Clone, Debug)]
pub struct BuiltScenario {
    /// The world (tools frozen if there is a settling stage).
    pub world: World,
    /// Settling stage.
    pub settle: Option<SettleSpec>,
    /// Bonds to install after settling.
    pub bonds: Option<PendingBonds>,
    /// Per tool.
    pub tools: Vec<ToolMeta>,
    /// Local damping of the run stage.
    pub run_damping: f64,
    /// Run length: steps, or simulated time [s].
    pub run_steps: Option<u64>,
    /// Run length in simulated time [s].
    pub run_duration_s: Option<f64>,
    /// Rows of the time series every this many steps (None: automatic).
    pub record_every: Option<u64>,
    /// VTK frames every this many steps.
    pub vtk_every: Option<u64>,
    /// The generated bed's report, when the soil is a generated bed.
    pub bed: Option<super::bed::BedReport>,
    /// Balls whose state is recorded (`run.track_balls`), checked against the ball count.
    pub track_balls: Vec<usize>,
    /// The run's active zone: its distance ahead of the moving tools [m] (`run.active_zone`).
    pub active_zone_ahead_m: Option<f64>,
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

/// Validate and build. `base` is the folder relative paths are resolved against. A
/// generated bed (`soil.packing.kind = bed`) needs its settled balls: use
/// [`build_world_on_bed`].
pub fn build_world(s: &Scenario, base: &Path) -> Result<BuiltScenario, FieldError> {
    build_world_on_bed(s, base, None)
}

/// The contact law of a scenario.
pub fn contact_law(s: &Scenario) -> ContactLaw {
    ContactLaw {
        dashpot: match s.contact.dashpot {
            DashpotSpec::None {} => Dashpot::None,
            DashpotSpec::Critical { beta_n, beta_s } => Dashpot::Critical { beta_n, beta_s },
            DashpotSpec::Absolute { cn_n_s_m, cs_n_s_m } => Dashpot::Absolute {
                cn: cn_n_s_m,
                cs: cs_n_s_m,
            },
        },
        mode: match s.contact.mode {
            DashpotModeSpec::NoTension => DashpotMode::NoTension,
            DashpotModeSpec::Full => DashpotMode::Full,
        },
        rolling_mu: s.contact.rolling_mu,
    }
}

fn sim_params(s: &Scenario, mean_r: f64, local_damping: f64) -> SimParams {
    SimParams {
        gravity: v3(s.gravity_m_s2),
        local_damping,
        law: contact_law(s),
        time_step: match s.run.time_step {
            TimeStepSpec::Auto {
                safety,
                dashpot_factor,
            } => TimeStep::Auto {
                safety,
                rule: match dashpot_factor {
                    DashpotFactorSpec::Largest => DashpotRule::Largest,
                    DashpotFactorSpec::PerTerm => DashpotRule::PerTerm,
                },
            },
            TimeStepSpec::Fixed { dt_s } => TimeStep::Fixed(dt_s),
        },
        skin: s.run.skin_m.unwrap_or(0.2 * mean_r),
        track_energy: false,
        max_speed: s.run.max_speed_m_s.unwrap_or(100.0),
    }
}

/// Ball specs with their material from the soil's property fields at each centre;
/// `mu_override` replaces the friction (a bed settling with its own friction).
fn ball_specs(
    s: &Scenario,
    raw: &[RawBall],
    mu_override: Option<f64>,
) -> Result<Vec<BallSpec>, FieldError> {
    let kn = s.soil.kn_n_m.to_field();
    let ks = s.soil.ks_n_m.to_field();
    let mu = s.soil.mu.to_field();
    let mut specs = Vec::with_capacity(raw.len());
    for (k, b) in raw.iter().enumerate() {
        let p = b.pos;
        let (kn, ks, mu) = (kn.at(p), ks.at(p), mu_override.unwrap_or_else(|| mu.at(p)));
        // The same ranges as a plain number has (scenario validation).
        if !(kn > 0.0 && kn <= 1e12) {
            return Err(field_err(
                "soil.kn_n_m",
                format!(
                    "evaluates to {kn} at ball {k} (z = {} m); must be in (0, 1e12] N/m",
                    p.z
                ),
            ));
        }
        if !(0.0..=1e12).contains(&ks) {
            return Err(field_err(
                "soil.ks_n_m",
                format!(
                    "evaluates to {ks} at ball {k} (z = {} m); must be in [0, 1e12] N/m",
                    p.z
                ),
            ));
        }
        if !(0.0..=10.0).contains(&mu) {
            return Err(field_err(
                "soil.mu",
                format!(
                    "evaluates to {mu} at ball {k} (z = {} m); must be in [0, 10]",
                    p.z
                ),
            ));
        }
        specs.push(BallSpec {
            pos: p,
            vel: b.vel,
            omega: b.omega,
            radius: b.radius,
            density: b.density,
            kn,
            ks,
            mu,
        });
    }
    Ok(specs)
}

/// The bond property fields, evaluated at every ball's centre, lie in the ranges a plain
/// number must: a bond's midpoint lies between its balls' centres, where a depth field takes
/// a value between theirs (it is monotone in depth) or between its table's points (checked
/// by validation).
fn check_bond_fields(s: &Scenario, world: &World) -> Result<(), FieldError> {
    let Some(BondSpec::Parallel {
        kn_pa_m,
        ks_pa_m,
        tensile_pa,
        shear_pa,
        ..
    }) = &s.bonds
    else {
        return Ok(());
    };
    for (name, f, hi, unit) in [
        ("bonds.kn_pa_m", kn_pa_m, 1e16, "Pa/m"),
        ("bonds.ks_pa_m", ks_pa_m, 1e16, "Pa/m"),
        ("bonds.tensile_pa", tensile_pa, 1e15, "Pa"),
        ("bonds.shear_pa", shear_pa, 1e15, "Pa"),
    ] {
        if matches!(f, Field::Value(_)) {
            continue;
        }
        let field = f.to_field();
        for (k, &p) in world.balls.pos.iter().enumerate() {
            let v = field.at(p);
            if !(0.0..=hi).contains(&v) {
                return Err(field_err(
                    name,
                    format!(
                        "evaluates to {v} at ball {k} (z = {} m); must be in [0, {hi:e}] {unit}",
                        p.z
                    ),
                ));
            }
        }
        // Bonds are installed after `settle`, where the balls have sunk: a field that changes
        // with depth is checked down to the lowest centre the floor allows (a depth table's
        // values are each checked, so only a linear one can leave the range).
        if s.settle.is_some() && matches!(field, PropertyField::LinearDepth { .. }) {
            let Some(c) = &s.container else {
                return Err(field_err(
                    name,
                    "a field that changes with depth needs a container when the balls settle \
                     before bonding (their depth after settling has no floor): give a \
                     container or a depth_table",
                ));
            };
            let r_min = world
                .balls
                .radius
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
            let z = c.lo_m[2] + r_min;
            let v = field.at(DVec3::new(0.0, 0.0, z));
            if !(0.0..=hi).contains(&v) {
                return Err(field_err(
                    name,
                    format!(
                        "evaluates to {v} at z = {z} m, as low as a ball can settle before \
                         bonding; must be in [0, {hi:e}] {unit}"
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn periodic_box(s: &Scenario) -> Option<PeriodicBox> {
    s.periodic.map(|p| PeriodicBox {
        lo: v3(p.lo_m),
        hi: v3(p.hi_m),
        x: p.x,
        y: p.y,
    })
}

/// The world a generated bed settles in: the poured balls on a jittered lattice above the
/// floor of the bin, the container, no tools, the bed's settling damping and friction.
pub fn bed_world(s: &Scenario) -> Result<World, FieldError> {
    validate(s)?;
    let Packing::Bed(b) = &s.soil.packing else {
        return Err(field_err("soil.packing.kind", "is not `bed`"));
    };
    let (lo, hi, floor) = super::validate::bed_bin(s)
        .ok_or_else(|| field_err("container", "a generated bed needs a container"))?;
    let want = super::validate::bed_ball_count(s, b);
    let spacing = 2.0 * b.radius_m.max * 1.02;
    let nx = ((hi[0] - lo[0]) / spacing).floor().max(1.0) as usize;
    let ny = ((hi[1] - lo[1]) / spacing).floor().max(1.0) as usize;
    let layers = want.div_ceil(nx * ny);
    let lo3 = DVec3::new(lo[0], lo[1], floor);
    let hi3 = DVec3::new(
        lo[0] + nx as f64 * spacing,
        lo[1] + ny as f64 * spacing,
        floor + layers as f64 * spacing,
    );
    let raw = in_ball_order(
        s,
        lattice_balls(s.seed, lo3, hi3, b.radius_m, want, s.soil.density_kg_m3)?,
    );
    let specs = ball_specs(s, &raw, b.settle_mu)?;
    let mean_r = 0.5 * (b.radius_m.min + b.radius_m.max);
    let mut params = sim_params(s, mean_r, b.local_damping);
    params.law.rolling_mu = b.settle_rolling_mu.unwrap_or(0.0);
    let c = s
        .container
        .as_ref()
        .ok_or_else(|| field_err("container", "missing"))?;
    let periodic = periodic_box(s);
    let tools = vec![container_tool(c, periodic.as_ref())];
    check_periodic_size(periodic.as_ref(), &specs, params.skin)?;
    World::new(params, &specs, tools, periodic).map_err(|e| field_err("scenario", e.0))
}

/// A periodic box must be at least three cut-offs (2 R_max + skin) long along each periodic
/// axis, as the engine needs; the error names the axis.
fn check_periodic_size(
    p: Option<&PeriodicBox>,
    specs: &[BallSpec],
    skin: f64,
) -> Result<(), FieldError> {
    let Some(p) = p else {
        return Ok(());
    };
    let rmax = specs.iter().map(|b| b.radius).fold(0.0, f64::max);
    let need = 3.0 * (2.0 * rmax + skin);
    let l = p.hi - p.lo;
    for (k, on, len) in [(0, p.x, l.x), (1, p.y, l.y)] {
        if on && len < need {
            return Err(field_err(
                format!("periodic.hi_m[{k}]"),
                format!(
                    "the periodic box is {len} m long along this axis: it must be at least \
                     3 x (2 R_max + skin) = {need:.4} m (R_max {rmax:.4} m, skin {skin:.4} m)"
                ),
            ));
        }
    }
    Ok(())
}

/// The order balls are stored in: slabs along the longest open axis of the packing (see
/// [`crate::engine::ordering`]), so the pair pass splits into many short blocks.
pub fn ball_order(s: &Scenario, pos: &[DVec3], rmax: f64) -> Vec<usize> {
    let periodic = s.periodic.map(|p| [p.x, p.y]).unwrap_or([false, false]);
    crate::engine::ordering::slab_permutation(pos, rmax, periodic)
}

/// `raw` in [`ball_order`].
fn in_ball_order(s: &Scenario, raw: Vec<RawBall>) -> Vec<RawBall> {
    let pos: Vec<DVec3> = raw.iter().map(|r| r.pos).collect();
    let rmax = raw.iter().map(|r| r.radius).fold(0.0, f64::max);
    let order = ball_order(s, &pos, rmax);
    let mut slots: Vec<Option<RawBall>> = raw.into_iter().map(Some).collect();
    order
        .iter()
        .map(|&k| slots[k].take().expect("a permutation"))
        .collect()
}

/// Validate and build, with the settled balls of a generated bed when the scenario has one.
pub fn build_world_on_bed(
    s: &Scenario,
    base: &Path,
    bed: Option<&super::bed::BedSnapshot>,
) -> Result<BuiltScenario, FieldError> {
    validate(s)?;
    let raw = match (&s.soil.packing, bed) {
        (Packing::Bed(_), Some(b)) => b
            .balls
            .iter()
            .map(|b| RawBall {
                pos: v3(b.pos),
                vel: v3(b.vel),
                omega: v3(b.omega),
                radius: b.radius,
                density: b.density,
            })
            .collect(),
        (Packing::Bed(_), None) => {
            return Err(field_err(
                "soil.packing",
                "a generated bed must be settled first (the runner's bed stage)",
            ));
        }
        _ => make_balls(s, base)?,
    };
    let mut specs = ball_specs(s, &raw, None)?;
    let mean_r = specs.iter().map(|b| b.radius).sum::<f64>() / specs.len() as f64;
    let min_r = specs.iter().map(|b| b.radius).fold(f64::INFINITY, f64::min);

    let params = sim_params(
        s,
        mean_r,
        s.settle
            .map(|st| st.local_damping)
            .unwrap_or(s.run.local_damping),
    );
    let periodic = periodic_box(s);
    let mut tools = Vec::new();
    if let Some(c) = &s.container {
        tools.push(container_tool(c, periodic.as_ref()));
    }
    let mut metas = Vec::new();
    if s.container.is_some() {
        metas.push(ToolMeta::fixed());
    }
    let placement = if s.tools.iter().any(|t| t.preset.is_some()) {
        Some(placement(s, bed, &specs)?)
    } else {
        None
    };
    let mut preset_duration: Option<f64> = None;
    // The preset whose travel (or a cone's stroke) sets the run's length, for errors.
    let mut duration_field = String::new();
    for (k, t) in s.tools.iter().enumerate() {
        let (tool, meta) = match (&t.preset, &placement) {
            (Some(p), Some((at, floor))) => {
                p.check_placement(&format!("tools[{k}].preset"), at, *floor)?;
                let placed = p.place(at, 2.0 * mean_r);
                if let Some(d) = placed.duration_s
                    && preset_duration.is_none_or(|x| d > x)
                {
                    preset_duration = Some(d);
                    duration_field = match p {
                        super::presets::ToolPreset::ConePenetrometer(_) => {
                            format!("tools[{k}].preset.cone.push_speed_m_s")
                        }
                        _ => format!("tools[{k}].preset.travel_m"),
                    };
                }
                preset_tool(t, p, placed)
            }
            _ => make_tool(t, 2.0 * mean_r, base).map_err(|e| FieldError {
                field: e.field.replace("tools[]", &format!("tools[{k}]")),
                message: e.message,
            })?,
        };
        // Every part's name keys its forces in the outputs: no two parts may share one. A
        // preset's parts (fixed names: tine_0, hub, blade, ...) that clash with an earlier
        // tool's take this tool's name as a prefix (a second tine: `tine2_tine_0`).
        let mut tool = tool;
        if t.preset.is_some() {
            for pi in 0..tool.parts.len() {
                let taken = |n: &str| tools.iter().any(|o| o.parts.iter().any(|q| q.name == n));
                if taken(&tool.parts[pi].name) {
                    tool.parts[pi].name = format!("{}_{}", t.name, tool.parts[pi].name);
                }
            }
        }
        for (pi, part) in tool.parts.iter().enumerate() {
            let clash = tools
                .iter()
                .enumerate()
                .find(|(_, o)| o.parts.iter().any(|q| q.name == part.name));
            if let Some((ti, _)) = clash {
                let owner = if s.container.is_some() && ti == 0 {
                    "the container's wall of that name".to_string()
                } else {
                    format!(
                        "a part of tools[{}]",
                        ti - usize::from(s.container.is_some())
                    )
                };
                let field = if t.preset.is_some() {
                    format!("tools[{k}].preset")
                } else {
                    format!("tools[{k}].parts[{pi}].name")
                };
                return Err(FieldError {
                    field,
                    message: format!(
                        "part `{}` has the name of {owner}: each part's forces are reported \
                         under its name, so names must differ (the container's are floor, \
                         wall_x_lo, wall_x_hi, wall_y_lo and wall_y_hi)",
                        part.name
                    ),
                });
            }
        }
        tools.push(tool);
        metas.push(meta);
    }
    // Generated balls never start inside a tool.
    if matches!(s.soil.packing, Packing::Box { .. } | Packing::Bed(_)) {
        let before = specs.len();
        specs.retain(|b| {
            !tools
                .iter()
                .skip(usize::from(s.container.is_some()))
                .any(|t| {
                    t.parts
                        .iter()
                        .any(|p| p.shape.overlaps_ball(b.pos, b.radius))
                })
        });
        if specs.is_empty() && before > 0 {
            return Err(field_err("tools", "the tools fill the whole packing box"));
        }
    }
    let settling = s.settle.is_some();
    if settling {
        for t in &mut tools {
            t.motion = Motion::fixed();
        }
    }
    check_periodic_size(periodic.as_ref(), &specs, params.skin)?;
    let world =
        World::new(params, &specs, tools, periodic).map_err(|e| field_err("scenario", e.0))?;

    if let Some(z) = s.run.active_zone {
        // Checked with the motions as given (a settling stage holds the world's tools still
        // until the run, when the world checks the zone again as it sets it).
        use crate::engine::active_zone::{ActiveZone, ZoneRefusal};
        ActiveZone::check(
            z.ahead_m,
            s.periodic.as_ref().is_some_and(|p| p.x),
            world
                .tools
                .iter()
                .zip(&metas)
                .map(|(t, m)| (t.name.as_str(), &m.motion)),
            world.balls.max_radius(),
            world.params.skin,
        )
        .map_err(|e| match e {
            ZoneRefusal::PeriodicX => {
                field_err("run.active_zone", format!("{e}: drop it or `periodic.x`"))
            }
            ZoneRefusal::TravelsAlongMinusX(_) => field_err("run.active_zone", e.to_string()),
            ZoneRefusal::TooClose { .. } => field_err("run.active_zone.ahead_m", e.to_string()),
        })?;
    }
    check_bond_fields(s, &world)?;
    let bonds = s.bonds.as_ref().map(|b| match b {
        BondSpec::Parallel {
            kn_pa_m,
            ks_pa_m,
            tensile_pa,
            shear_pa,
            radius_mult,
            gap_tol_m,
            stiffness_basis,
        } => PendingBonds::Parallel {
            kn: kn_pa_m.to_field(),
            ks: ks_pa_m.to_field(),
            tensile: tensile_pa.to_field(),
            shear: shear_pa.to_field(),
            radius_mult: *radius_mult,
            gap_tol: gap_tol_m.unwrap_or(1e-3 * min_r),
            basis: *stiffness_basis,
        },
        BondSpec::Contact {
            tensile_n,
            shear_n,
            gap_tol_m,
        } => PendingBonds::Contact {
            props: ContactBondProps {
                tensile_n: *tensile_n,
                shear_n: *shear_n,
            },
            gap_tol: gap_tol_m.unwrap_or(1e-3 * min_r),
        },
    });
    super::validate::validate_tracked_balls(&s.run, world.balls.len())?;
    let run_duration_s = s.run.duration_s.or(if s.run.steps.is_none() {
        preset_duration
    } else {
        None
    });
    let dt = world.dt_info.dt;
    if let Some(d) = run_duration_s {
        let field = if s.run.duration_s.is_some() {
            "run.duration_s"
        } else {
            duration_field.as_str()
        };
        super::validate::validate_step_count(field, d, dt)?;
        super::validate::validate_track_size(&s.run, d / dt)?;
    }
    if let Some(n) = s.run.steps {
        super::validate::validate_track_size(&s.run, n as f64)?;
    }
    if let Some(st) = &s.settle {
        // Settling steps while its time is short of max_s: any max_s > 0 takes a step.
        super::validate::validate_step_limit("settle.max_s", st.max_s, dt)?;
    }
    Ok(BuiltScenario {
        track_balls: s.run.track_balls.iter().map(|&b| b as usize).collect(),
        active_zone_ahead_m: s.run.active_zone.map(|z| z.ahead_m),
        world,
        settle: s.settle,
        bonds,
        tools: metas,
        run_damping: s.run.local_damping,
        run_steps: s.run.steps,
        run_duration_s,
        record_every: s.run.record_every,
        vtk_every: s.run.vtk_every,
        bed: bed.map(|b| b.report.clone()),
    })
}

/// Install pending bonds into a world.
pub fn install_bonds(world: &mut World, bonds: &PendingBonds) {
    match bonds {
        PendingBonds::Parallel {
            kn,
            ks,
            tensile,
            shear,
            radius_mult,
            gap_tol,
            basis,
        } => {
            world.install_parallel_bonds(*gap_tol, |p| BondProps {
                // In range at every place a bond can be (`check_bond_fields`).
                kn: kn.at(p),
                ks: ks.at(p),
                tensile: tensile.at(p),
                shear: shear.at(p),
                radius_mult: *radius_mult,
            });
            if *basis == StiffnessBasis::PerBond {
                // The numbers are springs per bond [N/m]: per area, divide by each bond's area.
                for b in &mut world.bonds {
                    let a = b.area();
                    if a > 0.0 {
                        b.props.kn /= a;
                        b.props.ks /= a;
                    }
                }
                world.update_time_step();
            }
        }
        PendingBonds::Contact { props, gap_tol } => world.install_contact_bonds(*gap_tol, *props),
    }
}

struct RawBall {
    pos: DVec3,
    vel: DVec3,
    omega: DVec3,
    radius: f64,
    density: f64,
}

fn make_balls(s: &Scenario, base: &Path) -> Result<Vec<RawBall>, FieldError> {
    let rho = s.soil.density_kg_m3;
    match &s.soil.packing {
        Packing::LammpsData { path } => {
            let p = base.join(path);
            let text = std::fs::read_to_string(&p).map_err(|e| {
                field_err("soil.packing.path", format!("cannot read `{path}`: {e}"))
            })?;
            let atoms = parse_granular_data(&text, "soil.packing.path")?;
            if atoms.len() > MAX_BALLS {
                return Err(field_err(
                    "soil.packing.path",
                    format!("more than {MAX_BALLS} balls"),
                ));
            }
            for (k, a) in atoms.iter().enumerate() {
                if let Some((_, msg)) = super::validate::outside_container(s, a.pos.to_array()) {
                    return Err(field_err(
                        "soil.packing.path",
                        format!("`{path}`: atom {} (the {}th): {msg}", a.id, k + 1),
                    ));
                }
            }
            let raw = atoms
                .into_iter()
                .map(|a| RawBall {
                    pos: a.pos,
                    vel: DVec3::ZERO,
                    omega: DVec3::ZERO,
                    radius: a.radius,
                    density: if s.soil.override_density {
                        rho
                    } else {
                        a.density
                    },
                })
                .collect();
            Ok(in_ball_order(s, raw))
        }
        Packing::List { balls } => Ok(balls
            .iter()
            .map(|b| RawBall {
                pos: v3(b.pos_m),
                vel: v3(b.vel_m_s),
                omega: v3(b.omega_rad_s),
                radius: b.radius_m,
                density: rho,
            })
            .collect()),
        Packing::Box {
            lo_m,
            hi_m,
            radius_m,
            count,
        } => {
            let cap = super::validate::box_lattice_count(*lo_m, *hi_m, radius_m.max);
            let want = count.unwrap_or(cap);
            let raw = lattice_balls(s.seed, v3(*lo_m), v3(*hi_m), *radius_m, want, rho)?;
            Ok(in_ball_order(s, raw))
        }
        Packing::Bed(_) => Err(field_err(
            "soil.packing",
            "a generated bed is made by the bed stage",
        )),
    }
}

/// `want` balls on a jittered cubic lattice filling the box from its lower corner, layer by
/// layer, radii uniform in `radius`.
fn lattice_balls(
    seed: u64,
    lo: DVec3,
    hi: DVec3,
    radius: RadiusRange,
    want: usize,
    rho: f64,
) -> Result<Vec<RawBall>, FieldError> {
    let spacing = 2.0 * radius.max * 1.02;
    let n = ((hi - lo) / spacing).floor();
    let (nx, ny, nz) = (n.x as usize, n.y as usize, n.z as usize);
    // Saturating: a huge box's lattice can hold more than usize counts.
    let cap = nx.saturating_mul(ny).saturating_mul(nz);
    if want > cap {
        return Err(field_err(
            "soil.packing.count",
            format!(
                "the box holds at most {cap} balls of radius {} m on its lattice, asked for {want}",
                radius.max
            ),
        ));
    }
    if want > MAX_BALLS {
        return Err(field_err(
            "soil.packing",
            format!("more than {MAX_BALLS} balls"),
        ));
    }
    let mut rng = Rng::new(seed);
    let jitter = 0.5 * (spacing - 2.0 * radius.max);
    let mut out = Vec::with_capacity(want);
    'fill: for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if out.len() == want {
                    break 'fill;
                }
                let c = lo
                    + DVec3::new(
                        (x as f64 + 0.5) * spacing,
                        (y as f64 + 0.5) * spacing,
                        (z as f64 + 0.5) * spacing,
                    );
                let j = DVec3::new(
                    rng.range(-jitter, jitter),
                    rng.range(-jitter, jitter),
                    rng.range(-jitter, jitter),
                );
                let r = rng.range(radius.min, radius.max);
                out.push(RawBall {
                    pos: c + j,
                    vel: DVec3::ZERO,
                    omega: DVec3::ZERO,
                    radius: r,
                    density: rho,
                });
            }
        }
    }
    Ok(out)
}

fn material(m: &MaterialSpec) -> ToolMaterial {
    ToolMaterial {
        kn: m.kn_n_m,
        ks: m.ks_n_m,
        mu: m.mu,
        adhesion: (m.adhesion_pa > 0.0).then_some(Adhesion {
            stress: m.adhesion_pa,
            rupture_gap: m.adhesion_gap_m,
        }),
    }
}

fn container_tool(c: &ContainerSpec, pbc: Option<&PeriodicBox>) -> Tool {
    let mat = material(&c.material);
    let lo = v3(c.lo_m);
    let hi = v3(c.hi_m);
    let mut parts = vec![ToolPart {
        name: "floor".into(),
        shape: Shape::Plane(Plane::new(lo, DVec3::Z)),
        material: mat,
    }];
    let px = pbc.is_some_and(|p| p.x);
    let py = pbc.is_some_and(|p| p.y);
    if !px {
        parts.push(ToolPart {
            name: "wall_x_lo".into(),
            shape: Shape::Plane(Plane::new(lo, DVec3::X)),
            material: mat,
        });
        parts.push(ToolPart {
            name: "wall_x_hi".into(),
            shape: Shape::Plane(Plane::new(hi, -DVec3::X)),
            material: mat,
        });
    }
    if !py {
        parts.push(ToolPart {
            name: "wall_y_lo".into(),
            shape: Shape::Plane(Plane::new(lo, DVec3::Y)),
            material: mat,
        });
        parts.push(ToolPart {
            name: "wall_y_hi".into(),
            shape: Shape::Plane(Plane::new(hi, -DVec3::Y)),
            material: mat,
        });
    }
    Tool {
        name: "container".into(),
        parts,
        motion: Motion::fixed(),
        reference: 0.5 * (lo + hi),
    }
}

/// A closed box mesh (12 triangles, outward winding).
pub fn box_mesh(center: DVec3, size: DVec3, rot: DQuat) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let h = 0.5 * size;
    let mut v = Vec::with_capacity(8);
    for k in 0..8 {
        let c = DVec3::new(
            if k & 1 == 0 { -h.x } else { h.x },
            if k & 2 == 0 { -h.y } else { h.y },
            if k & 4 == 0 { -h.z } else { h.z },
        );
        v.push(center + rot * c);
    }
    let t = vec![
        [0, 2, 1],
        [1, 2, 3], // -z
        [4, 5, 6],
        [5, 7, 6], // +z
        [0, 1, 4],
        [1, 5, 4], // -y
        [2, 6, 3],
        [3, 6, 7], // +y
        [0, 4, 2],
        [2, 4, 6], // -x
        [1, 3, 5],
        [3, 7, 5], // +x
    ];
    (v, t)
}

fn json_bbox(
    part: &str,
    path: &str,
    m: &super::tools::stl::StlMesh,
    off: DVec3,
) -> serde_json::Value {
    serde_json::json!({
        "part": part,
        "path": path,
        "triangles": m.triangles.len(),
        "degenerate_dropped": m.degenerate_dropped,
        "bbox_min_m": (m.bbox_min + off).to_array(),
        "bbox_max_m": (m.bbox_max + off).to_array(),
    })
}

fn make_tool(t: &ToolSpec, cell: f64, base: &Path) -> Result<(Tool, ToolMeta), FieldError> {
    let mut parts = Vec::new();
    let mut meshes_read = Vec::new();
    for p in &t.parts {
        let shape = match &p.shape {
            ShapeSpec::Plane { point_m, normal } => {
                Shape::Plane(Plane::new(v3(*point_m), v3(*normal)))
            }
            ShapeSpec::Box {
                center_m,
                size_m,
                rotation_deg,
            } => {
                let r = rotation_deg.map(f64::to_radians);
                let q = DQuat::from_euler(EulerRot::ZYX, r[2], r[1], r[0]);
                let (v, tri) = box_mesh(v3(*center_m), v3(*size_m), q);
                Shape::Mesh(TriMesh::new(v, tri, cell))
            }
            ShapeSpec::Cylinder {
                base_m,
                axis,
                radius_m,
                length_m,
            } => Shape::Revolved(Revolved::cylinder(
                v3(*base_m),
                v3(*axis),
                *radius_m,
                *length_m,
            )),
            ShapeSpec::Cone {
                apex_m,
                axis,
                base_radius_m,
                height_m,
                shaft_radius_m,
                shaft_length_m,
            } => Shape::Revolved(Revolved::cone(
                v3(*apex_m),
                v3(*axis),
                *base_radius_m,
                *height_m,
                (*shaft_radius_m > 0.0).then_some((*shaft_radius_m, *shaft_length_m)),
            )),
            ShapeSpec::Mesh {
                vertices_m,
                triangles,
            } => Shape::Mesh(TriMesh::new(
                vertices_m.iter().map(|v| v3(*v)).collect(),
                triangles.clone(),
                cell,
            )),
            ShapeSpec::Stl {
                path,
                units,
                offset_m,
            } => {
                let m = super::tools::stl::read_stl_file(base.join(path), *units).map_err(|e| {
                    field_err(
                        format!("tools[].parts[{}].shape.path", parts.len()),
                        format!("`{path}`: {e}"),
                    )
                })?;
                let off = v3(*offset_m);
                meshes_read.push(json_bbox(&p.name, path, &m, off));
                Shape::Mesh(TriMesh::new(
                    m.vertices.iter().map(|v| *v + off).collect(),
                    m.triangles,
                    cell,
                ))
            }
        };
        parts.push(ToolPart {
            name: p.name.clone(),
            shape,
            material: material(&p.material),
        });
    }
    let m = &t.motion;
    let motion = Motion {
        velocity: v3(m.velocity_m_s),
        angular_velocity: v3(m.angular_velocity_rad_s),
        pivot: v3(m.pivot_m),
        start_s: m.start_s,
        stop_s: m.stop_s.unwrap_or(f64::INFINITY),
    };
    let travel = t
        .travel_direction
        .map(|d| v3(d).normalize())
        .or_else(|| (motion.velocity != DVec3::ZERO).then(|| motion.velocity.normalize()));
    let speed = travel.map(|d| motion.velocity.dot(d)).unwrap_or(0.0);
    Ok((
        Tool {
            name: t.name.clone(),
            parts,
            motion,
            reference: t.reference_m.map(v3).unwrap_or(motion.pivot),
        },
        ToolMeta {
            travel,
            pass_length_m: t.pass_length_m.unwrap_or(0.1),
            speed_m_s: speed,
            motion,
            pass_start_s: motion.start_s,
            torque_axis: (motion.angular_velocity != DVec3::ZERO)
                .then(|| motion.angular_velocity.normalize()),
            spacing_m: None,
            cone: None,
            facts: if meshes_read.is_empty() {
                serde_json::Value::Null
            } else {
                serde_json::json!({"kind": "stl", "meshes": meshes_read})
            },
        },
    ))
}

/// Where preset tools go: the bed surface (the bed's report, or measured from the balls as
/// given) and the bin.
fn placement(
    s: &Scenario,
    bed: Option<&super::bed::BedSnapshot>,
    specs: &[BallSpec],
) -> Result<(super::presets::Placement, f64), FieldError> {
    let (lo, hi, floor) = match super::validate::bed_bin(s) {
        Some(b) => b,
        None => {
            let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
            for b in specs {
                lo = lo.min(b.pos - b.radius);
                hi = hi.max(b.pos + b.radius);
            }
            ([lo.x, lo.y], [hi.x, hi.y], lo.z)
        }
    };
    let surface_z = match bed {
        Some(b) => b.report.surface_z_m,
        None => {
            if s.settle.is_some() {
                return Err(field_err(
                    "tools",
                    "preset tools are placed against the bed surface: use a generated bed \
                     (soil.packing.kind = bed) or a packing that is already settled, not a \
                     settle stage",
                ));
            }
            let pos: Vec<DVec3> = specs.iter().map(|b| b.pos).collect();
            let rad: Vec<f64> = specs.iter().map(|b| b.radius).collect();
            let rmin = rad.iter().copied().fold(f64::INFINITY, f64::min);
            let rmax = rad.iter().copied().fold(0.0, f64::max);
            let prof = crate::runner::bed_metrics::solid_fraction_profile(
                &pos,
                &rad,
                lo,
                hi,
                floor,
                0.5 * rmin,
            );
            let top = pos.iter().map(|p| p.z).fold(floor, f64::max);
            let inner: Vec<f64> = prof
                .iter()
                .filter(|p| p[0] >= floor + 4.0 * rmax && p[0] <= top - 4.0 * rmax)
                .map(|p| p[1])
                .collect();
            let bulk = if inner.is_empty() {
                prof.iter().map(|p| p[1]).fold(0.0, f64::max)
            } else {
                inner.iter().sum::<f64>() / inner.len() as f64
            };
            crate::runner::bed_metrics::surface_height(&prof, bulk)
        }
    };
    Ok((
        super::presets::Placement {
            surface_z,
            bin_lo: lo,
            bin_hi: hi,
            periodic_x: s.periodic.is_some_and(|p| p.x),
        },
        floor,
    ))
}

fn preset_tool(
    t: &ToolSpec,
    p: &super::presets::ToolPreset,
    placed: super::presets::PlacedTool,
) -> (Tool, ToolMeta) {
    let mat = material(&p.material());
    let parts = placed
        .parts
        .into_iter()
        .map(|(name, shape)| ToolPart {
            name,
            shape,
            material: mat,
        })
        .collect();
    (
        Tool {
            name: t.name.clone(),
            parts,
            motion: placed.motion,
            reference: placed.reference,
        },
        ToolMeta {
            travel: placed.travel,
            pass_length_m: placed.pass_length_m,
            speed_m_s: placed.speed_m_s,
            motion: placed.motion,
            pass_start_s: placed.pass_start_s,
            torque_axis: placed.torque_axis,
            spacing_m: placed.spacing_m,
            cone: placed.cone,
            facts: placed.facts,
        },
    )
}
