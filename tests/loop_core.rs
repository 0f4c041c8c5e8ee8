//! The measured-data loop's data layer and statistical core, driven by a cheap analytic soil
//! bin (no DEM): each catalogued effect has a known, distinct signature over (depth, speed),
//! each packing seed its own scatter. Measured data are made with an effect switched on at a
//! magnitude drawn from a stated range by a test RNG, on packing seeds the loop never sees,
//! plus 3% noise.

use soilbin::scenario::rng::Rng;
use soilbin::study::effects::EffectName;
use soilbin::study::loop_stats::{chi2_cdf, chi2_quantile, gaussian};
use soilbin::study::measured::{self, Condition, MeasuredData, Observable};
use soilbin::study::report;
use soilbin::study::residual_loop::{
    EffectSetting, LoopOptions, LoopOutcome, LoopProgress, LoopStage, NumericalKnob, Observed,
    RunRequest, Simulator, Verdict, run_loop,
};
use std::path::PathBuf;

/// Depths [m] and speeds [m/s] of the synthetic tine data set: 6 x 2 = 12 rows.
const DEPTHS: [f64; 6] = [0.075, 0.1, 0.125, 0.15, 0.175, 0.2];
const SPEEDS: [f64; 2] = [0.2, 0.5];
/// Relative scatter of one run between packing seeds [-].
const SEED_SCATTER: f64 = 0.01;
/// Relative measurement noise of the synthetic data [-].
const NOISE: f64 = 0.03;
/// Packing seeds of the synthetic measurements (the loop uses 1, 2, 3).
const UNSEEN_SEED_BASE: u64 = 7000;

/// The analytic soil bin, noise-free: (draft [N], vertical [N]) at a condition with one
/// catalogued effect. Base: draft 2e4 d^2 (1 + 0.5 v), vertical 3e3 d (1 + 0.2 v).
fn response(c: &Condition, effect: Option<EffectSetting>) -> (f64, f64) {
    let d = c.depth.representative_m();
    let v = c.speed_m_s.unwrap_or(0.3);
    let mut dr = 2.0e4 * d * d * (1.0 + 0.5 * v);
    let mut vt = 3.0e3 * d * (1.0 + 0.2 * v);
    if let Some(e) = effect {
        let m = e.magnitude;
        match e.name {
            EffectName::DepthGradient => {
                dr *= 1.0 + m * d;
                vt *= 1.0 + 0.6 * m * d;
            }
            EffectName::RollingResistance => {
                dr *= 1.0 + 2.0 * m;
                vt *= 1.0 - 0.5 * m;
            }
            EffectName::ToolAdhesion => {
                dr += 0.05 * m * d;
                vt -= 0.08 * m * d;
            }
            // On draft alone the same signature as adhesion; vertical tells them apart.
            EffectName::Cohesion => {
                dr += 0.05 * m * d;
                vt += 0.02 * m * d;
            }
            EffectName::ContactDamping => {
                dr *= 1.0 + 1.5 * m * v;
                vt *= 1.0 + 0.5 * m * v;
            }
            EffectName::RollingSlip => {
                dr *= 1.0 + 0.8 * m;
                vt *= 1.0 + 1.2 * m;
            }
            EffectName::OffsetAngle => {
                dr /= m.to_radians().cos();
            }
        }
    }
    (dr, vt)
}

/// A change outside the catalogue: a worn, blunter tine whose extra draft peaks at mid depth
/// and whose vertical force swings with depth (no catalogued effect has these shapes).
fn worn_tine(c: &Condition, (dr, vt): (f64, f64)) -> (f64, f64) {
    let d = c.depth.representative_m();
    let x = (d - 0.075) / 0.125;
    (
        dr * (1.0 + 0.3 * (std::f64::consts::PI * x).sin()),
        vt * (1.0 - 0.2 * (2.0 * std::f64::consts::PI * x).cos()),
    )
}

/// One run's multiplicative scatter for a packing seed at a condition [-].
fn seed_factor(seed: u64, c: &Condition, obs: usize) -> f64 {
    seed_factor_sd(seed, c, obs, SEED_SCATTER)
}

/// [`seed_factor`] with a relative sd `sd` of one run [-].
fn seed_factor_sd(seed: u64, c: &Condition, obs: usize, sd: f64) -> f64 {
    let h = seed
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(c.depth.representative_m().to_bits().rotate_left(17))
        .wrapping_add(c.speed_m_s.unwrap_or(0.0).to_bits().rotate_left(31))
        .wrapping_add(obs as u64 * 0x2545_f491_4f6c_dd1d);
    1.0 + sd * gaussian(&mut Rng::new(h))
}

/// A soil whose between-packing scatter grows with rolling resistance: one run's relative
/// sd is SEED_SCATTER + BURST_SLOPE mu_r (at mu_r 0.15: 10% against 1% without it).
const BURST_SLOPE: f64 = 0.6;

fn run_sd(effect: Option<EffectSetting>, bursty: bool) -> f64 {
    match effect {
        Some(e) if bursty && e.name == EffectName::RollingResistance => {
            SEED_SCATTER + BURST_SLOPE * e.magnitude
        }
        _ => SEED_SCATTER,
    }
}

/// Relative sd of a packing's common factor in [`AnalyticBin::bed_scatter`] data: a bed
/// stiffer or softer than the average moves every force it gives by one factor [-].
const BED_SCATTER: f64 = 0.015;

/// The common factor of every force on packing `seed`, with relative sd `sd` [-].
fn bed_factor(seed: u64, sd: f64) -> f64 {
    1.0 + sd
        * gaussian(&mut Rng::new(
            seed.wrapping_mul(0xd1b5_4a32_d192_ed03) ^ 0xbed,
        ))
}

/// The loop's simulator: the catalogue only, with seed scatter. `knob_bias` makes a
/// numerical knob move the result (relative change per doubling).
struct AnalyticBin {
    knob_bias: Option<(NumericalKnob, f64)>,
    batches: usize,
    /// Scatter that grows with rolling resistance (see [`run_sd`]).
    bursty: bool,
    /// A knob whose changed runs this simulator declares not comparable with the base's.
    incomparable: Option<NumericalKnob>,
    /// Relative sd of each packing's common factor on every force (0: none).
    bed_scatter: f64,
    /// One run's relative sd between packings in place of [`run_sd`]'s (None: that).
    seed_sd: Option<f64>,
    /// Every run at this (depth [m], speed [m/s]) fails, with an effect or without, as an
    /// unstable DEM run would.
    fails_at: Option<(f64, f64)>,
    /// Relative sd of a factor drawn afresh for every magnitude of an effect (0: none): a
    /// DEM run that diverges from the base once the tool meets a changed soil.
    chaos: f64,
    /// Saturation scale of the rolling slip's response (see [`shaped`]).
    curve: Option<f64>,
    /// Runs of this effect above this magnitude fail, as an unstable DEM run would (or,
    /// with [`AnalyticBin::fail_as_incomparable`], succeed but do not compare).
    fails_above: Option<(EffectName, f64)>,
    /// Whether those runs succeed and are declared not comparable instead of failing.
    fail_as_incomparable: bool,
    /// The magnitudes of the runs that failed.
    failed: Vec<f64>,
    /// The magnitudes of every run of the `fails_above` effect.
    seen: Vec<f64>,
}

impl AnalyticBin {
    fn new() -> Self {
        AnalyticBin {
            knob_bias: None,
            batches: 0,
            bursty: false,
            incomparable: None,
            bed_scatter: 0.0,
            seed_sd: None,
            fails_at: None,
            chaos: 0.0,
            curve: None,
            fails_above: None,
            fail_as_incomparable: false,
            failed: Vec::new(),
            seen: Vec::new(),
        }
    }
}

/// The rolling slip's response made to saturate: magnitude m acts as c tanh(m / c) (c the
/// scale; None: as it is).
fn shaped(effect: Option<EffectSetting>, curve: Option<f64>) -> Option<EffectSetting> {
    match (effect, curve) {
        (Some(e), Some(c)) if e.name == EffectName::RollingSlip => Some(EffectSetting {
            magnitude: c * (e.magnitude / c).tanh(),
            ..e
        }),
        _ => effect,
    }
}

/// A run's factor for `chaos` (see [`AnalyticBin::chaos`]): fresh per seed, condition,
/// observable, effect and magnitude (1 for the base run).
fn chaos_factor(r: &RunRequest, obs: usize, sd: f64) -> f64 {
    match r.effect {
        Some(e) if sd > 0.0 => {
            let h = e.magnitude.to_bits().wrapping_mul(0x9e37_79b9_7f4a_7c15)
                ^ (e.name as u64 + 1).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
                ^ 0xc4a05;
            seed_factor_sd(r.seed ^ h, &r.condition, obs, sd)
        }
        _ => 1.0,
    }
}

impl Simulator for AnalyticBin {
    fn simulate(&mut self, runs: &[RunRequest]) -> Vec<Result<Observed, String>> {
        self.batches += 1;
        runs.iter()
            .map(|r| {
                if let (Some(e), Some((name, above))) = (r.effect, self.fails_above)
                    && e.name == name
                {
                    self.seen.push(e.magnitude);
                    if e.magnitude > above {
                        self.failed.push(e.magnitude);
                        if !self.fail_as_incomparable {
                            return Err(format!(
                                "unstable: kinetic energy ran away at {}",
                                e.magnitude
                            ));
                        }
                    }
                }
                if let Some((d, v)) = self.fails_at
                    && r.condition.depth.representative_m() == d
                    && r.condition.speed_m_s == Some(v)
                {
                    return Err(format!(
                        "unstable: a ball reached 2000 m/s at {d} m, {v} m/s"
                    ));
                }
                let (dr, vt) = response(&r.condition, shaped(r.effect, self.curve));
                let k = match (r.numerics, self.knob_bias) {
                    (Some(n), Some((knob, bias))) if n.knob == knob => 1.0 + bias * n.factor.log2(),
                    _ => 1.0,
                };
                let mut o = Observed::default();
                let sd = self
                    .seed_sd
                    .unwrap_or_else(|| run_sd(r.effect, self.bursty));
                let k = k * bed_factor(r.seed, self.bed_scatter);
                for obs in &r.observables {
                    let v = match obs {
                        Observable::Draft => {
                            dr * seed_factor_sd(r.seed, &r.condition, 0, sd)
                                * chaos_factor(r, 0, self.chaos)
                        }
                        Observable::Vertical => {
                            vt * seed_factor_sd(r.seed, &r.condition, 1, sd)
                                * chaos_factor(r, 1, self.chaos)
                        }
                        _ => return Err(format!("{} not simulated", obs.column())),
                    };
                    o = o.with(*obs, v * k);
                }
                Ok(o)
            })
            .collect()
    }

    fn numerical_knobs(&self) -> Vec<NumericalKnob> {
        vec![NumericalKnob::ParticleSize, NumericalKnob::PassLength]
    }

    fn not_comparable(&self, run: &RunRequest) -> Option<String> {
        if let (Some(e), Some((name, above)), true) =
            (run.effect, self.fails_above, self.fail_as_incomparable)
            && e.name == name
            && e.magnitude > above
        {
            return Some("averaged over another window".to_string());
        }
        let n = run.numerics?;
        (Some(n.knob) == self.incomparable).then(|| "averaged over another window".to_string())
    }
}

/// A synthetic data set and the noise-free truth behind each of its values (row order, then
/// draft before vertical).
struct Synthetic {
    data: MeasuredData,
    truth: Vec<f64>,
    /// The CSV text `data` was parsed from.
    csv: String,
}

const SIDECAR_SYNTHETIC: &str = r#"{
  "tool": "analytic rolling tine (test)",
  "soil": "analytic soil bin (test)",
  "units": {UNITS},
  "source": "tests/loop_core.rs: the analytic bin on packing seeds 7000+, plus 3% noise",
  "sd": {SD}
}"#;

fn sidecar_for(observables: &[Observable]) -> String {
    let mut units = vec![
        "\"depth_m\": \"m\"".to_string(),
        "\"speed_m_s\": \"m/s\"".to_string(),
    ];
    let mut sd = Vec::new();
    for o in observables {
        units.push(format!("\"{}\": \"N\"", o.column()));
        units.push(format!("\"{}\": \"N\"", o.sd_column()));
        sd.push(format!(
            "\"{}\": {{\"method\": \"synthetic\", \"text\": \"3% of the noise-free value: the generator's own noise sd\"}}",
            o.sd_column()
        ));
    }
    SIDECAR_SYNTHETIC
        .replace("{UNITS}", &format!("{{{}}}", units.join(", ")))
        .replace("{SD}", &format!("{{{}}}", sd.join(", ")))
}

/// Measured data: the truth (an optional effect, optionally the worn tine) on unseen packing
/// seeds, times (1 + 3% noise) from `noise_seed`.
fn synthetic(
    effect: Option<EffectSetting>,
    worn: bool,
    observables: &[Observable],
    depths: &[f64],
    noise_seed: u64,
) -> Synthetic {
    synthetic_sd(
        effect,
        worn,
        observables,
        depths,
        noise_seed,
        SEED_SCATTER,
        1.0,
    )
}

/// [`synthetic`] on packings whose one-run relative sd is `seed_sd` [-], every value times
/// `bed` (1: none; else all rows measured on one bed with that common factor).
fn synthetic_sd(
    effect: Option<EffectSetting>,
    worn: bool,
    observables: &[Observable],
    depths: &[f64],
    noise_seed: u64,
    seed_sd: f64,
    bed: f64,
) -> Synthetic {
    let mut rng = Rng::new(noise_seed);
    let mut header = vec!["depth_m".to_string(), "speed_m_s".to_string()];
    for o in observables {
        header.push(o.column().into());
        header.push(o.sd_column().into());
    }
    let mut csv = header.join(",") + "\n";
    let mut truth = Vec::new();
    let mut row = 0u64;
    for &d in depths {
        for &v in &SPEEDS {
            let c = Condition {
                depth: measured::Depth::At { depth_m: d },
                speed_m_s: Some(v),
                offset_deg: None,
            };
            let mut t = response(&c, effect);
            if worn {
                t = worn_tine(&c, t);
            }
            let mut cells = vec![format!("{d}"), format!("{v}")];
            for o in observables {
                let (k, clean) = match o {
                    Observable::Draft => (0, t.0),
                    _ => (1, t.1),
                };
                let value = clean
                    * bed
                    * seed_factor_sd(UNSEEN_SEED_BASE + row, &c, k, seed_sd)
                    * (1.0 + NOISE * gaussian(&mut rng));
                cells.push(format!("{value}"));
                cells.push(format!("{}", NOISE * clean));
                truth.push(clean);
            }
            csv += &(cells.join(",") + "\n");
            row += 1;
        }
    }
    let data = measured::parse(
        "synthetic.csv",
        &csv,
        "synthetic.json",
        &sidecar_for(observables),
    )
    .unwrap_or_else(|e| panic!("synthetic data invalid: {e}"));
    Synthetic { data, truth, csv }
}

const BOTH: [Observable; 2] = [Observable::Draft, Observable::Vertical];

/// Draft and vertical force at every depth with tool adhesion `pa` [Pa] in the truth, noise
/// from `noise_seed`.
fn adhesion_data(pa: f64, noise_seed: u64) -> Synthetic {
    synthetic(
        Some(EffectSetting {
            name: EffectName::ToolAdhesion,
            magnitude: pa,
        }),
        false,
        &BOTH,
        &DEPTHS,
        noise_seed,
    )
}

fn run(data: &MeasuredData) -> LoopOutcome {
    let mut sim = AnalyticBin::new();
    run_loop(&mut sim, data, &LoopOptions::default()).unwrap_or_else(|e| panic!("loop failed: {e}"))
}

/// RMS over the held-out points of (simulated after - measured) and of (measured - truth).
fn held_out_rms(o: &LoopOutcome, truth: &[f64]) -> (f64, f64) {
    let (mut a, mut n, mut k) = (0.0, 0.0, 0usize);
    for (p, t) in o.points.iter().zip(truth) {
        if p.held_out {
            let after = p.simulated_after.unwrap_or(p.simulated_before);
            a += (p.measured - after).powi(2);
            n += (p.measured - t).powi(2);
            k += 1;
        }
    }
    ((a / k as f64).sqrt(), (n / k as f64).sqrt())
}

/// (1) Undeclared effects with distinct signatures: named, magnitude within 2 stated sigmas,
/// sigma <= 30% of the magnitude, held-out RMSE after within 1.3x the noise RMS.
#[test]
fn undeclared_effects_are_named_and_fitted() {
    // Magnitudes drawn at test time from stated ranges, by a seeded test RNG.
    let mut rng = Rng::new(20_240_601);
    let cases = [
        (EffectName::DepthGradient, 3.0, 8.0),
        (EffectName::ToolAdhesion, 2000.0, 6000.0),
        (EffectName::ContactDamping, 0.3, 0.8),
        (EffectName::RollingSlip, 0.1, 0.3),
    ];
    for (k, (name, lo, hi)) in cases.into_iter().enumerate() {
        let truth = rng.range(lo, hi);
        let s = synthetic(
            Some(EffectSetting {
                name,
                magnitude: truth,
            }),
            false,
            &BOTH,
            &DEPTHS,
            100 + k as u64,
        );
        let o = run(&s.data);
        let (rmse_after, noise_rms) = held_out_rms(&o, &s.truth);
        println!(
            "{name}: truth {truth:.4}, verdict {}, effect {:?}, runs {}, held-out RMSE after {rmse_after:.3} N vs noise RMS {noise_rms:.3} N (ratio {:.3}); reason: {}",
            o.verdict.as_str(),
            o.effect,
            o.runs,
            rmse_after / noise_rms,
            o.reason
        );
        assert_eq!(o.verdict, Verdict::Effect, "{name}: {}", o.reason);
        let e = o.effect.as_ref().expect("an effect");
        assert_eq!(e.name, name);
        assert!(
            (e.magnitude - truth).abs() <= 2.0 * e.std,
            "{name}: fitted {} +- {} vs truth {truth}",
            e.magnitude,
            e.std
        );
        assert!(
            e.std <= 0.3 * truth,
            "{name}: std {} > 30% of {truth}",
            e.std
        );
        assert!(
            rmse_after <= 1.3 * noise_rms,
            "{name}: held-out RMSE after {rmse_after} > 1.3 x noise RMS {noise_rms}"
        );
        assert!(o.confounded_with.is_empty());
        let before = o.error_before.held_out.rmse.unwrap();
        assert!(rmse_after < before, "the fit must reduce the held-out RMSE");
    }
}

/// (2) Null data (noise only): nothing_to_explain on 5 of 5 noise draws.
#[test]
fn null_data_have_nothing_to_explain() {
    for noise_seed in 1..=5 {
        let s = synthetic(None, false, &BOTH, &DEPTHS, noise_seed);
        let o = run(&s.data);
        println!(
            "null draw {noise_seed}: {} (chi2 {:.2} / q95 {:.2}; top {:?} score {:.2} vs null bar {:.2})",
            o.verdict.as_str(),
            o.chi2_before.value,
            o.chi2_before.quantile,
            o.ranking.first().map(|r| r.name),
            o.ranking.first().map(|r| r.score).unwrap_or(0.0),
            o.null.as_ref().map(|n| n.threshold).unwrap_or(0.0)
        );
        assert_eq!(
            o.verdict,
            Verdict::NothingToExplain,
            "draw {noise_seed}: {}",
            o.reason
        );
        assert!(o.effect.is_none() && o.fit.is_none());
    }
}

/// The held-out error floor in `report.json` is what a model with nothing missing scores: on
/// null data from a soil whose packings scatter by 6% a run, twice the noise (each measured
/// row one more packing plus 3% noise; the loop's two seeds scatter alike), the mean square
/// of the base model's held-out residuals over 80 noise draws, against the mean square of
/// the floor's `rmse_expected`, must lie within 0.8-1.2 (pooled over 640 points; the points'
/// sizes differ, so about 0.08 is the ratio's sd). Per point the floor is
/// 0.03^2 + 0.06^2 (1 + 1/2) = 0.0063 of the value squared: one without the seeds' mean
/// (0.0045) would put the ratio near 1.4, one of the sds alone (0.0009) near 7; the test
/// computes the first and asserts that it misses the bar.
#[test]
fn the_error_floor_is_what_a_model_with_nothing_missing_scores() {
    const SCATTER: f64 = 0.06;
    let (mut scored, mut expected, mut without_mean) = (0.0, 0.0, 0.0);
    for noise_seed in 1000..1080u64 {
        let s = synthetic_sd(None, false, &BOTH, &DEPTHS, noise_seed, SCATTER, 1.0);
        let mut sim = AnalyticBin::new();
        sim.seed_sd = Some(SCATTER);
        let opts = LoopOptions {
            seeds: (0..2).map(|k| 5000 + 2 * noise_seed + k).collect(),
            ..LoopOptions::default()
        };
        let o = run_loop(&mut sim, &s.data, &opts).unwrap();
        let held: Vec<_> = o.points.iter().filter(|p| p.held_out).collect();
        let floor = report::error_floor(&held, false);
        let n = held.len() as f64;
        scored += n * o.error_before.held_out.rmse.unwrap().powi(2);
        expected += n * floor.rmse_expected.unwrap().powi(2);
        without_mean += held
            .iter()
            .map(|p| p.sd_measured.unwrap().powi(2) + p.sd_model_before.powi(2))
            .sum::<f64>();
        assert!(floor.rmse_expected.unwrap() > floor.rmse_measurement.unwrap());
    }
    let (ratio, wrong) = (scored / expected, scored / without_mean);
    println!(
        "held-out mean square before / the floor's: {ratio:.3} (over a floor without the seeds' mean: {wrong:.3})"
    );
    assert!((0.8..=1.2).contains(&ratio), "ratio {ratio}");
    assert!(wrong > 1.2, "the test tells the seeds' mean apart: {wrong}");
}

/// (3) A change outside the catalogue (a worn, blunter tine): unexplained, or confidence
/// below 0.5.
#[test]
fn a_change_outside_the_catalogue_is_not_forced_onto_an_effect() {
    let s = synthetic(None, true, &BOTH, &DEPTHS, 42);
    let o = run(&s.data);
    println!(
        "worn tine: {} ({}), effect {:?}, ranking top {:?}",
        o.verdict.as_str(),
        o.reason,
        o.effect,
        o.ranking.first().map(|r| (r.name, r.score))
    );
    let ok =
        o.verdict == Verdict::Unexplained || o.effect.as_ref().is_some_and(|e| e.confidence < 0.5);
    assert!(
        ok,
        "worn tine came out {}: {}",
        o.verdict.as_str(),
        o.reason
    );

    // With one candidate there is no tie to hide behind: rolling resistance is fitted, and the
    // acceptance tests (held-out and fitted chi^2 after the fit) must turn it down.
    let opts = LoopOptions {
        effects: Some(vec![EffectName::RollingResistance]),
        ..LoopOptions::default()
    };
    let o = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap();
    println!(
        "worn tine, rolling_resistance only: {} ({})",
        o.verdict.as_str(),
        o.reason
    );
    assert!(
        o.fit.is_some(),
        "rolling_resistance should have been fitted: {}",
        o.reason
    );
    assert_eq!(o.verdict, Verdict::Unexplained, "{}", o.reason);
    assert!(o.effect.is_none() && o.candidate_error.is_some());
    let after = o.chi2_after_fitted.unwrap();
    let held = o.chi2_held_out_after.unwrap();
    assert!(!after.passes || !held.passes);
    // The base model's errors stand: error_after is error_before.
    assert_eq!(o.error_after.held_out.rmse, o.error_before.held_out.rmse);
}

/// (4) Fewer points than parameters + 2: insufficient_data, and no effect is traced.
#[test]
fn too_few_points_are_insufficient_data() {
    let s = synthetic(
        Some(EffectSetting {
            name: EffectName::ToolAdhesion,
            magnitude: 4000.0,
        }),
        false,
        &[Observable::Draft],
        &[0.1],
        7,
    );
    // 2 rows, one held out: 1 fitted point for 1 parameter.
    let o = run(&s.data);
    assert_eq!(o.verdict, Verdict::InsufficientData, "{}", o.reason);
    assert!(o.ranking.is_empty() && o.effect.is_none());
    assert!(
        !o.runs_by_stage
            .contains_key(&soilbin::study::residual_loop::LoopStage::Signatures)
    );
    // The same data with nothing held out: 2 points, still fewer than 1 + 2.
    let mut sim = AnalyticBin::new();
    let opts = LoopOptions {
        split: soilbin::study::split::SplitRule::None,
        ..LoopOptions::default()
    };
    let o = run_loop(&mut sim, &s.data, &opts).unwrap();
    assert_eq!(o.verdict, Verdict::InsufficientData);
    // Calibrated parameters count: 6 fitted rows x 1 observable with 5 calibrated: 6 < 8.
    let s = synthetic(None, false, &[Observable::Draft], &DEPTHS[..3], 8);
    let opts = LoopOptions {
        split: soilbin::study::split::SplitRule::None,
        calibrated_parameters: 5,
        ..LoopOptions::default()
    };
    let o = run_loop(&mut sim, &s.data, &opts).unwrap();
    assert_eq!(o.verdict, Verdict::InsufficientData, "{}", o.reason);
}

/// (5) Two effects with near-identical signatures on draft alone are reported as confounded;
/// a second observable (vertical force) breaks the tie.
#[test]
fn confounded_effects_are_reported_and_a_second_observable_breaks_the_tie() {
    let adhesion = Some(EffectSetting {
        name: EffectName::ToolAdhesion,
        magnitude: 4000.0,
    });
    let s = synthetic(adhesion, false, &[Observable::Draft], &DEPTHS, 11);
    let o = run(&s.data);
    let cos = o
        .ranking
        .iter()
        .find(|r| r.name == EffectName::Cohesion)
        .map(|r| r.cos_with_top);
    println!(
        "draft only: {} ({}), confounded {:?}, cos(cohesion, top) {:?}",
        o.verdict.as_str(),
        o.reason,
        o.confounded_with,
        cos
    );
    assert_ne!(o.verdict, Verdict::Effect);
    assert!(o.confounded_with.contains(&EffectName::ToolAdhesion));
    assert!(o.confounded_with.contains(&EffectName::Cohesion));
    assert!(cos.is_some_and(|c| c > 0.95));

    let s = synthetic(adhesion, false, &BOTH, &DEPTHS, 11);
    let o = run(&s.data);
    println!("draft and vertical: {} ({})", o.verdict.as_str(), o.reason);
    assert_eq!(o.verdict, Verdict::Effect, "{}", o.reason);
    assert_eq!(
        o.effect.as_ref().map(|e| e.name),
        Some(EffectName::ToolAdhesion)
    );
    assert!(o.confounded_with.is_empty());
}

/// (5b) A rival with the winner's shape that the data still tell apart by size is named in
/// the notes, not hidden. Draft alone, tool adhesion at 6,000 Pa in the data, and every
/// cohesion run above 3,600 Pa failing (as unstable runs would): cohesion's signature is
/// adhesion's (|cos| > 0.95 on draft), but its range ends at the retried 3,500 Pa, below the
/// 6,000 Pa it would need, so it scores lower by more than the margin; adhesion is accepted
/// and a note names the near-identical rival. (At 4,000 Pa in the data the two are within
/// the margin and the verdict is, rightly, confounded.)
#[test]
fn a_beaten_rival_with_the_winners_shape_is_named_in_the_notes() {
    let adhesion = Some(EffectSetting {
        name: EffectName::ToolAdhesion,
        magnitude: 6000.0,
    });
    let s = synthetic(adhesion, false, &[Observable::Draft], &DEPTHS, 11);
    let mut sim = AnalyticBin::new();
    sim.fails_above = Some((EffectName::Cohesion, 3600.0));
    let opts = LoopOptions {
        effects: Some(vec![EffectName::ToolAdhesion, EffectName::Cohesion]),
        ..LoopOptions::default()
    };
    let o = run_loop(&mut sim, &s.data, &opts).unwrap();
    let rival = o.ranking.iter().find(|r| r.name == EffectName::Cohesion);
    println!(
        "{} ({}); cohesion {:?}; notes {:?}; skipped {:?}",
        o.verdict.as_str(),
        o.reason,
        rival.map(|r| (r.cos_with_top, r.score, r.amplitude)),
        o.notes,
        o.skipped
    );
    assert_eq!(o.verdict, Verdict::Effect, "{}", o.reason);
    assert_eq!(
        o.effect.as_ref().map(|e| e.name),
        Some(EffectName::ToolAdhesion)
    );
    assert!(rival.is_some_and(|r| r.cos_with_top.abs() > 0.95));
    assert!(
        o.notes
            .iter()
            .any(|n| n.starts_with("cohesion's signature is nearly tool_adhesion's")),
        "{:?}",
        o.notes
    );
}

/// (6) chi^2 quantiles and CDF against tables.
#[test]
fn chi2_quantiles_match_tables() {
    for (p, k, q) in [
        (0.95, 10.0, 18.307),
        (0.99, 10.0, 23.209),
        (0.95, 1.0, 3.841),
        (0.99, 4.0, 13.277),
        (0.95, 16.0, 26.296),
        (0.99, 24.0, 42.980),
        (0.05, 10.0, 3.940),
    ] {
        let got = chi2_quantile(p, k);
        assert!((got - q).abs() < 1e-3, "chi2_{p}({k}) = {got}, table {q}");
    }
    assert!((chi2_cdf(18.307, 10.0) - 0.95).abs() < 1e-4);
    assert!((chi2_cdf(2.0, 2.0) - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
}

const GOOD_SIDECAR: &str = r#"{
  "tool": "tine", "soil": "clay", "source": "test",
  "units": {"depth_m": "m", "draft_n": "N", "draft_n_sd": "N"},
  "sd": {"draft_n_sd": {"method": "repeat_readings", "text": "sd of 3 passes"}}
}"#;

fn parse_err(csv: &str, sidecar: &str) -> measured::MeasuredError {
    match measured::parse("d.csv", csv, "d.json", sidecar) {
        Ok(_) => panic!("accepted invalid data:\n{csv}\n{sidecar}"),
        Err(e) => {
            println!("{e}");
            e
        }
    }
}

/// (7) Validation errors name the file, line and field; the repository's field cone-index
/// summary loads.
#[test]
fn measured_data_are_validated_and_the_field_summary_loads() {
    let ok = "depth_m,draft_n,draft_n_sd\n0.1,200,5\n";
    assert!(measured::parse("d.csv", ok, "d.json", GOOD_SIDECAR).is_ok());

    let e = parse_err("depth_m,draft_newtons\n0.1,200\n", GOOD_SIDECAR);
    assert_eq!(
        (e.line, e.field.as_deref()),
        (Some(1), Some("draft_newtons"))
    );
    assert!(e.message.contains("draft_n") && e.message.contains("cone_index_kpa"));

    let no_sd = GOOD_SIDECAR.replace(
        r#""sd": {"draft_n_sd": {"method": "repeat_readings", "text": "sd of 3 passes"}}"#,
        r#""sd": {}"#,
    );
    let e = parse_err(ok, &no_sd);
    assert_eq!(e.field.as_deref(), Some("sd.draft_n_sd"));
    assert_eq!(e.file, "d.json");

    let range = GOOD_SIDECAR.replace("repeat_readings", "range");
    let e = parse_err(ok, &range);
    assert_eq!(e.field.as_deref(), Some("sd.draft_n_sd.method"));
    assert!(e.message.contains("not an sd"));

    let e = parse_err(
        "depth_m,draft_n,draft_n_sd\n0.1,200,5\n-0.05,180,5\n",
        GOOD_SIDECAR,
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(3), Some("depth_m")));

    let e = parse_err(
        "depth_m,draft_n,draft_n_sd\n0.1,about 200,5\n",
        GOOD_SIDECAR,
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(2), Some("draft_n")));
    assert!(e.message.contains("about 200"));

    let e = parse_err(
        ok,
        &GOOD_SIDECAR.replace(r#""draft_n": "N""#, r#""draft_n": "kN""#),
    );
    assert_eq!(e.field.as_deref(), Some("units.draft_n"));

    let e = parse_err(ok, &GOOD_SIDECAR.replace(r#""tool": "tine", "#, ""));
    assert!(e.message.contains("tool"), "{e}");

    let e = parse_err("depth_from_m,draft_n\n0.1,200\n", GOOD_SIDECAR);
    assert_eq!(e.field.as_deref(), Some("depth_to_m"));

    // Bug: a depth or speed past any tool's range was accepted here and refused only by the
    // scenario, naming the preset's field instead of the data's line.
    let e = parse_err(
        "depth_m,draft_n,draft_n_sd\n0.1,200,5\n12,180,5\n",
        GOOD_SIDECAR,
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(3), Some("depth_m")));
    assert!(e.message.contains("[0, 10] m"), "{e}");
    let e = parse_err(
        "depth_m,speed_m_s,draft_n,draft_n_sd\n0.1,80,200,5\n",
        &GOOD_SIDECAR.replace(
            r#""depth_m": "m","#,
            r#""depth_m": "m", "speed_m_s": "m/s","#,
        ),
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(2), Some("speed_m_s")));

    // A quoted note with commas and quotes.
    let with_note = "depth_m,draft_n,draft_n_sd,note\n0.1,200,5,\"wet, \"\"sticky\"\" clay\"\n";
    let d = measured::parse("d.csv", with_note, "d.json", GOOD_SIDECAR).unwrap();
    assert_eq!(d.rows[0].note.as_deref(), Some("wet, \"sticky\" clay"));

    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data");
    let field = measured::load(&dir.join("field-cone-index-summary.csv"), None)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(field.rows.len(), 1);
    let r = &field.rows[0];
    assert_eq!(
        r.condition.depth,
        measured::Depth::Band {
            from_m: 0.0,
            to_m: 0.15
        }
    );
    assert_eq!(r.values.len(), 1);
    assert_eq!(r.values[0].observable, Observable::ConeIndex);
    assert_eq!(r.values[0].value, 490.0);
    assert_eq!(r.values[0].sd, None, "a range is not an sd");
    let range = &field.sidecar.ranges[0];
    assert_eq!((range.min, range.max), (450.0, 600.0));
    assert_eq!(field.sidecar.sd["cone_index_kpa_sd"].method, "none");
}

/// A cone "simulator": 490 kPa times the seed scatter, for the calibrated field summary.
struct AnalyticCone;

impl Simulator for AnalyticCone {
    fn simulate(&mut self, runs: &[RunRequest]) -> Vec<Result<Observed, String>> {
        runs.iter()
            .map(|r| {
                Ok(Observed::default().with(
                    Observable::ConeIndex,
                    490.0 * seed_factor(r.seed, &r.condition, 3),
                ))
            })
            .collect()
    }
}

/// Calibrated on the field summary (2 parameters), the loop on the same data honestly says
/// insufficient_data, and still reports the error before.
#[test]
fn the_field_summary_after_calibration_is_insufficient_data() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data");
    let field = measured::load(&dir.join("field-cone-index-summary.csv"), None).unwrap();
    let opts = LoopOptions {
        calibrated_parameters: 2,
        ..LoopOptions::default()
    };
    let o = run_loop(&mut AnalyticCone, &field, &opts).unwrap();
    assert_eq!(o.verdict, Verdict::InsufficientData, "{}", o.reason);
    assert!(o.error_before.fitted.mape_pct.is_some_and(|m| m < 5.0));
    let skipped_or_ranked = o.ranking.len() + o.skipped.len();
    assert_eq!(
        skipped_or_ranked, 0,
        "nothing is traced on insufficient data"
    );
}

/// Data with an undeclared depth gradient (5 /m) on both observables, for the adequacy cases.
fn depth_gradient_data() -> Synthetic {
    synthetic(
        Some(EffectSetting {
            name: EffectName::DepthGradient,
            magnitude: 5.0,
        }),
        false,
        &BOTH,
        &DEPTHS,
        5,
    )
}

/// A numerical knob that moves the result more than the noise is reported first, and no
/// effect is fitted as physics.
#[test]
fn a_numerical_problem_comes_before_physics() {
    let s = depth_gradient_data();
    let mut sim = AnalyticBin::new();
    sim.knob_bias = Some((NumericalKnob::ParticleSize, 0.1));
    let o = run_loop(&mut sim, &s.data, &LoopOptions::default()).unwrap();
    println!("knob bias: {} ({})", o.verdict.as_str(), o.reason);
    assert!(o.adequacy.checked && o.adequacy.problem);
    assert!(
        o.adequacy
            .checks
            .iter()
            .any(|c| c.knob == NumericalKnob::ParticleSize && c.moved)
    );
    assert!(
        o.adequacy
            .checks
            .iter()
            .all(|c| c.knob != NumericalKnob::PassLength || !c.moved)
    );
    assert_eq!(o.verdict, Verdict::Unexplained);
    assert!(o.fit.is_none() && o.reason.contains("numerical"));
}

/// A knob run the simulator declares not comparable with the base's (a halved one-pass
/// travel averages part of a pass) is listed with the reason and not counted as moved, however
/// far it moved; the same runs counted otherwise make it a numerical problem.
#[test]
fn a_knob_run_that_is_not_comparable_is_not_counted_as_moved() {
    let s = depth_gradient_data();
    let mut sim = AnalyticBin::new();
    sim.knob_bias = Some((NumericalKnob::PassLength, 0.3));
    let counted = run_loop(&mut sim, &s.data, &LoopOptions::default()).unwrap();
    assert!(counted.adequacy.problem, "{:?}", counted.adequacy.checks);
    sim.incomparable = Some(NumericalKnob::PassLength);
    let o = run_loop(&mut sim, &s.data, &LoopOptions::default()).unwrap();
    assert!(!o.adequacy.problem, "{:?}", o.adequacy.checks);
    let pass: Vec<_> = o
        .adequacy
        .checks
        .iter()
        .filter(|c| c.knob == NumericalKnob::PassLength)
        .collect();
    assert!(!pass.is_empty());
    assert!(pass.iter().all(|c| !c.moved
        && c.z.is_some_and(|z| z > 3.0)
        && c.not_comparable.as_deref() == Some("averaged over another window")));
    let md = report::report_markdown(&o, &s.data, &[]);
    assert!(md.contains("Not comparable, so not counted: averaged over another window."));
    assert_eq!(o.verdict, Verdict::Effect, "{}", o.reason);
}

/// report.json carries the contract's keys with the contract's names, and its schema lists
/// them; the Markdown report and the SVG plots are written.
#[test]
fn the_report_follows_the_contract() {
    let s = synthetic(
        Some(EffectSetting {
            name: EffectName::ContactDamping,
            magnitude: 0.5,
        }),
        false,
        &BOTH,
        &DEPTHS,
        9,
    );
    let o = run(&s.data);
    let dir = std::env::temp_dir().join(format!("soilbin-loop-report-{}", std::process::id()));
    let doc = report::write_report(&dir, &o, &s.data).unwrap();
    let text = std::fs::read_to_string(dir.join("report.json")).unwrap();
    let back: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(back["verdict"], doc["verdict"]);
    assert_eq!(
        back["ranking"].as_array().map(Vec::len),
        doc["ranking"].as_array().map(Vec::len)
    );
    for key in [
        "schema_version",
        "verdict",
        "effect",
        "ranking",
        "confounded_with",
        "split",
        "error_before",
        "error_after",
        "runs",
        "wall_time_s",
    ] {
        assert!(doc.get(key).is_some(), "report.json lacks `{key}`");
    }
    assert_eq!(doc["verdict"], "effect", "{}", doc["reason"]);
    for key in ["name", "magnitude", "unit", "std", "confidence"] {
        assert!(doc["effect"].get(key).is_some(), "effect lacks `{key}`");
    }
    assert_eq!(doc["effect"]["name"], "contact_damping");
    for r in doc["ranking"].as_array().unwrap() {
        for key in ["name", "score", "amplitude", "p_null"] {
            assert!(r.get(key).is_some(), "ranking entry lacks `{key}`");
        }
        assert!(EffectName::parse(r["name"].as_str().unwrap()).is_some());
    }
    for side in ["error_before", "error_after"] {
        for set in ["fitted", "held_out"] {
            for key in ["mape_pct", "rmse"] {
                assert!(doc[side][set][key].is_number(), "{side}.{set}.{key}");
            }
        }
    }
    assert!(
        doc["split"]["held_out"]
            .as_array()
            .is_some_and(|h| !h.is_empty())
    );
    // The error floor: the RMS of the held-out points' sigmas (after: with the accepted
    // effect) and of their stated sds, recomputed here from the points.
    let held: Vec<_> = o.points.iter().filter(|p| p.held_out).collect();
    let rms = |f: &dyn Fn(&soilbin::study::residual_loop::PointResult) -> f64| {
        (held.iter().map(|p| f(p).powi(2)).sum::<f64>() / held.len() as f64).sqrt()
    };
    let floor = &doc["error_floor"]["after"]["held_out"];
    let expected = rms(&|p| p.sigma_after.unwrap());
    let measurement = rms(&|p| p.sd_measured.unwrap());
    assert!((floor["rmse_expected"].as_f64().unwrap() - expected).abs() <= 1e-12 * expected);
    assert!(
        (floor["rmse_measurement"].as_f64().unwrap() - measurement).abs() <= 1e-12 * measurement
    );
    assert!(
        expected > measurement,
        "the model's scatter adds to the sds"
    );
    assert_eq!(floor["n"].as_u64(), Some(held.len() as u64));
    assert_eq!(floor["unit"], "N");
    assert!(doc["split"]["rule"]["kind"].is_string());
    assert_eq!(doc["runs"].as_u64(), Some(o.runs as u64));
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("contact_damping") && md.contains("plots/residual_vs_depth_m.svg"));
    assert!(md.contains("A model with nothing missing would score a held-out RMSE"));
    for f in [
        "measured_vs_simulated_draft_n.svg",
        "measured_vs_simulated_vertical_n.svg",
        "residual_vs_depth_m.svg",
        "residual_vs_speed_m_s.svg",
        "fit_chi2.svg",
    ] {
        let svg = std::fs::read_to_string(dir.join("plots").join(f)).unwrap();
        let marks = if f == "fit_chi2.svg" {
            "<polyline"
        } else {
            "<circle"
        };
        assert!(svg.starts_with("<svg") && svg.contains(marks), "{f}");
    }
    // KEEPTMP

    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("api/report.schema.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let required: Vec<&str> = schema["required"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    for key in required {
        assert!(
            doc.get(key).is_some(),
            "schema requires `{key}`, report lacks it"
        );
    }
    let names: Vec<&str> = schema["$defs"]["effect_name"]["enum"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    let ours: Vec<&str> = EffectName::ALL.iter().map(|e| e.as_str()).collect();
    assert_eq!(names, ours);
}

/// Signatures and the fit on one of the three seeds (common random numbers: differences from
/// the baseline on that same seed): about a third of the runs, the same answer.
#[test]
fn signatures_on_one_seed_find_the_same_effect() {
    let truth = 3000.0;
    let s = adhesion_data(truth, 77);
    let full = run(&s.data);
    let opts = LoopOptions {
        trace_seeds: Some(1),
        ..LoopOptions::default()
    };
    let o = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap();
    println!(
        "all seeds: {:?} in {} runs; one trace seed: {:?} in {} runs {:?}",
        full.effect, full.runs, o.effect, o.runs, o.runs_by_stage
    );
    assert_eq!(o.verdict, Verdict::Effect, "{}", o.reason);
    let e = o.effect.as_ref().unwrap();
    assert_eq!(e.name, EffectName::ToolAdhesion);
    assert!((e.magnitude - truth).abs() <= 2.0 * e.std);
    assert!(2 * o.runs < full.runs);
    let opts = LoopOptions {
        trace_seeds: Some(4),
        ..LoopOptions::default()
    };
    let err = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap_err();
    assert!(err.to_string().contains("trace_seeds"));
}

/// The adequacy check's halved and doubled knobs on one of the three seeds: a third of its
/// runs, every comparison still made, and a count outside 1..=seeds refused by name.
#[test]
fn adequacy_on_one_seed_runs_a_third_of_the_knob_runs() {
    use soilbin::study::residual_loop::LoopStage;
    let s = synthetic(None, false, &BOTH, &DEPTHS, 5);
    let full = run(&s.data);
    let opts = LoopOptions {
        adequacy_seeds: Some(1),
        ..LoopOptions::default()
    };
    let o = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap();
    let knob_runs = |o: &soilbin::study::residual_loop::LoopOutcome| {
        *o.runs_by_stage.get(&LoopStage::Adequacy).unwrap_or(&0)
    };
    // 2 knobs x 2 factors x 2 rows x seeds.
    assert_eq!(knob_runs(&full), 2 * 2 * 2 * 3);
    assert_eq!(knob_runs(&o), 2 * 2 * 2);
    assert!(o.adequacy.checked);
    assert_eq!(o.adequacy.checks.len(), full.adequacy.checks.len());
    assert!(!o.adequacy.problem, "{:?}", o.adequacy.checks);
    assert_eq!(o.verdict, full.verdict);
    for k in [0, 4] {
        let opts = LoopOptions {
            adequacy_seeds: Some(k),
            ..LoopOptions::default()
        };
        let err = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap_err();
        assert!(err.to_string().contains("adequacy_seeds"), "{err}");
    }
}

/// The fit's sigma takes the model's scatter at the fitted magnitude, not the baseline's:
/// on a soil whose packing scatter grows with rolling resistance (1% at mu_r 0 to 10% at
/// 0.15, see [`run_sd`]) the truth lies within 2 stated sigmas in at least 8 of 10 draws
/// (magnitudes from 0.1-0.2, each on its own unseen packings and noise), and the sigma from
/// the chi^2 curvature alone is within a factor 1.5 of the one the true scatter at the fitted
/// magnitude gives (measured: x0.75 to x0.79; with the baseline's 1% it was x0.21,
/// and only the chi^2 inflation widened the stated sigma).
#[test]
fn the_fit_sigma_uses_the_scatter_at_the_fitted_magnitude() {
    let mut rng = Rng::new(31_337);
    let mut inside = 0;
    for draw in 0..10u64 {
        let truth = rng.range(0.1, 0.2);
        let effect = EffectSetting {
            name: EffectName::RollingResistance,
            magnitude: truth,
        };
        let s = synthetic_sd(
            Some(effect),
            false,
            &BOTH,
            &DEPTHS,
            600 + draw,
            run_sd(Some(effect), true),
            1.0,
        );
        let mut sim = AnalyticBin::new();
        sim.bursty = true;
        let o = run_loop(&mut sim, &s.data, &LoopOptions::default()).unwrap();
        let f = o
            .fit
            .as_ref()
            .unwrap_or_else(|| panic!("draw {draw}: no fit ({})", o.reason));
        assert_eq!(f.effect.name, EffectName::RollingResistance, "draw {draw}");
        let z = (f.effect.magnitude - truth).abs() / f.effect.std;
        println!(
            "draw {draw}: truth {truth:.4}, fitted {:.4} +- {:.4} ({z:.2} sigmas), verdict {}",
            f.effect.magnitude,
            f.effect.std,
            o.verdict.as_str()
        );
        assert!(f.effect.std <= 0.3 * truth, "draw {draw}: sigma over 30%");
        inside += usize::from(z <= 2.0);
        // The sigma from the curvature alone (before any chi^2 inflation) against the one the
        // true scatter at the fitted magnitude gives: 1 / sqrt(sum (dmu/dm)^2 / sigma_i^2),
        // sigma_i^2 = sd_i^2 + (sd_run mu_i)^2 (1 + 1/3) over the fitted points.
        let m = f.effect.magnitude;
        let sd_run = run_sd(
            Some(EffectSetting {
                magnitude: m,
                ..effect
            }),
            true,
        );
        let info: f64 = o
            .points
            .iter()
            .filter(|p| !p.held_out)
            .map(|p| {
                let base = response(&p.condition, None);
                let (mu, slope) = match p.observable {
                    Observable::Draft => (base.0 * (1.0 + 2.0 * m), 2.0 * base.0),
                    _ => (base.1 * (1.0 - 0.5 * m), -0.5 * base.1),
                };
                let var = p.sd_measured.unwrap().powi(2) + (sd_run * mu).powi(2) * (4.0 / 3.0);
                slope * slope / var
            })
            .sum();
        let expected = 1.0 / info.sqrt();
        let curvature_sd = 1.0 / f.curvature.sqrt();
        let ratio = curvature_sd / expected;
        println!(
            "  curvature sigma {curvature_sd:.4} against {expected:.4} expected (x{ratio:.2})"
        );
        assert!(
            (0.67..=1.5).contains(&ratio),
            "draw {draw}: the curvature's sigma is {ratio:.2} times the one the scatter at the fit gives"
        );
    }
    assert!(
        inside >= 8,
        "the truth within 2 sigmas in {inside} of 10 draws"
    );
}

/// Bug: the fit's stated sigma drew every point's packing scatter on its own, so it averaged
/// away what one bed does to all points at once (a bed 1.5% stiffer than the average raises
/// every force 1.5%, and a rolling slip, nearly a scale on this bin, takes that up). Here
/// each of the loop's packings and the one bed the data were measured on carry such a common
/// factor (sd 1.5%) besides the rows' own 1% and the 3% noise. Over 20 draws (slip 0.15-0.3,
/// a fresh data bed, noise and three loop packings each) the truth lies within 2 stated
/// sigmas in at least 15, each sigma at most 30% of the truth. Measured: 18 of 20; the
/// independent draws' sigma alone covered it in 14 (with the loop's packings fixed at 1, 2,
/// 3, which happen to lie close together, a 3% bed scatter and slip 0.1-0.3: 11 against 8
/// of 20). With the
/// fit on 2 of the 3 seeds there is no packings' share, and the report's notes say so.
#[test]
fn the_fit_sigma_counts_a_bed_that_raises_every_point() {
    let mut rng = Rng::new(4_242);
    let (mut inside, mut inside_independent, mut named) = (0, 0, 0);
    for draw in 0..20u64 {
        let truth = rng.range(0.15, 0.3);
        let effect = EffectSetting {
            name: EffectName::RollingSlip,
            magnitude: truth,
        };
        let bed = bed_factor(9_000 + draw, BED_SCATTER);
        let s = synthetic_sd(
            Some(effect),
            false,
            &BOTH,
            &DEPTHS,
            800 + draw,
            SEED_SCATTER,
            bed,
        );
        let mut sim = AnalyticBin::new();
        sim.bed_scatter = BED_SCATTER;
        // The loop's own packings are drawn afresh too: three beds are a small sample of
        // their scatter, and one fixed three would make every draw share their luck.
        let opts = LoopOptions {
            seeds: (0..3).map(|k| 100 + 3 * draw + k).collect(),
            ..LoopOptions::default()
        };
        let o = run_loop(&mut sim, &s.data, &opts).unwrap();
        let Some(f) = o.fit.as_ref() else {
            println!("draw {draw}: no fit ({})", o.reason);
            continue;
        };
        if f.effect.name != EffectName::RollingSlip {
            println!("draw {draw}: fitted {}", f.effect.name);
            continue;
        }
        named += 1;
        let z = (f.effect.magnitude - truth).abs() / f.effect.std;
        let independent =
            f.inflation * (1.0 / f.curvature.sqrt()).max(f.std_bootstrap.unwrap_or(0.0));
        println!(
            "draw {draw}: bed x{bed:.4}, truth {truth:.4}, fitted {:.4} +- {:.4} ({z:.2} sigmas; \
             independent draws' sigma {independent:.4}, seed jackknife {:?}), verdict {}",
            f.effect.magnitude,
            f.effect.std,
            f.std_seed_jackknife,
            o.verdict.as_str()
        );
        assert!(
            f.std_packings.is_some(),
            "draw {draw}: no packings' std with 3 trace seeds"
        );
        assert!(f.effect.std <= 0.3 * truth, "draw {draw}: sigma over 30%");
        inside += usize::from(z <= 2.0);
        inside_independent += usize::from((f.effect.magnitude - truth).abs() <= 2.0 * independent);
    }
    println!(
        "slip named in {named} of 20; truth within 2 sigmas in {inside} (independent draws' \
         sigma: {inside_independent})"
    );
    assert!(named >= 18, "slip named in {named} of 20 draws");
    assert!(
        inside >= 15,
        "the truth within 2 sigmas in {inside} of 20 draws"
    );
    assert!(
        inside > inside_independent,
        "the packings' std added no coverage ({inside} against {inside_independent})"
    );
    // With the fit on fewer seeds than the baseline the jackknife's factor would not hold:
    // no packings' share, and a note that says so.
    let s = synthetic_sd(
        Some(EffectSetting {
            name: EffectName::RollingSlip,
            magnitude: 0.2,
        }),
        false,
        &BOTH,
        &DEPTHS,
        899,
        SEED_SCATTER,
        1.0,
    );
    let mut sim = AnalyticBin::new();
    sim.bed_scatter = BED_SCATTER;
    let opts = LoopOptions {
        trace_seeds: Some(2),
        ..LoopOptions::default()
    };
    let o = run_loop(&mut sim, &s.data, &opts).unwrap();
    let f = o.fit.as_ref().expect("a fit on two trace seeds");
    assert!(f.std_seed_jackknife.is_none() && f.std_packings.is_none());
    assert!(
        o.notes
            .iter()
            .any(|n| n.contains("no packings' share") && n.contains("2 of the 3 seeds")),
        "notes {:?}",
        o.notes
    );
}

/// Bug: draft-only data with a draft deficit (made here by a negative depth gradient, an effect
/// left out of the catalogue the loop is given) ranked the offset angle first on a negative
/// linearised amplitude (a negative angle seems to lower the draft, which no angle can: the
/// draft is even in it), fitted it near 0 with a wide sd and accepted it as `effect` on some
/// noise draws (about one in ten: `offset_angle` 1.0 +- 4.4 deg, confidence up to 0.94). A
/// fitted magnitude within 2 sds of absent is now not accepted. Over 40 draws none may come
/// out as an effect whose fitted magnitude is within 2 of its sds of 0.
#[test]
fn a_draft_deficit_outside_the_catalogue_is_not_taken_for_an_offset_angle() {
    let effects = vec![
        EffectName::OffsetAngle,
        EffectName::RollingResistance,
        EffectName::ToolAdhesion,
        EffectName::Cohesion,
        EffectName::ContactDamping,
    ];
    let mut verdicts = std::collections::BTreeMap::new();
    let mut offset_fits = 0;
    for g in [-0.1, -0.2, -0.3, -0.4] {
        for draw in 1..=10u64 {
            let s = synthetic(
                Some(EffectSetting {
                    name: EffectName::DepthGradient,
                    magnitude: g,
                }),
                false,
                &[Observable::Draft],
                &DEPTHS,
                500 + draw,
            );
            let opts = LoopOptions {
                effects: Some(effects.clone()),
                ..LoopOptions::default()
            };
            let o = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap();
            // Draft alone is even in the angle: it ranks on magnitudes from 0 up only.
            if let Some(r) = o.ranking.iter().find(|r| r.name == EffectName::OffsetAngle) {
                assert!(
                    r.amplitude >= 0.0,
                    "g {g}, draw {draw}: offset ranked at {}",
                    r.amplitude
                );
            }
            if o.fit
                .as_ref()
                .is_some_and(|f| f.effect.name == EffectName::OffsetAngle)
            {
                offset_fits += 1;
            }
            *verdicts.entry(o.verdict.as_str()).or_insert(0) += 1;
            if let Some(e) = &o.effect {
                assert!(
                    e.magnitude.abs() >= 2.0 * e.std,
                    "g {g}, draw {draw}: {} accepted at {} +- {} ({})",
                    e.name.as_str(),
                    e.magnitude,
                    e.std,
                    o.reason
                );
            }
        }
    }
    eprintln!("verdicts over 40 draws: {verdicts:?}; offset angle fitted {offset_fits} times");
    assert_eq!(offset_fits, 0, "a deficit fitted as an offset angle");
}

/// Bug: the fit searched only a quarter of the simulated span beyond it each run, so a tool
/// adhesion of 19 kPa (probes 2 and 8 kPa) crept up by about 1.25 times a run and, on a
/// budget of 4 runs, was fitted at 12.2 kPa and rejected on the held-out points; a minimum
/// still on that window's edge was reported as if converged. The fit now jumps to the
/// linearised guess when the minimum lies beyond the runs, and refuses a minimum left on the
/// edge. With 4 fit runs the magnitude is found within 2 of its sds.
#[test]
fn a_magnitude_beyond_the_probes_is_reached_by_the_fit() {
    let truth = 19000.0;
    let s = adhesion_data(truth, 5);
    let opts = LoopOptions {
        max_fit_evaluations: 4,
        ..LoopOptions::default()
    };
    let o = run_loop(&mut AnalyticBin::new(), &s.data, &opts).unwrap();
    let f = o.fit.as_ref().expect("fitted");
    assert_eq!(f.effect.name, EffectName::ToolAdhesion, "{}", o.reason);
    assert!(
        (f.effect.magnitude - truth).abs() <= 2.0 * f.effect.std,
        "fitted {} +- {} for {truth} ({})",
        f.effect.magnitude,
        f.effect.std,
        o.reason
    );
    assert_eq!(o.verdict, Verdict::Effect, "{}", o.reason);
}

/// Bug: the fit's side runs went one stated sigma either side of the surrogate's minimum, so
/// on runs whose means scatter afresh at every magnitude (a DEM run's chaos) no run lay
/// beyond the 2-sigma interval it states, the quadratic took its bend from the far probes,
/// and on a response that bends the truth fell outside 2 stated sigmas too often. Here the
/// slip acts as 0.25 tanh(m / 0.25) and every magnitude's runs carry a fresh 6% factor
/// besides the seeds' 1%; over 40 draws (slip 0.08-0.2, fresh noise and loop packings each)
/// the slip is fitted in at least 38, the truth lies within 2 stated sigmas in at least 35 of
/// those, and the fits fall on both sides of it. Measured: 36 of 40 with the side runs two
/// sigmas out, 32 with one (19 and 22 fits below the truth).
#[test]
fn the_fit_follows_a_bending_response_through_chaotic_runs() {
    const CURVE: f64 = 0.25;
    let mut rng = Rng::new(5_151);
    let mut z = Vec::new();
    for draw in 0..40u64 {
        let truth = rng.range(0.08, 0.2);
        let effect = EffectSetting {
            name: EffectName::RollingSlip,
            magnitude: truth,
        };
        let s = synthetic_sd(
            shaped(Some(effect), Some(CURVE)),
            false,
            &BOTH,
            &DEPTHS,
            600 + draw,
            SEED_SCATTER,
            1.0,
        );
        let mut sim = AnalyticBin::new();
        sim.curve = Some(CURVE);
        sim.chaos = 0.06;
        let opts = LoopOptions {
            seeds: (0..3).map(|k| 200 + 3 * draw + k).collect(),
            ..LoopOptions::default()
        };
        let o = run_loop(&mut sim, &s.data, &opts).unwrap();
        let Some(f) = o.fit.as_ref() else {
            println!("draw {draw}: no fit ({})", o.reason);
            continue;
        };
        let zi = (f.effect.magnitude - truth) / f.effect.std;
        let runs: Vec<String> = f
            .evaluations
            .iter()
            .map(|e| format!("{:.3}", e.magnitude))
            .collect();
        println!(
            "draw {draw}: {} truth {truth:.4}, fitted {:.4} +- {:.4} ({zi:+.2} sigmas), {}; \
             magnitudes run {}",
            f.effect.name,
            f.effect.magnitude,
            f.effect.std,
            o.verdict.as_str(),
            runs.join(" ")
        );
        if f.effect.name == EffectName::RollingSlip {
            z.push(zi);
        }
    }
    let inside = z.iter().filter(|x| x.abs() <= 2.0).count();
    let low = z.iter().filter(|x| **x < 0.0).count();
    println!(
        "slip fitted in {} of 40: within 2 sigmas {inside}, below the truth {low}",
        z.len()
    );
    assert!(z.len() >= 38, "slip fitted in {} of 40 draws", z.len());
    assert!(inside >= 35, "within 2 sigmas in {inside} of {}", z.len());
    assert!(
        (12..=28).contains(&low),
        "{low} of {} fits below the truth",
        z.len()
    );
}

/// Bug: a fit whose minimum lay beyond the effect's valid range stopped on the range's edge
/// and was accepted there, its magnitude biased and its sd read from the curvature of a
/// constrained point. A tool adhesion of 30 kPa (valid range 0-20 kPa): now `unexplained`,
/// saying the fit stops at the range's edge.
#[test]
fn a_fit_stopped_at_the_valid_range_edge_is_not_accepted() {
    let s = adhesion_data(30000.0, 5);
    let o = run_loop(&mut AnalyticBin::new(), &s.data, &LoopOptions::default()).unwrap();
    println!("{} ({})", o.verdict.as_str(), o.reason);
    assert_eq!(
        o.ranking.first().map(|r| r.name),
        Some(EffectName::ToolAdhesion)
    );
    assert_eq!(o.verdict, Verdict::Unexplained, "{}", o.reason);
    assert!(o.reason.contains("edge of the valid range"), "{}", o.reason);
}

/// Bug: the best-of-K null drew every point's error independently, but a packing raises every
/// force of its bed together (here a common factor of sd 3% on the data's one bed and on each
/// of the loop's three), so a signature taking up the beds' common offset passed the 99% bar
/// on null data in 23 of 40 draws (3 accepted as effects). A second null draws the model's
/// and the data's packing parts from the baseline's per-seed deviations, correlated across the
/// points as they are, and the bar is the higher of the two: 3 of 40 pass, none accepted (the
/// correlated null with the model's part alone: 11 and 3).
/// Over 40 draws (fresh data packings, noise and loop packings each) at most 4 may pass.
#[test]
fn a_common_bed_offset_is_not_taken_for_an_effect() {
    const BED: f64 = 0.03;
    let mut passed = 0;
    let mut effects = 0;
    for draw in 0..40u64 {
        let bed = bed_factor(11_000 + draw, BED);
        let s = synthetic_sd(None, false, &BOTH, &DEPTHS, 1_200 + draw, SEED_SCATTER, bed);
        let mut sim = AnalyticBin::new();
        sim.bed_scatter = BED;
        let opts = LoopOptions {
            seeds: (0..3).map(|k| 500 + 3 * draw + k).collect(),
            ..LoopOptions::default()
        };
        let o = run_loop(&mut sim, &s.data, &opts).unwrap();
        let top = o.ranking.first();
        passed += usize::from(top.is_some_and(|r| r.passes_null));
        effects += usize::from(o.verdict == Verdict::Effect);
        println!(
            "draw {draw}: bed x{bed:.4}, {} ({:?} p_null {:.4})",
            o.verdict.as_str(),
            top.map(|r| r.name),
            top.map(|r| r.p_null).unwrap_or(1.0)
        );
    }
    println!("tops passing the null: {passed} of 40; verdict effect: {effects}");
    assert!(passed <= 4, "{passed} of 40 null tops pass the 99% bar");
    assert_eq!(effects, 0, "null data taken for an effect");
}

/// The loop on [`adhesion_data`] at `truth` [Pa] (noise seed 7), on a bin whose adhesion runs
/// above `above` [Pa] fail (or, `incomparable`, do not compare), trying adhesion against a
/// distinct signature only: at 2 kPa it and rolling resistance are a near tie on this bin
/// (two of four noise draws fall within the margin), which is the ranking's business, not
/// that of the tests using this.
fn adhesion_loop_failing_above(
    truth: f64,
    above: f64,
    incomparable: bool,
) -> (LoopOutcome, AnalyticBin) {
    let s = adhesion_data(truth, 7);
    let mut sim = AnalyticBin::new();
    sim.fails_above = Some((EffectName::ToolAdhesion, above));
    sim.fail_as_incomparable = incomparable;
    let opts = LoopOptions {
        effects: Some(vec![EffectName::ToolAdhesion, EffectName::RollingSlip]),
        ..LoopOptions::default()
    };
    let o = run_loop(&mut sim, &s.data, &opts).unwrap();
    (o, sim)
}

/// Bug: a signature run that failed (an unstable run at the upper probe, say) dropped its
/// effect from the ranking, though smaller magnitudes run. Here tool adhesion at 2,000 Pa is
/// in the data and every adhesion run above 3,000 Pa fails (or, second, runs but does not
/// compare with the base): the 4,000 Pa probe fails, the probes are retried at 1,000 and
/// 2,500 Pa, the effect is named and fitted within 2 stated sigmas, no run goes past
/// 2,500 Pa (the range's new end), and a note says so; at 2,300 Pa the fit stops on that
/// end and the reason says why the range ends there. Third, every adhesion run above
/// 800 Pa fails, the lower probe too: the probes go to 250 and 500 Pa, and nothing runs
/// above 500 Pa but the two failed probes.
#[test]
fn a_probe_run_that_fails_is_retried_smaller() {
    for (truth, above, incomparable) in [
        (2000.0, 3000.0, false),
        (2000.0, 3000.0, true),
        (400.0, 800.0, false),
    ] {
        let (o, sim) = adhesion_loop_failing_above(truth, above, incomparable);
        let case = format!("truth {truth}, failing above {above}, incomparable {incomparable}");
        println!(
            "{case}: {} {:?}; skipped {:?}; notes {:?}",
            o.verdict.as_str(),
            o.effect,
            o.skipped,
            o.notes
        );
        let end = if above > 1000.0 { 2500.0 } else { 500.0 };
        let failed: Vec<f64> = if above > 1000.0 {
            vec![4000.0]
        } else {
            vec![1000.0, 4000.0]
        };
        assert!(!sim.failed.is_empty(), "{case}: no run failed");
        assert!(
            sim.failed.iter().all(|m| failed.contains(m)),
            "{case}: runs failed at {:?}: the loop went beyond the failed probe again",
            sim.failed
        );
        assert!(
            sim.seen.iter().all(|&m| m <= end || failed.contains(&m)),
            "{case}: adhesion ran at {:?}, past the range's new end {end}",
            sim.seen
        );
        assert!(
            o.notes
                .iter()
                .any(|n| n.contains("tool_adhesion") && n.contains("failed")),
            "{case}: notes {:?}",
            o.notes
        );
        if above > 1000.0 {
            assert!(
                o.skipped.iter().all(|k| k.name != EffectName::ToolAdhesion),
                "{case}: adhesion skipped: {:?}",
                o.skipped
            );
            assert_eq!(o.verdict, Verdict::Effect, "{case}: {}", o.reason);
            let e = o.effect.as_ref().expect("an effect");
            assert_eq!(e.name, EffectName::ToolAdhesion);
            assert!(
                (e.magnitude - truth).abs() <= 2.0 * e.std && e.std <= 0.3 * truth,
                "{case}: fitted {} +- {}",
                e.magnitude,
                e.std
            );
        }
    }
    // A truth between the retried upper probe (the range's new end) and the failure: the
    // fit stops on that end and the reason says why the range ends there.
    let (o, _) = adhesion_loop_failing_above(2300.0, 3000.0, false);
    assert_eq!(o.verdict, Verdict::Unexplained, "{}", o.reason);
    assert!(
        o.reason.contains("ends below magnitudes whose runs failed"),
        "{}",
        o.reason
    );
}

/// Bug: an sd of 1e-200 passed the check (it is > 0), its square underflowed to 0, the
/// point's weight became infinite and the loop's chi^2 with it, and the verdict read as a
/// numerical problem. An sd narrower than 1e-9 of its value, or whose square is not a normal
/// number, is refused, naming its column.
#[test]
fn a_measured_sd_whose_square_underflows_is_refused() {
    for sd in ["1e-200", "1e-8"] {
        let csv = format!("depth_m,draft_n,draft_n_sd\n0.1,200,{sd}\n");
        let e = parse_err(&csv, GOOD_SIDECAR);
        assert_eq!((e.line, e.field.as_deref()), (Some(2), Some("draft_n_sd")));
        assert!(e.message.contains("at least 1e-9 of its value"), "{e}");
    }
    // An sd a millionth of its value is narrow but a measurement's.
    let csv = "depth_m,draft_n,draft_n_sd\n0.1,200,2e-4\n";
    assert!(measured::parse("d.csv", csv, "d.json", GOOD_SIDECAR).is_ok());
}

const CONE_SIDECAR: &str = r#"{
  "tool": "cone", "soil": "loam", "source": "test",
  "units": {"depth_from_m": "m", "depth_to_m": "m", "cone_index_kpa": "kPa"},
  "sd": {}
}"#;

/// Bug: a cone-index target of 0 kPa was accepted, every grid point's relative error came
/// out infinite or NaN (written as null), every point lay in the "valley", and the
/// calibration finished with a meaningless best point; and a band ending above the first
/// reading (0-20 mm) was moved to 25-20 mm, so every run failed with "no cone-index
/// reading". Both are refused before any run, naming the field.
#[test]
fn a_calibration_target_of_zero_or_above_the_first_reading_is_refused() {
    use soilbin::study::calibration::ConeTarget;
    let target = |csv: &str| {
        let d = measured::parse("d.csv", csv, "d.json", CONE_SIDECAR).expect("valid data");
        ConeTarget::from_data(&d)
    };
    let e = target("depth_from_m,depth_to_m,cone_index_kpa\n0.0,0.15,0\n").unwrap_err();
    assert!(
        e.starts_with("cone_index_kpa:") && e.contains("> 0 kPa"),
        "{e}"
    );
    let e = target("depth_from_m,depth_to_m,cone_index_kpa\n0.0,0.02,490\n").unwrap_err();
    assert!(e.starts_with("depth_to_m:") && e.contains("0.025 m"), "{e}");
    let t = target("depth_from_m,depth_to_m,cone_index_kpa\n0.0,0.15,490\n").unwrap();
    assert_eq!((t.from_m, t.to_m, t.mean_kpa), (0.025, 0.15, 490.0));
}

/// Bug: a CSV saved as "CSV UTF-8" by a spreadsheet starts with a byte-order mark, which
/// stayed on the first column's name: "`depth_m`: unknown column". The mark is dropped (from
/// the sidecar too).
#[test]
fn a_measured_csv_with_a_byte_order_mark_loads() {
    let csv = "\u{feff}depth_m,draft_n,draft_n_sd\n0.1,200,5\n";
    let side = format!("\u{feff}{GOOD_SIDECAR}");
    let d = measured::parse("d.csv", csv, "d.json", &side).expect("loads");
    assert_eq!(d.columns[0], "depth_m");
}

/// Bug: a sidecar whose field had the wrong type (`"sd": {"draft_n_sd": "3 passes"}`) or an
/// unknown key inside an entry was refused with serde's bare message, naming no field.
#[test]
fn a_sidecar_type_error_names_its_field() {
    let csv = "depth_m,draft_n,draft_n_sd\n0.1,200,5\n";
    let e = parse_err(
        csv,
        &GOOD_SIDECAR.replace(
            r#"{"method": "repeat_readings", "text": "sd of 3 passes"}"#,
            r#""sd of 3 passes""#,
        ),
    );
    assert_eq!(e.field.as_deref(), Some("sd.draft_n_sd"), "{e}");
    assert!(e.line.is_some(), "{e}");
    let e = parse_err(csv, &GOOD_SIDECAR.replace(r#""method""#, r#""methd""#));
    assert_eq!(e.field.as_deref(), Some("sd.draft_n_sd.methd"), "{e}");
    assert!(e.to_string().contains("expected `method` or `text`"), "{e}");
    let e = parse_err(
        csv,
        &GOOD_SIDECAR.replace(r#""tool": "tine""#, r#""tool": {"kind": "tine"}"#),
    );
    assert_eq!(e.field.as_deref(), Some("tool"), "{e}");
    let e = parse_err(csv, &format!("{GOOD_SIDECAR} {{}}"));
    assert!(e.to_string().contains("after the sidecar's object"), "{e}");
}

/// Bug: a sidecar naming its JSON Schema for an editor (`"$schema"`) was refused as an
/// unknown field.
#[test]
fn a_sidecar_naming_its_json_schema_loads() {
    let side = GOOD_SIDECAR.replacen('{', r#"{"$schema": "../api/sidecar.schema.json","#, 1);
    let d = measured::parse(
        "d.csv",
        "depth_m,draft_n,draft_n_sd\n0.1,200,5\n",
        "d.json",
        &side,
    )
    .expect("loads");
    assert_eq!(
        d.sidecar.json_schema.as_deref(),
        Some("../api/sidecar.schema.json")
    );
}

/// Bug: the rows of bare commas a spreadsheet writes below its data (`,,`) were refused as
/// rows missing their depth; a quoted empty field still makes a row.
#[test]
fn a_row_of_bare_commas_is_blank() {
    let csv = "depth_m,draft_n,draft_n_sd\n0.1,200,5\n,,\n  , ,\n0.2,300,5\n,,";
    let d = measured::parse("d.csv", csv, "d.json", GOOD_SIDECAR).expect("loads");
    assert_eq!(d.rows.len(), 2);
    assert_eq!(d.rows[1].line, 5);
    let e = parse_err(
        "depth_m,draft_n,draft_n_sd\n0.1,200,5\n\"\",,\n",
        GOOD_SIDECAR,
    );
    assert_eq!(
        (e.line, e.field.as_deref()),
        (Some(3), Some("depth_m")),
        "{e}"
    );
}

/// Bug: a range written in an sd cell (`450-600`, as sources state their readings) was
/// refused as "not a number", where the rule it breaks is that a range is not an sd.
#[test]
fn a_range_in_an_sd_cell_is_refused_as_a_range() {
    for cell in [
        "150-250",
        "150 - 250",
        "150..250",
        "150 to 250",
        "1.5e2-2.5e2",
    ] {
        let e = parse_err(
            &format!("depth_m,draft_n,draft_n_sd\n0.1,200,{cell}\n"),
            GOOD_SIDECAR,
        );
        assert_eq!(e.field.as_deref(), Some("draft_n_sd"), "{cell}: {e}");
        assert!(e.message.contains("is a range, not an sd"), "{cell}: {e}");
    }
    // A number with a signed exponent is a number; a negative one is refused as not > 0.
    let d = measured::parse(
        "d.csv",
        "depth_m,draft_n,draft_n_sd\n0.1,200,5e-1\n",
        "d.json",
        GOOD_SIDECAR,
    )
    .expect("loads");
    assert_eq!(d.rows[0].values[0].sd, Some(0.5));
    let e = parse_err("depth_m,draft_n,draft_n_sd\n0.1,200,-5\n", GOOD_SIDECAR);
    assert!(e.message.contains("must be > 0"), "{e}");
}

/// Bug: a quoted number with spaces (`" 0.1"`) was refused as not a number.
#[test]
fn a_quoted_number_with_spaces_is_a_number() {
    let csv = "depth_m,draft_n,draft_n_sd\n\" 0.1\",\"200 \",5\n";
    let d = measured::parse("d.csv", csv, "d.json", GOOD_SIDECAR).expect("loads");
    assert_eq!(d.rows[0].values[0].value, 200.0);
}

/// Bug: without a sidecar (a service calibration may omit it) a byte-order mark stayed on the
/// first column's name, which was then refused as unknown.
#[test]
fn a_csv_without_a_sidecar_loses_its_byte_order_mark() {
    let d = measured::parse_without_sidecar("c.csv", "\u{feff}depth_m,cone_index_kpa\n0.05,500\n")
        .expect("loads");
    assert_eq!(d.columns[0], "depth_m");
}

/// Comment lines and semicolon- or tab-separated files are refused with what to do, not
/// with an unknown column or a miscounted row alone.
#[test]
fn comment_lines_and_other_delimiters_are_refused_with_what_to_do() {
    let e = parse_err(
        "# field trial 2024\ndepth_m,draft_n,draft_n_sd\n0.1,200,5\n",
        GOOD_SIDECAR,
    );
    assert!(
        e.message
            .contains("comment lines are not part of the format"),
        "{e}"
    );
    let e = parse_err(
        "depth_m,draft_n,draft_n_sd\n# repeat\n0.1,200,5\n",
        GOOD_SIDECAR,
    );
    assert_eq!(e.line, Some(2), "{e}");
    assert!(e.message.contains("a comment line"), "{e}");
    // A note first may start with `#`: it is text, not a comment.
    let side = GOOD_SIDECAR.replace(r#""depth_m": "m","#, r#""depth_m": "m", "note": "","#);
    let d = measured::parse(
        "d.csv",
        "note,depth_m,draft_n,draft_n_sd\n#2 plot,0.1,200,5\n",
        "d.json",
        &side,
    );
    assert_eq!(
        d.map(|d| d.rows[0].note.clone()),
        Ok(Some("#2 plot".to_string()))
    );
    for sep in [";", "\t"] {
        let csv = format!("depth_m{sep}draft_n{sep}draft_n_sd\n0.1{sep}200{sep}5\n");
        let e = parse_err(&csv, GOOD_SIDECAR);
        assert!(e.message.contains("separated by commas"), "{sep:?}: {e}");
    }
}

/// Points without a stated sd weigh by the model's scatter alone; the report says so.
#[test]
fn points_without_a_measured_sd_are_noted() {
    let s = synthetic(None, false, &BOTH, &DEPTHS, 3);
    let mut csv = String::new();
    for line in s.csv.lines() {
        // Drop the vertical force's sd column (the header's and every row's last field).
        let mut f: Vec<&str> = line.split(',').collect();
        f.pop();
        csv += &f.join(",");
        csv += "\n";
    }
    let side = sidecar_for(&BOTH)
        .replace(r#", "vertical_n_sd": "N""#, "")
        .replace(
            r#", "vertical_n_sd": {"method": "synthetic", "text": "3% of the noise-free value: the generator's own noise sd"}"#,
            "",
        );
    let data = measured::parse("d.csv", &csv, "d.json", &side).expect("loads");
    let o = run(&data);
    let n = data.rows.len();
    let note = format!("no measured sd for vertical_n at {n} of {} points", 2 * n);
    assert!(
        o.notes.iter().any(|x| x.starts_with(&note)),
        "{:?}",
        o.notes
    );
    assert!(
        !run(&s.data)
            .notes
            .iter()
            .any(|x| x.starts_with("no measured sd"))
    );
}

/// Bug: a held-out point with no uncertainty (no sd given, and a model that does not scatter
/// between seeds there) entered the held-out chi^2 as a residual over 0: inf, or NaN, which
/// vetoed any effect and was written as null. Only the fitted points were checked for it. It
/// is left out of the held-out chi^2, with a note naming its line.
#[test]
fn a_held_out_point_without_uncertainty_is_left_out_of_the_chi2() {
    let s = synthetic(None, false, &[Observable::Draft], &DEPTHS, 4);
    // The default split holds out sorted positions 1, 4, 7 and 10 (the file's order here):
    // their sd cells are left empty.
    let mut csv = String::new();
    for (k, line) in s.csv.lines().enumerate() {
        if k >= 1 && (k - 1) % 3 == 1 {
            let mut f: Vec<&str> = line.split(',').collect();
            f.pop();
            csv += &(f.join(",") + ",\n");
        } else {
            csv += &(line.to_string() + "\n");
        }
    }
    let data = measured::parse("d.csv", &csv, "d.json", &sidecar_for(&[Observable::Draft]))
        .expect("loads");
    let mut sim = AnalyticBin::new();
    sim.seed_sd = Some(0.0);
    let o = run_loop(&mut sim, &data, &LoopOptions::default()).expect("the loop ends");
    let left_out: Vec<&String> = o
        .notes
        .iter()
        .filter(|n| n.starts_with("held-out line") && n.contains("left out of the held-out chi^2"))
        .collect();
    assert_eq!(left_out.len(), 4, "{:?}", o.notes);
    assert!(
        o.chi2_held_out_before.is_none(),
        "{:?}",
        o.chi2_held_out_before
    );
    assert!(o.error_before.held_out.rmse.is_some_and(f64::is_finite));
    assert!(o.chi2_before.value.is_finite());
}

/// Bug: a held-out row whose base run failed ended the loop with an error after all its
/// runs were done (the held-out baseline runs last), writing no report. The row leaves the
/// acceptance test with a note, and the loop gives its verdict on the other held-out rows;
/// its run with the fitted effect, which fails as well, does not fail the rerun.
#[test]
fn a_held_out_row_whose_base_run_fails_leaves_the_acceptance_test() {
    // Sorted position 1 (held out by the default split): depth 0.075 m at 0.5 m/s.
    let fails = (DEPTHS[0], SPEEDS[1]);
    for (effect, verdict) in [
        (None, Verdict::NothingToExplain),
        (
            Some(EffectSetting {
                name: EffectName::ContactDamping,
                magnitude: 0.5,
            }),
            Verdict::Effect,
        ),
    ] {
        let s = synthetic(effect, false, &BOTH, &DEPTHS, 9);
        let mut sim = AnalyticBin::new();
        sim.fails_at = Some(fails);
        let o = run_loop(&mut sim, &s.data, &LoopOptions::default()).expect("the loop ends");
        assert_eq!(o.verdict, verdict, "{}", o.reason);
        let line = s.data.rows[1].line;
        let note = format!("held-out line {line}: the base run failed; the row is left out");
        assert!(
            o.notes
                .iter()
                .any(|n| n.starts_with(&note) && n.contains("unstable")),
            "{:?}",
            o.notes
        );
        assert!(o.points.iter().all(|p| p.row != 1));
        assert_eq!(o.points.len(), 2 * (s.data.rows.len() - 1));
        // Three held-out rows of two forces are tested.
        assert_eq!(o.chi2_held_out_before.as_ref().map(|t| t.n), Some(6));
        assert_eq!(o.error_before.held_out.n, 6);
    }
}

/// Bug: a column present but empty in every row counted as measured: an empty `lateral_n`
/// turned off the offset angle's sign guard (which holds only without a lateral force), and
/// with a cone base an empty `draft_n` had the data refused as asking for a draft. The
/// observables are those with a value in at least one row.
#[test]
fn a_column_left_empty_in_every_row_measures_nothing() {
    let side = GOOD_SIDECAR.replace(
        r#""draft_n_sd": "N"}"#,
        r#""draft_n_sd": "N", "lateral_n": "N"}"#,
    );
    let csv = "depth_m,draft_n,draft_n_sd,lateral_n\n0.1,200,5,\n0.2,300,5,\n";
    let d = measured::parse("d.csv", csv, "d.json", &side).expect("loads");
    assert_eq!(d.observables(), vec![Observable::Draft]);
    let csv = "depth_m,draft_n,draft_n_sd,lateral_n\n0.1,200,5,\n0.2,300,5,4\n";
    let d = measured::parse("d.csv", csv, "d.json", &side).expect("loads");
    assert_eq!(
        d.observables(),
        vec![Observable::Draft, Observable::Lateral]
    );
}

/// The fit through a soil whose packings scatter by 5% a run (measured data and the loop's
/// runs alike) and whose every effect run is a fresh chaotic realisation (another 5%), about
/// what one run does on the blade bin of `tests/loop_dem_blade.rs`: rolling resistance drawn
/// from 0.10-0.16 in 30 draws. Measured: fitted in 30, within 2 stated sigmas in 29, below the
/// truth in 11, the fitted magnitude 2.9% above the truth on average. So the DEM bins' fits
/// of rolling resistance, 13-27% low in the seven the README lists (some on shared packings),
/// do not come from the fit's method alone.
#[test]
fn the_fit_is_unbiased_through_chaotic_runs_of_a_scattered_soil() {
    const SCATTER: f64 = 0.05;
    let mut rng = Rng::new(77);
    let (mut z, mut rel) = (Vec::new(), Vec::new());
    for draw in 0..30u64 {
        let truth = rng.range(0.10, 0.16);
        let effect = EffectSetting {
            name: EffectName::RollingResistance,
            magnitude: truth,
        };
        let s = synthetic_sd(
            Some(effect),
            false,
            &BOTH,
            &DEPTHS,
            900 + draw,
            SCATTER,
            1.0,
        );
        let mut sim = AnalyticBin::new();
        sim.chaos = SCATTER;
        let opts = LoopOptions {
            seeds: (0..3).map(|k| 300 + 3 * draw + k).collect(),
            ..LoopOptions::default()
        };
        let o = run_loop(&mut sim, &s.data, &opts).unwrap();
        let Some(f) = o.fit.as_ref() else {
            println!("draw {draw}: no fit ({})", o.reason);
            continue;
        };
        let zi = (f.effect.magnitude - truth) / f.effect.std;
        println!(
            "draw {draw}: {} truth {truth:.4}, fitted {:.4} +- {:.4} ({zi:+.2} sigmas), {}",
            f.effect.name,
            f.effect.magnitude,
            f.effect.std,
            o.verdict.as_str()
        );
        if f.effect.name == EffectName::RollingResistance {
            z.push(zi);
            rel.push(f.effect.magnitude / truth - 1.0);
        }
    }
    let inside = z.iter().filter(|x| x.abs() <= 2.0).count();
    let low = z.iter().filter(|x| **x < 0.0).count();
    let mean_rel = rel.iter().sum::<f64>() / rel.len().max(1) as f64;
    println!(
        "fitted {} of 30, within 2 sigmas {inside}, below the truth {low}, mean relative error {mean_rel:+.3}",
        z.len()
    );
    assert!(
        z.len() >= 27,
        "rolling resistance fitted in {} of 30",
        z.len()
    );
    assert!(inside >= 26, "within 2 sigmas in {inside} of {}", z.len());
    // Binomial(n, 1/2) within about two sds of n / 2, and no shift beyond 8% on average.
    assert!(
        (9..=21).contains(&low),
        "{low} of {} fits below the truth",
        z.len()
    );
    assert!(mean_rel.abs() < 0.08, "mean relative error {mean_rel}");
}

/// One request as [`Recorder`] keeps it: (stage, row, effect name and magnitude bits, seed,
/// whether a numerical knob was changed).
type Request = (LoopStage, usize, Option<(EffectName, u64)>, u64, bool);

/// Every request of a loop with the stage it was made in.
struct Recorder {
    inner: AnalyticBin,
    stage: Option<LoopStage>,
    requests: Vec<Request>,
}

impl Simulator for Recorder {
    fn simulate(&mut self, runs: &[RunRequest]) -> Vec<Result<Observed, String>> {
        let stage = self.stage.expect("a batch before any progress report");
        for r in runs {
            self.requests.push((
                stage,
                r.row,
                r.effect.map(|e| (e.name, e.magnitude.to_bits())),
                r.seed,
                r.numerics.is_some(),
            ));
        }
        self.inner.simulate(runs)
    }

    fn numerical_knobs(&self) -> Vec<NumericalKnob> {
        self.inner.numerical_knobs()
    }

    fn not_comparable(&self, run: &RunRequest) -> Option<String> {
        self.inner.not_comparable(run)
    }

    fn progress(&mut self, p: &LoopProgress) {
        self.stage = Some(p.stage);
    }
}

/// The honesty rule of the split: held-out rows take no part in anything before the end.
/// They are simulated only in the final rerun, and scaling their measured values threefold
/// changes not one run request, nor the baseline's or the fit's chi^2 on the fitted points,
/// nor the fitted magnitude and its sigma (exact equality); only the held-out test sees them.
#[test]
fn held_out_rows_take_no_part_in_the_loop_before_its_acceptance_test() {
    let truth = EffectSetting {
        name: EffectName::ToolAdhesion,
        magnitude: 4000.0,
    };
    let s = synthetic(Some(truth), false, &BOTH, &DEPTHS, 7);
    let go = |data: &MeasuredData| {
        let mut rec = Recorder {
            inner: AnalyticBin::new(),
            stage: None,
            requests: Vec::new(),
        };
        let o = run_loop(&mut rec, data, &LoopOptions::default())
            .unwrap_or_else(|e| panic!("loop failed: {e}"));
        (o, rec.requests)
    };
    let (o, requests) = go(&s.data);
    let held: std::collections::BTreeSet<usize> = o
        .points
        .iter()
        .filter(|p| p.held_out)
        .map(|p| p.row)
        .collect();
    assert!(!held.is_empty(), "the default split holds rows out");
    for &(stage, row, ..) in &requests {
        assert!(
            !held.contains(&row) || stage == LoopStage::Rerun,
            "held-out row {row} simulated in the {} stage",
            stage.as_str()
        );
    }
    for &row in &held {
        assert!(
            requests
                .iter()
                .any(|r| r.1 == row && r.0 == LoopStage::Rerun),
            "held-out row {row} never rerun"
        );
    }
    assert_eq!(o.verdict, Verdict::Effect, "{}", o.reason);

    let mut scaled = s.data.clone();
    for &row in &held {
        for m in &mut scaled.rows[row].values {
            m.value *= 3.0;
        }
    }
    let (o3, requests3) = go(&scaled);
    assert_eq!(requests3, requests, "the held-out values changed a run");
    assert_eq!(o3.chi2_before.value, o.chi2_before.value);
    assert_eq!(
        o3.chi2_after_fitted.map(|c| c.value),
        o.chi2_after_fitted.map(|c| c.value)
    );
    let fit = |o: &LoopOutcome| {
        o.fit
            .as_ref()
            .map(|f| (f.effect.name, f.effect.magnitude, f.effect.std))
    };
    assert!(fit(&o).is_some());
    assert_eq!(fit(&o3), fit(&o), "the held-out values moved the fit");
    // The held-out test sees them: a threefold miss is no longer an accepted effect.
    assert_ne!(o3.verdict, Verdict::Effect, "{}", o3.reason);
}
