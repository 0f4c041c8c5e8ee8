//! The harness of the loop-on-DEM tests (`tests/loop_dem.rs`, `tests/loop_dem_blade.rs`):
//! a small bin ([`Bin`]), synthetic measured data made by the engine with an effect switched
//! on at a magnitude drawn at test time from a stated range, on packing seeds the loop never
//! sees (7000+; each measured row the mean of [`REPLICATES`] beds), plus 3% noise, and the
//! loop run on them. One [`DemSimulator`] (and its memo) per bin is shared by every case of a
//! test binary, so the base runs and the signatures are computed once.
//!
//! The magnitude draws: `SOILBIN_TEST_DRAW_SEED` fixes them (the seed in use is printed);
//! without it they come from the clock. For measurements beside the suite,
//! `SOILBIN_TEST_REPLICATES` sets the beds a measured row averages (default [`REPLICATES`]),
//! `SOILBIN_TEST_LOOP_SEEDS` the loop's packing seeds (1..=n, default 3; shifted by
//! `SOILBIN_TEST_LOOP_SEED_OFFSET`, default 0) and
//! `SOILBIN_TEST_UNSEEN_OFFSET` shifts the data's packing seeds (default 0: seeds 7000+), so
//! that repeated cases can be made on independent packings. [`DataSeeds::Loop`] makes the
//! data on the loop's own packings instead, and [`Bin::data_scaled`] scales the noise (0:
//! none): diagnoses of the fit, never the test's data.

#![allow(dead_code)] // each test binary uses its own part of the harness

use serde_json::Value;
use soilbin::scenario::rng::Rng;
use soilbin::study::dem_simulator::{DemOptions, DemSimulator, observed_from_summary};
use soilbin::study::effects::EffectName;
use soilbin::study::loop_stats::gaussian;
use soilbin::study::measured::{self, Condition, Depth, MeasuredData, Observable};
use soilbin::study::residual_loop::{
    EffectSetting, LoopOptions, LoopOutcome, Observed, RunRequest, Simulator, run_loop,
};
use soilbin::study::sweep::set_path;
use std::sync::{Mutex, MutexGuard};

/// Relative noise added to the synthetic measurements [-].
pub const NOISE: f64 = 0.03;
/// First packing seed of the synthetic measurements (the loop uses 1, 2, 3).
pub const UNSEEN_SEED_BASE: u64 = 7000;
/// Replicate beds per measured row by default: a soil bin's measured force is the mean of
/// replicate runs, each on its own unseen packing seed.
pub const REPLICATES: u64 = 3;

/// A whole number of at least `min` from the environment variable `name`, or `default`.
fn env_u64(name: &str, default: u64, min: u64) -> u64 {
    match std::env::var(name) {
        Ok(v) => match v.trim().parse::<u64>() {
            Ok(n) if n >= min => n,
            _ => panic!("{name} = {v:?}: expected a whole number >= {min}"),
        },
        Err(_) => default,
    }
}

/// A count (>= 1) from the environment variable `name`, or `default`.
fn env_count(name: &str, default: u64) -> u64 {
    env_u64(name, default, 1)
}

/// An offset (>= 0) from the environment variable `name`, or 0.
fn env_offset(name: &str) -> u64 {
    env_u64(name, 0, 0)
}

/// Replicate beds per measured row: `SOILBIN_TEST_REPLICATES`, or [`REPLICATES`].
pub fn replicates() -> u64 {
    env_count("SOILBIN_TEST_REPLICATES", REPLICATES)
}

/// The loop's packing seeds: 1..=`SOILBIN_TEST_LOOP_SEEDS` (default 3), each shifted by
/// `SOILBIN_TEST_LOOP_SEED_OFFSET` (default 0).
pub fn loop_seeds() -> Vec<u64> {
    let offset = env_offset("SOILBIN_TEST_LOOP_SEED_OFFSET");
    (1..=env_count("SOILBIN_TEST_LOOP_SEEDS", 3))
        .map(|s| s + offset)
        .collect()
}

/// The data's packing seed of replicate `k` of row `row`: 7000 + `SOILBIN_TEST_UNSEEN_OFFSET`
/// (default 0) + replicates x row + k.
pub fn unseen_seed(row: usize, k: u64) -> u64 {
    UNSEEN_SEED_BASE + env_offset("SOILBIN_TEST_UNSEEN_OFFSET") + replicates() * row as u64 + k
}

/// The packings a synthetic data set is made on.
#[derive(Clone, Copy, Debug)]
pub enum DataSeeds {
    /// [`replicates`] unseen packings a row ([`unseen_seed`]): the test's data.
    Unseen,
    /// The loop's own packings ([`loop_seeds`]), every row on all of them: a diagnosis of the
    /// fit alone, with no packing of the data's own.
    Loop,
}

impl DataSeeds {
    /// Beds a row averages.
    pub fn per_row(self) -> u64 {
        match self {
            DataSeeds::Unseen => replicates(),
            DataSeeds::Loop => loop_seeds().len() as u64,
        }
    }

    /// The packing seed of replicate `k` of row `row`.
    pub fn seed(self, row: usize, k: u64) -> u64 {
        match self {
            DataSeeds::Unseen => unseen_seed(row, k),
            DataSeeds::Loop => loop_seeds()[k as usize],
        }
    }
}

/// A small soil bin the loop is tested on.
pub struct Bin {
    /// Short name (cache folder, messages).
    pub name: &'static str,
    /// The base scenario.
    pub base: fn() -> Value,
    /// Working depths [m].
    pub depths: &'static [f64],
    /// Travel speeds [m/s].
    pub speeds: &'static [f64],
    /// Forces measured, in column order.
    pub observables: &'static [Observable],
    /// The effects the loop is told to try.
    pub tried: &'static [EffectName],
    /// The tool, for the data's sidecar.
    pub tool: &'static str,
}

impl Bin {
    /// The bin's shared simulator (built on first use, knobs off: no adequacy check).
    pub fn sim(
        &self,
        cell: &'static std::sync::OnceLock<Mutex<DemSimulator>>,
    ) -> MutexGuard<'static, DemSimulator> {
        cell.get_or_init(|| {
            let cache = std::env::temp_dir().join(format!(
                "soilbin-loop-{}-{}",
                self.name,
                std::process::id()
            ));
            let mut o = DemOptions::new(cache);
            o.threads = 0;
            o.knobs = Some(Vec::new());
            o.verbose = std::env::var_os("SOILBIN_TEST_VERBOSE").is_some();
            Mutex::new(
                DemSimulator::new((self.base)(), std::path::Path::new("."), o).expect("valid base"),
            )
        })
        .lock()
        .unwrap_or_else(|e| e.into_inner())
    }

    /// The measured rows' conditions: every depth at every speed.
    pub fn conditions(&self) -> Vec<Condition> {
        self.depths
            .iter()
            .flat_map(|&d| {
                self.speeds.iter().map(move |&v| Condition {
                    depth: Depth::At { depth_m: d },
                    speed_m_s: Some(v),
                    offset_deg: None,
                })
            })
            .collect()
    }

    /// The forces of a run, in `observables` order [N].
    fn forces(&self, o: &Observed) -> Vec<f64> {
        self.observables
            .iter()
            .map(|&ob| o.get(ob).expect("every force is observed"))
            .collect()
    }

    /// Clean synthetic forces per row, each the mean over [`replicates`] unseen seeds: with
    /// `effect`, or with the base's tool changed by `worn` (a path and value).
    pub fn clean(
        &self,
        sim: &mut DemSimulator,
        effect: Option<EffectSetting>,
        worn: Option<(&str, Value)>,
    ) -> Vec<Vec<f64>> {
        self.clean_on(sim, effect, worn, DataSeeds::Unseen)
    }

    /// [`Bin::clean`] on the packings `seeds` names.
    pub fn clean_on(
        &self,
        sim: &mut DemSimulator,
        effect: Option<EffectSetting>,
        worn: Option<(&str, Value)>,
        seeds: DataSeeds,
    ) -> Vec<Vec<f64>> {
        let reps = seeds.per_row();
        let reqs: Vec<RunRequest> = self
            .conditions()
            .into_iter()
            .enumerate()
            .flat_map(|(row, condition)| {
                (0..reps).map(move |k| RunRequest {
                    row,
                    condition,
                    observables: self.observables.to_vec(),
                    effect,
                    seed: seeds.seed(row, k),
                    numerics: None,
                })
            })
            .collect();
        let runs: Vec<Vec<f64>> = match worn {
            None => sim
                .simulate(&reqs)
                .into_iter()
                .map(|r| self.forces(&r.expect("synthetic run")))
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
                        self.forces(
                            &observed_from_summary(
                                &s.expect("worn run"),
                                &r.condition,
                                self.observables,
                            )
                            .expect("forces"),
                        )
                    })
                    .collect()
            }
        };
        runs.chunks(reps as usize)
            .map(|rs| {
                let mut m = vec![0.0; self.observables.len()];
                for f in rs {
                    for (k, x) in f.iter().enumerate() {
                        m[k] += x / reps as f64;
                    }
                }
                m
            })
            .collect()
    }

    /// Measured data: `clean` plus 3% noise from `noise_seed`. The vertical and lateral
    /// forces can be near zero, so every force of a row gets noise (and an sd column) of 3%
    /// of the row's largest force, rather than an sd of almost nothing.
    pub fn data(&self, clean: &[Vec<f64>], noise_seed: u64) -> MeasuredData {
        self.data_scaled(clean, noise_seed, 1.0)
    }

    /// [`Bin::data`] with the noise added scaled by `scale` (0: none), its sds as stated.
    pub fn data_scaled(&self, clean: &[Vec<f64>], noise_seed: u64, scale: f64) -> MeasuredData {
        let mut rng = Rng::new(noise_seed);
        let mut header = vec!["depth_m".to_string(), "speed_m_s".to_string()];
        let mut units = vec![
            "\"depth_m\": \"m\"".to_string(),
            "\"speed_m_s\": \"m/s\"".to_string(),
        ];
        let mut sds = Vec::new();
        let sd_text = r#"{"method": "synthetic", "text": "3% of the row's largest noise-free force: the generator's own noise sd"}"#;
        for o in self.observables {
            header.push(o.column().into());
            header.push(o.sd_column().into());
            units.push(format!(
                "\"{}\": \"N\", \"{}\": \"N\"",
                o.column(),
                o.sd_column()
            ));
            sds.push(format!("\"{}\": {sd_text}", o.sd_column()));
        }
        let mut csv = header.join(",") + "\n";
        for (c, f) in self.conditions().iter().zip(clean) {
            let sd = NOISE * f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            csv += &format!(
                "{},{}",
                c.depth.representative_m(),
                c.speed_m_s.unwrap_or(0.0)
            );
            for x in f {
                csv += &format!(",{},{sd}", x + scale * sd * gaussian(&mut rng));
            }
            csv += "\n";
        }
        let sidecar = format!(
            r#"{{"tool": "{}", "soil": "DEM bin (test)", "units": {{{}}},
            "source": "tests/loop_harness: per row the mean of DEM runs on several packings, plus noise of {scale} times the stated sds",
            "sd": {{{}}}}}"#,
            self.tool,
            units.join(", "),
            sds.join(", ")
        );
        measured::parse("synthetic.csv", &csv, "synthetic.json", &sidecar)
            .unwrap_or_else(|e| panic!("synthetic data invalid: {e}"))
    }

    /// The loop's options: [`loop_seeds`] (1-3 by default), a fit of at most 6 runs, this
    /// bin's effects.
    pub fn options(&self) -> LoopOptions {
        LoopOptions {
            seeds: loop_seeds(),
            trace_seeds: None,
            max_fit_evaluations: 6,
            effects: Some(self.tried.to_vec()),
            ..LoopOptions::default()
        }
    }

    /// The loop on `d`, its verdict, ranking and skips printed.
    pub fn run(&self, sim: &mut DemSimulator, d: &MeasuredData) -> LoopOutcome {
        let t = std::time::Instant::now();
        let o = run_loop(sim, d, &self.options()).unwrap_or_else(|e| panic!("loop failed: {e}"));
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
                "  ranked {}: score {:.2}, amplitude {:.3}, p_null {:.3}, response {:.1} sd, \
                 nonlinearity {:.2}, cos with the top {:.3}",
                r.name,
                r.score,
                r.amplitude,
                r.p_null,
                r.response_ratio,
                r.nonlinearity,
                r.cos_with_top
            );
        }
        for s in &o.skipped {
            eprintln!("  skipped {}: {:?}", s.name, s.why);
        }
        o
    }
}

/// The seed of this run's magnitude draws: `SOILBIN_TEST_DRAW_SEED`, or the clock.
pub fn draw_seed() -> u64 {
    std::env::var("SOILBIN_TEST_DRAW_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(1)
        })
}

/// What one recovery case found.
pub struct Recovery {
    /// The magnitude drawn.
    pub truth: f64,
    /// The loop's outcome.
    pub outcome: LoopOutcome,
    /// (fitted magnitude, stated std) when something was fitted.
    pub fit: Option<(f64, f64)>,
}

impl Bin {
    /// One undeclared effect at a magnitude drawn from `range` (draw seed xor `salt`), data
    /// noise from `noise_seed(draw seed)`: asserts that the loop ranks it first among the effects tried,
    /// beating the 99th percentile of the best-of-K null, with no other candidate doing so
    /// (the runner-up margin), and prints the fit against the truth and the held-out RMSE
    /// against the noise actually added there.
    pub fn recover(
        &self,
        sim: &mut DemSimulator,
        name: EffectName,
        range: (f64, f64),
        salt: u64,
        noise_seed: impl Fn(u64) -> u64,
    ) -> Recovery {
        self.recover_from(sim, name, range, salt, noise_seed, DataSeeds::Unseen, 1.0)
    }

    /// [`Bin::recover`] on data made on `seeds` with the noise scaled by `noise_scale`.
    #[allow(clippy::too_many_arguments)]
    pub fn recover_from(
        &self,
        sim: &mut DemSimulator,
        name: EffectName,
        range: (f64, f64),
        salt: u64,
        noise_seed: impl Fn(u64) -> u64,
        seeds: DataSeeds,
        noise_scale: f64,
    ) -> Recovery {
        let seed = draw_seed();
        let mut rng = Rng::new(seed ^ salt);
        let truth = range.0 + (range.1 - range.0) * rng.uniform();
        eprintln!(
            "{}: true magnitude {truth:.4} drawn from {range:?} (SOILBIN_TEST_DRAW_SEED={seed} repeats it)",
            name.as_str(),
        );
        let setting = EffectSetting {
            name,
            magnitude: truth,
        };
        let c = self.clean_on(sim, Some(setting), None, seeds);
        let o = self.run(sim, &self.data_scaled(&c, noise_seed(seed), noise_scale));
        let top = o.ranking.first().unwrap_or_else(|| {
            panic!(
                "{}: nothing ranked: verdict {} ({})",
                name.as_str(),
                o.verdict.as_str(),
                o.reason
            )
        });
        assert_eq!(top.name, name, "the wrong effect was ranked first");
        assert!(
            top.passes_null,
            "{} does not beat the best-of-K null (p = {})",
            name.as_str(),
            top.p_null
        );
        assert!(
            o.ranking.iter().skip(1).all(|r| !r.passes_null)
                || o.margin.observed.is_some_and(|m| m >= o.margin.required),
            "another candidate ties with {}: {:?}",
            name.as_str(),
            o.ranking
                .iter()
                .map(|r| (r.name.as_str(), r.score))
                .collect::<Vec<_>>()
        );
        let held: Vec<usize> = (0..o.points.len())
            .filter(|&k| o.points[k].held_out)
            .collect();
        let rms = |f: &dyn Fn(usize) -> Option<f64>| -> Option<f64> {
            let v: Option<Vec<f64>> = held.iter().map(|&k| f(k)).collect();
            v.map(|v| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt())
        };
        let before = rms(&|k| Some(o.points[k].measured - o.points[k].simulated_before));
        let after = rms(&|k| {
            o.points[k]
                .simulated_after
                .map(|a| o.points[k].measured - a)
        });
        // The noise actually added at the held-out points: measured minus the noise-free means.
        let noise = rms(&|k| {
            let p = &o.points[k];
            let j = self.observables.iter().position(|x| *x == p.observable)?;
            Some(p.measured - c[p.row][j])
        });
        // The floor the packings set: the model at the true magnitude, on the loop's own
        // seeds, against the same held-out measurements (what a perfect fit would score).
        let truth_seeds = self.options().seeds;
        let at_truth = {
            let seeds = &truth_seeds;
            let reqs: Vec<RunRequest> = held
                .iter()
                .flat_map(|&k| {
                    let p = &o.points[k];
                    seeds.iter().map(move |&seed| RunRequest {
                        row: p.row,
                        condition: p.condition,
                        observables: self.observables.to_vec(),
                        effect: Some(setting),
                        seed,
                        numerics: None,
                    })
                })
                .collect();
            let runs: Vec<Observed> = sim
                .simulate(&reqs)
                .into_iter()
                .map(|r| r.expect("run at the true magnitude"))
                .collect();
            let n = seeds.len();
            let sq: f64 = held
                .iter()
                .zip(runs.chunks(n))
                .map(|(&k, rs)| {
                    let p = &o.points[k];
                    let m = rs.iter().map(|r| r.get(p.observable).unwrap()).sum::<f64>() / n as f64;
                    let j = self.observables.iter().position(|x| *x == p.observable);
                    eprintln!(
                        "  held-out row {} {}: measured {:.3}, noise-free data {:.3}, before {:.3}, \
                         after {:?}, model at the truth {m:.3} N",
                        p.row,
                        p.observable.column(),
                        p.measured,
                        j.map_or(f64::NAN, |j| c[p.row][j]),
                        p.simulated_before,
                        p.simulated_after.map(|a| (a * 1e3).round() / 1e3),
                    );
                    (p.measured - m).powi(2)
                })
                .sum();
            (sq / held.len().max(1) as f64).sqrt()
        };
        eprintln!(
            "{}: held-out RMSE of the model at the true magnitude on the loop's {} seeds: {at_truth:.4} N",
            name.as_str(),
            truth_seeds.len()
        );
        // The noise's own RMS at those points: the sds it was drawn with (the draw above is
        // one sample of six or so values, which scatters by about 30%).
        let noise_sd = rms(&|k| o.points[k].sd_measured);
        eprintln!(
            "{}: noise at the held-out points: RMS of the draw {noise:.4?} N, of its sds {noise_sd:.4?} N",
            name.as_str()
        );
        let fit = o.fit.as_ref().map(|f| (f.effect.magnitude, f.effect.std));
        if let Some(f) = &o.fit {
            // In order of magnitude, as the fit reports them.
            let ev: Vec<String> = f
                .evaluations
                .iter()
                .map(|e| {
                    format!(
                        "{:.4} -> {:.2}{}",
                        e.magnitude,
                        e.chi2,
                        if e.fit_run { "" } else { " (known)" }
                    )
                })
                .collect();
            eprintln!("{}: fit evaluations {}", name.as_str(), ev.join(", "));
        }
        match &o.fit {
            Some(f) => eprintln!(
                "{}: fitted {:.4} +- {:.4} (true {truth:.4}, {:.1} stated sigmas off; curvature \
                 std {:.4}, bootstrap {:?}, packings {:?}, seed jackknife {:?}); verdict {}; \
                 held-out RMSE {before:.4?} N before, {after:.4?} N after, noise RMS {noise:.4?} N",
                name.as_str(),
                f.effect.magnitude,
                f.effect.std,
                (f.effect.magnitude - truth).abs() / f.effect.std,
                f.inflation / f.curvature.sqrt(),
                f.std_bootstrap,
                f.std_packings,
                f.std_seed_jackknife,
                o.verdict.as_str()
            ),
            None => eprintln!(
                "{}: no fit: verdict {} ({})",
                name.as_str(),
                o.verdict.as_str(),
                o.reason
            ),
        }
        // The bars of closing-the-loop.md, as ratios: the magnitude within 2 stated sigmas
        // with the sigma at most 30% of it, the held-out RMSE after within 1.3 times the
        // noise RMS (against the draw, and against the sds it was drawn with).
        if let (Some(f), Some(after)) = (&o.fit, after) {
            // No ratio to a noise of nothing (data made without noise).
            let ratio = |n: Option<f64>| n.filter(|n| *n > 0.0).map(|n| after / n);
            eprintln!(
                "{}: bars: {:.2} stated sigmas off (2), sigma {:.0}% of the magnitude (30%), \
                 held-out RMSE after over the noise RMS {:.2?} as drawn, {:.2?} from its sds (1.3)",
                name.as_str(),
                (f.effect.magnitude - truth).abs() / f.effect.std,
                100.0 * f.effect.std / f.effect.magnitude.abs(),
                ratio(noise),
                ratio(noise_sd)
            );
        }
        Recovery {
            truth,
            outcome: o,
            fit,
        }
    }
}
