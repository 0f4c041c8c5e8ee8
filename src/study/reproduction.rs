//! `soilbin reproduce`: the study's runs with our engine, written up as
//! `docs/reproduction.md` with SVG plots: the cone index for several ball stiffnesses
//! (the study's Figure 4), draft and vertical force against depth (Figures 5 and 6), and the
//! study's ambiguities run side by side (how its damping and its bond stiffness are read).

use super::execute::{ExecOptions, execute_scenario};
use super::published::{self, PublishedValue};
use super::sweep::set_path;
use crate::output::svg::{ErrorSeries, error_plot};
use crate::runner::{Observer, Status};
use crate::scenario::Scenario;
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// How finely the study is resolved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Fidelity {
    /// The study's own ball size (radius 10-20 mm) and bins.
    Study,
    /// Balls 1.5 times larger (radius 15-30 mm), the same bins: about 3.4 times fewer
    /// balls, for a quick look.
    Coarse,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ReproOptions {
    /// The repository's `examples/` folder (study-tine.json, study-cone.json).
    pub examples: PathBuf,
    /// Where the Markdown goes (its plots go into a folder beside it).
    pub doc: PathBuf,
    /// Packing seeds per point.
    pub seeds: u32,
    /// Ball size.
    pub fidelity: Fidelity,
    /// Depths of the tine runs [m].
    pub depths_m: Vec<f64>,
    /// Ball stiffnesses of the cone runs [N/m].
    pub cone_kn_n_m: Vec<f64>,
    /// Bed cache.
    pub cache_dir: Option<PathBuf>,
}

struct Run {
    label: String,
    doc: Value,
}

fn load(p: &Path) -> Result<Value, String> {
    let t = std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
    crate::scenario::error::parse_json(&t).map_err(|e| format!("{}: {e}", p.display()))
}

fn set(doc: &mut Value, path: &str, v: Value) -> Result<(), String> {
    set_path(doc, path, v)
}

fn coarse(doc: &mut Value, f: Fidelity) -> Result<(), String> {
    if f == Fidelity::Coarse {
        set(
            doc,
            "soil.packing.radius_m",
            json!({"min": 0.015, "max": 0.03}),
        )?;
    }
    Ok(())
}

fn stat(d: &Value, key: &str) -> f64 {
    d["summary"][key]["mean"].as_f64().unwrap_or(f64::NAN)
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

/// Run everything and write the report; returns the path of the Markdown.
pub fn reproduce(
    o: &ReproOptions,
    pool: &rayon::ThreadPool,
    obs: &mut (dyn Observer + Send),
) -> Result<PathBuf, String> {
    let start = std::time::Instant::now();
    let assets = o.doc.with_extension("");
    let runs_dir = assets.join("runs");
    std::fs::create_dir_all(&runs_dir).map_err(|e| format!("{}: {e}", runs_dir.display()))?;
    let exec = ExecOptions {
        cache_dir: o.cache_dir.clone(),
    };
    let mut one = |label: String, doc: Value| -> Result<Run, String> {
        let sc: Scenario = serde_json::from_value(doc).map_err(|e| format!("{label}: {e}"))?;
        let dir = runs_dir.join(label.replace([' ', '/', '=', ','], "_"));
        eprintln!("reproduce: {label}");
        let ex = execute_scenario(&sc, &o.examples, &dir, pool, obs, &exec)?;
        // The time series and break lists are large; rerun the scenario in result.json to get
        // them back.
        let _ = std::fs::remove_file(dir.join("timeseries.csv"));
        let _ = std::fs::remove_file(dir.join("bond_breaks.csv"));
        if let Status::Unstable(r) = &ex.status {
            eprintln!("reproduce: {label} went unstable: {r}");
        }
        Ok(Run { label, doc: ex.doc })
    };
    let tine = load(&o.examples.join("study-tine.json"))?;
    let cone = load(&o.examples.join("study-cone.json"))?;

    // Figure 4: cone index against depth for several ball stiffnesses.
    let mut cone_runs = Vec::new();
    for &kn in &o.cone_kn_n_m {
        for s in 0..o.seeds {
            let mut d = cone.clone();
            coarse(&mut d, o.fidelity)?;
            set(&mut d, "soil.kn_n_m", json!(kn))?;
            set(&mut d, "soil.ks_n_m", json!(kn))?;
            set(&mut d, "seed", json!(1 + s))?;
            cone_runs.push((kn, one(format!("cone kn={kn} seed={}", 1 + s), d)?));
        }
    }
    // Figures 5 and 6: the baseline reading at every depth.
    let mut depth_runs = Vec::new();
    for &z in &o.depths_m {
        for s in 0..o.seeds {
            let mut d = tine.clone();
            coarse(&mut d, o.fidelity)?;
            set(&mut d, "tools.0.preset.depth_m", json!(z))?;
            set(&mut d, "seed", json!(1 + s))?;
            depth_runs.push((z, one(format!("tine depth={z} seed={}", 1 + s), d)?));
        }
    }
    // The ambiguities at 150 mm: damping and the bond-stiffness reading.
    let dampings = [
        (
            "contact dashpots beta = 1, no tension",
            json!({"dashpot": {"kind": "critical", "beta_n": 1.0, "beta_s": 0.0}, "mode": "no_tension"}),
            0.0,
        ),
        (
            "contact dashpots beta = 1, full",
            json!({"dashpot": {"kind": "critical", "beta_n": 1.0, "beta_s": 0.0}, "mode": "full"}),
            0.0,
        ),
        (
            "local damping alpha = 0.7",
            json!({"dashpot": {"kind": "none"}, "mode": "no_tension"}),
            0.7,
        ),
    ];
    let readings = [
        ("kn_bar per area, 1e3 Pa/m", "per_area"),
        ("per bond, 1e3 N/m", "per_bond"),
    ];
    let mut amb = Vec::new();
    for (dl, contact, alpha) in &dampings {
        for (bl, basis) in &readings {
            let mut d = tine.clone();
            coarse(&mut d, o.fidelity)?;
            set(&mut d, "tools.0.preset.depth_m", json!(0.15))?;
            set(&mut d, "contact", contact.clone())?;
            set(&mut d, "run.local_damping", json!(alpha))?;
            set(&mut d, "bonds.stiffness_basis", json!(basis))?;
            let label = format!("ambiguity {dl} / {bl}");
            amb.push((dl.to_string(), bl.to_string(), one(label, d)?));
        }
    }
    let wall = start.elapsed().as_secs_f64();
    write_report(o, &assets, &cone_runs, &depth_runs, &amb, wall)?;
    Ok(o.doc.clone())
}

fn write_report(
    o: &ReproOptions,
    assets: &Path,
    cone_runs: &[(f64, Run)],
    depth_runs: &[(f64, Run)],
    amb: &[(String, String, Run)],
    wall_s: f64,
) -> Result<(), String> {
    let w =
        |p: PathBuf, s: String| std::fs::write(&p, s).map_err(|e| format!("{}: {e}", p.display()));
    let rel = assets
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The study's own numbers, from `data/study-dem-results.csv`.
    let published = published::study_dem_results();
    let need = |q: &str| -> Result<PublishedValue, String> {
        published::find(published, q, None)
            .ok_or_else(|| format!("data/study-dem-results.csv has no `{q}`"))
    };
    let (rise, plateau) = (
        need("vertical_force_per_tine")?,
        need("vertical_force_plateau")?,
    );
    let band = |p: &PublishedValue| p.depth_m.unwrap_or((f64::NAN, f64::NAN));
    let (rise_band, plateau_band) = (band(&rise), band(&plateau));
    let mut md = String::new();
    let _ = writeln!(md, "# Reproducing the AerWay shatter-tine study\n");
    let _ = writeln!(
        md,
        "Written by `soilbin reproduce` ({} fidelity, {} packing seed(s) per point, {:.0} s of \
         wall time). Every number below comes from the runs under `{rel}/runs/`, each with its \
         own `result.json` (scenario, seed and state hash: rerun any of them with \
         `soilbin run`). The study's own numbers are from `data/` (its text; none read off a \
         figure).\n",
        match o.fidelity {
            Fidelity::Study => "study",
            Fidelity::Coarse => "coarse",
        },
        o.seeds,
        wall_s
    );
    if let Some(r) = depth_runs.first() {
        let b = &r.1.doc["summary"]["bed"];
        let _ = writeln!(
            md,
            "## The bed\n\nTable 1 soil: radii 10-20 mm (PFC's ball size is a radius), 2650 kg/m^3, \
             kn = ks = 1e4 N/m, mu 0.5; parallel bonds lambda 0.5, kn_bar = ks_bar = 1e3 Pa/m, \
             sigma_bar 3761 Pa (c cot phi at c = 2 kPa and phi = 28 deg, as the study's text \
             works it out; its Table 1 rounds it to 3700 Pa), tau_bar 2000 Pa; steel tool \
             kn = ks = 1e9 N/m, mu 0.42. The tine \
             bin is 2 m long, 0.4 m wide and 0.4 m deep. Achieved: {} balls, interior porosity \
             {:.3}, bulk density {:.0} kg/m^3, coordination number {:.2}. The study quotes a \
             porosity of 0.5 (1300 kg/m^3); gravity-settled frictional spheres do not reach it, \
             and we do not fake it.\n",
            b["balls"],
            b["interior_porosity"].as_f64().unwrap_or(f64::NAN),
            b["bulk_density_kg_m3"].as_f64().unwrap_or(f64::NAN),
            b["coordination_number"].as_f64().unwrap_or(f64::NAN)
        );
        let s = &r.1.doc["sanity"];
        let _ = writeln!(
            md,
            "Sanity of the baseline run: dt {:.3e} s (set by {}; the dashpots' factor {:.3}), \
             {:.0} steps per shortest contact, bond-to-contact stiffness ratio {:.1e}, breaking \
             stretch {:.0} radii: with kn_bar read per area the bonds carry almost nothing, the \
             quirk physics.md describes.\n",
            s["dt_s"].as_f64().unwrap_or(f64::NAN),
            s["dt_term"].as_str().unwrap_or(""),
            s["dashpot_factor"].as_f64().unwrap_or(f64::NAN),
            s["steps_per_shortest_contact"].as_f64().unwrap_or(f64::NAN),
            s["bond_to_contact_stiffness_ratio"]
                .as_f64()
                .unwrap_or(f64::NAN),
            s["bond_breaking_stretch_over_radius"]
                .as_f64()
                .unwrap_or(f64::NAN),
        );
    }
    // Figure 4.
    let mut series = Vec::new();
    let mut labels = Vec::new();
    let mut kns: Vec<f64> = cone_runs.iter().map(|r| r.0).collect();
    kns.dedup();
    let _ = writeln!(
        md,
        "## Figure 4: cone index against depth\n\nASABE large cone (20.27 mm, 323 mm^2), 30 mm/s, \
         to 200 mm, one seed per line averaged over seeds. The field: mean 490 kPa, range \
         450-600 kPa over 0-150 mm, rising with depth. The study's cone is no bigger than one \
         particle (its cone-to-particle diameter ratio is in each run's sanity report).\n"
    );
    let _ = writeln!(
        md,
        "| ball kn [N/m] | mean CI 25-150 mm [kPa] | between-seed std [kPa] | error vs 490 kPa [%] |"
    );
    let _ = writeln!(md, "|---|---|---|---|");
    for &kn in &kns {
        let docs: Vec<&Value> = cone_runs
            .iter()
            .filter(|r| r.0 == kn)
            .map(|r| &r.1.doc)
            .collect();
        let mut per_depth: Vec<(f64, Vec<f64>)> = Vec::new();
        let mut means = Vec::new();
        for d in &docs {
            let ci = d["summary"]["cone_index"]
                .as_array()
                .cloned()
                .unwrap_or_default();
            let vals: Vec<f64> = ci
                .iter()
                .filter(|r| r["depth_m"].as_f64().is_some_and(|z| z <= 0.1500001))
                .filter_map(|r| r["kpa"].as_f64())
                .collect();
            means.push(mean_sd(&vals).0);
            for r in &ci {
                let (z, k) = (
                    r["depth_m"].as_f64().unwrap_or(0.0),
                    r["kpa"].as_f64().unwrap_or(f64::NAN),
                );
                match per_depth.iter_mut().find(|p| (p.0 - z).abs() < 1e-9) {
                    Some(p) => p.1.push(k),
                    None => per_depth.push((z, vec![k])),
                }
            }
        }
        let (m, s) = mean_sd(&means);
        let _ = writeln!(
            md,
            "| {kn:.0} | {m:.1} | {s:.1} | {:.1} |",
            100.0 * (m - 490.0) / 490.0
        );
        labels.push(format!("kn = {kn:.0} N/m"));
        series.push(
            per_depth
                .iter()
                .map(|(z, v)| {
                    let (m, s) = mean_sd(v);
                    (*z, m, s)
                })
                .collect::<Vec<_>>(),
        );
    }
    let mut es: Vec<ErrorSeries> = labels
        .iter()
        .zip(&series)
        .map(|(l, p)| ErrorSeries {
            label: l,
            points: p.clone(),
        })
        .collect();
    es.push(ErrorSeries {
        label: "field mean 490 kPa",
        points: vec![(0.0, 490.0, 0.0), (0.15, 490.0, 0.0)],
    });
    es.push(ErrorSeries {
        label: "field range 450-600 kPa",
        points: vec![(0.075, 525.0, 75.0)],
    });
    w(
        assets.join("fig4_cone_index.svg"),
        error_plot(
            "Cone index against depth (bars: between-seed std)",
            "depth of the cone base [m]",
            "cone index [kPa]",
            &es,
        ),
    )?;
    let _ = writeln!(md, "\n![cone index]({rel}/fig4_cone_index.svg)\n");
    let base_ci = cone_runs
        .iter()
        .filter(|r| (r.0 - 1e4).abs() < 1.0)
        .flat_map(|r| {
            r.1.doc["summary"]["cone_index"]
                .as_array()
                .cloned()
                .unwrap_or_default()
        })
        .filter(|r| r["depth_m"].as_f64().is_some_and(|z| z <= 0.1500001))
        .filter_map(|r| r["kpa"].as_f64())
        .collect::<Vec<_>>();
    let (ci0, _) = mean_sd(&base_ci);
    let cal = published::find(published, "cone_calibration_relative_error", None)
        .map_or(f64::NAN, |p| p.low);
    let _ = writeln!(
        md,
        "The study reports a {cal:.1}% calibration error at kn = 1e4 N/m with kn_bar = 1e3 Pa/m. \
         With those values our bed gives a mean cone index of {ci0:.1} kPa over 25-150 mm, \
         {:.0}% from the field's 490 kPa. With bonds that carry almost nothing (read per \
         area), the bed is a cohesionless packing whose cone resistance follows the overburden \
         and the ball stiffness. The calibration stage of `soilbin loop` maps the whole \
         kn x kn_bar surface.\n",
        100.0 * (ci0 - 490.0) / 490.0
    );
    // Figures 5 and 6.
    let mut depths: Vec<f64> = depth_runs.iter().map(|r| r.0).collect();
    depths.dedup();
    let mut dr = Vec::new();
    let mut vr = Vec::new();
    let mut vmax = Vec::new();
    let _ = writeln!(
        md,
        "## Figures 5 and 6: draft and vertical force against depth\n"
    );
    let _ = writeln!(
        md,
        "0 deg offset, 0.4 m/s, contact dashpots beta = 1 (no tension), kn_bar per area. Forces on the whole wheel (four blades and the hub) as means over complete tine periods; the per-blade column is the largest of the four blade means over the same passes (at any time one or two blades are in the soil).\n"
    );
    let _ = writeln!(
        md,
        "| depth [m] | draft [N] | +- seeds | vertical [N] | +- seeds | largest per-blade vertical [N] | passes | study's draft error vs McLaughlin [%] |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    let study = |z: f64| -> String {
        match published::find(published, "draft_relative_error", Some(z)) {
            Some(p) => {
                let qualifier = if p.note.contains("which depth") {
                    " (which depth is not stated)"
                } else if p.note.contains("extended regression") {
                    " (extended regression)"
                } else {
                    ""
                };
                format!("{}{qualifier}", p.value_text())
            }
            None => "-".into(),
        }
    };
    for &z in &depths {
        let docs: Vec<&Value> = depth_runs
            .iter()
            .filter(|r| r.0 == z)
            .map(|r| &r.1.doc)
            .collect();
        let (dm, ds) = mean_sd(&docs.iter().map(|d| stat(d, "draft_n")).collect::<Vec<_>>());
        let (vm, vs) = mean_sd(
            &docs
                .iter()
                .map(|d| stat(d, "vertical_n"))
                .collect::<Vec<_>>(),
        );
        let pv: Vec<f64> = docs
            .iter()
            .map(|d| {
                d["summary"]["per_part"]
                    .as_object()
                    .map(|m| {
                        m.iter()
                            .filter(|(k, _)| k.starts_with("tine_"))
                            .filter_map(|(_, v)| v["vertical_n"]["mean"].as_f64())
                            .fold(f64::NEG_INFINITY, f64::max)
                    })
                    .unwrap_or(f64::NAN)
            })
            .collect();
        let passes = docs
            .first()
            .map(|d| d["summary"]["draft_n"]["passes"].clone())
            .unwrap_or(Value::Null);
        let (pm, _) = mean_sd(&pv);
        let _ = writeln!(
            md,
            "| {z:.3} | {dm:.1} | {ds:.1} | {vm:.1} | {vs:.1} | {pm:.1} | {passes} | {} |",
            study(z)
        );
        dr.push((z, dm, ds));
        vr.push((z, vm, vs));
        vmax.push((z, pm));
    }
    w(
        assets.join("fig5_draft.svg"),
        error_plot(
            "Draft against depth (bars: between-seed std)",
            "working depth [m]",
            "draft [N]",
            &[ErrorSeries {
                label: "soilbin, whole wheel",
                points: dr.clone(),
            }],
        ),
    )?;
    w(
        assets.join("fig6_vertical.svg"),
        error_plot(
            "Vertical force against depth",
            "working depth [m]",
            "vertical force [N]",
            &[
                ErrorSeries {
                    label: "soilbin, whole wheel",
                    points: vr.clone(),
                },
                ErrorSeries {
                    label: &format!(
                        "study's prediction, {:.0}-{:.0} N per shatter tine",
                        rise.low, rise.high
                    ),
                    points: vec![
                        (rise_band.0, rise.low, 0.0),
                        (rise_band.1, rise.high, 0.0),
                        (plateau_band.1, plateau.high, 0.0),
                    ],
                },
            ],
        ),
    )?;
    let _ = writeln!(
        md,
        "\n![draft]({rel}/fig5_draft.svg)\n\n![vertical]({rel}/fig6_vertical.svg)\n"
    );
    let at = |z: f64| {
        vr.iter()
            .find(|p| (p.0 - z).abs() < 1e-9)
            .map(|p| p.1)
            .unwrap_or(f64::NAN)
    };
    let v15 = at(rise_band.1);
    let _ = writeln!(
        md,
        "The study predicts {:.0}-{:.0} N of vertical force \"per shatter tine\", rising to a \
         plateau near {} m. A shatter tine in the AerWay sense is the whole four-blade \
         wheel (one roller of the gang), so we compare the wheel; the largest single-blade \
         mean is in the table too. At {} m our wheel carries {v15:.1} N, {:.2} times the \
         study's {:.0} N.{} Where the two differ, the likely cause is the model rather than the \
         solver: read per area, the calibrated bonds add springs about 1e5 times softer than \
         the balls that break only at stretches of metres, so the bed is a cohesionless, soft \
         granular medium (see the ambiguity table for the per-bond reading). The study's draft \
         measurements (McLaughlin et al. 2006) are not available as numbers, so we compute no \
         relative errors against them and do not rebuild them from the study's percentages.\n",
        rise.low,
        rise.high,
        rise_band.1,
        rise_band.1,
        v15 / rise.high,
        rise.high,
        plateau_text(v15, at(plateau_band.1), plateau_band),
    );
    // Ambiguities.
    let _ = writeln!(
        md,
        "## The study's ambiguities, run side by side (150 mm, 0 deg, 0.4 m/s)\n"
    );
    let _ = writeln!(
        md,
        "| damping | bond stiffness read | draft [N] | vertical [N] | bonds broken | bond/contact stiffness |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    for (dl, bl, r) in amb {
        let _ = writeln!(
            md,
            "| {dl} | {bl} | {:.1} | {:.1} | {} | {:.2e} |",
            stat(&r.doc, "draft_n"),
            stat(&r.doc, "vertical_n"),
            r.doc["summary"]["bonds_broken"],
            r.doc["sanity"]["bond_to_contact_stiffness_ratio"]
                .as_f64()
                .unwrap_or(f64::NAN)
        );
    }
    let find = |d: &str, b: &str| {
        amb.iter()
            .find(|(dl, bl, _)| dl == d && bl.starts_with(b))
            .map(|(_, _, r)| (stat(&r.doc, "draft_n"), stat(&r.doc, "vertical_n")))
            .unwrap_or((f64::NAN, f64::NAN))
    };
    let d0 = "contact dashpots beta = 1, no tension";
    let (pa, pb) = (find(d0, "kn_bar per area"), find(d0, "per bond"));
    let la = find("local damping alpha = 0.7", "kn_bar per area");
    let _ = writeln!(
        md,
        "\nRead per bond (1e3 N/m per bond, a tenth of a ball's spring) the bonds are stiff \
         enough to matter and break at sub-millimetre stretch: the table counts the bonds the \
         tine broke. With dashpots beta = 1 (no tension) that reading moves the draft from \
         {:.1} N to {:.1} N ({:+.0}%) and the vertical force from {:.1} N to {:.1} N. Local \
         damping alpha = 0.7 instead of the dashpots gives a draft of {:.1} N ({:+.0}%); it \
         biases the dynamic forces of a moving tool. Differences smaller than the between-seed \
         std of the depth table are not resolved by these single-seed runs.\n",
        pa.0,
        pb.0,
        100.0 * (pb.0 - pa.0) / pa.0,
        pa.1,
        pb.1,
        la.0,
        100.0 * (la.0 - pa.0) / pa.0
    );
    let _ = writeln!(
        md,
        "## Where and why we differ\n\n- Porosity: the study quotes 0.5; settled spheres give about 0.40 (reported above).\n- The study's \"global viscous damping coefficient of 1\" has no unique reading; all three are run above.\n- Bond stiffness 1e3 Pa/m per area makes bonds inert; per bond it makes them strong. The text uses both units.\n- What the study leaves open about the tine (hub radius, blade width and thickness, r*) are named parameters of `preset.geometry` with documented defaults; different choices move the forces.\n- Our runs are recorded with every parameter: rerun any of them from its `result.json`."
    );
    let results = json!({
        "fidelity": format!("{:?}", o.fidelity),
        "seeds": o.seeds,
        "wall_time_s": wall_s,
        "cone": cone_runs.iter().map(|(kn, r)| json!({"kn_n_m": kn, "label": r.label, "cone_index": r.doc["summary"]["cone_index"]})).collect::<Vec<_>>(),
        "tine": depth_runs.iter().map(|(z, r)| json!({"depth_m": z, "label": r.label, "draft_n": r.doc["summary"]["draft_n"], "vertical_n": r.doc["summary"]["vertical_n"]})).collect::<Vec<_>>(),
        "ambiguities": amb.iter().map(|(d, b, r)| json!({"damping": d, "bond_reading": b, "draft_n": r.doc["summary"]["draft_n"], "vertical_n": r.doc["summary"]["vertical_n"]})).collect::<Vec<_>>(),
    });
    w(
        assets.join("results.json"),
        serde_json::to_string_pretty(&results).unwrap_or_default(),
    )?;
    w(o.doc.clone(), md)
}

/// Whether our vertical force levels off over the study's plateau band as the study's does,
/// in one sentence: that it still rises (or falls) when it changes by more than 10% from `v0`
/// at the band's top to `v1` at its bottom, else that it levels off; none when a value is
/// missing.
fn plateau_text(v0: f64, v1: f64, band: (f64, f64)) -> String {
    if !(v0.is_finite() && v1.is_finite() && v0 > 0.0) {
        return String::new();
    }
    let change = v1 / v0 - 1.0;
    if change.abs() <= 0.1 {
        return format!(
            " Like the study's, ours levels off from {} to {} m ({v0:.1} to {v1:.1} N).",
            band.0, band.1
        );
    }
    format!(
        " Unlike the study's, ours does not level off from {} to {} m: it {} from {v0:.1} to \
         {v1:.1} N ({:+.0}%).",
        band.0,
        band.1,
        if change > 0.0 { "still rises" } else { "falls" },
        100.0 * change
    )
}
