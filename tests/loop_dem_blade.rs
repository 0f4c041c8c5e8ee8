//! The measured-data loop on real DEM runs, on a flat-blade bin: a 60 deg rake blade as wide
//! as a bin periodic across travel (0.3 x 0.06 m, balls of radius 4-6 mm, 50 mm deep, about
//! 880 balls, 0.15 m of travel after a 40 mm entry, passes of 50 mm); 4 depths of 15-36 mm x
//! 0.3 and 0.9 m/s, draft and vertical force. One run's draft scatters by 4-6% between
//! packings here, against about 70% on the small tine of `tests/loop_dem.rs`.
//!
//! Measurements, not part of the suite (about 9 minutes on 2 cores for the four loop cases,
//! about 4 more for the scatter table, 90 s for the loop's beds against the data's, 381 s for
//! the three cases that take the fit apart, 51 s for the chaos between runs):
//! `cargo test --profile suite --test loop_dem_blade -- --ignored --nocapture --test-threads 1`.
//! The README quotes what these cases printed. The data and the loop: see `tests/loop_harness`.

mod loop_harness;

use loop_harness::{Bin, DataSeeds, NOISE, replicates, unseen_seed};
use serde_json::{Value, json};
use soilbin::study::dem_simulator::DemSimulator;
use soilbin::study::effects::EffectName;
use soilbin::study::loop_stats::mean_sd;
use soilbin::study::measured::Observable;
use soilbin::study::residual_loop::{EffectSetting, RunRequest, Simulator, Verdict};
use std::sync::{Mutex, MutexGuard, OnceLock};

/// The effects the loop is told to try: those a blade can show (`rolling_slip` needs a
/// rolling tool; `cohesion` and `depth_gradient` need bonds, which this bed has not).
const BLADE: Bin = Bin {
    name: "blade",
    base,
    depths: &[0.015, 0.022, 0.029, 0.036],
    speeds: &[0.3, 0.9],
    observables: &[Observable::Draft, Observable::Vertical],
    tried: &[
        EffectName::OffsetAngle,
        EffectName::ContactDamping,
        EffectName::RollingResistance,
        EffectName::ToolAdhesion,
    ],
    tool: "flat blade 60 mm wide, rake 60 deg (test)",
};

fn base() -> Value {
    json!({
        "name": "loop test: blade bin",
        "seed": 1,
        "soil": {"packing": {"kind": "bed", "radius_m": {"min": 0.004, "max": 0.006}, "depth_m": 0.05},
                 "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
        "contact": {"dashpot": {"kind": "critical", "beta_n": 0.3}},
        "container": {"lo_m": [0, 0, 0], "hi_m": [0.3, 0.06, 0.3],
                      "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}},
        "periodic": {"y": true, "lo_m": [0, 0, 0], "hi_m": [0.3, 0.06, 0.3]},
        "tools": [{"name": "blade", "preset": {"kind": "blade",
            "blade": {"width_m": 0.06, "rake_deg": 60, "thickness_m": 0.01, "length_m": 0.1},
            "depth_m": 0.03, "speed_m_s": 0.5, "entry_m": 0.04, "pass_length_m": 0.05, "travel_m": 0.15}}],
        "run": {}
    })
}

fn sim() -> MutexGuard<'static, DemSimulator> {
    static SIM: OnceLock<Mutex<DemSimulator>> = OnceLock::new();
    BLADE.sim(&SIM)
}

/// Null data (noise only, on unseen seeds): `nothing_to_explain` on 5 of 5 noise draws.
#[test]
#[ignore = "a measurement: about 2 minutes"]
fn blade_null_data_have_nothing_to_explain() {
    let mut sim = sim();
    let c = BLADE.clean(&mut sim, None, None);
    let verdicts: Vec<Verdict> = (0..5u64)
        .map(|draw| BLADE.run(&mut sim, &BLADE.data(&c, 500 + draw)).verdict)
        .collect();
    assert!(
        verdicts.iter().all(|v| *v == Verdict::NothingToExplain),
        "null verdicts {verdicts:?}"
    );
}

/// The data's noise seed of a case with `salt`: drawn afresh with the magnitude (from the
/// draw seed `s`).
fn noise_seed(salt: u64) -> impl Fn(u64) -> u64 {
    move |s| 100 + salt + 1000 * (s % 1000)
}

/// One undeclared effect, its noise drawn afresh with the magnitude.
fn recover(name: EffectName, range: (f64, f64), salt: u64) {
    let mut sim = sim();
    BLADE.recover(&mut sim, name, range, salt, noise_seed(salt));
}

#[test]
#[ignore = "a measurement: about 2 minutes"]
fn blade_undeclared_offset_angle_is_named() {
    recover(EffectName::OffsetAngle, (8.0, 14.0), 11);
}

#[test]
#[ignore = "a measurement: about 2 minutes"]
fn blade_undeclared_rolling_resistance_is_named() {
    recover(EffectName::RollingResistance, (0.1, 0.16), 37);
}

/// Named at 2-5 kPa (its fit is loose there: see the README); at 8-14 kPa contact damping
/// was ranked first instead (one trial).
#[test]
#[ignore = "a measurement: about 2 minutes"]
fn blade_undeclared_tool_adhesion_is_named() {
    recover(EffectName::ToolAdhesion, (2000.0, 5000.0), 23);
}

/// The scatter between packings against the magnitude of rolling resistance: per magnitude,
/// one run's relative sd of the draft and the sd of the vertical force over 6 packings a row
/// (the loop's seeds 1-3 and 3 unseen ones), root mean square over the rows, and the mean
/// draft; and from the same runs the beds a side the held-out bar needs even for a perfect
/// fit ([`beds_for_the_held_out_bar`]). Asserts what the README states: both sds grow with
/// the magnitude, by at least 1.3 times from mu_r 0 to 0.147 (measured: 4.0% to 6.7%, 0.34
/// to 0.83 N), and at mu_r 0.147 the bar needs more than the suite's three beds a side
/// (measured: 9.1, 13.2, 27.6 and 30.6 beds at mu_r 0, 0.07, 0.147 and 0.22).
#[test]
#[ignore = "a measurement: about 4 minutes"]
fn blade_scatter_against_rolling_resistance() {
    let mut sim = sim();
    let conds = BLADE.conditions();
    let mut table = Vec::new();
    for m in [0.0, 0.07, 0.147, 0.22] {
        let effect = (m > 0.0).then_some(EffectSetting {
            name: EffectName::RollingResistance,
            magnitude: m,
        });
        let reqs: Vec<RunRequest> = conds
            .iter()
            .enumerate()
            .flat_map(|(row, c)| {
                [1, 2, 3, 7000, 7001, 7002]
                    .into_iter()
                    .map(move |s| RunRequest {
                        row,
                        condition: *c,
                        observables: BLADE.observables.to_vec(),
                        effect,
                        seed: s + if s >= 7000 { 3 * row as u64 } else { 0 },
                        numerics: None,
                    })
            })
            .collect();
        let runs = sim.simulate(&reqs);
        let (mut rel2, mut vert2, mut mean) = (0.0, 0.0, 0.0);
        // Per point (a row's draft or vertical force): one run's variance between packings
        // and the noise's variance, summed over the points [N^2].
        let (mut scatter2, mut noise2) = (0.0, 0.0);
        for row in runs.chunks(6) {
            let d: Vec<f64> = row
                .iter()
                .map(|r| r.as_ref().expect("run").get(Observable::Draft).unwrap())
                .collect();
            let v: Vec<f64> = row
                .iter()
                .map(|r| r.as_ref().expect("run").get(Observable::Vertical).unwrap())
                .collect();
            let (md, sd) = mean_sd(&d);
            let (mv, sv) = mean_sd(&v);
            rel2 += (sd / md).powi(2);
            vert2 += sv.powi(2);
            mean += md;
            scatter2 += sd.powi(2) + sv.powi(2);
            noise2 += 2.0 * (NOISE * md.abs().max(mv.abs())).powi(2);
        }
        let n = conds.len() as f64;
        let (rel, vert) = ((rel2 / n).sqrt(), (vert2 / n).sqrt());
        let beds = beds_for_the_held_out_bar(scatter2, noise2);
        eprintln!(
            "mu_r {m}: draft sd {:.1}% of the mean, vertical sd {vert:.2} N, mean draft {:.3} N; \
             one run's scatter {:.3} N RMS against the noise's {:.3} N: the held-out bar needs \
             at least {beds:.1} beds a side with a perfect fit",
            100.0 * rel,
            mean / n,
            (scatter2 / (2.0 * n)).sqrt(),
            (noise2 / (2.0 * n)).sqrt(),
        );
        table.push((rel, vert, beds));
    }
    assert!(table[2].0 >= 1.3 * table[0].0, "draft scatter {table:?}");
    assert!(table[2].1 >= 1.3 * table[0].1, "vertical scatter {table:?}");
    // The suite's three beds a side cannot meet the bar at a magnitude the cases draw.
    assert!(table[2].2 > 3.0, "beds needed at mu_r 0.147: {table:?}");
}

/// The beds a side (the data's replicates, and the loop's seeds, equal in number) at which
/// the held-out RMSE of a perfect fit reaches the bar of 1.3 times the noise RMS, from the
/// sums over the points of one run's variance between packings (`scatter2`) and of the
/// noise's variance (`noise2`) [N^2]. Each side's mean of R runs adds scatter2 / R, and the
/// noise adds its own: 2 scatter2 / R + noise2 <= 1.3^2 noise2. A real fit adds its error on
/// top, so this is a floor.
fn beds_for_the_held_out_bar(scatter2: f64, noise2: f64) -> f64 {
    2.0 * scatter2 / ((1.3f64.powi(2) - 1.0) * noise2)
}

/// Per row, the mean draft and vertical force [N] over the loop's seeds 1-3 and over the
/// [`replicates`] unseen seeds `Bin::clean` makes that row's data on.
struct RowMeans {
    draft_loop: f64,
    draft_data: f64,
    vertical_loop: f64,
    vertical_data: f64,
}

/// [`RowMeans`] of every row with `effect` on (None: the base).
fn loop_and_data_means(sim: &mut DemSimulator, effect: Option<EffectSetting>) -> Vec<RowMeans> {
    let reqs: Vec<RunRequest> = BLADE
        .conditions()
        .into_iter()
        .enumerate()
        .flat_map(|(row, condition)| {
            let unseen = (0..replicates()).map(move |k| unseen_seed(row, k));
            [1u64, 2, 3]
                .into_iter()
                .chain(unseen)
                .map(move |seed| RunRequest {
                    row,
                    condition,
                    observables: BLADE.observables.to_vec(),
                    effect,
                    seed,
                    numerics: None,
                })
        })
        .collect();
    sim.simulate(&reqs)
        .chunks(3 + replicates() as usize)
        .map(|rs| {
            let get = |o: Observable| -> Vec<f64> {
                rs.iter()
                    .map(|r| r.as_ref().expect("run").get(o).unwrap())
                    .collect()
            };
            let (d, v) = (get(Observable::Draft), get(Observable::Vertical));
            RowMeans {
                draft_loop: mean_sd(&d[..3]).0,
                draft_data: mean_sd(&d[3..]).0,
                vertical_loop: mean_sd(&v[..3]).0,
                vertical_data: mean_sd(&v[3..]).0,
            }
        })
        .collect()
}

/// The loop's packings against the data's: per row, the mean draft and vertical force over
/// the loop's seeds 1-3 and over the 3 unseen seeds the harness makes that row's data on, at
/// the baseline and with tool adhesion at 4.95 kPa; printed with the rows' mean ratio, which
/// must lie within 2 standard errors of 1: no offset common to the rows beyond what eight
/// rows resolve (2.5-3% here). The vertical force is printed only.
#[test]
#[ignore = "a measurement: about 90 s"]
fn blade_loop_seeds_against_unseen_seeds() {
    let mut sim = sim();
    for m in [0.0, 4951.66] {
        let effect = (m > 0.0).then_some(EffectSetting {
            name: EffectName::ToolAdhesion,
            magnitude: m,
        });
        let (mut rd, mut rv) = (Vec::new(), Vec::new());
        for (row, r) in loop_and_data_means(&mut sim, effect).iter().enumerate() {
            let (dl, du) = (r.draft_loop, r.draft_data);
            let (vl, vu) = (r.vertical_loop, r.vertical_data);
            eprintln!(
                "adhesion {m}: row {row}: draft loop {dl:.3} unseen {du:.3} ({:+.1}%), vertical loop {vl:.3} unseen {vu:.3}",
                100.0 * (dl / du - 1.0)
            );
            rd.push(dl / du - 1.0);
            rv.push(vl - vu);
        }
        let (md, sd) = mean_sd(&rd);
        let (mv, sv) = mean_sd(&rv);
        eprintln!(
            "adhesion {m}: draft loop/unseen - 1 = {:+.2}% +- {:.2}% (sd of rows), vertical loop - unseen = {mv:+.3} +- {sv:.3} N",
            100.0 * md,
            100.0 * sd
        );
        // What the README states: no offset common to the rows, within 2 standard errors.
        let se = sd / (rd.len() as f64).sqrt();
        assert!(
            md.abs() < 2.0 * se,
            "the loop's beds differ from the data's by {md} on every row (standard error {se})"
        );
    }
}

/// The response to rolling resistance (mu_r 0.14 against none) on the loop's packings
/// (seeds 1-3) and on the 3 unseen packings each row's data are made on: per row the draft's
/// and the vertical force's change on each set, and over the rows the mean of the loop's
/// draft response over the data's with its standard error. The fits of rolling resistance on
/// this bin came out 13-25% low, every trial on these same packings. Measured: 1.078 +- 0.061,
/// the loop's packings respond about 8% more (a fit about 7% low) but within 1.3 standard
/// errors of the data's. Asserts no difference beyond 3 standard errors.
#[test]
#[ignore = "a measurement: about 2 minutes"]
fn blade_rolling_resistance_response_on_the_loops_seeds_against_unseen_seeds() {
    let mut sim = sim();
    let base = loop_and_data_means(&mut sim, None);
    let on = loop_and_data_means(
        &mut sim,
        Some(EffectSetting {
            name: EffectName::RollingResistance,
            magnitude: 0.14,
        }),
    );
    let mut ratio = Vec::new();
    for (row, (b, e)) in base.iter().zip(&on).enumerate() {
        let (dl, du) = (e.draft_loop - b.draft_loop, e.draft_data - b.draft_data);
        let (vl, vu) = (
            e.vertical_loop - b.vertical_loop,
            e.vertical_data - b.vertical_data,
        );
        eprintln!(
            "row {row}: draft {:.3} -> {:.3} on the loop's seeds ({dl:+.3}), {:.3} -> {:.3} on the data's ({du:+.3}); vertical {vl:+.3} and {vu:+.3} N",
            b.draft_loop, e.draft_loop, b.draft_data, e.draft_data
        );
        ratio.push(dl / du);
    }
    let (mr, sr) = mean_sd(&ratio);
    let se = sr / (ratio.len() as f64).sqrt();
    eprintln!(
        "draft response, loop's seeds over the data's: {mr:.3} +- {se:.3} (mean +- standard error over {} rows)",
        ratio.len()
    );
    assert!(
        (mr - 1.0).abs() < 3.0 * se,
        "the loop's packings respond {mr} times the data's (standard error {se})"
    );
}

/// Where the rolling-resistance fits' low side comes from, one part at a time (the same loop):
/// data made on the loop's own packings without noise (the fit's search and surrogate alone),
/// the same with the noise (the noise's share), and on unseen packings without noise (the
/// data's own beds' share, their packings and their draws of the chaos together). Run them
/// with `SOILBIN_TEST_DRAW_SEED` set, or each draws its own truth from the clock.
fn decompose(seeds: DataSeeds, noise_scale: f64) {
    let mut sim = sim();
    BLADE.recover_from(
        &mut sim,
        EffectName::RollingResistance,
        (0.1, 0.16),
        37,
        noise_seed(37),
        seeds,
        noise_scale,
    );
}

#[test]
#[ignore = "a measurement: about 3 minutes"]
fn blade_rolling_resistance_fit_on_the_loops_own_beds_without_noise() {
    decompose(DataSeeds::Loop, 0.0);
}

#[test]
#[ignore = "a measurement: about 3 minutes"]
fn blade_rolling_resistance_fit_on_the_loops_own_beds_with_noise() {
    decompose(DataSeeds::Loop, 1.0);
}

#[test]
#[ignore = "a measurement: about 3 minutes"]
fn blade_rolling_resistance_fit_on_unseen_beds_without_noise() {
    decompose(DataSeeds::Unseen, 0.0);
}

/// What the scatter between runs is: per row, one run's sd over the packings (seeds 1-6) and
/// the sd of the change a tool friction higher by 1e-7 of itself (0.42 to 0.420000042) makes on each of
/// those same packings, over sqrt(2); root mean square over the rows. A change that small
/// moves nothing in the mechanics, so what it moves is the trajectory's chaos: a run's forces
/// are one draw of it, whatever the bed. Measured with `soilbin run` on 16 packings at 36 mm
/// and 0.3 m/s: draft 0.188 N from the nudge against 0.168 N between packings, vertical 0.191
/// against 0.275 N; here (8 rows, 51 s) draft 0.208 against 0.251 N, vertical 0.236 against
/// 0.336 N: about two thirds of the draft's variance between runs (0.69) and half the
/// vertical force's (0.49) is the chaos. A blade 1 nm thicker (its back face moves, the front face the soil
/// rides up does not) moved the draft by 0.097 N only: a nudge that few contacts feel
/// decorrelates less within a run. Asserts that the nudge's share of the draft's variance
/// between runs is at least a half (measured 0.69), and that it moves the mean draft by no
/// more than 3 standard errors of the changes (measured -0.85% +- 0.69%).
#[test]
#[ignore = "a measurement: about 1 minute"]
fn blade_scatter_between_runs_is_chaos_not_the_packing() {
    let mut sim = sim();
    let seeds: Vec<u64> = (1..=6).collect();
    let reqs: Vec<RunRequest> = BLADE
        .conditions()
        .into_iter()
        .enumerate()
        .flat_map(|(row, condition)| {
            seeds.iter().map(move |&seed| RunRequest {
                row,
                condition,
                observables: BLADE.observables.to_vec(),
                effect: None,
                seed,
                numerics: None,
            })
        })
        .collect();
    let forces = |o: &soilbin::study::residual_loop::Observed| {
        [
            o.get(Observable::Draft).expect("draft"),
            o.get(Observable::Vertical).expect("vertical"),
        ]
    };
    let base: Vec<[f64; 2]> = sim
        .simulate(&reqs)
        .into_iter()
        .map(|r| forces(&r.expect("base run")))
        .collect();
    // The base's tool material (the preset's default) with its friction nudged.
    let jobs: Vec<(Value, Value)> = reqs
        .iter()
        .map(|r| {
            let (mut a, b) = sim.scenarios_for(r).expect("scenario");
            soilbin::study::sweep::set_path(
                &mut a,
                "tools.0.preset.material",
                json!({"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.420_000_042}),
            )
            .expect("tool material");
            (a, b)
        })
        .collect();
    let nudged: Vec<[f64; 2]> = sim
        .run_scenarios(&jobs)
        .into_iter()
        .zip(&reqs)
        .map(|(s, r)| {
            forces(
                &soilbin::study::dem_simulator::observed_from_summary(
                    &s.expect("nudged run"),
                    &r.condition,
                    BLADE.observables,
                )
                .expect("forces"),
            )
        })
        .collect();
    let n = seeds.len();
    let (mut packing2, mut chaos2) = ([0.0; 2], [0.0; 2]);
    let rows = base.len() / n;
    // The draft's changes relative to each row's mean draft, for the mean's test.
    let mut rel_change = Vec::new();
    for (b, c) in base.chunks(n).zip(nudged.chunks(n)) {
        for j in 0..2 {
            let x: Vec<f64> = b.iter().map(|f| f[j]).collect();
            let d: Vec<f64> = b.iter().zip(c).map(|(f, g)| g[j] - f[j]).collect();
            packing2[j] += mean_sd(&x).1.powi(2) / rows as f64;
            chaos2[j] += mean_sd(&d).1.powi(2) / (2.0 * rows as f64);
            if j == 0 {
                let m = mean_sd(&x).0;
                rel_change.extend(d.iter().map(|v| v / m));
            }
        }
    }
    let (dm, dsd) = mean_sd(&rel_change);
    let se = dsd / (rel_change.len() as f64).sqrt();
    let (packing, chaos) = (packing2.map(f64::sqrt), chaos2.map(f64::sqrt));
    eprintln!(
        "one run's sd over {n} packings: draft {:.3} N, vertical {:.3} N; from the tool \
         friction 1e-7 higher on the same packings: draft {:.3} N, vertical {:.3} N (rms over \
         {rows} rows)",
        packing[0], packing[1], chaos[0], chaos[1]
    );
    eprintln!(
        "the nudge's mean change of the draft: {:+.2}% +- {:.2}% (standard error over {} runs)",
        100.0 * dm,
        100.0 * se,
        rel_change.len()
    );
    assert!(
        chaos[0].powi(2) >= 0.5 * packing[0].powi(2),
        "the nudge moved the draft by {} N against {} N between packings",
        chaos[0],
        packing[0]
    );
    assert!(
        dm.abs() <= 3.0 * se,
        "the nudge moved the mean draft by {dm} (standard error {se}): not a nudge"
    );
}
