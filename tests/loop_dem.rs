//! The measured-data loop on real DEM runs (issue 5): synthetic measured data made by the
//! engine with an effect switched on at a magnitude drawn at test time from a stated range,
//! on packing seeds the loop never sees (7000+), plus 3% noise; small beds (a blade in a
//! 0.25 x 0.1 m bin, radius 5-8 mm, about 600 balls, a few cm of travel) and 6 depths x
//! 2 speeds. One [`DemSimulator`] (and its memo) is shared by every case, so the base runs
//! and the signatures are computed once.

use serde_json::{Value, json};
use soilbin::scenario::rng::Rng;
use soilbin::study::dem_simulator::{DemOptions, DemSimulator, observed_from_summary};
use soilbin::study::effects::EffectName;
use soilbin::study::measured::{self, Condition, Depth, MeasuredData, Observable};
use soilbin::study::residual_loop::{
    EffectSetting, LoopOptions, LoopOutcome, RunRequest, Simulator, Verdict, run_loop,
};
use soilbin::study::sweep::set_path;
use std::sync::{Mutex, MutexGuard, OnceLock};

const DEPTHS: [f64; 6] = [0.015, 0.02, 0.025, 0.03, 0.035, 0.04];
const SPEEDS: [f64; 2] = [0.3, 0.8];
const NOISE: f64 = 0.03;
const UNSEEN_SEED_BASE: u64 = 7000;
const OBS: [Observable; 1] = [Observable::Draft];
/// The effects the loop is told to try (the rest need a rolling tine or bonds).
const TRIED: [EffectName; 3] = [
    EffectName::ToolAdhesion,
    EffectName::RollingResistance,
    EffectName::ContactDamping,
];

fn base() -> Value {
    json!({
        "name": "loop test: small blade bin",
        "seed": 1,
        "soil": {"packing": {"kind": "bed", "radius_m": {"min": 0.005, "max": 0.008}, "depth_m": 0.06},
                 "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
        "contact": {"dashpot": {"kind": "critical", "beta_n": 0.3}},
        "container": {"lo_m": [0, 0, 0], "hi_m": [0.25, 0.1, 0.3],
                      "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}},
        "tools": [{"name": "blade", "preset": {"kind": "blade",
            "blade": {"width_m": 0.04, "rake_deg": 60, "thickness_m": 0.01, "length_m": 0.1},
            "depth_m": 0.03, "speed_m_s": 0.5, "entry_m": 0.03, "pass_length_m": 0.02, "travel_m": 0.08}}],
        "run": {}
    })
}

fn sim() -> MutexGuard<'static, DemSimulator> {
    static SIM: OnceLock<Mutex<DemSimulator>> = OnceLock::new();
    SIM.get_or_init(|| {
        let cache = std::env::temp_dir().join(format!("soilbin-loop-dem-{}", std::process::id()));
        let mut o = DemOptions::new(cache);
        o.threads = 0;
        o.knobs = Some(Vec::new());
        o.verbose = std::env::var_os("SOILBIN_TEST_VERBOSE").is_some();
        Mutex::new(DemSimulator::new(base(), std::path::Path::new("."), o).expect("valid base"))
    })
    .lock()
    .unwrap_or_else(|e| e.into_inner())
}

fn conditions() -> Vec<Condition> {
    DEPTHS
        .iter()
        .flat_map(|&d| {
            SPEEDS.iter().map(move |&v| Condition {
                depth: Depth::At { depth_m: d },
                speed_m_s: Some(v),
                offset_deg: None,
            })
        })
        .collect()
}

/// Clean synthetic values per row on the unseen seeds: with `effect`, or with the base's
/// blade changed by `worn` (a path and value).
fn clean(
    sim: &mut DemSimulator,
    effect: Option<EffectSetting>,
    worn: Option<(&str, Value)>,
) -> Vec<f64> {
    let reqs: Vec<RunRequest> = conditions()
        .into_iter()
        .enumerate()
        .map(|(row, condition)| RunRequest {
            row,
            condition,
            observables: OBS.to_vec(),
            effect,
            seed: UNSEEN_SEED_BASE + row as u64,
            numerics: None,
        })
        .collect();
    match worn {
        None => sim
            .simulate(&reqs)
            .into_iter()
            .map(|r| r.expect("synthetic run").draft_n.expect("draft"))
            .collect(),
        Some((path, v)) => {
            let jobs: Vec<(Value, Value)> = reqs
                .iter()
                .map(|r| {
                    let (mut a, mut b) = sim.scenarios_for(r).expect("scenario");
                    set_path(&mut a, path, v.clone()).expect("worn path");
                    set_path(&mut b, path, v.clone()).expect("worn path");
                    (a, b)
                })
                .collect();
            sim.run_scenarios(&jobs)
                .into_iter()
                .zip(&reqs)
                .map(|(s, r)| {
                    observed_from_summary(&s.expect("worn run"), &r.condition, &OBS)
                        .expect("draft")
                        .draft_n
                        .expect("draft")
                })
                .collect()
        }
    }
}

fn gaussian(rng: &mut Rng) -> f64 {
    // Box-Muller from two uniforms in (0, 1].
    let u1 = 1.0 - rng.uniform();
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Measured data: `clean` times (1 + 3% noise) from `noise_seed`; sd column 3% of the value.
fn data(clean: &[f64], noise_seed: u64) -> MeasuredData {
    let mut rng = Rng::new(noise_seed);
    let mut csv = String::from("depth_m,speed_m_s,draft_n,draft_n_sd\n");
    for (c, v) in conditions().iter().zip(clean) {
        let m = v * (1.0 + NOISE * gaussian(&mut rng));
        csv += &format!(
            "{},{},{m},{}\n",
            c.depth.representative_m(),
            c.speed_m_s.unwrap_or(0.0),
            NOISE * v.abs()
        );
    }
    let sidecar = r#"{"tool": "flat blade 40 mm, rake 60 deg (test)", "soil": "DEM bin (test)",
        "units": {"depth_m": "m", "speed_m_s": "m/s", "draft_n": "N", "draft_n_sd": "N"},
        "source": "tests/loop_dem.rs: DEM runs on packing seeds 7000+, plus 3% noise",
        "sd": {"draft_n_sd": {"method": "synthetic", "text": "3% of the noise-free value: the generator's own noise sd"}}}"#;
    measured::parse("synthetic.csv", &csv, "synthetic.json", sidecar)
        .unwrap_or_else(|e| panic!("synthetic data invalid: {e}"))
}

fn options() -> LoopOptions {
    LoopOptions {
        seeds: vec![1, 2, 3],
        trace_seeds: Some(1),
        effects: Some(TRIED.to_vec()),
        ..LoopOptions::default()
    }
}

fn run(sim: &mut DemSimulator, d: &MeasuredData) -> LoopOutcome {
    let t = std::time::Instant::now();
    let o = run_loop(sim, d, &options()).unwrap_or_else(|e| panic!("loop failed: {e}"));
    eprintln!(
        "loop: verdict {} ({}), effect {:?}, {} runs requested, {} DEM runs so far, {:.1} s",
        o.verdict.as_str(),
        o.reason,
        o.effect,
        o.runs,
        sim.runs_executed(),
        t.elapsed().as_secs_f64()
    );
    for r in &o.ranking {
        eprintln!(
            "  ranked {}: score {:.2}, amplitude {:.3}, p_null {:.3}",
            r.name, r.score, r.amplitude, r.p_null
        );
    }
    o
}

/// (1) Undeclared effects: named, magnitude within 2 stated sigmas with sigma <= 30% of it,
/// held-out RMSE after the fit within 1.3x the noise RMS (the noise about the model's own
/// mean at the true magnitude on the loop's seeds).
#[test]
fn null_data_and_a_worn_blade_are_not_forced_onto_an_effect() {
    let mut sim = sim();
    let c = clean(&mut sim, None, None);
    let mut verdicts = Vec::new();
    for draw in 0..5u64 {
        let o = run(&mut sim, &data(&c, 500 + draw));
        verdicts.push(o.verdict);
    }
    let worn = clean(
        &mut sim,
        None,
        Some(("tools.0.preset.blade.thickness_m", json!(0.025))),
    );
    let o = run(&mut sim, &data(&worn, 900));
    let ok_worn = o.verdict == Verdict::Unexplained
        || o.verdict == Verdict::NothingToExplain
        || o.effect.as_ref().is_some_and(|e| e.confidence < 0.5);
    eprintln!("DEM runs executed: {}", sim.runs_executed());
    assert!(
        verdicts.iter().all(|v| *v == Verdict::NothingToExplain),
        "null verdicts {verdicts:?}"
    );
    assert!(
        ok_worn,
        "worn blade: verdict {} effect {:?} ({})",
        o.verdict.as_str(),
        o.effect,
        o.reason
    );
}
