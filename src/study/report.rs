//! The loop's report: `report.json` as contracts.md defines it (verdict, effect, ranking,
//! confounded_with, split, error_before, error_after, runs, wall_time_s, plus the statistics
//! behind them and `error_floor`, what a model with nothing missing would score), and a
//! readable `report.md` with SVG plots of measured against simulated
//! before and after the fit and of the normalised residual against each condition.

use super::loop_stats::{ErrorMetrics, ScatterModel, error_metrics, one_unit};
use super::measured::{Depth, MeasuredData, Observable};
use super::residual_loop::{Chi2Test, LoopOutcome, PointResult, SkipReason};
use crate::output::svg::{self, Frame, escape};
use serde_json::{Map, Value, json};
use std::fmt::Write as _;
use std::path::Path;

/// Version of the `report.json` format (`api/report.schema.json`).
pub const REPORT_SCHEMA_VERSION: u32 = 1;

/// How the total sigma of a residual is made, as the report states it.
pub const NOISE_MODEL: &str = "sigma_i^2 = sd_meas,i^2 + sd_model,i^2 (1 + 1/n_seeds): sd_model is one run's scatter between packing seeds, pooled per observable (sd^2 = a + b mean^2 fitted over the points, a or b possibly 0; with fewer than three points of different size: relative to the mean where the means keep one sign, absolute otherwise); the measurement is one more realisation of a bed and the simulated mean over n seeds carries sd_model^2/n";

fn metrics_json(e: &ErrorMetrics, pts: &[&PointResult], after: bool) -> Value {
    let worst = e.worst.as_ref().and_then(|w| {
        pts.get(w.index).map(|p| {
            json!({
                "line": p.line,
                "row": p.row,
                "observable": p.observable.column(),
                "residual": w.residual,
                "relative_error_pct": w.relative_error_pct,
            })
        })
    });
    let mut by = Map::new();
    for o in Observable::ALL {
        let sel: Vec<&&PointResult> = pts.iter().filter(|p| p.observable == o).collect();
        if sel.is_empty() {
            continue;
        }
        let m: Vec<f64> = sel.iter().map(|p| p.measured).collect();
        let s: Vec<f64> = sel.iter().map(|p| simulated(p, after)).collect();
        let u: Vec<&str> = sel.iter().map(|p| p.observable.unit()).collect();
        let em = error_metrics(&m, &s, &u);
        by.insert(
            o.column().into(),
            json!({"n": em.n, "mape_pct": em.mape_pct, "wape_pct": em.wape_pct, "rmse": em.rmse, "unit": em.unit}),
        );
    }
    json!({
        "n": e.n,
        "mape_pct": e.mape_pct,
        "wape_pct": e.wape_pct,
        "rmse": e.rmse,
        "unit": e.unit,
        "worst": worst,
        "by_observable": by,
    })
}

/// What a model with nothing missing would score on `pts`, in expectation, under the loop's
/// noise model ([`NOISE_MODEL`]): the RMS of the points' total sigmas (the measurement's sd
/// and the model's scatter between packings, counted once for the measured bed and once over
/// the seeds' mean), and of the measurement's sds alone. `after`: the sigmas of the model with
/// the accepted effect. A point without a stated sd counts 0 in the measurement's RMS, as
/// the noise model takes it. Units as [`ErrorMetrics`] gives them: None where the points mix
/// units or there are none.
pub fn error_floor(pts: &[&PointResult], after: bool) -> ErrorFloor {
    let units: Vec<&str> = pts.iter().map(|p| p.observable.unit()).collect();
    let unit = one_unit(&units);
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let sigmas: Vec<f64> = pts
        .iter()
        .map(|p| {
            if after {
                p.sigma_after.unwrap_or(p.sigma_before)
            } else {
                p.sigma_before
            }
        })
        .collect();
    let sds: Vec<f64> = pts.iter().map(|p| p.sd_measured.unwrap_or(0.0)).collect();
    // One unit implies at least one point.
    ErrorFloor {
        n: pts.len(),
        rmse_expected: unit.map(|_| rms(&sigmas)),
        rmse_measurement: unit.map(|_| rms(&sds)),
        unit: unit.map(str::to_string),
    }
}

/// The RMSE a model with nothing missing would reach on a set of points (see
/// [`error_floor`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorFloor {
    /// Number of points.
    pub n: usize,
    /// Expected RMSE of a model with nothing missing, in `unit`.
    pub rmse_expected: Option<f64>,
    /// RMS of the measurement's stated sds (0 where none is stated), in `unit`.
    pub rmse_measurement: Option<f64>,
    /// The unit.
    pub unit: Option<String>,
}

fn floor_json(f: &ErrorFloor) -> Value {
    json!({
        "n": f.n,
        "rmse_expected": f.rmse_expected,
        "rmse_measurement": f.rmse_measurement,
        "unit": f.unit,
    })
}

/// The report's sentence on the RMSE a model with nothing missing would reach (held-out
/// points, the model the verdict stands on).
fn floor_text(o: &LoopOutcome) -> String {
    let held: Vec<&PointResult> = o.points.iter().filter(|p| p.held_out).collect();
    let f = error_floor(&held, o.effect.is_some());
    let (Some(expected), Some(unit)) = (f.rmse_expected, f.unit.as_deref()) else {
        return String::new();
    };
    let mut s = format!(
        "\nA model with nothing missing would score a held-out RMSE of about {expected:.3} {unit} \
         here (the noise model's sigmas; `error_floor` in report.json)"
    );
    match f.rmse_measurement {
        Some(0.0) => s.push_str(
            ". The data state no sd at these points: all of it is the model's scatter between \
             packings.",
        ),
        Some(m) => {
            let _ = write!(s, ", against {m:.3} {unit} from the data's sds alone.");
            if expected * expected > 2.0 * m * m {
                s.push_str(
                    " Most of it is the model's scatter between packings: the measured bed's \
                     share stays whatever the fit, and more seeds lower only the simulated \
                     means' share.",
                );
            }
        }
        _ => s.push('.'),
    }
    s.push('\n');
    s
}

fn simulated(p: &PointResult, after: bool) -> f64 {
    if after {
        p.simulated_after.unwrap_or(p.simulated_before)
    } else {
        p.simulated_before
    }
}

fn chi2_json(t: &Option<Chi2Test>) -> Value {
    match t {
        None => Value::Null,
        Some(t) => json!({
            "value": t.value, "n": t.n, "dof": t.dof, "quantile_p": t.quantile_p,
            "quantile": t.quantile, "p_value": t.p_value, "passes": t.passes,
        }),
    }
}

fn depth_json(d: &Depth) -> Value {
    match *d {
        Depth::At { depth_m } => json!({"depth_m": depth_m}),
        Depth::Band { from_m, to_m } => json!({"depth_from_m": from_m, "depth_to_m": to_m}),
    }
}

fn condition_json(data: &MeasuredData, row: usize) -> Value {
    let r = &data.rows[row];
    let mut v = depth_json(&r.condition.depth);
    v["row"] = json!(row);
    v["line"] = json!(r.line);
    if let Some(s) = r.condition.speed_m_s {
        v["speed_m_s"] = json!(s);
    }
    if let Some(a) = r.condition.offset_deg {
        v["offset_deg"] = json!(a);
    }
    v
}

/// The `report.json` document.
pub fn report_json(o: &LoopOutcome, data: &MeasuredData) -> Value {
    let fit_pts: Vec<&PointResult> = o.points.iter().filter(|p| !p.held_out).collect();
    let held_pts: Vec<&PointResult> = o.points.iter().filter(|p| p.held_out).collect();
    let pair = |before: bool| {
        let (e, after) = if before {
            (&o.error_before, false)
        } else {
            (&o.error_after, o.effect.is_some())
        };
        json!({
            "fitted": metrics_json(&e.fitted, &fit_pts, after),
            "held_out": metrics_json(&e.held_out, &held_pts, after),
        })
    };
    let ranking: Vec<Value> = o
        .ranking
        .iter()
        .map(|r| {
            json!({
                "name": r.name.as_str(), "score": r.score, "amplitude": r.amplitude,
                "p_null": r.p_null, "unit": r.unit, "passes_null": r.passes_null,
                "probes": r.probes, "response_ratio": r.response_ratio,
                "nonlinearity": r.nonlinearity, "cos_with_top": r.cos_with_top,
            })
        })
        .collect();
    let not_ranked: Vec<Value> = o
        .skipped
        .iter()
        .map(|s| {
            let mut v = serde_json::to_value(&s.why).unwrap_or(Value::Null);
            v["name"] = json!(s.name.as_str());
            v
        })
        .collect();
    let scatter = scatter_json(&o.scatter);
    let scatter_after = scatter_json(&o.scatter_after);
    let candidate_error = o.candidate_error.as_ref().map(|e| {
        json!({
            "fitted": metrics_json(&e.fitted, &fit_pts, true),
            "held_out": metrics_json(&e.held_out, &held_pts, true),
        })
    });
    let points: Vec<Value> = o
        .points
        .iter()
        .map(|p| {
            let mut v = condition_json(data, p.row);
            v["observable"] = json!(p.observable.column());
            v["unit"] = json!(p.observable.unit());
            v["held_out"] = json!(p.held_out);
            v["measured"] = json!(p.measured);
            v["sd_measured"] = json!(p.sd_measured);
            v["simulated_before"] = json!(p.simulated_before);
            v["sd_model_before"] = json!(p.sd_model_before);
            v["sigma_before"] = json!(p.sigma_before);
            v["simulated_after"] = json!(p.simulated_after);
            v["sigma_after"] = json!(p.sigma_after);
            v
        })
        .collect();
    let runs_by_stage: Map<String, Value> = o
        .runs_by_stage
        .iter()
        .map(|(k, v)| (k.as_str().to_string(), json!(v)))
        .collect();
    json!({
        "schema_version": REPORT_SCHEMA_VERSION,
        "verdict": o.verdict.as_str(),
        "reason": o.reason,
        "effect": o.effect.as_ref().map(|e| json!({
            "name": e.name.as_str(), "magnitude": e.magnitude, "unit": e.unit,
            "std": e.std, "confidence": e.confidence,
        })),
        "ranking": ranking,
        "confounded_with": o.confounded_with.iter().map(|e| e.as_str()).collect::<Vec<_>>(),
        "split": {
            "rule": serde_json::to_value(&o.split.rule).unwrap_or(Value::Null),
            "description": o.split.rule.describe(),
            "held_out": o.split.held_out.iter().map(|&r| condition_json(data, r)).collect::<Vec<_>>(),
            "fitted_rows": o.split.fitted,
        },
        "error_before": pair(true),
        "error_after": pair(false),
        "error_floor": {
            "description": "the RMSE a model with nothing missing would reach, in expectation, under noise_model; rmse_measurement: the data's stated sds alone",
            "before": {
                "fitted": floor_json(&error_floor(&fit_pts, false)),
                "held_out": floor_json(&error_floor(&held_pts, false)),
            },
            "after": {
                "fitted": floor_json(&error_floor(&fit_pts, o.effect.is_some())),
                "held_out": floor_json(&error_floor(&held_pts, o.effect.is_some())),
            },
        },
        "runs": o.runs,
        "wall_time_s": o.wall_time_s,
        "runs_by_stage": runs_by_stage,
        "effects_tried": o.effects_tried.iter().map(|e| e.as_str()).collect::<Vec<_>>(),
        "not_ranked": not_ranked,
        "chi2": {
            "before": chi2_json(&Some(o.chi2_before)),
            "after_fitted": chi2_json(&o.chi2_after_fitted),
            "held_out_before": chi2_json(&o.chi2_held_out_before),
            "held_out_after": chi2_json(&o.chi2_held_out_after),
        },
        "null_test": serde_json::to_value(&o.null).unwrap_or(Value::Null),
        "margin": serde_json::to_value(&o.margin).unwrap_or(Value::Null),
        "fit": serde_json::to_value(&o.fit).unwrap_or(Value::Null),
        "candidate_error": candidate_error,
        "adequacy": serde_json::to_value(&o.adequacy).unwrap_or(Value::Null),
        "noise_model": NOISE_MODEL,
        "scatter": scatter,
        "scatter_after": scatter_after,
        "points": points,
        "options": serde_json::to_value(&o.options).unwrap_or(Value::Null),
        "data": {
            "csv": data.csv_name,
            "sidecar": data.sidecar_name,
            "tool": data.sidecar.tool,
            "soil": data.sidecar.soil,
            "source": data.sidecar.source,
            "rows": data.rows.len(),
            "values": data.value_count(),
        },
        "notes": o.notes,
    })
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "-".into(),
    }
}

fn metrics_row(label: &str, e: &ErrorMetrics) -> String {
    format!(
        "| {label} | {} | {} | {} | {} {} |\n",
        e.n,
        fmt_opt(e.mape_pct, 1),
        fmt_opt(e.wape_pct, 1),
        fmt_opt(e.rmse, 2),
        e.unit.as_deref().unwrap_or("")
    )
}

/// The readable report; plot files are referenced as `plots/<name>.svg`.
pub fn report_markdown(o: &LoopOutcome, data: &MeasuredData, plot_names: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Measured-data loop: {}\n", o.verdict.as_str());
    let _ = writeln!(s, "{}\n", o.reason);
    if let Some(e) = &o.effect {
        let _ = writeln!(
            s,
            "**Effect:** `{}` = {:.4} +- {:.4} [{}] (confidence {:.3}).\n",
            e.name, e.magnitude, e.std, e.unit, e.confidence
        );
    }
    let _ = writeln!(s, "## Data\n");
    let _ = writeln!(
        s,
        "- CSV `{}`, sidecar `{}`: {} rows, {} values.",
        data.csv_name,
        data.sidecar_name,
        data.rows.len(),
        data.value_count()
    );
    let _ = writeln!(s, "- Tool: {}", data.sidecar.tool);
    let _ = writeln!(s, "- Soil: {}", data.sidecar.soil);
    let _ = writeln!(s, "- Source: {}", data.sidecar.source);
    for r in &data.sidecar.ranges {
        let _ = writeln!(
            s,
            "- Stated range (not an sd): {} {}-{} over {}-{} m. {}",
            r.observable, r.min, r.max, r.depth_from_m, r.depth_to_m, r.note
        );
    }
    let _ = writeln!(s, "\n## Step 0: split\n\n{}.", o.split.rule.describe());
    let held: Vec<String> = o
        .split
        .held_out
        .iter()
        .map(|&r| format!("line {} ({})", data.rows[r].line, data.rows[r].condition))
        .collect();
    let _ = writeln!(
        s,
        "Held out: {}.\n",
        if held.is_empty() {
            "none".to_string()
        } else {
            held.join("; ")
        }
    );
    let _ = writeln!(s, "## Step 1: numerical adequacy\n");
    if !o.adequacy.checked {
        let _ = writeln!(s, "Not checked: the simulator offers no numerical knob.\n");
    } else {
        let _ = writeln!(
            s,
            "| knob | factor | line | observable | base | changed | z | moved |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
        for c in &o.adequacy.checks {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.3} | {} | {} | {} |",
                c.knob.as_str(),
                c.factor,
                data.rows[c.row].line,
                c.observable.column(),
                c.base,
                fmt_opt(c.changed, 3),
                fmt_opt(c.z, 2),
                if c.not_comparable.is_some() {
                    "not comparable"
                } else if c.moved {
                    "yes"
                } else {
                    "no"
                }
            );
        }
        let mut whys: Vec<&str> = o
            .adequacy
            .checks
            .iter()
            .filter_map(|c| c.not_comparable.as_deref())
            .collect();
        whys.dedup();
        for w in whys {
            let _ = writeln!(s, "\nNot comparable, so not counted: {w}.");
        }
        let _ = writeln!(
            s,
            "\n{}\n",
            if o.adequacy.problem {
                "A result moved more than the noise: a numerical problem, reported before any physics."
            } else {
                "No result moved more than the noise."
            }
        );
    }
    let _ = writeln!(s, "## Step 2: baseline and noise\n");
    let _ = writeln!(s, "Noise model: {NOISE_MODEL}.\n");
    let c = &o.chi2_before;
    let _ = writeln!(
        s,
        "chi^2 = {:.2} on {} fitted points ({} dof); {:.0}% quantile {:.2}; p = {:.4}.\n",
        c.value,
        c.n,
        c.dof,
        100.0 * c.quantile_p,
        c.quantile,
        c.p_value
    );
    let _ = writeln!(s, "## Step 3: trace\n");
    if let Some(n) = &o.null {
        let _ = writeln!(
            s,
            "Best-of-{} null: {} draws (seed {}), {:.0}th percentile {:.2}. Runner-up margin required: {:.2}{}.\n",
            n.candidates,
            n.draws,
            n.seed,
            100.0 * n.quantile_p,
            n.threshold,
            o.margin.required,
            o.margin
                .observed
                .map(|m| format!(", observed {m:.2}"))
                .unwrap_or_default()
        );
    }
    if !o.ranking.is_empty() {
        let _ = writeln!(
            s,
            "| rank | effect | score | amplitude | unit | p_null | passes null | probes | response / sd | nonlinearity | cos with top |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
        for (k, r) in o.ranking.iter().enumerate() {
            let _ = writeln!(
                s,
                "| {} | `{}` | {:.2} | {:.4} | {} | {:.4} | {} | {}, {} | {:.1} | {:.2} | {:.3} |",
                k + 1,
                r.name,
                r.score,
                r.amplitude,
                r.unit,
                r.p_null,
                if r.passes_null { "yes" } else { "no" },
                r.probes[0],
                r.probes[1],
                r.response_ratio,
                r.nonlinearity,
                r.cos_with_top
            );
        }
        s.push('\n');
    }
    for sk in &o.skipped {
        let why = match &sk.why {
            SkipReason::NotApplicable { reason } => format!("not applicable: {reason}"),
            SkipReason::NotSupported => "not supported by the simulator".into(),
            SkipReason::NoResponse {
                response_ratio,
                probes,
            } => format!(
                "no response: {response_ratio:.2} model sds at probes {}, {}",
                probes[0], probes[1]
            ),
            SkipReason::Failed { message } => format!("a run failed: {message}"),
        };
        let _ = writeln!(s, "- `{}` not ranked: {why}", sk.name);
    }
    if !o.confounded_with.is_empty() {
        let names: Vec<&str> = o.confounded_with.iter().map(|e| e.as_str()).collect();
        let _ = writeln!(s, "\n**Confounded:** {}.", names.join(", "));
    }
    let _ = writeln!(s, "\n## Step 4: fit by re-simulation\n");
    match &o.fit {
        None => {
            let _ = writeln!(s, "Nothing fitted.\n");
        }
        Some(f) => {
            let or_none = |v: Option<f64>| v.map_or("none".to_string(), |b| format!("{b:.4}"));
            let _ = writeln!(
                s,
                "`{}` = {:.4} +- {:.4} [{}] (curvature {:.4e}, inflation {:.3}, bootstrap std {}, packings' std {} (seed jackknife {}), chi^2 min {:.2} on {} dof{}).\n",
                f.effect.name,
                f.effect.magnitude,
                f.effect.std,
                f.effect.unit,
                f.curvature,
                f.inflation,
                or_none(f.std_bootstrap),
                or_none(f.std_packings),
                or_none(f.std_seed_jackknife),
                f.chi2_min,
                f.dof,
                if f.at_bound {
                    ", at the valid range's bound"
                } else {
                    ""
                }
            );
            let _ = writeln!(s, "| magnitude | chi^2 | run for the fit |\n|---|---|---|");
            for e in &f.evaluations {
                let _ = writeln!(
                    s,
                    "| {:.5} | {:.3} | {} |",
                    e.magnitude,
                    e.chi2,
                    if e.fit_run { "yes" } else { "no" }
                );
            }
            s.push('\n');
        }
    }
    let _ = writeln!(s, "## Step 5: acceptance\n");
    for (label, t) in [
        ("held-out, before", &o.chi2_held_out_before),
        ("held-out, after", &o.chi2_held_out_after),
        ("fitted, after", &o.chi2_after_fitted),
    ] {
        if let Some(t) = t {
            let _ = writeln!(
                s,
                "- {label}: chi^2 = {:.2} on {} points, {} dof (chi^2/n {:.3}); {:.0}% quantile {:.2} (/n {:.3}): {}.",
                t.value,
                t.n,
                t.dof,
                t.value / t.n.max(1) as f64,
                100.0 * t.quantile_p,
                t.quantile,
                t.quantile / t.n.max(1) as f64,
                if t.passes { "below" } else { "above" }
            );
        }
    }
    let _ = writeln!(s, "\n## Step 6: error before and after\n");
    let _ = writeln!(
        s,
        "| set | n | MAPE [%] | WAPE [%] | RMSE |\n|---|---|---|---|---|"
    );
    s.push_str(&metrics_row("fitted, before", &o.error_before.fitted));
    s.push_str(&metrics_row("fitted, after", &o.error_after.fitted));
    s.push_str(&metrics_row("held-out, before", &o.error_before.held_out));
    s.push_str(&metrics_row("held-out, after", &o.error_after.held_out));
    if let Some(c) = &o.candidate_error {
        s.push_str(&metrics_row("fitted, rejected candidate", &c.fitted));
        s.push_str(&metrics_row("held-out, rejected candidate", &c.held_out));
    }
    s.push_str(&floor_text(o));
    let _ = writeln!(
        s,
        "\n| line | condition | observable | held out | measured | sd | before | after |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for p in &o.points {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.3} | {} | {:.3} | {} |",
            p.line,
            p.condition,
            p.observable.column(),
            if p.held_out { "yes" } else { "no" },
            p.measured,
            fmt_opt(p.sd_measured, 3),
            p.simulated_before,
            fmt_opt(p.simulated_after, 3)
        );
    }
    let _ = writeln!(s, "\n## Cost\n");
    let stages: Vec<String> = o
        .runs_by_stage
        .iter()
        .map(|(k, v)| format!("{} {v}", k.as_str()))
        .collect();
    let tried: Vec<&str> = o.effects_tried.iter().map(|e| e.as_str()).collect();
    let _ = writeln!(
        s,
        "{} runs ({}) on seeds {:?}, {:.1} s. Effects tried: {}.\n",
        o.runs,
        stages.join(", "),
        o.options.seeds,
        o.wall_time_s,
        tried.join(", ")
    );
    for n in &o.notes {
        let _ = writeln!(s, "- {n}");
    }
    if !plot_names.is_empty() {
        let _ = writeln!(s, "\n## Plots\n");
        for p in plot_names {
            let _ = writeln!(s, "![{p}](plots/{p})\n");
        }
    }
    s
}

const BLUE: &str = "#1f77b4";
const RED: &str = "#d62728";

/// One set of markers.
struct Markers<'a> {
    label: &'a str,
    colour: &'a str,
    triangle: bool,
    /// (x, y, filled): hollow markers are held-out points.
    points: Vec<(f64, f64, bool)>,
}

fn bounds(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * lo.abs().max(1e-300) {
        let pad = if lo != 0.0 { 0.1 * lo.abs() } else { 1.0 };
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

/// One marker: a circle, or a triangle (the fitted model's points).
fn marker(s: &mut String, cx: f64, cy: f64, triangle: bool, fill: &str, stroke: &str) {
    if triangle {
        let _ = writeln!(
            s,
            "<polygon points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" fill=\"{fill}\" stroke=\"{stroke}\"/>",
            cx,
            cy - 5.0,
            cx - 4.5,
            cy + 4.0,
            cx + 4.5,
            cy + 4.0
        );
    } else {
        let _ = writeln!(
            s,
            "<circle cx=\"{cx:.1}\" cy=\"{cy:.1}\" r=\"4\" fill=\"{fill}\" stroke=\"{stroke}\"/>"
        );
    }
}

/// The pooled scatter per observable column, as report.json gives it.
fn scatter_json(models: &[(Observable, ScatterModel)]) -> Value {
    let mut scatter = Map::new();
    for (obs, s) in models {
        scatter.insert(
            obs.column().into(),
            match s {
                ScatterModel::Relative { sd_rel } => json!({"kind": "relative", "sd_rel": sd_rel}),
                ScatterModel::Absolute { sd } => {
                    json!({"kind": "absolute", "sd": sd, "unit": obs.unit()})
                }
                ScatterModel::Combined { sd_abs, sd_rel } => json!({
                    "kind": "combined", "sd_abs": sd_abs, "sd_rel": sd_rel, "unit": obs.unit()
                }),
            },
        );
    }
    Value::Object(scatter)
}

/// A scatter plot with optional 1:1 diagonal and horizontal reference lines.
fn scatter_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    sets: &[Markers],
    diagonal: bool,
    hlines: &[f64],
) -> String {
    let xs = sets.iter().flat_map(|m| m.points.iter().map(|p| p.0));
    let ys = sets.iter().flat_map(|m| m.points.iter().map(|p| p.1));
    let (mut x0, mut x1) = bounds(xs.clone());
    let (mut y0, mut y1) = bounds(ys.chain(hlines.iter().copied()));
    if diagonal {
        let (a, b) = bounds([x0, x1, y0, y1].into_iter());
        (x0, x1, y0, y1) = (a, b, a, b);
    }
    // A margin so that points on a round value do not sit on the frame.
    let (px0, py0) = (0.04 * (x1 - x0), 0.04 * (y1 - y0));
    let f = Frame::new(
        (720.0, 460.0),
        [80.0, 20.0, 60.0, 60.0],
        (x0 - px0, x1 + px0),
        (y0 - py0, y1 + py0),
    );
    let (x0, x1, y0, y1) = f.limits();
    let (px, py) = (|x: f64| f.px(x), |y: f64| f.py(y));
    let (ml, right, _, _) = f.area();
    let mut s = String::new();
    f.open(&mut s, title);
    let tick = |v: f64, step: f64| {
        let digits = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        format!("{v:.digits$}")
    };
    f.grid(&mut s, tick);
    if diagonal {
        let (a, b) = (x0.max(y0), x1.min(y1));
        let _ = writeln!(
            s,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#888\" stroke-dasharray=\"4 3\"/>",
            px(a),
            py(a),
            px(b),
            py(b)
        );
    }
    for &v in hlines {
        let _ = writeln!(
            s,
            "<line x1=\"{ml}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#888\" stroke-dasharray=\"4 3\"/>",
            py(v),
            right,
            py(v)
        );
    }
    for m in sets {
        for &(x, y, filled) in m
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
        {
            let fill = if filled { m.colour } else { "none" };
            marker(&mut s, px(x), py(y), m.triangle, fill, m.colour);
        }
    }
    // Legend in the top margin, one row.
    let ly = 44.0;
    let mut lx = ml + 8.0;
    for m in sets {
        marker(&mut s, lx, ly, m.triangle, m.colour, m.colour);
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            lx + 10.0,
            ly + 4.0,
            escape(m.label)
        );
        lx += 20.0 + 7.0 * m.label.len() as f64 + 20.0;
    }
    marker(&mut s, lx, ly, false, "none", "#555");
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"#555\">hollow: held-out points</text>",
        lx + 10.0,
        ly + 4.0
    );
    f.labels(&mut s, x_label, y_label);
    s.push_str("</svg>\n");
    s
}

/// The plots: (file name, SVG text).
pub fn plots(o: &LoopOutcome, data: &MeasuredData) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let has_after = o.points.iter().any(|p| p.simulated_after.is_some());
    for obs in data.observables() {
        let sel: Vec<&PointResult> = o.points.iter().filter(|p| p.observable == obs).collect();
        if sel.is_empty() {
            continue;
        }
        let mut sets = vec![Markers {
            label: "before",
            colour: BLUE,
            triangle: false,
            points: sel
                .iter()
                .map(|p| (p.measured, p.simulated_before, !p.held_out))
                .collect(),
        }];
        if has_after {
            sets.push(Markers {
                label: "after the fit",
                colour: RED,
                triangle: true,
                points: sel
                    .iter()
                    .filter_map(|p| p.simulated_after.map(|a| (p.measured, a, !p.held_out)))
                    .collect(),
            });
        }
        out.push((
            format!("measured_vs_simulated_{}.svg", obs.column()),
            scatter_plot(
                &format!("{}: simulated against measured", obs.column()),
                &format!("measured [{}]", obs.unit()),
                &format!("simulated [{}]", obs.unit()),
                &sets,
                true,
                &[],
            ),
        ));
    }
    type Getter = fn(&PointResult) -> Option<f64>;
    let conditions: [(&str, &str, Getter); 3] = [
        ("depth_m", "depth [m]", |p| {
            Some(p.condition.depth.representative_m())
        }),
        ("speed_m_s", "speed [m/s]", |p| p.condition.speed_m_s),
        ("offset_deg", "offset angle [deg]", |p| {
            p.condition.offset_deg
        }),
    ];
    for (name, label, get) in conditions {
        if o.points.iter().all(|p| get(p).is_none()) {
            continue;
        }
        let norm = |p: &PointResult, after: bool| -> Option<(f64, f64, bool)> {
            let x = get(p)?;
            let (s, sig) = if after {
                (p.simulated_after?, p.sigma_after?)
            } else {
                (p.simulated_before, p.sigma_before)
            };
            Some((x, (p.measured - s) / sig, !p.held_out))
        };
        let mut sets = vec![Markers {
            label: "before",
            colour: BLUE,
            triangle: false,
            points: o.points.iter().filter_map(|p| norm(p, false)).collect(),
        }];
        if has_after {
            sets.push(Markers {
                label: "after the fit",
                colour: RED,
                triangle: true,
                points: o.points.iter().filter_map(|p| norm(p, true)).collect(),
            });
        }
        out.push((
            format!("residual_vs_{name}.svg"),
            scatter_plot(
                &format!("Normalised residual (measured - simulated) / sigma against {name}"),
                label,
                "residual / sigma [-]",
                &sets,
                false,
                &[-2.0, 0.0, 2.0],
            ),
        ));
    }
    if let Some(f) = &o.fit {
        let pts: Vec<(f64, f64)> = f
            .evaluations
            .iter()
            .map(|e| (e.magnitude, e.chi2))
            .collect();
        out.push((
            "fit_chi2.svg".into(),
            svg::line_plot(
                &format!(
                    "chi^2 of the fitted points against {} magnitude",
                    f.effect.name
                ),
                &format!("magnitude [{}]", f.effect.unit),
                "chi^2 [-]",
                &[svg::Series {
                    label: "simulated magnitudes",
                    points: pts,
                }],
            ),
        ));
    }
    out
}

/// Write `report.json`, `report.md` and `plots/*.svg` into `dir`; returns the JSON document.
pub fn write_report(dir: &Path, o: &LoopOutcome, data: &MeasuredData) -> std::io::Result<Value> {
    std::fs::create_dir_all(dir.join("plots"))?;
    let doc = report_json(o, data);
    std::fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&doc)? + "\n",
    )?;
    let plots = plots(o, data);
    let mut names = Vec::new();
    for (name, svg) in &plots {
        std::fs::write(dir.join("plots").join(name), svg)?;
        names.push(name.clone());
    }
    std::fs::write(dir.join("report.md"), report_markdown(o, data, &names))?;
    Ok(doc)
}
