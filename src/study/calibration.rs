//! Calibration: fit named scenario parameters to a measured target by running the engine.
//!
//! The study's calibration: the ball stiffness kn (= ks) [N/m] and the parallel bonds'
//! stiffness kn_bar (= ks_bar) [Pa/m] on a log grid against the field cone index (a mean of
//! 490 kPa over 0-150 mm, a stated range of 450-600 kPa). For each grid point and packing
//! seed a cone penetrometer run gives readings every 25 mm; the error of a grid point is
//!
//! - `rel_err`: |mean over seeds of the 25-150 mm mean - 490| / 490 [-] (the ranking), and
//! - `share_in_range`: the share of the 25 mm readings (one per seed) inside 450-600 kPa [-]
//!   (reported beside it, a tie-breaker).
//!
//! One number (the mean) cannot fix two parameters: the report gives the whole error surface
//! and the valley of grid points whose error is within the seed noise of the best.

use super::dem_simulator::DemSimulator;
use super::measured::{Depth, MeasuredData, Observable};
use super::sweep::set_path;
use crate::output::svg::{Series, line_plot};
use serde::Serialize;
use serde_json::{Value, json};
use std::path::Path;

/// Depth of the cone's first reading below the surface [m] (its readings go at 25 mm steps).
const FIRST_READING_M: f64 = 0.025;

/// What a calibration aims at (from the measured data and its sidecar).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConeTarget {
    /// Target mean cone index [kPa].
    pub mean_kpa: f64,
    /// Top of the band the mean is taken over [m] (readings at 0 m are excluded: 25 mm up).
    pub from_m: f64,
    /// Bottom of the band [m].
    pub to_m: f64,
    /// Stated range (min, max) [kPa], if the sidecar gives one.
    pub range_kpa: Option<(f64, f64)>,
    /// The depth whose readings the range is checked on [m].
    pub range_depth_m: f64,
}

impl ConeTarget {
    /// The first cone-index row of `data` (a band or a depth) and the sidecar's range.
    pub fn from_data(data: &MeasuredData) -> Result<Self, String> {
        let row = data
            .rows
            .iter()
            .find(|r| {
                r.values
                    .iter()
                    .any(|m| m.observable == Observable::ConeIndex)
            })
            .ok_or("the measured data have no cone_index_kpa")?;
        let mean = row
            .values
            .iter()
            .find(|m| m.observable == Observable::ConeIndex)
            .map(|m| m.value)
            .ok_or("no cone index value")?;
        if mean.is_nan() || mean <= 0.0 {
            return Err(format!(
                "cone_index_kpa: the calibration target must be > 0 kPa (its error is relative \
                 to it), got {mean}"
            ));
        }
        // The cone's readings start at 25 mm (they are taken at 25 mm steps): a band's top
        // shallower than that starts at the first reading.
        let (from, to) = match row.condition.depth {
            Depth::Band { from_m, to_m } if to_m < FIRST_READING_M => {
                return Err(format!(
                    "depth_to_m: the calibration band {from_m}-{to_m} m ends above the cone's \
                     first reading at {FIRST_READING_M} m; it must reach at least that deep"
                ));
            }
            Depth::Band { from_m, to_m } => (from_m.max(FIRST_READING_M), to_m),
            Depth::At { depth_m } => (depth_m, depth_m),
        };
        let range = data
            .sidecar
            .ranges
            .iter()
            .find(|r| r.observable == "cone_index_kpa")
            .map(|r| (r.min, r.max));
        Ok(ConeTarget {
            mean_kpa: mean,
            from_m: from,
            to_m: to,
            range_kpa: range,
            range_depth_m: from,
        })
    }
}

/// The grid and the runs.
#[derive(Clone, Debug)]
pub struct CalibrationSpec {
    /// Ball stiffnesses kn = ks [N/m].
    pub kn: Vec<f64>,
    /// Bond stiffnesses kn_bar = ks_bar [Pa/m].
    pub kn_bar: Vec<f64>,
    /// Packing seeds per grid point (>= 1; the study asks for >= 2).
    pub seeds: Vec<u64>,
}

impl CalibrationSpec {
    /// The study's grid: kn 5e3-5e4 N/m (5 points) x kn_bar 1e2-1e9 Pa/m (8 points), 2 seeds.
    pub fn study() -> Self {
        CalibrationSpec {
            kn: log_grid(5e3, 5e4, 5),
            kn_bar: log_grid(1e2, 1e9, 8),
            seeds: vec![1, 2],
        }
    }
}

/// `n` points from `lo` to `hi`, equally spaced in log.
pub fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![lo];
    }
    (0..n)
        .map(|k| {
            let t = k as f64 / (n - 1) as f64;
            let v = (lo.ln() + t * (hi.ln() - lo.ln())).exp();
            // Three significant digits, so grids print cleanly.
            let p = 10f64.powi(v.log10().floor() as i32 - 2);
            (v / p).round() * p
        })
        .collect()
}

/// One grid point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridPoint {
    /// kn = ks [N/m].
    pub kn_n_m: f64,
    /// kn_bar = ks_bar [Pa/m].
    pub kn_bar_pa_m: f64,
    /// Band mean per seed [kPa] (None: the run failed).
    pub band_mean_kpa: Vec<Option<f64>>,
    /// Reading at the range depth per seed [kPa].
    pub range_depth_kpa: Vec<Option<f64>>,
    /// Mean over seeds of the band mean [kPa].
    pub mean_kpa: Option<f64>,
    /// Between-seed sd of the band mean [kPa].
    pub sd_kpa: Option<f64>,
    /// Relative error of the mean against the target [-].
    pub rel_err: Option<f64>,
    /// Share of the range-depth readings inside the stated range [-].
    pub share_in_range: Option<f64>,
    /// Why runs failed.
    pub failures: Vec<String>,
}

/// The calibration's result.
#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    /// The target.
    pub target: ConeTarget,
    /// Every grid point, kn-major.
    pub grid: Vec<GridPoint>,
    /// Index of the best grid point (least rel_err, then the largest share in range).
    pub best: Option<usize>,
    /// Grid points within the noise of the best: the valley.
    pub valley: Vec<usize>,
    /// The valley's tolerance on rel_err [-].
    pub valley_tolerance: f64,
    /// What the data can identify, in words.
    pub identifiability: String,
    /// Runs the grid took (executed now, or earlier and recalled from an on-disk memo).
    pub runs: usize,
    /// Wall time [s].
    pub wall_time_s: f64,
}

impl Calibration {
    /// The grid's axes as a spec (its distinct kn and kn_bar values; no seeds).
    fn spec_axes(&self) -> CalibrationSpec {
        let axis = |f: fn(&GridPoint) -> f64| {
            let mut v: Vec<f64> = self.grid.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        };
        CalibrationSpec {
            kn: axis(|g| g.kn_n_m),
            kn_bar: axis(|g| g.kn_bar_pa_m),
            seeds: Vec::new(),
        }
    }
}

/// The scenario of one grid point and seed.
pub fn grid_scenario(
    base: &Value,
    kn: f64,
    kn_bar: f64,
    seed: u64,
    depth_m: f64,
) -> Result<Value, String> {
    let mut d = base.clone();
    set_path(&mut d, "seed", json!(seed))?;
    set_path(&mut d, "soil.kn_n_m", json!(kn))?;
    set_path(&mut d, "soil.ks_n_m", json!(kn))?;
    if d.pointer("/bonds/kind").and_then(Value::as_str) != Some("parallel") {
        return Err(
            "calibration: the base scenario needs parallel bonds (bonds.kind parallel)".into(),
        );
    }
    set_path(&mut d, "bonds.kn_pa_m", json!(kn_bar))?;
    set_path(&mut d, "bonds.ks_pa_m", json!(kn_bar))?;
    let cur = d
        .pointer("/tools/0/preset/cone/depth_m")
        .and_then(Value::as_f64)
        .ok_or("calibration: the base's first tool must be a cone_penetrometer preset")?;
    if depth_m > cur {
        set_path(&mut d, "tools.0.preset.cone.depth_m", json!(depth_m))?;
    }
    Ok(d)
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, sd)
}

/// Run the grid with `sim` (its base is the cone scenario; each run stands on its own bed:
/// kn enters the bed, kn_bar does not).
pub fn calibrate(
    sim: &mut DemSimulator,
    target: &ConeTarget,
    spec: &CalibrationSpec,
) -> Result<Calibration, String> {
    if spec.kn.is_empty() || spec.kn_bar.is_empty() || spec.seeds.is_empty() {
        return Err("calibration: empty grid or no seeds".into());
    }
    if spec
        .kn
        .iter()
        .chain(&spec.kn_bar)
        .any(|x| !(x.is_finite() && *x > 0.0))
    {
        return Err("calibration: every kn and kn_bar must be a positive number".into());
    }
    let start = std::time::Instant::now();
    // Runs recalled from an on-disk memo were executed for this calibration before.
    let before = sim.runs_executed() + sim.runs_recalled();
    let base = sim.base().clone();
    let mut jobs = Vec::new();
    for &kn in &spec.kn {
        for &kb in &spec.kn_bar {
            for &s in &spec.seeds {
                let d = grid_scenario(&base, kn, kb, s, target.to_m)?;
                jobs.push((d.clone(), d));
            }
        }
    }
    sim.announce(
        "calibration",
        &format!(
            "{} x {} grid points x {} seeds: {} cone runs",
            spec.kn.len(),
            spec.kn_bar.len(),
            spec.seeds.len(),
            jobs.len()
        ),
    );
    let res = sim.run_scenarios(&jobs);
    let mut it = res.into_iter();
    let mut grid = Vec::new();
    for &kn in &spec.kn {
        for &kb in &spec.kn_bar {
            let mut band = Vec::new();
            let mut at = Vec::new();
            let mut failures = Vec::new();
            for _ in &spec.seeds {
                match it.next() {
                    Some(Ok(summary)) => {
                        let b = super::dem_simulator::cone_in(
                            &summary,
                            &Depth::Band {
                                from_m: target.from_m,
                                to_m: target.to_m,
                            },
                        );
                        let a = super::dem_simulator::cone_in(
                            &summary,
                            &Depth::At {
                                depth_m: target.range_depth_m,
                            },
                        );
                        if let Err(e) = &b {
                            failures.push(e.clone());
                        }
                        band.push(b.ok());
                        at.push(a.ok());
                    }
                    Some(Err(e)) => {
                        failures.push(e);
                        band.push(None);
                        at.push(None);
                    }
                    None => failures.push("internal: missing result".into()),
                }
            }
            let ok: Vec<f64> = band.iter().flatten().copied().collect();
            let (mean, sd) = if ok.is_empty() {
                (None, None)
            } else {
                let (m, s) = mean_sd(&ok);
                (Some(m), Some(s))
            };
            let rel = mean.map(|m| (m - target.mean_kpa).abs() / target.mean_kpa);
            let share = target.range_kpa.and_then(|(lo, hi)| {
                let v: Vec<f64> = at.iter().flatten().copied().collect();
                (!v.is_empty()).then(|| {
                    v.iter().filter(|x| (lo..=hi).contains(*x)).count() as f64 / v.len() as f64
                })
            });
            grid.push(GridPoint {
                kn_n_m: kn,
                kn_bar_pa_m: kb,
                band_mean_kpa: band,
                range_depth_kpa: at,
                mean_kpa: mean,
                sd_kpa: sd,
                rel_err: rel,
                share_in_range: share,
                failures,
            });
        }
    }
    let best = (0..grid.len())
        .filter(|&i| grid[i].rel_err.is_some())
        .min_by(|&a, &b| {
            let ka = (
                grid[a].rel_err.unwrap_or(f64::INFINITY),
                -grid[a].share_in_range.unwrap_or(0.0),
            );
            let kb = (
                grid[b].rel_err.unwrap_or(f64::INFINITY),
                -grid[b].share_in_range.unwrap_or(0.0),
            );
            ka.0.total_cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
        });
    // The valley: within two standard errors of the best's mean (seed noise), at least 2%.
    let n_seeds = spec.seeds.len() as f64;
    let tol = best
        .and_then(|b| grid[b].sd_kpa)
        .map(|sd| (2.0 * sd / n_seeds.sqrt() / target.mean_kpa).max(0.02))
        .unwrap_or(0.02);
    let valley: Vec<usize> = match best.and_then(|b| grid[b].rel_err) {
        Some(e0) => (0..grid.len())
            .filter(|&i| grid[i].rel_err.is_some_and(|e| e <= e0 + tol))
            .collect(),
        None => Vec::new(),
    };
    let identifiability = identifiability_text(&grid, best, &valley, tol, spec);
    Ok(Calibration {
        target: target.clone(),
        grid,
        best,
        valley,
        valley_tolerance: tol,
        identifiability,
        runs: sim.runs_executed() + sim.runs_recalled() - before,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

fn identifiability_text(
    grid: &[GridPoint],
    best: Option<usize>,
    valley: &[usize],
    tol: f64,
    spec: &CalibrationSpec,
) -> String {
    let Some(b) = best else {
        return "no grid point gave a cone index: nothing is identified".into();
    };
    let range = |f: &dyn Fn(&GridPoint) -> f64| {
        let v: Vec<f64> = valley.iter().map(|&i| f(&grid[i])).collect();
        (
            v.iter().copied().fold(f64::INFINITY, f64::min),
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    };
    let (kn_lo, kn_hi) = range(&|g| g.kn_n_m);
    let (kb_lo, kb_hi) = range(&|g| g.kn_bar_pa_m);
    let mut kns: Vec<f64> = valley.iter().map(|&i| grid[i].kn_n_m).collect();
    kns.sort_by(f64::total_cmp);
    kns.dedup();
    let mut kbs: Vec<f64> = valley.iter().map(|&i| grid[i].kn_bar_pa_m).collect();
    kbs.sort_by(f64::total_cmp);
    kbs.dedup();
    format!(
        "One number (the 0-150 mm mean cone index) cannot fix two parameters. The best grid point is kn = {:.3e} N/m, kn_bar = {:.3e} Pa/m (relative error {:.1}%), but {} of {} grid points lie within {:.1} percentage points of it (two standard errors of the seed scatter, at least 2): a valley spanning kn {:.3e}-{:.3e} N/m ({} of {} values) and kn_bar {:.3e}-{:.3e} Pa/m ({} of {} values). {}",
        grid[b].kn_n_m,
        grid[b].kn_bar_pa_m,
        100.0 * grid[b].rel_err.unwrap_or(f64::NAN),
        valley.len(),
        grid.len(),
        100.0 * tol,
        kn_lo,
        kn_hi,
        kns.len(),
        spec.kn.len(),
        kb_lo,
        kb_hi,
        kbs.len(),
        spec.kn_bar.len(),
        if kbs.len() > 1 && kns.len() == 1 {
            "The cone index pins the ball stiffness at this grid's resolution; the bond stiffness is not identified over the valley's range."
        } else if kbs.len() > 1 && kns.len() > 1 {
            "Neither parameter is pinned: the data identify only a combination of them."
        } else {
            "At this grid's resolution the valley is one point, but a second observable (a profile with depth, a shear test) is still needed to confirm two parameters."
        }
    ) + &edge_text(&best_on_edge(&grid[b], spec))
}

/// The parameters whose best value lies on the grid's edge (its smallest or largest of at
/// least three values: on an axis of two every value is an end, and the edge says nothing),
/// with that value and which end: `("kn", 5e4, "largest")`.
pub fn best_on_edge(
    best: &GridPoint,
    spec: &CalibrationSpec,
) -> Vec<(&'static str, f64, &'static str)> {
    let mut out = Vec::new();
    for (name, v, axis) in [
        ("kn", best.kn_n_m, &spec.kn),
        ("kn_bar", best.kn_bar_pa_m, &spec.kn_bar),
    ] {
        if axis.len() < 3 {
            continue;
        }
        let lo = axis.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = axis.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if v == lo {
            out.push((name, v, "smallest"));
        } else if v == hi {
            out.push((name, v, "largest"));
        }
    }
    out
}

/// The sentence that warns of a best point on the grid's edge (empty when it is inside).
fn edge_text(edges: &[(&str, f64, &str)]) -> String {
    if edges.is_empty() {
        return String::new();
    }
    let what: Vec<String> = edges
        .iter()
        .map(|(n, v, end)| format!("{n} = {v:.3e}, the grid's {end}"))
        .collect();
    format!(
        " The best point lies on the grid's edge ({}): the error may fall further beyond it, so \
         extend the grid before trusting the best point.",
        what.join("; ")
    )
}

/// The calibration as JSON.
pub fn calibration_json(c: &Calibration) -> Value {
    json!({
        "schema_version": 1,
        "target": c.target,
        "error_definition": "rel_err = |mean over seeds of the mean cone index over the band - target| / target; share_in_range = share of the readings at range_depth_m (one per seed) inside the stated range",
        "best": c.best.map(|b| json!({
            "kn_n_m": c.grid[b].kn_n_m, "kn_bar_pa_m": c.grid[b].kn_bar_pa_m,
            "mean_kpa": c.grid[b].mean_kpa, "rel_err": c.grid[b].rel_err,
            "share_in_range": c.grid[b].share_in_range,
        })),
        "valley": c.valley.iter().map(|&i| json!({"kn_n_m": c.grid[i].kn_n_m, "kn_bar_pa_m": c.grid[i].kn_bar_pa_m, "rel_err": c.grid[i].rel_err})).collect::<Vec<_>>(),
        "valley_tolerance": c.valley_tolerance,
        "best_on_edge": c.best.map(|b| best_on_edge(&c.grid[b], &c.spec_axes()).iter().map(|(n, v, end)| json!({"parameter": n, "value": v, "end": end})).collect::<Vec<_>>()),
        "identifiability": c.identifiability,
        "grid": c.grid,
        "runs": c.runs,
        "wall_time_s": c.wall_time_s,
    })
}

/// Error-surface plots: relative error [%] against log10 kn_bar, one line per kn.
pub fn error_surface_svg(c: &Calibration) -> String {
    let mut kns: Vec<f64> = c.grid.iter().map(|g| g.kn_n_m).collect();
    kns.dedup();
    let labels: Vec<String> = kns.iter().map(|k| format!("kn {k:.3e} N/m")).collect();
    let series: Vec<Series> = kns
        .iter()
        .zip(&labels)
        .map(|(k, l)| Series {
            label: l,
            points: c
                .grid
                .iter()
                .filter(|g| g.kn_n_m == *k)
                .filter_map(|g| Some((g.kn_bar_pa_m.log10(), 100.0 * g.rel_err?)))
                .collect(),
        })
        .collect();
    line_plot(
        "Calibration error surface: cone index 25-150 mm against 490 kPa",
        "log10 kn_bar [Pa/m]",
        "relative error [%]",
        &series,
    )
}

/// The calibration as Markdown (plots named relative to the document).
pub fn calibration_markdown(c: &Calibration, plot: &str) -> String {
    let mut s =
        String::from("## Calibration: ball and bond stiffness against the field cone index\n\n");
    s += &format!(
        "Target: {:.0} kPa, the mean over {:.3}-{:.3} m{}. Error: relative error of the seed-mean band mean; share of the {:.3} m readings inside the stated range. {} runs, {:.0} s.\n\n",
        c.target.mean_kpa,
        c.target.from_m,
        c.target.to_m,
        c.target
            .range_kpa
            .map(|(a, b)| format!(" (stated range {a:.0}-{b:.0} kPa, not an sd)"))
            .unwrap_or_default(),
        c.target.range_depth_m,
        c.runs,
        c.wall_time_s
    );
    s += "| kn [N/m] | kn_bar [Pa/m] | mean [kPa] | sd [kPa] | rel. error [%] | share in range |\n|---|---|---|---|---|---|\n";
    for (i, g) in c.grid.iter().enumerate() {
        let f = |x: Option<f64>, k: f64| x.map(|v| format!("{:.1}", k * v)).unwrap_or("-".into());
        s += &format!(
            "| {:.3e} | {:.3e} | {} | {} | {}{} | {} |\n",
            g.kn_n_m,
            g.kn_bar_pa_m,
            f(g.mean_kpa, 1.0),
            f(g.sd_kpa, 1.0),
            f(g.rel_err, 100.0),
            if Some(i) == c.best {
                " (best)"
            } else if c.valley.contains(&i) {
                " (valley)"
            } else {
                ""
            },
            g.share_in_range
                .map(|v| format!("{v:.2}"))
                .unwrap_or("-".into()),
        );
    }
    s += &format!(
        "\n![error surface]({plot})\n\n**Identifiability.** {}\n",
        c.identifiability
    );
    s
}

/// Write `calibration.json`, `calibration.md` and `plots/error_surface.svg` into `dir`.
pub fn write_calibration(dir: &Path, c: &Calibration) -> std::io::Result<()> {
    std::fs::create_dir_all(dir.join("plots"))?;
    std::fs::write(
        dir.join("calibration.json"),
        serde_json::to_string_pretty(&calibration_json(c))? + "\n",
    )?;
    std::fs::write(dir.join("plots/error_surface.svg"), error_surface_svg(c))?;
    std::fs::write(
        dir.join("calibration.md"),
        calibration_markdown(c, "plots/error_surface.svg"),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(kn: f64, kb: f64, rel: f64) -> GridPoint {
        GridPoint {
            kn_n_m: kn,
            kn_bar_pa_m: kb,
            band_mean_kpa: vec![Some(490.0 * (1.0 + rel))],
            range_depth_kpa: vec![None],
            mean_kpa: Some(490.0 * (1.0 + rel)),
            sd_kpa: Some(0.0),
            rel_err: Some(rel),
            share_in_range: None,
            failures: Vec::new(),
        }
    }

    /// What the data can identify, on hand-made grids: a valley along kn_bar at one kn pins
    /// kn and leaves kn_bar free; a valley across both pins neither; a best point on the
    /// grid's edge is flagged with its parameter, value and end, and one inside is not.
    #[test]
    fn identifiability_names_the_valley_and_flags_a_best_point_on_the_grids_edge() {
        let spec = CalibrationSpec {
            kn: vec![1e4, 2e4, 4e4],
            kn_bar: vec![1e2, 1e5, 1e8],
            seeds: vec![1],
        };
        let grid_of = |rel: &dyn Fn(usize, usize) -> f64| -> Vec<GridPoint> {
            let mut g = Vec::new();
            for (a, &kn) in spec.kn.iter().enumerate() {
                for (b, &kb) in spec.kn_bar.iter().enumerate() {
                    g.push(point(kn, kb, rel(a, b)));
                }
            }
            g
        };
        // A valley along kn_bar at the middle kn (index 1): points 3, 4, 5.
        let g = grid_of(&|a, b| if a == 1 { 0.05 + 0.001 * b as f64 } else { 0.5 });
        let t = identifiability_text(&g, Some(3), &[3, 4, 5], 0.02, &spec);
        assert!(t.contains("pins the ball stiffness"), "{t}");
        assert!(t.contains("3 of 9 grid points"), "{t}");
        // kn in the middle, kn_bar at its smallest: the edge is flagged for kn_bar only.
        assert_eq!(
            best_on_edge(&g[3], &spec),
            vec![("kn_bar", 1e2, "smallest")]
        );
        assert!(
            t.contains("grid's edge (kn_bar = 1.000e2, the grid's smallest)"),
            "{t}"
        );
        // A valley across both, best at the largest kn and the middle kn_bar.
        let g = grid_of(&|a, b| 0.05 + 0.001 * (a + b) as f64);
        let t = identifiability_text(&g, Some(7), &[4, 5, 7, 8], 0.02, &spec);
        assert!(t.contains("Neither parameter is pinned"), "{t}");
        assert!(t.contains("kn = 4.000e4, the grid's largest"), "{t}");
        assert_eq!(best_on_edge(&g[7], &spec), vec![("kn", 4e4, "largest")]);
        // An axis of two values has no inside: no edge is flagged on it.
        let two = CalibrationSpec {
            kn: vec![1e4, 2e4],
            kn_bar: vec![1e2, 1e5, 1e8],
            seeds: vec![1],
        };
        assert!(best_on_edge(&point(2e4, 1e5, 0.1), &two).is_empty());
        // Inside the grid on both axes: no edge sentence.
        let t = identifiability_text(&g, Some(4), &[4], 0.02, &spec);
        assert!(best_on_edge(&g[4], &spec).is_empty());
        assert!(!t.contains("edge"), "{t}");
        assert!(t.contains("the valley is one point"), "{t}");
    }

    #[test]
    fn log_grid_spans_the_range() {
        let g = log_grid(1e2, 1e9, 8);
        assert_eq!(g.len(), 8);
        assert!((g[0] - 1e2).abs() < 1e-9 && (g[7] - 1e9).abs() < 1.0);
        assert!((g[1] - 1e3).abs() < 1e-6);
        let k = log_grid(5e3, 5e4, 5);
        assert!((k[4] - 5e4).abs() < 1e-6 && k.windows(2).all(|w| w[1] > w[0]));
    }
}
