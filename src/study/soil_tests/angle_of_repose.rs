//! The angle of repose: a column of balls released from a lifted cylinder onto a rough floor.
//!
//! A cylindrical tube of inner diameter `column_diameters` largest ball diameters (default 10)
//! stands on a rough floor: a layer of balls of the same soil, one deep, placed at random on a
//! plane and held fixed (their velocity, spin and force sums are zeroed after every step; the
//! engine has no flag for fixed balls). The tube is filled by random placement and the column
//! settles under gravity to a height of `column_height_ratio` tube diameters. The tube is then
//! lifted at a constant speed and the balls run out into a heap, which settles by the same
//! unbalanced-force criterion. Balls that roll past the rough floor's edge are held fixed where
//! they are and left out of the measure.
//!
//! Measure: the heap's surface profile. Around the tube axis, balls are binned by horizontal
//! distance (bins `bin_width_diameters` mean diameters wide) and by azimuth (`sectors` equal
//! sectors); the surface height of a (bin, sector) cell is its highest ball top, and the
//! bin's height the mean over its sectors. A straight line is fitted by least squares to the
//! bins outside the summit whose height above the floor layer lies between `fit_band.0` and
//! `fit_band.1` of the heap height (the rounded summit and the toe left out); the angle of
//! repose is atan of minus its slope.

use super::{
    FixedBalls, SoilSpec, SoilTestError, check_pos, err, random_placement, settle, step,
    unbalanced_ratio,
};
use crate::engine::geometry::{Plane, TriMesh};
use crate::engine::{Motion, Shape, SimParams, Tool, ToolMaterial, ToolPart, World};
use crate::scenario::rng::Rng;
use glam::DVec3;
use std::f64::consts::PI;

/// How the angle-of-repose test is set up. Defaults in [`Default`].
#[derive(Clone, Debug, PartialEq)]
pub struct AngleOfReposeConfig {
    /// Tube inner diameter over the largest ball diameter [-] (default 10).
    pub column_diameters: f64,
    /// Settled column height over the tube diameter [-] (default 1).
    pub column_height_ratio: f64,
    /// Rough floor radius over the tube radius [-] (default 3.5).
    pub floor_radius_ratio: f64,
    /// Lift speed of the tube [m/s]; `None`: 0.05 sqrt(g H0), H0 the settled column height
    /// (slow enough that the heap forms by collapse, not by a jet: at 0.1 sqrt(g H0) the
    /// angle of mu = 0.5 spheres fell by 2 deg, at 0.2 by 6 deg).
    pub lift_speed_m_s: Option<f64>,
    /// Tube friction [-] (default 0).
    pub wall_mu: f64,
    /// Tube and floor-plane stiffness over the ball kn [-] (default 100).
    pub wall_stiffness_factor: f64,
    /// Local damping while the column settles in the tube [-] (default 0.3).
    pub settle_damping: f64,
    /// Local damping while the heap forms [-] (default 0: the contact dashpots alone).
    pub flow_damping: f64,
    /// Settled when the unbalanced-force ratio of the free balls (sum of |F| over the sum of
    /// their weights) is below this [-] (default 1e-3).
    pub settle_tol: f64,
    /// Step limit of the column's settling [-] (default 400,000).
    pub max_settle_steps: u64,
    /// Step limit of lifting and the heap's settling [-] (default 1,000,000).
    pub max_flow_steps: u64,
    /// Azimuthal sectors of the profile [-] (default 8).
    pub sectors: usize,
    /// Radial bin width over the mean ball diameter [-] (default 1).
    pub bin_width_diameters: f64,
    /// Band of heights, as fractions of the heap height, whose bins are fitted [-]
    /// (default 0.2 to 0.8).
    pub fit_band: (f64, f64),
    /// Solid fraction the settled column is assumed to reach when the ball count is chosen
    /// [-] (default 0.6).
    pub assumed_solid_fraction: f64,
}

impl Default for AngleOfReposeConfig {
    fn default() -> Self {
        Self {
            column_diameters: 10.0,
            column_height_ratio: 1.0,
            floor_radius_ratio: 3.5,
            lift_speed_m_s: None,
            wall_mu: 0.0,
            wall_stiffness_factor: 100.0,
            settle_damping: 0.3,
            flow_damping: 0.0,
            settle_tol: 1e-3,
            max_settle_steps: 400_000,
            max_flow_steps: 1_000_000,
            sectors: 8,
            bin_width_diameters: 1.0,
            fit_band: (0.2, 0.8),
            assumed_solid_fraction: 0.6,
        }
    }
}

impl AngleOfReposeConfig {
    /// Check every field; the message names the field.
    pub fn validate(&self) -> Result<(), SoilTestError> {
        check_pos(
            "angle_of_repose.column_diameters",
            self.column_diameters,
            "",
            false,
        )?;
        if self.column_diameters < 3.0 {
            return err(format!(
                "angle_of_repose.column_diameters must be >= 3, got {}",
                self.column_diameters
            ));
        }
        check_pos(
            "angle_of_repose.column_height_ratio",
            self.column_height_ratio,
            "",
            false,
        )?;
        if !(self.floor_radius_ratio > 1.5 && self.floor_radius_ratio.is_finite()) {
            return err(format!(
                "angle_of_repose.floor_radius_ratio must be > 1.5, got {}",
                self.floor_radius_ratio
            ));
        }
        if let Some(v) = self.lift_speed_m_s {
            check_pos("angle_of_repose.lift_speed_m_s", v, "m/s", false)?;
        }
        check_pos("angle_of_repose.wall_mu", self.wall_mu, "", true)?;
        check_pos(
            "angle_of_repose.wall_stiffness_factor",
            self.wall_stiffness_factor,
            "",
            false,
        )?;
        for (name, a) in [
            ("angle_of_repose.settle_damping", self.settle_damping),
            ("angle_of_repose.flow_damping", self.flow_damping),
        ] {
            if !(0.0..1.0).contains(&a) {
                return err(format!("{name} must be in [0, 1), got {a}"));
            }
        }
        check_pos("angle_of_repose.settle_tol", self.settle_tol, "", false)?;
        if self.max_settle_steps == 0 || self.max_flow_steps == 0 {
            return err("angle_of_repose.max_settle_steps and max_flow_steps must be >= 1");
        }
        if self.sectors == 0 {
            return err("angle_of_repose.sectors must be >= 1");
        }
        check_pos(
            "angle_of_repose.bin_width_diameters",
            self.bin_width_diameters,
            "",
            false,
        )?;
        let (a, b) = self.fit_band;
        if !(a >= 0.0 && a < b && b <= 1.0) {
            return err(format!(
                "angle_of_repose.fit_band must satisfy 0 <= lo < hi <= 1, got ({a}, {b})"
            ));
        }
        if !(self.assumed_solid_fraction > 0.1 && self.assumed_solid_fraction < 0.75) {
            return err(format!(
                "angle_of_repose.assumed_solid_fraction must be in (0.1, 0.75), got {}",
                self.assumed_solid_fraction
            ));
        }
        Ok(())
    }
}

/// One radial bin of the heap profile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileBin {
    /// Bin centre's horizontal distance from the tube axis [m].
    pub r_m: f64,
    /// Surface height: mean over sectors of the highest ball top [m].
    pub height_m: f64,
    /// Sectors that had a ball.
    pub sectors: usize,
    /// Whether the bin was in the fit.
    pub fitted: bool,
}

/// The measured heap.
#[derive(Clone, Debug, PartialEq)]
pub struct AngleOfReposeResult {
    /// Angle of repose [deg].
    pub angle_deg: f64,
    /// R^2 of the straight-line fit of the profile [-].
    pub fit_r_squared: f64,
    /// Radial range of the fitted bins [m].
    pub fit_range_m: (f64, f64),
    /// The profile.
    pub profile: Vec<ProfileBin>,
    /// Heap height above the floor layer's top [m].
    pub heap_height_m: f64,
    /// Mean height of the floor layer's ball tops [m].
    pub floor_top_m: f64,
    /// Tube inner radius [m].
    pub column_radius_m: f64,
    /// Settled column height above the floor layer [m].
    pub column_height_m: f64,
    /// Lift speed [m/s].
    pub lift_speed_m_s: f64,
    /// Balls of the column.
    pub ball_count: usize,
    /// Balls of the rough floor.
    pub floor_balls: usize,
    /// Column balls that rolled past the floor's edge (held there, not measured).
    pub escaped: usize,
    /// Steps taken in all.
    pub steps: u64,
    /// How the angle was measured.
    pub method: String,
}

/// A closed tube mesh: inner radius `r_in` (faces at that distance), thickness `t`, from `z0`
/// to `z1`, `n` segments.
fn tube_mesh(r_in: f64, t: f64, z0: f64, z1: f64, n: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let k = 1.0 / (PI / n as f64).cos();
    let (ri, ro) = (r_in * k, (r_in + t) * k);
    let mut v = Vec::with_capacity(4 * n);
    for s in 0..n {
        let a = 2.0 * PI * s as f64 / n as f64;
        let (c, sn) = (a.cos(), a.sin());
        v.push(DVec3::new(ri * c, ri * sn, z0));
        v.push(DVec3::new(ri * c, ri * sn, z1));
        v.push(DVec3::new(ro * c, ro * sn, z0));
        v.push(DVec3::new(ro * c, ro * sn, z1));
    }
    let zc = 0.5 * (z0 + z1);
    let rc = r_in + 0.5 * t;
    let mut tris = Vec::with_capacity(8 * n);
    for s in 0..n {
        let e = (s + 1) % n;
        let (ib0, it0, ob0, ot0) = (4 * s, 4 * s + 1, 4 * s + 2, 4 * s + 3);
        let (ib1, it1, ob1, ot1) = (4 * e, 4 * e + 1, 4 * e + 2, 4 * e + 3);
        let quads = [
            [ib0, ib1, it1, it0],
            [ob0, ot0, ot1, ob1],
            [it0, it1, ot1, ot0],
            [ib0, ob0, ob1, ib1],
        ];
        // The middle of this segment's solid: every face must wind away from it.
        let am = 2.0 * PI * (s as f64 + 0.5) / n as f64;
        let mid = DVec3::new(rc * am.cos(), rc * am.sin(), zc);
        for q in quads {
            for tri in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                let (a, b, c) = (v[tri[0]], v[tri[1]], v[tri[2]]);
                let nrm = (b - a).cross(c - a);
                let out = (a + b + c) / 3.0 - mid;
                let t = if nrm.dot(out) >= 0.0 {
                    [tri[0] as u32, tri[1] as u32, tri[2] as u32]
                } else {
                    [tri[0] as u32, tri[2] as u32, tri[1] as u32]
                };
                tris.push(t);
            }
        }
    }
    (v, tris)
}

/// Random placement of one layer of balls on the plane z = 0 (centres at z = R) within
/// radius `r_floor` of the axis, `keep` deciding which places are allowed.
fn floor_layer(
    soil: &SoilSpec,
    rng: &mut Rng,
    r_floor: f64,
    keep: impl Fn(f64, f64) -> bool,
) -> Vec<(DVec3, f64)> {
    let rmax = soil.radius_max_m;
    let cell = 2.0 * rmax;
    let n = ((2.0 * r_floor / cell).ceil() as usize).max(1);
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); n * n];
    let idx = |x: f64| (((x + r_floor) / cell).max(0.0) as usize).min(n - 1);
    let mean_area = PI * soil.mean_radius().powi(2);
    let attempts = (40.0 * PI * r_floor * r_floor / mean_area) as usize + 100;
    let mut out: Vec<(DVec3, f64)> = Vec::new();
    for _ in 0..attempts {
        let r = rng.range(soil.radius_min_m, soil.radius_max_m);
        let x = rng.range(-r_floor, r_floor);
        let y = rng.range(-r_floor, r_floor);
        let rho = (x * x + y * y).sqrt();
        if rho + r > r_floor || !keep(rho, r) {
            continue;
        }
        let p = DVec3::new(x, y, r);
        let (cx, cy) = (idx(x), idx(y));
        let mut free = true;
        'search: for gy in cy.saturating_sub(1)..=(cy + 1).min(n - 1) {
            for gx in cx.saturating_sub(1)..=(cx + 1).min(n - 1) {
                for &k in &grid[gy * n + gx] {
                    let (q, rq) = out[k as usize];
                    let s = r + rq;
                    if (q - p).length_squared() < s * s {
                        free = false;
                        break 'search;
                    }
                }
            }
        }
        if free {
            grid[cy * n + cx].push(out.len() as u32);
            out.push((p, r));
        }
    }
    out
}

/// Run the angle-of-repose test for `soil` (bonds, if any, are not installed: a heap is a
/// test of cohesionless flow).
pub fn angle_of_repose(
    soil: &SoilSpec,
    cfg: &AngleOfReposeConfig,
) -> Result<AngleOfReposeResult, SoilTestError> {
    soil.validate()?;
    cfg.validate()?;
    let dmax = 2.0 * soil.radius_max_m;
    let dmean = 2.0 * soil.mean_radius();
    let r0 = 0.5 * cfg.column_diameters * dmax;
    let h0 = cfg.column_height_ratio * 2.0 * r0;
    let r_floor = cfg.floor_radius_ratio * r0;
    let tt = dmax;
    let g = 9.81;
    let mut rng = Rng::new(soil.seed);
    // The rough floor, kept clear of the tube wall.
    let floor = floor_layer(soil, &mut rng, r_floor, |rho, r| {
        rho + r <= r0 || rho - r >= r0 + tt
    });
    let z_base = dmax;
    let volume = cfg.assumed_solid_fraction * PI * r0 * r0 * h0;
    let expected = (volume / soil.mean_ball_volume()).ceil() as usize;
    if expected + floor.len() > 200_000 {
        return err(format!(
            "angle_of_repose: about {} balls (> 200000): lower angle_of_repose.column_diameters, \
             column_height_ratio or floor_radius_ratio",
            expected + floor.len()
        ));
    }
    let fill_h = volume / (0.25 * PI * r0 * r0);
    let column = random_placement(
        soil,
        &mut rng,
        DVec3::new(-r0, -r0, z_base),
        DVec3::new(r0, r0, z_base + fill_h),
        volume,
        400 * expected.max(10),
        |p, r| (p.x * p.x + p.y * p.y).sqrt() + r <= r0,
    );
    let placed: f64 = column.iter().map(|(_, r)| 4.0 / 3.0 * PI * r.powi(3)).sum();
    if placed < 0.98 * volume {
        return err(format!(
            "angle_of_repose: random placement reached only {:.1}% of the column's ball volume; \
             lower angle_of_repose.assumed_solid_fraction",
            100.0 * placed / volume
        ));
    }
    let nf = floor.len();
    let specs: Vec<_> = floor
        .iter()
        .chain(column.iter())
        .map(|(p, r)| soil.ball(*p, *r))
        .collect();
    let kw = cfg.wall_stiffness_factor;
    let floor_mat = ToolMaterial::new(kw * soil.kn_n_m, kw * soil.ks_n_m, soil.mu);
    let tube_mat = ToolMaterial::new(kw * soil.kn_n_m, kw * soil.ks_n_m, cfg.wall_mu);
    let (tv, tt_tris) = tube_mesh(r0, tt, 0.0, z_base + fill_h + dmax, 48);
    let tools = vec![
        Tool {
            name: "floor".into(),
            parts: vec![ToolPart {
                name: "floor".into(),
                shape: Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
                material: floor_mat,
            }],
            motion: Motion::fixed(),
            reference: DVec3::ZERO,
        },
        Tool {
            name: "tube".into(),
            parts: vec![ToolPart {
                name: "tube".into(),
                shape: Shape::Mesh(TriMesh::new(tv, tt_tris, dmax)),
                material: tube_mat,
            }],
            motion: Motion::fixed(),
            reference: DVec3::ZERO,
        },
    ];
    let params = SimParams {
        local_damping: cfg.settle_damping,
        law: soil.law,
        skin: 0.2 * soil.mean_radius(),
        max_speed: 100.0,
        ..SimParams::default()
    };
    let mut w = World::new(params, &specs, tools, None)
        .map_err(|e| SoilTestError(format!("angle_of_repose: {e}")))?;
    let mut fixed = FixedBalls {
        idx: (0..nf).collect(),
    };
    let mut free: Vec<bool> = (0..w.balls.len()).map(|k| k >= nf).collect();
    fixed.hold(&mut w);
    let mut steps = settle(
        &mut w,
        &fixed,
        &free,
        cfg.settle_tol,
        2000,
        cfg.max_settle_steps,
        "angle_of_repose.max_settle_steps",
        "angle_of_repose column settling",
    )?;
    let floor_top = floor.iter().map(|(p, r)| p.z + r).sum::<f64>() / nf.max(1) as f64;
    let column_top = (nf..w.balls.len())
        .map(|k| w.balls.pos[k].z + w.balls.radius[k])
        .fold(f64::NEG_INFINITY, f64::max);
    let column_height = column_top - floor_top;
    let lift = cfg
        .lift_speed_m_s
        .unwrap_or(0.05 * (g * column_height.max(dmax)).sqrt());
    // 2. Lift the tube and let the heap form.
    w.params.local_damping = cfg.flow_damping;
    w.tools[1].motion = Motion {
        velocity: DVec3::new(0.0, 0.0, lift),
        start_s: w.time,
        ..Motion::fixed()
    };
    let t_lift = w.time;
    let mut escaped = 0usize;
    let mut n = 0u64;
    let check = 100u64;
    let mut clear = false;
    loop {
        for _ in 0..check {
            step(&mut w, &fixed, "angle_of_repose heap")?;
        }
        n += check;
        let mut top = f64::NEG_INFINITY;
        for (k, is_free) in free.iter_mut().enumerate().skip(nf) {
            if !*is_free {
                continue;
            }
            let p = w.balls.pos[k];
            if (p.x * p.x + p.y * p.y).sqrt() > r_floor - dmax {
                *is_free = false;
                fixed.idx.push(k);
                escaped += 1;
            } else {
                top = top.max(p.z + w.balls.radius[k]);
            }
        }
        fixed.hold(&mut w);
        // The tube is clear once its bottom has risen a diameter above every free ball.
        clear = clear || lift * (w.time - t_lift) > top + dmax;
        if clear && unbalanced_ratio(&w, &free, g) < cfg.settle_tol {
            break;
        }
        if n >= cfg.max_flow_steps {
            return err(format!(
                "angle_of_repose: the heap did not settle within {n} steps (unbalanced-force ratio \
                 {:.3e}); raise angle_of_repose.max_flow_steps",
                unbalanced_ratio(&w, &free, g)
            ));
        }
    }
    steps += n;
    // 3. The profile.
    let bw = cfg.bin_width_diameters * dmean;
    let nb = (r_floor / bw).ceil() as usize + 1;
    let ns = cfg.sectors;
    let mut top = vec![f64::NEG_INFINITY; nb * ns];
    for (k, _) in free.iter().enumerate().skip(nf).filter(|(_, f)| **f) {
        let p = w.balls.pos[k];
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let b = ((rho / bw) as usize).min(nb - 1);
        let a = p.y.atan2(p.x) + PI;
        let s = ((a / (2.0 * PI) * ns as f64) as usize).min(ns - 1);
        let t = &mut top[b * ns + s];
        *t = t.max(p.z + w.balls.radius[k]);
    }
    let mut profile = Vec::new();
    for b in 0..nb {
        let cells: Vec<f64> = top[b * ns..(b + 1) * ns]
            .iter()
            .copied()
            .filter(|t| t.is_finite())
            .collect();
        if 2 * cells.len() < ns {
            // The heap's edge: the profile ends at the first bin most sectors miss.
            if b > 0 {
                break;
            }
            continue;
        }
        profile.push(ProfileBin {
            r_m: (b as f64 + 0.5) * bw,
            height_m: cells.iter().sum::<f64>() / cells.len() as f64,
            sectors: cells.len(),
            fitted: false,
        });
    }
    let (kmax, hmax) = profile
        .iter()
        .enumerate()
        .map(|(k, p)| (k, p.height_m))
        .fold((0, f64::NEG_INFINITY), |a, x| if x.1 > a.1 { x } else { a });
    let heap_h = hmax - floor_top;
    if heap_h.is_nan() || heap_h <= dmean {
        return err(format!(
            "angle_of_repose: no heap formed (height {heap_h:.4} m above the floor layer); \
             check the soil's friction or angle_of_repose.column_height_ratio"
        ));
    }
    let (lo, hi) = (
        floor_top + cfg.fit_band.0 * heap_h,
        floor_top + cfg.fit_band.1 * heap_h,
    );
    let mut xs = Vec::new();
    for p in profile.iter_mut().skip(kmax) {
        if p.height_m >= lo && p.height_m <= hi {
            p.fitted = true;
            xs.push((p.r_m, p.height_m));
        }
    }
    if xs.len() < 3 {
        return err(format!(
            "angle_of_repose: only {} profile bins in the fit band; lower \
             angle_of_repose.bin_width_diameters or raise column_diameters",
            xs.len()
        ));
    }
    let r_out = xs.iter().map(|p| p.0).fold(0.0, f64::max);
    if r_out > r_floor - 2.0 * dmax {
        return err(format!(
            "angle_of_repose: the heap reaches the rough floor's edge ({r_out:.4} m of \
             {r_floor:.4} m); raise angle_of_repose.floor_radius_ratio"
        ));
    }
    let (_, slope, r2) = super::fit_line(&xs, "angle_of_repose profile (r, height)")?;
    Ok(AngleOfReposeResult {
        angle_deg: (-slope).atan().to_degrees(),
        fit_r_squared: r2,
        fit_range_m: (xs.iter().map(|p| p.0).fold(f64::INFINITY, f64::min), r_out),
        profile,
        heap_height_m: heap_h,
        floor_top_m: floor_top,
        column_radius_m: r0,
        column_height_m: column_height,
        lift_speed_m_s: lift,
        ball_count: w.balls.len() - nf,
        floor_balls: nf,
        escaped,
        steps,
        method: format!(
            "surface profile: highest ball top per radial bin ({:.2} mean diameters wide) and \
             {ns} azimuthal sectors, averaged over the sectors; least-squares line through the \
             bins outside the summit between {:.0}% and {:.0}% of the heap height; angle = \
             atan(-slope)",
            cfg.bin_width_diameters,
            100.0 * cfg.fit_band.0,
            100.0 * cfg.fit_band.1
        ),
    })
}
