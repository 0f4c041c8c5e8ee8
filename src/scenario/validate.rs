//! Range checks of a scenario, each naming the field and the allowed range.

use super::error::{FieldError, field_err, finite_vec, in_range, in_range_open_low};
use super::*;

/// Largest number of balls a scenario may ask for.
pub const MAX_BALLS: usize = 5_000_000;

/// Check a scenario before anything is built.
pub fn validate(s: &Scenario) -> Result<(), FieldError> {
    if s.schema_version != SCENARIO_SCHEMA_VERSION {
        return Err(field_err(
            "schema_version",
            format!(
                "must be {SCENARIO_SCHEMA_VERSION}, got {}",
                s.schema_version
            ),
        ));
    }
    finite_vec("gravity_m_s2", s.gravity_m_s2, 1e3, "m/s^2")?;
    validate_soil(&s.soil)?;
    if let Some(b) = &s.bonds {
        validate_bonds(b)?;
    }
    validate_contact(&s.contact)?;
    if let Some(c) = &s.container {
        finite_vec("container.lo_m", c.lo_m, 1e4, "m")?;
        finite_vec("container.hi_m", c.hi_m, 1e4, "m")?;
        for k in 0..3 {
            if c.hi_m[k] <= c.lo_m[k] {
                return Err(field_err(
                    format!("container.hi_m[{k}]"),
                    format!("must be greater than container.lo_m[{k}] = {}", c.lo_m[k]),
                ));
            }
        }
        validate_material("container.material", &c.material)?;
    }
    if let Some(p) = &s.periodic {
        finite_vec("periodic.lo_m", p.lo_m, 1e4, "m")?;
        finite_vec("periodic.hi_m", p.hi_m, 1e4, "m")?;
        if !p.x && !p.y {
            return Err(field_err(
                "periodic",
                "set x or y (or both) to true, or leave periodic out",
            ));
        }
        for (k, on) in [(0, p.x), (1, p.y)] {
            if on && p.hi_m[k] <= p.lo_m[k] {
                return Err(field_err(
                    format!("periodic.hi_m[{k}]"),
                    format!("must be greater than periodic.lo_m[{k}] = {}", p.lo_m[k]),
                ));
            }
        }
    }
    if let Packing::Bed(b) = &s.soil.packing {
        validate_bed(s, b)?;
    }
    if let (Packing::Box { lo_m, hi_m, .. }, Some(c)) = (&s.soil.packing, &s.container) {
        // The lattice fills the box: a box reaching past a wall would put balls behind it.
        for k in 0..3 {
            if periodic_axis(s, k) {
                continue;
            }
            let low = lo_m[k] < c.lo_m[k];
            if low || (k < 2 && hi_m[k] > c.hi_m[k]) {
                return Err(field_err(
                    format!("soil.packing.{}_m[{k}]", if low { "lo" } else { "hi" }),
                    format!(
                        "the box [{}, {}] m must lie inside the container, [{}, {}] m \
                         (along {}; the top may rise above it)",
                        lo_m[k],
                        hi_m[k],
                        c.lo_m[k],
                        c.hi_m[k],
                        ["x", "y", "z"][k]
                    ),
                ));
            }
        }
    }
    if let Packing::List { balls } = &s.soil.packing {
        for (i, b) in balls.iter().enumerate() {
            if let Some((k, msg)) = outside_container(s, b.pos_m) {
                return Err(field_err(
                    format!("soil.packing.balls[{i}].pos_m[{k}]"),
                    msg,
                ));
            }
        }
    }
    let mut names = std::collections::BTreeSet::new();
    for (t, tool) in s.tools.iter().enumerate() {
        validate_tool(&format!("tools[{t}]"), tool, &mut names)?;
    }
    if let Some(st) = &s.settle {
        in_range_open_low("settle.max_s", st.max_s, 0.0, 1e4, "s")?;
        if let Some(k) = st.ke_per_ball_j {
            in_range_open_low("settle.ke_per_ball_j", k, 0.0, 1e6, "J")?;
        }
        if let Some(m) = st.rolling_mu {
            in_range("settle.rolling_mu", m, 0.0, 10.0, "")?;
        }
        if !(0.0..1.0).contains(&st.local_damping) {
            return Err(field_err(
                "settle.local_damping",
                format!("must be in [0, 1), got {}", st.local_damping),
            ));
        }
    }
    validate_run(&s.run, s)
}

fn validate_field(
    name: &str,
    f: &Field,
    lo: f64,
    hi: f64,
    open_low: bool,
    unit: &str,
) -> Result<(), FieldError> {
    let check = |field: &str, x: f64| {
        if open_low {
            in_range_open_low(field, x, lo, hi, unit)
        } else {
            in_range(field, x, lo, hi, unit)
        }
    };
    match f {
        Field::Value(v) => check(name, *v),
        Field::Field(PropertyField::Constant { value }) => check(&format!("{name}.value"), *value),
        Field::Field(PropertyField::LinearDepth {
            at_surface,
            per_m,
            surface_z,
        }) => {
            check(&format!("{name}.at_surface"), *at_surface)?;
            in_range(&format!("{name}.per_m"), *per_m, -1e15, 1e15, "per m")?;
            in_range(&format!("{name}.surface_z"), *surface_z, -1e4, 1e4, "m")
        }
        Field::Field(PropertyField::DepthTable { surface_z, points }) => {
            in_range(&format!("{name}.surface_z"), *surface_z, -1e4, 1e4, "m")?;
            if points.is_empty() {
                return Err(field_err(
                    format!("{name}.points"),
                    "needs at least one (depth, value) point",
                ));
            }
            let mut last = f64::NEG_INFINITY;
            for (k, (d, v)) in points.iter().enumerate() {
                in_range(&format!("{name}.points[{k}][0]"), *d, 0.0, 1e4, "m")?;
                if *d < last {
                    return Err(field_err(
                        format!("{name}.points[{k}][0]"),
                        "depths must increase",
                    ));
                }
                last = *d;
                check(&format!("{name}.points[{k}][1]"), *v)?;
            }
            Ok(())
        }
    }
}

fn validate_soil(s: &Soil) -> Result<(), FieldError> {
    in_range_open_low("soil.density_kg_m3", s.density_kg_m3, 0.0, 1e5, "kg/m^3")?;
    validate_field("soil.kn_n_m", &s.kn_n_m, 0.0, 1e12, true, "N/m")?;
    validate_field("soil.ks_n_m", &s.ks_n_m, 0.0, 1e12, false, "N/m")?;
    validate_field("soil.mu", &s.mu, 0.0, 10.0, false, "")?;
    if let Some(r) = s.field_bulk_density_kg_m3 {
        in_range_open_low("soil.field_bulk_density_kg_m3", r, 0.0, 1e5, "kg/m^3")?;
    }
    match &s.packing {
        Packing::LammpsData { path } => {
            if path.is_empty() {
                return Err(field_err("soil.packing.path", "must name a data file"));
            }
        }
        Packing::Box {
            lo_m,
            hi_m,
            radius_m,
            count,
        } => {
            finite_vec("soil.packing.lo_m", *lo_m, 1e4, "m")?;
            finite_vec("soil.packing.hi_m", *hi_m, 1e4, "m")?;
            in_range_open_low("soil.packing.radius_m.min", radius_m.min, 0.0, 10.0, "m")?;
            in_range(
                "soil.packing.radius_m.max",
                radius_m.max,
                radius_m.min,
                10.0,
                "m (at least radius_m.min)",
            )?;
            for k in 0..3 {
                if hi_m[k] - lo_m[k] < 2.0 * radius_m.max {
                    return Err(field_err(
                        format!("soil.packing.hi_m[{k}]"),
                        format!(
                            "the box must be at least one ball diameter ({} m) wide",
                            2.0 * radius_m.max
                        ),
                    ));
                }
            }
            if count.is_none() {
                let n = box_lattice_count(*lo_m, *hi_m, radius_m.max);
                if n > MAX_BALLS {
                    return Err(field_err(
                        "soil.packing",
                        format!(
                            "the box holds about {n} balls of radius {} m; at most {MAX_BALLS} \
                             are allowed (set count, use larger radii or a smaller box)",
                            radius_m.max
                        ),
                    ));
                }
            }
            if let Some(n) = count
                && (*n == 0 || *n > MAX_BALLS)
            {
                return Err(field_err(
                    "soil.packing.count",
                    format!("must be in [1, {MAX_BALLS}], got {n}"),
                ));
            }
        }
        Packing::Bed(_) => {}
        Packing::List { balls } => {
            if balls.is_empty() || balls.len() > MAX_BALLS {
                return Err(field_err(
                    "soil.packing.balls",
                    format!("must hold 1 to {MAX_BALLS} balls, got {}", balls.len()),
                ));
            }
            for (k, b) in balls.iter().enumerate() {
                finite_vec(&format!("soil.packing.balls[{k}].pos_m"), b.pos_m, 1e4, "m")?;
                finite_vec(
                    &format!("soil.packing.balls[{k}].vel_m_s"),
                    b.vel_m_s,
                    1e4,
                    "m/s",
                )?;
                finite_vec(
                    &format!("soil.packing.balls[{k}].omega_rad_s"),
                    b.omega_rad_s,
                    1e6,
                    "rad/s",
                )?;
                in_range_open_low(
                    &format!("soil.packing.balls[{k}].radius_m"),
                    b.radius_m,
                    0.0,
                    10.0,
                    "m",
                )?;
            }
        }
    }
    Ok(())
}

fn validate_bonds(b: &BondSpec) -> Result<(), FieldError> {
    match b {
        BondSpec::Parallel {
            kn_pa_m,
            ks_pa_m,
            tensile_pa,
            shear_pa,
            radius_mult,
            gap_tol_m,
            stiffness_basis: _,
        } => {
            validate_field("bonds.kn_pa_m", kn_pa_m, 0.0, 1e16, false, "Pa/m")?;
            validate_field("bonds.ks_pa_m", ks_pa_m, 0.0, 1e16, false, "Pa/m")?;
            validate_field("bonds.tensile_pa", tensile_pa, 0.0, 1e15, false, "Pa")?;
            validate_field("bonds.shear_pa", shear_pa, 0.0, 1e15, false, "Pa")?;
            in_range_open_low("bonds.radius_mult", *radius_mult, 0.0, 1.0, "")?;
            if let Some(g) = gap_tol_m {
                in_range("bonds.gap_tol_m", *g, 0.0, 1.0, "m")?;
            }
        }
        BondSpec::Contact {
            tensile_n,
            shear_n,
            gap_tol_m,
        } => {
            in_range("bonds.tensile_n", *tensile_n, 0.0, 1e12, "N")?;
            in_range("bonds.shear_n", *shear_n, 0.0, 1e12, "N")?;
            if let Some(g) = gap_tol_m {
                in_range("bonds.gap_tol_m", *g, 0.0, 1.0, "m")?;
            }
        }
    }
    Ok(())
}

fn validate_contact(c: &ContactSpec) -> Result<(), FieldError> {
    match c.dashpot {
        DashpotSpec::None {} => {}
        DashpotSpec::Critical { beta_n, beta_s } => {
            in_range("contact.dashpot.beta_n", beta_n, 0.0, 10.0, "")?;
            in_range("contact.dashpot.beta_s", beta_s, 0.0, 10.0, "")?;
        }
        DashpotSpec::Absolute { cn_n_s_m, cs_n_s_m } => {
            in_range("contact.dashpot.cn_n_s_m", cn_n_s_m, 0.0, 1e9, "N s/m")?;
            in_range("contact.dashpot.cs_n_s_m", cs_n_s_m, 0.0, 1e9, "N s/m")?;
        }
    }
    in_range("contact.rolling_mu", c.rolling_mu, 0.0, 10.0, "")
}

fn validate_material(name: &str, m: &MaterialSpec) -> Result<(), FieldError> {
    in_range_open_low(&format!("{name}.kn_n_m"), m.kn_n_m, 0.0, 1e13, "N/m")?;
    in_range(&format!("{name}.ks_n_m"), m.ks_n_m, 0.0, 1e13, "N/m")?;
    in_range(&format!("{name}.mu"), m.mu, 0.0, 10.0, "")?;
    in_range(
        &format!("{name}.adhesion_pa"),
        m.adhesion_pa,
        0.0,
        1e8,
        "Pa",
    )?;
    in_range(
        &format!("{name}.adhesion_gap_m"),
        m.adhesion_gap_m,
        0.0,
        1.0,
        "m",
    )
}

fn valid_name(s: &str) -> bool {
    !s.is_empty() && s.len() <= 64 && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn validate_tool(
    name: &str,
    t: &ToolSpec,
    names: &mut std::collections::BTreeSet<String>,
) -> Result<(), FieldError> {
    if !valid_name(&t.name) {
        return Err(field_err(
            format!("{name}.name"),
            "must be 1-64 characters of letters, digits and _",
        ));
    }
    if let Some(pr) = &t.preset {
        if !t.parts.is_empty()
            || t.motion != MotionSpec::default()
            || t.reference_m.is_some()
            || t.travel_direction.is_some()
            || t.pass_length_m.is_some()
        {
            return Err(field_err(
                format!("{name}.preset"),
                "a preset tool brings its own parts and motion: leave parts, motion, \
                 reference_m, travel_direction and pass_length_m out",
            ));
        }
        validate_material(&format!("{name}.preset.material"), &pr.material())?;
        pr.validate(&format!("{name}.preset"))?;
        return Ok(());
    }
    if t.parts.is_empty() {
        return Err(field_err(
            format!("{name}.parts"),
            "needs at least one part (or a preset)",
        ));
    }
    for (k, p) in t.parts.iter().enumerate() {
        let pn = format!("{name}.parts[{k}]");
        if !valid_name(&p.name) {
            return Err(field_err(
                format!("{pn}.name"),
                "must be 1-64 characters of letters, digits and _",
            ));
        }
        if !names.insert(p.name.clone()) {
            return Err(field_err(
                format!("{pn}.name"),
                format!("`{}` is used twice", p.name),
            ));
        }
        validate_material(&format!("{pn}.material"), &p.material)?;
        validate_shape(&format!("{pn}.shape"), &p.shape)?;
    }
    let m = &t.motion;
    finite_vec(
        &format!("{name}.motion.velocity_m_s"),
        m.velocity_m_s,
        1e3,
        "m/s",
    )?;
    finite_vec(
        &format!("{name}.motion.angular_velocity_rad_s"),
        m.angular_velocity_rad_s,
        1e4,
        "rad/s",
    )?;
    finite_vec(&format!("{name}.motion.pivot_m"), m.pivot_m, 1e4, "m")?;
    in_range(&format!("{name}.motion.start_s"), m.start_s, 0.0, 1e4, "s")?;
    if let Some(stop) = m.stop_s {
        in_range(
            &format!("{name}.motion.stop_s"),
            stop,
            m.start_s,
            1e4,
            "s (at least start_s)",
        )?;
    }
    if let Some(r) = t.reference_m {
        finite_vec(&format!("{name}.reference_m"), r, 1e4, "m")?;
    }
    if let Some(d) = t.travel_direction {
        finite_vec(&format!("{name}.travel_direction"), d, 1e6, "")?;
        if d.iter().all(|x| *x == 0.0) {
            return Err(field_err(
                format!("{name}.travel_direction"),
                "must not be zero",
            ));
        }
    }
    if let Some(p) = t.pass_length_m {
        // A pass shorter than a millimetre is no measure of a soil tool, and its count over
        // a run grows without bound.
        in_range(&format!("{name}.pass_length_m"), p, 1e-3, 100.0, "m")?;
    }
    Ok(())
}

fn nonzero(field: &str, v: [f64; 3]) -> Result<(), FieldError> {
    finite_vec(field, v, 1e6, "")?;
    if v.iter().all(|x| *x == 0.0) {
        return Err(field_err(field, "must not be the zero vector"));
    }
    Ok(())
}

fn validate_shape(name: &str, s: &ShapeSpec) -> Result<(), FieldError> {
    match s {
        ShapeSpec::Plane { point_m, normal } => {
            finite_vec(&format!("{name}.point_m"), *point_m, 1e4, "m")?;
            nonzero(&format!("{name}.normal"), *normal)
        }
        ShapeSpec::Box {
            center_m,
            size_m,
            rotation_deg,
        } => {
            finite_vec(&format!("{name}.center_m"), *center_m, 1e4, "m")?;
            for (k, size) in size_m.iter().enumerate() {
                in_range_open_low(&format!("{name}.size_m[{k}]"), *size, 0.0, 1e3, "m")?;
            }
            finite_vec(&format!("{name}.rotation_deg"), *rotation_deg, 360.0, "deg")
        }
        ShapeSpec::Cylinder {
            base_m,
            axis,
            radius_m,
            length_m,
        } => {
            finite_vec(&format!("{name}.base_m"), *base_m, 1e4, "m")?;
            nonzero(&format!("{name}.axis"), *axis)?;
            in_range_open_low(&format!("{name}.radius_m"), *radius_m, 0.0, 1e3, "m")?;
            in_range_open_low(&format!("{name}.length_m"), *length_m, 0.0, 1e3, "m")
        }
        ShapeSpec::Cone {
            apex_m,
            axis,
            base_radius_m,
            height_m,
            shaft_radius_m,
            shaft_length_m,
        } => {
            finite_vec(&format!("{name}.apex_m"), *apex_m, 1e4, "m")?;
            nonzero(&format!("{name}.axis"), *axis)?;
            in_range_open_low(
                &format!("{name}.base_radius_m"),
                *base_radius_m,
                0.0,
                1e3,
                "m",
            )?;
            in_range_open_low(&format!("{name}.height_m"), *height_m, 0.0, 1e3, "m")?;
            in_range(
                &format!("{name}.shaft_radius_m"),
                *shaft_radius_m,
                0.0,
                *base_radius_m,
                "m (at most base_radius_m)",
            )?;
            in_range(
                &format!("{name}.shaft_length_m"),
                *shaft_length_m,
                0.0,
                1e3,
                "m",
            )
        }
        ShapeSpec::Stl { path, offset_m, .. } => {
            if path.is_empty() {
                return Err(field_err(format!("{name}.path"), "must name an STL file"));
            }
            finite_vec(&format!("{name}.offset_m"), *offset_m, 1e4, "m")
        }
        ShapeSpec::Mesh {
            vertices_m,
            triangles,
        } => {
            if vertices_m.len() < 3 || triangles.is_empty() {
                return Err(field_err(
                    name,
                    "a mesh needs at least 3 vertices and 1 triangle",
                ));
            }
            let most = crate::engine::geometry::MAX_MESH_TRIANGLES;
            if triangles.len() > most {
                return Err(field_err(
                    format!("{name}.triangles"),
                    format!("{} triangles; at most {most} allowed", triangles.len()),
                ));
            }
            for (k, v) in vertices_m.iter().enumerate() {
                finite_vec(&format!("{name}.vertices_m[{k}]"), *v, 1e4, "m")?;
            }
            for (k, t) in triangles.iter().enumerate() {
                for &i in t {
                    if i as usize >= vertices_m.len() {
                        return Err(field_err(
                            format!("{name}.triangles[{k}]"),
                            format!("vertex index {i} out of range 0..{}", vertices_m.len()),
                        ));
                    }
                }
            }
            // A triangle of zero area has no normal: refused (an STL file's are dropped).
            let v = |i: u32| glam::DVec3::from_array(vertices_m[i as usize]);
            let (lo, hi) = vertices_m.iter().fold(
                (
                    glam::DVec3::splat(f64::INFINITY),
                    glam::DVec3::splat(f64::NEG_INFINITY),
                ),
                |(lo, hi), p| {
                    let p = glam::DVec3::from_array(*p);
                    (lo.min(p), hi.max(p))
                },
            );
            let size2 = (hi - lo).length_squared();
            for (k, t) in triangles.iter().enumerate() {
                if crate::engine::geometry::is_sliver(v(t[0]), v(t[1]), v(t[2]), size2) {
                    return Err(field_err(
                        format!("{name}.triangles[{k}]"),
                        format!(
                            "triangle {t:?} has zero area (a repeated vertex or three in a \
                             line): give three distinct, non-collinear vertices"
                        ),
                    ));
                }
            }
            Ok(())
        }
    }
}

fn validate_run(r: &RunSpec, s: &Scenario) -> Result<(), FieldError> {
    let preset_length = s
        .tools
        .iter()
        .any(|t| t.preset.as_ref().is_some_and(|p| p.sets_duration()));
    match (r.duration_s, r.steps) {
        (None, None) if preset_length => {}
        (Some(d), None) => in_range_open_low("run.duration_s", d, 0.0, 1e4, "s")?,
        (None, Some(n)) => {
            if n == 0 || n > 1_000_000_000 {
                return Err(field_err(
                    "run.steps",
                    format!("must be in [1, 1e9], got {n}"),
                ));
            }
        }
        _ => {
            return Err(field_err(
                "run",
                "give exactly one of duration_s [s] and steps (or a preset tool's travel_m)",
            ));
        }
    }
    match r.time_step {
        TimeStepSpec::Auto { safety, .. } => {
            in_range_open_low("run.time_step.safety", safety, 0.0, 1.0, "")?
        }
        TimeStepSpec::Fixed { dt_s } => {
            in_range_open_low("run.time_step.dt_s", dt_s, 0.0, 1.0, "s")?
        }
    }
    if !(0.0..1.0).contains(&r.local_damping) {
        return Err(field_err(
            "run.local_damping",
            format!("must be in [0, 1), got {}", r.local_damping),
        ));
    }
    if let Some(s) = r.skin_m {
        in_range_open_low("run.skin_m", s, 0.0, 10.0, "m")?;
    }
    if let Some(k) = r.record_every
        && k == 0
    {
        return Err(field_err("run.record_every", "must be at least 1 step"));
    }
    if r.vtk_every == Some(0) {
        return Err(field_err("run.vtk_every", "must be at least 1 step"));
    }
    if let Some(v) = r.max_speed_m_s {
        in_range_open_low("run.max_speed_m_s", v, 0.0, 1e6, "m/s")?;
    }
    if let Some(z) = r.active_zone {
        in_range_open_low("run.active_zone.ahead_m", z.ahead_m, 0.0, 100.0, "m")?;
    }
    if r.track_balls.len() > MAX_TRACKED_BALLS {
        return Err(field_err(
            "run.track_balls",
            format!(
                "lists {} balls: at most {MAX_TRACKED_BALLS} can be tracked (VTK frames, \
                 `run.vtk_every`, hold every ball)",
                r.track_balls.len()
            ),
        ));
    }
    let mut seen = std::collections::HashSet::new();
    for (k, &b) in r.track_balls.iter().enumerate() {
        if !seen.insert(b) {
            return Err(field_err(
                format!("run.track_balls[{k}]"),
                format!("ball {b} is listed twice: list each ball once"),
            ));
        }
    }
    Ok(())
}

/// The most steps a run or a settling stage may take (as `run.steps` allows).
pub const MAX_STEPS: f64 = 1e9;

/// Check that `duration` [s] at the time step `dt` [s] takes at least one and at most
/// [`MAX_STEPS`] steps; `field` names the value that set the duration.
pub fn validate_step_count(field: &str, duration: f64, dt: f64) -> Result<(), FieldError> {
    // A run stops once its time reaches duration - dt / 2: half a step or less runs none.
    let steps = duration / dt;
    if steps.is_nan() || steps <= 0.5 {
        return Err(field_err(
            field,
            format!(
                "{duration} s is shorter than one time step ({dt:.4e} s): nothing would run; \
                 give at least {dt:.4e} s"
            ),
        ));
    }
    validate_step_limit(field, duration, dt)
}

/// Check that `duration` [s] at the time step `dt` [s] takes at most [`MAX_STEPS`] steps.
pub fn validate_step_limit(field: &str, duration: f64, dt: f64) -> Result<(), FieldError> {
    let steps = duration / dt;
    if steps.is_nan() || steps > MAX_STEPS {
        return Err(field_err(
            field,
            format!(
                "{duration} s takes {steps:.3e} steps of {dt:.4e} s, more than the {MAX_STEPS:e} \
                 a run may take: shorten it, or raise the time step (the automatic one \
                 grows with larger balls and softer contacts, as sqrt(m / k))"
            ),
        ));
    }
    Ok(())
}

/// The most samples (balls times rows) `balls.csv` may hold: about 1 GB of text.
pub const MAX_TRACK_SAMPLES: f64 = 1e7;

/// Check that the tracked balls' history over `steps` steps stays within
/// [`MAX_TRACK_SAMPLES`] samples (a row every `record_every` steps, about 1000 rows by
/// default, plus the first).
pub fn validate_track_size(r: &RunSpec, steps: f64) -> Result<(), FieldError> {
    if r.track_balls.is_empty() {
        return Ok(());
    }
    let every = r
        .record_every
        .map(|k| k as f64)
        .unwrap_or_else(|| (steps / 1000.0).floor().max(1.0));
    let samples = r.track_balls.len() as f64 * ((steps / every).ceil() + 1.0);
    if samples > MAX_TRACK_SAMPLES {
        return Err(field_err(
            "run.track_balls",
            format!(
                "{} balls over {:.0} rows are {samples:.3e} samples, more than the \
                 {MAX_TRACK_SAMPLES:e} balls.csv may hold: track fewer balls or raise \
                 run.record_every",
                r.track_balls.len(),
                (steps / every).ceil() + 1.0
            ),
        ));
    }
    Ok(())
}

/// The most balls `run.track_balls` may list.
pub const MAX_TRACKED_BALLS: usize = 1000;

/// Check `run.track_balls` against the number of balls the run has.
pub fn validate_tracked_balls(r: &RunSpec, balls: usize) -> Result<(), FieldError> {
    for (k, &b) in r.track_balls.iter().enumerate() {
        if b >= balls as u64 {
            return Err(field_err(
                format!("run.track_balls[{k}]"),
                format!(
                    "must be a ball index in [0, {}] (the run has {balls} balls), got {b}",
                    balls.saturating_sub(1)
                ),
            ));
        }
    }
    Ok(())
}

/// Mean volume of a ball with radius uniform in [a, b] [m^3].
pub fn mean_ball_volume(a: f64, b: f64) -> f64 {
    if b > a {
        std::f64::consts::PI * (b.powi(4) - a.powi(4)) / (3.0 * (b - a))
    } else {
        4.0 / 3.0 * std::f64::consts::PI * a.powi(3)
    }
}

/// Porosity assumed when a bed has no target: gravity-settled spheres with friction.
pub const SETTLED_POROSITY_GUESS: f64 = 0.40;

/// How much deeper than `depth_m` a bed is poured, so that levelling has balls to delete.
pub const BED_OVERFILL: f64 = 1.15;

/// The bed's bin: lower and upper corner in x and y [m], and the floor height [m].
pub fn bed_bin(s: &Scenario) -> Option<([f64; 2], [f64; 2], f64)> {
    let c = s.container.as_ref()?;
    let mut lo = [c.lo_m[0], c.lo_m[1]];
    let mut hi = [c.hi_m[0], c.hi_m[1]];
    if let Some(p) = &s.periodic {
        for (k, on) in [(0, p.x), (1, p.y)] {
            if on {
                lo[k] = p.lo_m[k];
                hi[k] = p.hi_m[k];
            }
        }
    }
    Some((lo, hi, c.lo_m[2]))
}

/// How many balls a bed pours (before levelling).
pub fn bed_ball_count(s: &Scenario, b: &BedSpec) -> usize {
    let Some((lo, hi, _)) = bed_bin(s) else {
        return 0;
    };
    let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
    let n = b.target_porosity.unwrap_or(SETTLED_POROSITY_GUESS);
    let vol = area * b.depth_m * BED_OVERFILL * (1.0 - n);
    let count = vol / mean_ball_volume(b.radius_m.min, b.radius_m.max);
    if count.is_finite() && count >= 0.0 {
        count.ceil().min(1e15) as usize
    } else {
        usize::MAX
    }
}

/// The number of balls a scenario will hold (a bed's poured count, a list's length; a data
/// file is not read: None).
pub fn estimated_ball_count(s: &Scenario) -> Option<usize> {
    match &s.soil.packing {
        Packing::Bed(b) => Some(bed_ball_count(s, b)),
        Packing::List { balls } => Some(balls.len()),
        Packing::Box {
            lo_m,
            hi_m,
            radius_m,
            count,
        } => Some(count.unwrap_or_else(|| box_lattice_count(*lo_m, *hi_m, radius_m.max))),
        Packing::LammpsData { .. } => None,
    }
}

fn validate_bed(s: &Scenario, b: &BedSpec) -> Result<(), FieldError> {
    let f = "soil.packing";
    in_range_open_low(&format!("{f}.radius_m.min"), b.radius_m.min, 0.0, 10.0, "m")?;
    in_range(
        &format!("{f}.radius_m.max"),
        b.radius_m.max,
        b.radius_m.min,
        10.0,
        "m (at least radius_m.min)",
    )?;
    let Some((lo, hi, _)) = bed_bin(s) else {
        return Err(field_err(
            "container",
            "a generated bed (soil.packing.kind = bed) needs a container: its floor and \
             sides (or periodic sides) bound the bin",
        ));
    };
    let d = 2.0 * b.radius_m.max;
    for k in 0..2 {
        if hi[k] - lo[k] < 2.0 * d {
            return Err(field_err(
                format!("container.hi_m[{k}]"),
                format!(
                    "the bin must be at least two ball diameters ({} m) wide, got {} m",
                    2.0 * d,
                    hi[k] - lo[k]
                ),
            ));
        }
    }
    in_range(
        &format!("{f}.depth_m"),
        b.depth_m,
        2.0 * d,
        100.0,
        "m (at least two ball diameters)",
    )?;
    if let Some(n) = b.target_porosity {
        in_range(&format!("{f}.target_porosity"), n, 0.2, 0.9, "")?;
    }
    in_range(
        &format!("{f}.porosity_tolerance"),
        b.porosity_tolerance,
        0.0,
        0.5,
        "",
    )?;
    if let Some(m) = b.settle_mu {
        in_range(&format!("{f}.settle_mu"), m, 0.0, 10.0, "")?;
    }
    if let Some(m) = b.settle_rolling_mu {
        in_range(&format!("{f}.settle_rolling_mu"), m, 0.0, 10.0, "")?;
    }
    in_range_open_low(&format!("{f}.max_settle_s"), b.max_settle_s, 0.0, 1e3, "s")?;
    in_range(
        &format!("{f}.ke_per_ball_j"),
        b.ke_per_ball_j,
        0.0,
        1e3,
        "J",
    )?;
    in_range(
        &format!("{f}.unbalanced_ratio"),
        b.unbalanced_ratio,
        0.0,
        10.0,
        "",
    )?;
    in_range(
        &format!("{f}.local_damping"),
        b.local_damping,
        0.0,
        0.99,
        "",
    )?;
    let n = bed_ball_count(s, b);
    if n > MAX_BALLS {
        return Err(field_err(
            f,
            format!(
                "the bed would pour about {n} balls; at most {MAX_BALLS} are allowed (use larger \
                 radii or a smaller bin)"
            ),
        ));
    }
    if s.settle.is_some() {
        return Err(field_err(
            "settle",
            "a generated bed settles by its own criterion (soil.packing.max_settle_s, \
             ke_per_ball_j, unbalanced_ratio): leave `settle` out",
        ));
    }
    Ok(())
}

/// Whether axis `k` (0 x, 1 y, 2 z) has periodic sides (z never has).
fn periodic_axis(s: &Scenario, k: usize) -> bool {
    s.periodic.is_some_and(|p| match k {
        0 => p.x,
        1 => p.y,
        _ => false,
    })
}

/// Where a ball centre lies outside the scenario's container (the axis and a message), if
/// it does: a ball placed outside the bin would be shot in by a wall's spring. The top is
/// open and periodic sides have no walls.
pub fn outside_container(s: &Scenario, pos: [f64; 3]) -> Option<(usize, String)> {
    let c = s.container.as_ref()?;
    (0..3).find_map(|k| {
        let open_top = k == 2 && pos[2] >= c.lo_m[2];
        if open_top || periodic_axis(s, k) || (pos[k] >= c.lo_m[k] && pos[k] <= c.hi_m[k]) {
            return None;
        }
        Some((
            k,
            format!(
                "the ball's centre must lie inside the container, [{}, {}] m, got {}",
                c.lo_m[k], c.hi_m[k], pos[k]
            ),
        ))
    })
}

/// How many balls of largest radius `r_max` the jittered lattice of a `box` packing holds
/// (computed in floating point; saturates at `usize::MAX`).
pub fn box_lattice_count(lo: [f64; 3], hi: [f64; 3], r_max: f64) -> usize {
    let spacing = 2.0 * r_max * 1.02;
    let n: f64 = (0..3)
        .map(|k| ((hi[k] - lo[k]) / spacing).floor().max(0.0))
        .product();
    if n.is_finite() && n < usize::MAX as f64 {
        n as usize
    } else {
        usize::MAX
    }
}
