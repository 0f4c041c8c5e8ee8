//! `soilbin loop-report`: the measured-data loop applied to the study, written up as
//! `docs/loop-report.md`.
//!
//! Three parts, each from real runs:
//! 1. the calibration of ball stiffness kn and bond stiffness kn_bar against the field's
//!    cone-index summary (the study's procedure, with its error surface and what one number
//!    can and cannot identify);
//! 2. the loop on the same summary with the calibrated soil (having been calibrated on it,
//!    the honest outcome is `nothing_to_explain` or `insufficient_data`; it is reported as it
//!    comes);
//! 3. a sensitivity table: how much each catalogued effect, at two magnitudes, moves the
//!    tine's draft at the study's depths, set beside the study's 13.4-60.4% draft errors.
//!
//! No draft data are reconstructed from the study's relative errors: the table says which
//! effects are large enough to matter, not which one the field had.

use super::calibration::{self, CalibrationSpec, ConeTarget, log_grid};
use super::dem_simulator::{DemOptions, DemSimulator};
use super::effects::{EffectName, catalogue};
use super::loop_cli::{LoopFidelity, apply_fidelity, read_scenario};
use super::measured::{self, Condition, Depth, Observable};
use super::residual_loop::{EffectSetting, LoopOptions, RunRequest, Simulator, run_loop};
use super::sweep::set_path;
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// What to run.
#[derive(Clone, Debug)]
pub struct LoopReportOptions {
    /// The examples folder (study-cone.json, study-tine.json).
    pub examples: PathBuf,
    /// The field cone-index summary (CSV with its sidecar beside it).
    pub field_data: PathBuf,
    /// The Markdown to write; its runs' reports go into a folder of the same stem.
    pub doc: PathBuf,
    /// Fidelity of every run.
    pub fidelity: LoopFidelity,
    /// Packing seeds per calibration point and per sensitivity point (>= 1).
    pub seeds: u64,
    /// Grid sizes of the calibration (kn points, kn_bar points).
    pub grid: (usize, usize),
    /// Tine depths of the sensitivity table [m].
    pub depths_m: Vec<f64>,
    /// Runs at once (0: all cores).
    pub threads: usize,
    /// Bed cache.
    pub cache_dir: PathBuf,
}

/// The study's draft errors against the field, as the study states them [%]: the smallest
/// and largest over its depths in `data/study-dem-results.csv` (the range, not data: nothing
/// is reconstructed from it).
pub fn study_draft_error_pct() -> (f64, f64) {
    super::published::study_dem_results()
        .iter()
        .filter(|r| r.quantity == "draft_relative_error")
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
            (lo.min(r.low), hi.max(r.high))
        })
}

/// The study's cone calibration error [%], from `data/study-dem-results.csv`.
fn study_calibration_error_pct() -> f64 {
    super::published::find(
        super::published::study_dem_results(),
        "cone_calibration_relative_error",
        None,
    )
    .map_or(f64::NAN, |r| r.low)
}

/// One row of the sensitivity table.
#[derive(Clone, Debug)]
pub struct SensitivityRow {
    /// The effect.
    pub effect: EffectName,
    /// Its magnitude (in the effect's unit).
    pub magnitude: f64,
    /// Unit of the magnitude.
    pub unit: &'static str,
    /// Per depth: mean over seeds of the draft change against the base on the same seed [%],
    /// and its between-seed sd [%] (None when a run failed).
    pub change_pct: Vec<Option<(f64, f64)>>,
}

/// Run everything and write the report; returns the Markdown.
pub fn loop_report(o: &LoopReportOptions) -> Result<String, String> {
    if o.seeds == 0 {
        return Err("seeds must be >= 1".into());
    }
    if o.depths_m.is_empty() {
        return Err("depths: at least one depth".into());
    }
    let t0 = Instant::now();
    let stem = o.doc.with_extension("");
    let run_dir = stem.clone();
    std::fs::create_dir_all(&run_dir)
        .map_err(|e| format!("cannot create {}: {e}", run_dir.display()))?;
    let seeds: Vec<u64> = (1..=o.seeds).collect();
    let mut opts = DemOptions::new(&o.cache_dir);
    opts.threads = o.threads;
    opts.verbose = true;
    // Every run's summary is kept beside the bed cache: the report can be rewritten (a new
    // table layout, another depth) without running again what it already ran.
    opts.memo_dir = Some(o.cache_dir.join("loop-report-runs"));

    // 1. Calibration.
    let data = measured::load(&o.field_data, None).map_err(|e| format!("field cone index: {e}"))?;
    let target = ConeTarget::from_data(&data)?;
    let mut cone = read_scenario(&o.examples.join("study-cone.json"))?;
    apply_fidelity(&mut cone, o.fidelity)?;
    let mut cone_sim = DemSimulator::new(cone.clone(), &o.examples, opts.clone())?;
    let spec = CalibrationSpec {
        kn: log_grid(5e3, 5e4, o.grid.0),
        kn_bar: log_grid(1e2, 1e9, o.grid.1),
        seeds: seeds.clone(),
    };
    eprintln!(
        "[loop-report] calibration: {} x {} grid x {} seeds",
        spec.kn.len(),
        spec.kn_bar.len(),
        spec.seeds.len()
    );
    let cal = calibration::calibrate(&mut cone_sim, &target, &spec)?;
    let cal_dir = run_dir.join("calibration");
    calibration::write_calibration(&cal_dir, &cal)
        .map_err(|e| format!("cannot write {}: {e}", cal_dir.display()))?;

    // 2. The loop on the field summary, with the calibrated soil.
    let best = cal.best.map(|k| &cal.grid[k]);
    let mut calibrated = cone.clone();
    if let Some(b) = best {
        for (path, v) in [
            ("soil.kn_n_m", b.kn_n_m),
            ("soil.ks_n_m", b.kn_n_m),
            ("bonds.kn_pa_m", b.kn_bar_pa_m),
            ("bonds.ks_pa_m", b.kn_bar_pa_m),
        ] {
            set_path(&mut calibrated, path, json!(v))?;
        }
    }
    let mut loop_sim = DemSimulator::new(calibrated, &o.examples, opts.clone())?;
    let lo = LoopOptions {
        seeds: vec![1, 2, 3],
        calibrated_parameters: 2,
        ..LoopOptions::default()
    };
    eprintln!("[loop-report] loop on the field cone-index summary");
    let outcome = run_loop(&mut loop_sim, &data, &lo).map_err(|e| e.to_string())?;
    let loop_dir = run_dir.join("loop");
    let loop_doc = super::report::write_report(&loop_dir, &outcome, &data)
        .map_err(|e| format!("cannot write {}: {e}", loop_dir.display()))?;

    // 3. Sensitivity of the tine's draft.
    let mut tine = read_scenario(&o.examples.join("study-tine.json"))?;
    apply_fidelity(&mut tine, o.fidelity)?;
    let mut tine_sim = DemSimulator::new(tine.clone(), &o.examples, opts)?;
    eprintln!(
        "[loop-report] sensitivity: {} depths x {} seeds x (1 + 2 per effect) runs",
        o.depths_m.len(),
        seeds.len()
    );
    let (base_draft, rows) = sensitivity(&mut tine_sim, &o.depths_m, &seeds)?;

    // 4. The fidelity against the study's own ball size, at the shallowest and deepest depth.
    let study_tine = read_scenario(&o.examples.join("study-tine.json"))?;
    let mut fidelity_runs = 0;
    let fidelity_cmp = if matches!(o.fidelity, LoopFidelity::Default | LoopFidelity::Study) {
        Vec::new()
    } else {
        let mut pts = vec![0];
        if o.depths_m.len() > 1 {
            pts.push(o.depths_m.len() - 1);
        }
        let depths: Vec<f64> = pts.iter().map(|&k| o.depths_m[k]).collect();
        let mut dem = DemOptions::new(&o.cache_dir);
        dem.threads = o.threads;
        dem.verbose = true;
        dem.memo_dir = Some(o.cache_dir.join("loop-report-runs"));
        let mut study_sim = DemSimulator::new(study_tine.clone(), &o.examples, dem)?;
        eprintln!(
            "[loop-report] fidelity: the study's ball size at {} depths x {} seeds",
            depths.len(),
            seeds.len()
        );
        let study = per_depth(
            &drafts(&mut study_sim, &[None], &depths, &seeds),
            0,
            depths.len(),
            seeds.len(),
        );
        fidelity_runs = study_sim.runs_executed();
        pts.iter()
            .zip(&depths)
            .zip(study)
            .map(|((&k, &d), st)| FidelityPoint {
                depth_m: d,
                study: st,
                coarse: base_draft[k],
            })
            .collect()
    };
    let wall = t0.elapsed().as_secs_f64();
    let study_error = study_draft_error_pct();
    let table = json!({
        "depths_m": o.depths_m,
        "seeds": seeds,
        "base_draft_n": base_draft.iter().map(|(m, sd)| json!({"mean": m, "sd": sd})).collect::<Vec<_>>(),
        "rows": rows.iter().map(|r| json!({
            "effect": r.effect.as_str(),
            "magnitude": r.magnitude,
            "unit": r.unit,
            "change_pct": r.change_pct.iter().map(|x| x.map(|(m, sd)| json!({"mean": m, "sd": sd}))).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "study_draft_error_pct": [study_error.0, study_error.1],
    });
    std::fs::write(
        run_dir.join("sensitivity.json"),
        serde_json::to_string_pretty(&table).map_err(|e| e.to_string())? + "\n",
    )
    .map_err(|e| format!("cannot write sensitivity.json: {e}"))?;

    let md = markdown(&MdInput {
        o,
        cal: &cal,
        cal_rel: "calibration",
        loop_doc: &loop_doc,
        loop_rel: "loop",
        verdict: outcome.verdict.as_str(),
        reason: &outcome.reason,
        base_draft: &base_draft,
        rows: &rows,
        tine: &tine,
        runs: cone_sim.runs_executed()
            + loop_sim.runs_executed()
            + tine_sim.runs_executed()
            + fidelity_runs,
        wall_s: wall,
        fidelity_cmp: &fidelity_cmp,
        study_tine: &study_tine,
    });
    let rel = stem
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let md = md.replace("{DIR}", &rel);
    if let Some(parent) = o.doc.parent() {
        std::fs::create_dir_all(parent).map_err(|e| e.to_string())?;
    }
    std::fs::write(&o.doc, &md).map_err(|e| format!("cannot write {}: {e}", o.doc.display()))?;
    Ok(md)
}

/// The base draft per depth (mean and sd over seeds) [N] and the change each effect makes.
type Sensitivity = (Vec<(f64, f64)>, Vec<SensitivityRow>);

/// Run the base and every supported effect at its two probes on each depth and seed.
fn sensitivity(
    sim: &mut DemSimulator,
    depths: &[f64],
    seeds: &[u64],
) -> Result<Sensitivity, String> {
    let effects: Vec<_> = catalogue()
        .into_iter()
        .filter(|e| sim.supports(e.name))
        .collect();
    let mut settings: Vec<Option<EffectSetting>> = vec![None];
    for e in &effects {
        for &m in &e.probes {
            settings.push(Some(EffectSetting {
                name: e.name,
                magnitude: m,
            }));
        }
    }
    let all = drafts(sim, &settings, depths, seeds);
    let draft = |k: usize, d: usize, s: usize| -> Option<f64> {
        all.get(slot(k, d, s, depths.len(), seeds.len()))
            .copied()
            .flatten()
    };
    let base = per_depth(&all, 0, depths.len(), seeds.len());
    let mut rows = Vec::new();
    for (k, s) in settings.iter().enumerate().skip(1) {
        let s = s.expect("effects after the base");
        let unit = effects
            .iter()
            .find(|e| e.name == s.name)
            .map(|e| e.unit)
            .unwrap_or("");
        let change_pct = (0..depths.len())
            .map(|d| {
                let mut v = Vec::new();
                for sd in 0..seeds.len() {
                    let (Some(b), Some(x)) = (draft(0, d, sd), draft(k, d, sd)) else {
                        return None;
                    };
                    if b.abs() > 0.0 {
                        v.push(100.0 * (x - b) / b.abs());
                    }
                }
                (!v.is_empty()).then(|| mean_sd(&v))
            })
            .collect();
        rows.push(SensitivityRow {
            effect: s.name,
            magnitude: s.magnitude,
            unit,
            change_pct,
        });
    }
    Ok((base, rows))
}

/// Mean and sample sd over seeds; the sd of one seed is unknown (NaN), not zero, so a
/// one-seed change is never taken as resolved.
fn mean_sd(v: &[f64]) -> (f64, f64) {
    let (m, sd) = super::loop_stats::mean_sd(v);
    (m, if v.len() > 1 { sd } else { f64::NAN })
}

struct MdInput<'a> {
    o: &'a LoopReportOptions,
    cal: &'a calibration::Calibration,
    cal_rel: &'a str,
    loop_doc: &'a Value,
    loop_rel: &'a str,
    verdict: &'a str,
    reason: &'a str,
    base_draft: &'a [(f64, f64)],
    rows: &'a [SensitivityRow],
    tine: &'a Value,
    runs: usize,
    wall_s: f64,
    fidelity_cmp: &'a [FidelityPoint],
    study_tine: &'a Value,
}

/// The base draft at one depth at the report's fidelity and at the study's ball size.
struct FidelityPoint {
    depth_m: f64,
    /// Mean and sd over seeds at the study's ball size [N].
    study: (f64, f64),
    /// The same at the report's fidelity [N].
    coarse: (f64, f64),
}

/// Where [`drafts`] puts setting `k`'s run at depth `d` and seed `s`.
fn slot(k: usize, d: usize, s: usize, n_depths: usize, n_seeds: usize) -> usize {
    (k * n_depths + d) * n_seeds + s
}

/// The draft of every setting at every depth and seed, setting by setting, then depth,
/// then seed ([`slot`]) [N] (None where the run failed).
fn drafts(
    sim: &mut DemSimulator,
    settings: &[Option<EffectSetting>],
    depths: &[f64],
    seeds: &[u64],
) -> Vec<Option<f64>> {
    let mut reqs = Vec::new();
    for s in settings {
        for (row, &d) in depths.iter().enumerate() {
            for &seed in seeds {
                reqs.push(RunRequest {
                    row,
                    condition: Condition {
                        depth: Depth::At { depth_m: d },
                        speed_m_s: None,
                        offset_deg: None,
                    },
                    observables: vec![Observable::Draft],
                    effect: *s,
                    seed,
                    numerics: None,
                });
            }
        }
    }
    sim.simulate(&reqs)
        .iter()
        .map(|r| r.as_ref().ok().and_then(|o| o.draft_n))
        .collect()
}

/// Mean and sd over seeds of setting `k`'s draft at each depth, from [`drafts`] [N].
fn per_depth(all: &[Option<f64>], k: usize, n_depths: usize, n_seeds: usize) -> Vec<(f64, f64)> {
    (0..n_depths)
        .map(|d| {
            let v: Vec<f64> = (0..n_seeds)
                .filter_map(|s| all.get(slot(k, d, s, n_depths, n_seeds)).copied().flatten())
                .collect();
            mean_sd(&v)
        })
        .collect()
}

fn pct(x: Option<(f64, f64)>) -> String {
    match x {
        Some((m, s)) if s.is_finite() => format!("{m:+.1} ± {s:.1}"),
        Some((m, _)) => format!("{m:+.1}"),
        None => "failed".into(),
    }
}

/// Whether a mean change over `n` seeds with between-seed sd `sd` is resolved: at least two
/// standard errors (sd / sqrt(n)) from zero. One seed resolves nothing.
fn resolved(x: Option<(f64, f64)>, n: usize) -> bool {
    x.is_some_and(|(m, sd)| n > 1 && sd.is_finite() && m.abs() >= 2.0 * sd / (n as f64).sqrt())
}

/// Whether a change reaches the study's error band (by its magnitude).
fn in_band(x: Option<(f64, f64)>) -> bool {
    let (lo, hi) = study_draft_error_pct();
    x.is_some_and(|(m, _)| m.abs() >= lo && m.abs() <= hi)
}

/// `{mape_pct, rmse, unit}` in words.
fn error_words(e: &Value) -> String {
    match (e["mape_pct"].as_f64(), e["rmse"].as_f64()) {
        (Some(m), Some(r)) => format!(
            "{m:.1}% mean absolute error, RMSE {r:.1} {}",
            e["unit"].as_str().unwrap_or("")
        ),
        (Some(m), None) => format!("{m:.1}% mean absolute error"),
        _ => "not defined (no points)".into(),
    }
}

/// Whether a change exceeds the study's error band (a smaller magnitude would reach it).
fn beyond_band(x: Option<(f64, f64)>) -> bool {
    let hi = study_draft_error_pct().1;
    x.is_some_and(|(m, _)| m.abs() > hi)
}

fn markdown(i: &MdInput<'_>) -> String {
    let o = i.o;
    let mut s = String::new();
    let _ = writeln!(s, "# The loop applied to the study\n");
    let _ = writeln!(
        s,
        "Written by `soilbin loop-report --fidelity {f} --seeds {n}` ({runs} DEM runs executed, \
         {w:.0} s on this machine). Every number below comes from those runs; the study's own \
         results and the field summary are quoted, never re-derived. Fidelity `{f}`: {d}.\n",
        f = o.fidelity.as_str(),
        n = o.seeds,
        runs = i.runs,
        w = i.wall_s,
        d = o.fidelity.describe()
    );
    // Calibration.
    let c = i.cal;
    let _ = writeln!(s, "## 1. Calibration on the field cone index\n");
    let _ = writeln!(
        s,
        "The study's procedure: ball stiffness kn = ks on a log grid 5e3-5e4 N/m ({} values) and \
         bond stiffness kn_bar = ks_bar on a log grid 1e2-1e9 Pa/m ({} values), {} packing \
         seed(s) per point, the cone pushed at 30 mm/s. Target: the field's {:.0} kPa mean over \
         {:.3}-{:.3} m (`data/field-cone-index-summary.csv`). Error: the relative error of the \
         seed-mean band mean, and the share of the {:.3} m readings inside the stated \
         450-600 kPa range. The study reached {:.1}%.\n",
        o.grid.0,
        o.grid.1,
        o.seeds,
        c.target.mean_kpa,
        c.target.from_m,
        c.target.to_m,
        c.target.range_depth_m,
        study_calibration_error_pct()
    );
    match c.best.map(|k| &c.grid[k]) {
        Some(b) => {
            let _ = writeln!(
                s,
                "Best point: kn = {:.3e} N/m, kn_bar = {:.3e} Pa/m: {} kPa ± {} between seeds, \
                 relative error {}. Points within the noise of the best (the valley): {} of {}.\n",
                b.kn_n_m,
                b.kn_bar_pa_m,
                b.mean_kpa.map_or("-".into(), |v| format!("{v:.0}")),
                b.sd_kpa.map_or("-".into(), |v| format!("{v:.0}")),
                b.rel_err
                    .map_or("-".into(), |v| format!("{:.1}%", 100.0 * v)),
                c.valley.len(),
                c.grid.len()
            );
        }
        None => {
            let _ = writeln!(s, "No grid point produced a cone index.\n");
        }
    }
    let _ = writeln!(s, "**What the data can identify.** {}\n", c.identifiability);
    let _ = writeln!(
        s,
        "![error surface]({{DIR}}/{}/plots/error_surface.svg)\n\nThe whole surface: \
         [`calibration.json`]({{DIR}}/{}/calibration.json).\n",
        i.cal_rel, i.cal_rel
    );
    let _ = writeln!(
        s,
        "| kn [N/m] | kn_bar [Pa/m] | cone index 25-150 mm [kPa] | rel. error |"
    );
    let _ = writeln!(s, "|---|---|---|---|");
    for g in &c.grid {
        let _ = writeln!(
            s,
            "| {:.3e} | {:.3e} | {} | {} |",
            g.kn_n_m,
            g.kn_bar_pa_m,
            match (g.mean_kpa, g.sd_kpa) {
                (Some(m), Some(sd)) => format!("{m:.0} ± {sd:.0}"),
                (Some(m), None) => format!("{m:.0}"),
                _ => "failed".into(),
            },
            g.rel_err
                .map_or("-".into(), |v| format!("{:.1}%", 100.0 * v))
        );
    }
    // Loop.
    let _ = writeln!(s, "\n## 2. The loop on the field summary\n");
    let _ = writeln!(
        s,
        "The calibrated soil against the same summary, two parameters counted as calibrated on \
         it. Verdict: **`{}`**: {}\n\nReport: [`report.md`]({{DIR}}/{}/report.md), \
         [`report.json`]({{DIR}}/{}/report.json). Error on the fitted points before: {}; \
         after: {}.\n",
        i.verdict,
        i.reason,
        i.loop_rel,
        i.loop_rel,
        error_words(&i.loop_doc["error_before"]["fitted"]),
        error_words(&i.loop_doc["error_after"]["fitted"])
    );
    let _ = writeln!(
        s,
        "Having been calibrated on this one number, the model cannot be tested against it: a \
         summary of one band mean has fewer points than parameters + 2, so nothing can be \
         traced to a missing effect from it. Field drafts are what would test the model; the \
         study publishes only their relative errors, and those are not data.\n"
    );
    // Sensitivity.
    let _ = writeln!(s, "## 3. Which effects move the tine's draft by 13-60%\n");
    let _ = writeln!(
        s,
        "The study's tine (`examples/study-tine.json` at fidelity `{}`, travel speed {} m/s, \
         offset {} deg), each catalogued effect at its two probe magnitudes, change of the \
         mean draft over whole passes against the base on the same packing seed (mean ± sd \
         over {} seeds) [%]. Cells inside the study's {:.1}-{:.1}% draft-error band are in \
         bold.\n",
        o.fidelity.as_str(),
        i.tine
            .pointer("/tools/0/preset/speed_m_s")
            .unwrap_or(&Value::Null),
        i.tine
            .pointer("/tools/0/preset/offset_deg")
            .unwrap_or(&json!(0)),
        o.seeds,
        study_draft_error_pct().0,
        study_draft_error_pct().1
    );
    let mut head = String::from("| effect | magnitude |");
    let mut rule = String::from("|---|---|");
    for d in &o.depths_m {
        let _ = write!(head, " {:.0} mm |", d * 1000.0);
        rule += "---|";
    }
    let _ = writeln!(s, "{head}\n{rule}");
    let mut base = String::from("| base draft [N] | - |");
    for (m, sd) in i.base_draft {
        if sd.is_finite() {
            let _ = write!(base, " {m:.1} ± {sd:.1} |");
        } else {
            let _ = write!(base, " {m:.1} |");
        }
    }
    let _ = writeln!(s, "{base}");
    let n = o.seeds as usize;
    for r in i.rows {
        let mut line = format!("| `{}` | {} {} |", r.effect.as_str(), r.magnitude, r.unit);
        for x in &r.change_pct {
            let cell = pct(*x);
            if !resolved(*x, n) {
                let _ = write!(line, " *{cell}* |");
            } else if in_band(*x) {
                let _ = write!(line, " **{cell}** |");
            } else {
                let _ = write!(line, " {cell} |");
            }
        }
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(
        s,
        "\nItalic: not resolved (less than two standard errors of the seed scatter from zero, \
         sd / sqrt({n})); bold: resolved and inside the band."
    );
    let label =
        |r: &SensitivityRow| format!("`{}` at {} {}", r.effect.as_str(), r.magnitude, r.unit);
    let reaching: Vec<String> = i
        .rows
        .iter()
        .filter(|r| r.change_pct.iter().any(|x| resolved(*x, n) && in_band(*x)))
        .map(label)
        .collect();
    let beyond: Vec<String> = i
        .rows
        .iter()
        .filter(|r| {
            r.change_pct
                .iter()
                .any(|x| resolved(*x, n) && beyond_band(*x))
        })
        .map(label)
        .collect();
    let unresolved: Vec<String> = i
        .rows
        .iter()
        .filter(|r| !r.change_pct.iter().any(|x| resolved(*x, n)))
        .map(label)
        .collect();
    let _ = writeln!(s, "\n### What this says about the study's draft errors\n");
    if !beyond.is_empty() {
        let _ = writeln!(
            s,
            "Changes beyond the band at some depth (a smaller magnitude would land inside it): \
             {}.\n",
            beyond.join(", ")
        );
    }
    if !unresolved.is_empty() {
        let _ = writeln!(
            s,
            "Not resolved at any depth with {n} seeds (the change is within the model's own \
             scatter): {}.\n",
            unresolved.join(", ")
        );
    }
    if reaching.is_empty() {
        let _ = writeln!(
            s,
            "No catalogued effect at its probe magnitudes moves the draft into the {:.1}-{:.1}% \
             band by a resolved amount: within this model at this fidelity, errors that large \
             need either larger magnitudes than probed, more seeds to resolve them, or \
             something outside the catalogue (tool geometry, the soil's bulk density, the bin's \
             side walls).\n",
            study_draft_error_pct().0,
            study_draft_error_pct().1
        );
    } else {
        let _ = writeln!(
            s,
            "Effects that reach the band by a resolved amount at some depth: {}. Each of them \
             alone could account \
             for errors of the study's size, so the size of the errors does not single one \
             out; only measured drafts at several depths and speeds (their signatures differ \
             in shape) could. The loop is built to do that as soon as such data exist.\n",
            reaching.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "Caveats: fidelity `{}` balls are larger than the study's; the between-seed sd is the \
         model's own scatter; the bin's side walls are closer than the analytical failure \
         zone (see the runs' sanity warnings), which confines the soil alike in every row.",
        o.fidelity.as_str()
    );
    s.push_str(&fidelity_markdown(&FidelityInput {
        fidelity: o.fidelity,
        seeds: o.seeds,
        tine: i.tine,
        study_tine: i.study_tine,
        runs: i.runs,
        points: i.fidelity_cmp,
    }));
    s
}

/// What section 4 says.
struct FidelityInput<'a> {
    fidelity: LoopFidelity,
    seeds: u64,
    tine: &'a Value,
    study_tine: &'a Value,
    runs: usize,
    points: &'a [FidelityPoint],
}

/// Section 4: the fidelity the runs stood at, against the study's ball size.
fn fidelity_markdown(i: &FidelityInput<'_>) -> String {
    let mut s = String::new();
    let radius = |v: &Value| {
        let r = |k: &str| v.pointer(&format!("/soil/packing/radius_m/{k}"))?.as_f64();
        match (r("min"), r("max")) {
            (Some(a), Some(b)) => format!("{:.1}-{:.1} mm", a * 1e3, b * 1e3),
            _ => "as given".into(),
        }
    };
    let bin = |v: &Value| {
        let c = |p: &str| v.pointer(p).and_then(Value::as_f64).unwrap_or(f64::NAN);
        format!(
            "{:.2} x {:.2} x {:.2} m",
            c("/container/hi_m/0") - c("/container/lo_m/0"),
            c("/container/hi_m/1") - c("/container/lo_m/1"),
            c("/container/hi_m/2") - c("/container/lo_m/2")
        )
    };
    let travel = i
        .tine
        .pointer("/tools/0/preset/travel_m")
        .and_then(Value::as_f64)
        .map_or("as given".into(), |t| format!("{t:.2} m"));
    let _ = writeln!(s, "\n## 4. Fidelity\n");
    let _ = writeln!(
        s,
        "The tine runs above stood at fidelity `{}`: ball radius {} (the study's: {}), bin {}, \
         {} of measured travel after the first full tine entry, means over whole passes (one \
         pass: a quarter turn of the wheel). {} DEM runs were executed for this report.\n",
        i.fidelity.as_str(),
        radius(i.tine),
        radius(i.study_tine),
        bin(i.tine),
        travel,
        i.runs
    );
    if i.points.is_empty() {
        let _ = writeln!(
            s,
            "This is the study's own ball size: no comparison to make."
        );
        return s;
    }
    let _ = writeln!(
        s,
        "The base draft at the shallowest and deepest depth, against the same runs at the study's \
         ball size (mean ± sd over {} seed(s)):\n",
        i.seeds
    );
    let _ = writeln!(
        s,
        "| depth | draft, `{}` [N] | draft, study size [N] | ratio |\n|---|---|---|---|",
        i.fidelity.as_str()
    );
    let ms = |(m, sd): (f64, f64)| {
        if sd.is_finite() {
            format!("{m:.1} ± {sd:.1}")
        } else {
            format!("{m:.1}")
        }
    };
    for p in i.points {
        let _ = writeln!(
            s,
            "| {:.0} mm | {} | {} | {:.2} |",
            p.depth_m * 1e3,
            ms(p.coarse),
            ms(p.study),
            p.coarse.0 / p.study.0
        );
    }
    let _ = writeln!(
        s,
        "\nA ratio far from 1 says the sensitivity table's base drafts are fidelity-bound: its \
         percentages are this model's at this ball size, not the study-size model's. How long \
         the loop takes on a tine data set of 6 depths at 2 speeds: `benches/loop_timing.sh` \
         (figures in the README)."
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fidelity_section_states_the_ball_sizes_and_the_ratio_to_the_study_size() {
        let tine = json!({
            "soil": {"packing": {"radius_m": {"min": 0.015, "max": 0.03}}},
            "container": {"lo_m": [0, 0, 0], "hi_m": [2, 0.4, 0.4]},
            "tools": [{"preset": {"travel_m": 1.25}}]
        });
        let study = json!({"soil": {"packing": {"radius_m": {"min": 0.01, "max": 0.02}}}});
        let pts = [FidelityPoint {
            depth_m: 0.075,
            study: (2.0, 0.5),
            coarse: (5.0, f64::NAN),
        }];
        let coarse = FidelityInput {
            fidelity: LoopFidelity::Coarse,
            seeds: 2,
            tine: &tine,
            study_tine: &study,
            runs: 17,
            points: &pts,
        };
        let md = fidelity_markdown(&coarse);
        assert!(
            md.contains("ball radius 15.0-30.0 mm (the study's: 10.0-20.0 mm)"),
            "{md}"
        );
        assert!(md.contains("bin 2.00 x 0.40 x 0.40 m") && md.contains("1.25 m of measured"));
        assert!(md.contains("| 75 mm | 5.0 | 2.0 ± 0.5 | 2.50 |"), "{md}");
        assert!(md.contains("17 DEM runs"));
        let none = fidelity_markdown(&FidelityInput {
            fidelity: LoopFidelity::Study,
            points: &[],
            ..coarse
        });
        assert!(none.contains("no comparison to make"));
    }

    #[test]
    fn band_cells_are_classified_by_the_size_of_the_change() {
        assert!(in_band(Some((13.4, 1.0))));
        assert!(in_band(Some((-60.4, 1.0))));
        assert!(!in_band(Some((13.3, 1.0))));
        assert!(!in_band(None));
        assert!(beyond_band(Some((-75.0, 2.0))));
        assert!(!beyond_band(Some((60.4, 2.0))));
        assert_eq!(pct(Some((12.345, 0.5))), "+12.3 ± 0.5");
        assert_eq!(pct(Some((-3.0, f64::NAN))), "-3.0");
        assert_eq!(pct(None), "failed");
    }

    #[test]
    fn a_change_is_resolved_only_beyond_two_standard_errors() {
        // sd 10 over 4 seeds: standard error 5, so 10 is resolved and 9.9 is not.
        assert!(resolved(Some((10.0, 10.0)), 4));
        assert!(resolved(Some((-10.0, 10.0)), 4));
        assert!(!resolved(Some((9.9, 10.0)), 4));
        assert!(!resolved(Some((50.0, f64::NAN)), 1));
        assert!(!resolved(None, 4));
    }

    #[test]
    fn errors_read_as_words_and_missing_ones_say_so() {
        let e = json!({"mape_pct": 12.5, "rmse": 3.26, "unit": "N"});
        assert_eq!(error_words(&e), "12.5% mean absolute error, RMSE 3.3 N");
        assert_eq!(error_words(&json!({})), "not defined (no points)");
    }

    #[test]
    fn mean_and_sd_over_seeds() {
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-15 && (s - 1.0).abs() < 1e-15);
        let (m, s) = mean_sd(&[4.0]);
        assert_eq!(m, 4.0);
        assert!(s.is_nan());
    }
}
