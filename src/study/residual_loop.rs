//! The measured-data loop (closing-the-loop.md, steps 0-6), generic over a [`Simulator`]:
//! split, numerical adequacy, baseline and noise with the chi^2 gate, signatures of the
//! candidate effects from real runs, weighted amplitudes and leave-one-out scores, the
//! best-of-K null test and the runner-up margin, the winner's magnitude fitted by
//! re-simulation with its uncertainty, every point rerun, and the held-out acceptance test.
//!
//! Every simulation goes through [`Simulator::simulate`] as a batch of [`RunRequest`]s that
//! the simulator may spread over a worker pool. The same packing seeds serve the baseline,
//! every signature and the fit (common random numbers), so a DEM-backed simulator can build
//! each settled bed once per seed and reuse it. Identical requests are never run twice.
//!
//! Noise model: for a measured point i with `n` seeds, sigma_i^2 = sd_meas,i^2 +
//! sd_model,i^2 (1 + 1/n), where sd_model,i is one run's scatter between packing seeds
//! (pooled per observable, see [`ScatterModel`]): the measurement is one more realisation of
//! a bed, and the simulated mean over n seeds carries sd_model^2 / n of its own. Detection
//! (the gate, the signatures, the null) takes sd_model from the baseline runs; the fit takes
//! it from its own runs around the fitted magnitude, since an effect can change the scatter
//! as well as the mean.

use super::effects::{Applicability, DataShape, Effect, EffectName, catalogue};
use super::loop_stats::{
    ErrorMetrics, NullDistribution, ScatterModel, chi2, chi2_quantile, chi2_sf, error_metrics,
    gaussian, loo_score, mean_sd, quantile_sorted, weighted_cosine, wls_amplitude,
};
use super::measured::{Condition, MeasuredData, Observable};
use super::split::{Split, SplitRule, split};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::time::Instant;

/// A numerical knob of the simulation that the adequacy check halves and doubles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NumericalKnob {
    /// Bin width (or the periodic sides' spacing).
    BinWidth,
    /// Particle size (radius range scaled, ball count following).
    ParticleSize,
    /// Pass length: the travel over which forces are averaged.
    PassLength,
}

impl NumericalKnob {
    /// Every knob, in declaration order.
    pub const ALL: [NumericalKnob; 3] = [
        NumericalKnob::BinWidth,
        NumericalKnob::ParticleSize,
        NumericalKnob::PassLength,
    ];

    /// Name as reports print it.
    pub fn as_str(self) -> &'static str {
        match self {
            NumericalKnob::BinWidth => "bin_width",
            NumericalKnob::ParticleSize => "particle_size",
            NumericalKnob::PassLength => "pass_length",
        }
    }
}

/// A numerical knob scaled by a factor (0.5: halved, 2: doubled).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NumericsChange {
    /// Which knob.
    pub knob: NumericalKnob,
    /// Factor on its default value [-].
    pub factor: f64,
}

/// An effect switched on at a magnitude (in the effect's unit, see [`Effect::unit`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EffectSetting {
    /// Which effect.
    pub name: EffectName,
    /// Its magnitude (0 = absent).
    pub magnitude: f64,
}

/// One simulation the loop asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct RunRequest {
    /// Index of the measured row whose condition this is (for caching per condition).
    pub row: usize,
    /// The measured condition to reproduce (depth or band, speed, offset angle).
    pub condition: Condition,
    /// The observables to return.
    pub observables: Vec<Observable>,
    /// The candidate effect switched on, or None for the base model.
    pub effect: Option<EffectSetting>,
    /// Packing seed (the same seeds recur for every effect: common random numbers).
    pub seed: u64,
    /// A numerical knob changed for the adequacy check, or None for the default fidelity.
    pub numerics: Option<NumericsChange>,
}

/// What one simulation returns: the requested observables (N for forces, kPa for the cone
/// index; a cone index of a band is its mean over the band).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Observed {
    /// Draft [N].
    pub draft_n: Option<f64>,
    /// Vertical force [N].
    pub vertical_n: Option<f64>,
    /// Lateral force [N].
    pub lateral_n: Option<f64>,
    /// Cone index [kPa].
    pub cone_index_kpa: Option<f64>,
}

impl Observed {
    /// The value of one observable.
    pub fn get(&self, o: Observable) -> Option<f64> {
        match o {
            Observable::Draft => self.draft_n,
            Observable::Vertical => self.vertical_n,
            Observable::Lateral => self.lateral_n,
            Observable::ConeIndex => self.cone_index_kpa,
        }
    }

    /// With one observable set.
    pub fn with(mut self, o: Observable, v: f64) -> Self {
        let slot = match o {
            Observable::Draft => &mut self.draft_n,
            Observable::Vertical => &mut self.vertical_n,
            Observable::Lateral => &mut self.lateral_n,
            Observable::ConeIndex => &mut self.cone_index_kpa,
        };
        *slot = Some(v);
        self
    }
}

/// Stages of the loop, for progress and run counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopStage {
    /// Step 1: halved and doubled numerical knobs.
    Adequacy,
    /// Step 2: the base model on every fitted condition and seed.
    Baseline,
    /// Step 3: each candidate at its probe magnitudes.
    Signatures,
    /// Step 4: the winner's magnitude by re-simulation.
    Fit,
    /// Steps 4-5: every point rerun, and the held-out baseline.
    Rerun,
}

impl LoopStage {
    /// Name as reports print it.
    pub fn as_str(self) -> &'static str {
        match self {
            LoopStage::Adequacy => "adequacy",
            LoopStage::Baseline => "baseline",
            LoopStage::Signatures => "signatures",
            LoopStage::Fit => "fit",
            LoopStage::Rerun => "rerun",
        }
    }
}

/// Progress of the loop.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopProgress<'a> {
    /// The stage about to run.
    pub stage: LoopStage,
    /// Runs done so far.
    pub runs_done: usize,
    /// Runs in the batch about to start.
    pub batch: usize,
    /// What is happening.
    pub message: &'a str,
}

/// The simulation engine behind the loop. A DEM-backed implementation turns each
/// [`RunRequest`] into a scenario (the base scenario at the request's condition, the effect's
/// knobs turned per [`Effect::scenario_knobs`], the seed as packing seed, the numerical knob
/// scaled) and runs the batch on its worker pool, reusing cached beds.
pub trait Simulator {
    /// Run every request of the batch (in any order, in parallel if it likes) and return one
    /// result per request, in request order: the observables, or why that run failed (an
    /// unstable run). A result list of another length is an error of the loop.
    fn simulate(&mut self, runs: &[RunRequest]) -> Vec<Result<Observed, String>>;

    /// Why these data cannot be simulated at all (say, a force the tool does not measure, or
    /// a depth band for a tool that works at one depth), checked before any run; None when
    /// they can (default).
    fn check_data(&self, _data: &MeasuredData) -> Option<String> {
        None
    }

    /// Whether this simulator can switch `effect` on (default: yes). Unsupported effects are
    /// reported as not tried.
    fn supports(&self, _effect: EffectName) -> bool {
        true
    }

    /// The numerical knobs it can halve and double (default: none, and the adequacy check is
    /// reported as not done).
    fn numerical_knobs(&self) -> Vec<NumericalKnob> {
        Vec::new()
    }

    /// Called before each batch (default: nothing).
    fn progress(&mut self, _progress: &LoopProgress) {}

    /// Why a run with a numerical knob changed (`run.numerics`) or an effect on
    /// (`run.effect`) measures something other than the base's run at its condition and
    /// seed, so that comparing the two would test the definition rather than the numerics or
    /// the physics (say, a mean over part of a pass against one over whole passes, when a
    /// rolling slip lengthens the pass past the travel); None when they compare (default).
    /// Asked after the run. An effect run that does not compare counts as failed.
    fn not_comparable(&self, _run: &RunRequest) -> Option<String> {
        None
    }

    /// Called when a loop starts, so that what [`Simulator::notes`] and
    /// [`Simulator::not_comparable`] report is about that loop's runs (default: nothing).
    fn start_loop(&mut self) {}

    /// What the simulator noticed about its runs that a reader of the report should know
    /// (default: nothing); appended to the report's notes when the loop ends.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
}

/// The most packing seeds a loop (or a calibration point) takes from the command line or the
/// service. A small bin's forces are largely one draw of the trajectory's chaos each, and its
/// loop needs 12 seeds a side or more before the held-out error comes within 1.3 times the
/// noise's sds (README, "Twelve beds a side": met on some draws at 12, not on all).
pub const MAX_SEEDS: usize = 16;

/// The loop's settings. Every one is written into the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopOptions {
    /// Packing seeds for every run (>= 2; closing-the-loop.md asks for >= 3).
    pub seeds: Vec<u64>,
    /// How many of `seeds` (the first ones) the signatures and the fit run on (None: all).
    /// Their responses are differences from the baseline on the same seeds (common random
    /// numbers); the baseline and the final rerun use every seed, the adequacy check
    /// `adequacy_seeds` of them.
    pub trace_seeds: Option<usize>,
    /// How many of `seeds` (the first ones) the adequacy check's halved and doubled knobs run
    /// on (None: all). Fewer seeds make the check cheaper (a halved particle size is 8 times
    /// the balls) and less sensitive: the difference's noise is sd sqrt(1/k + 1/n).
    pub adequacy_seeds: Option<usize>,
    /// The held-out rule.
    pub split: SplitRule,
    /// Effects to try (None: the whole catalogue).
    pub effects: Option<Vec<EffectName>>,
    /// Parameters already calibrated on these data (they count against the points).
    pub calibrated_parameters: usize,
    /// A signature's response must exceed this many model sds at some point [-].
    pub response_factor: f64,
    /// Times the probes are raised when the response is too small (the upper tripled, the old
    /// upper becoming the lower; or both scaled to end at the valid range's end), and times
    /// they are lowered when a probe run fails (the range then ends below the failure).
    pub probe_escalations: usize,
    /// Monte Carlo draws of the best-of-K null.
    pub null_draws: usize,
    /// Seed of those draws.
    pub null_seed: u64,
    /// Quantile of the null a winner must beat [-].
    pub null_quantile: f64,
    /// Leave-one-out score a winner must lead the runner-up by [chi^2 units].
    pub margin: f64,
    /// |cos| above which two signatures are confounded [-].
    pub confounded_cos: f64,
    /// Quantile of chi^2 below which the baseline is consistent with the data [-].
    pub gate_quantile: f64,
    /// Quantile the held-out (and the fitted) chi^2 must stay below after the fit [-].
    pub accept_quantile: f64,
    /// Most magnitudes the fit simulates (each on every fitted row and seed).
    pub max_fit_evaluations: usize,
    /// A halved or doubled knob that moves a mean by more than this many sds of the
    /// difference is a numerical problem [-].
    pub adequacy_z: f64,
}

impl Default for LoopOptions {
    fn default() -> Self {
        LoopOptions {
            seeds: vec![1, 2, 3],
            trace_seeds: None,
            adequacy_seeds: None,
            split: SplitRule::default(),
            effects: None,
            calibrated_parameters: 0,
            response_factor: 3.0,
            probe_escalations: 2,
            null_draws: 4000,
            null_seed: 0x5eed,
            null_quantile: 0.99,
            margin: 4.0,
            confounded_cos: 0.95,
            gate_quantile: 0.95,
            accept_quantile: 0.99,
            max_fit_evaluations: 8,
            adequacy_z: 3.0,
        }
    }
}

/// Why the loop could not run.
#[derive(Clone, Debug, PartialEq)]
pub enum LoopError {
    /// Options that cannot work (the message names the option).
    Options(String),
    /// Data the loop cannot use.
    Data(String),
    /// The simulator failed where the loop cannot go on (the baseline).
    Simulator(String),
}

impl fmt::Display for LoopError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LoopError::Options(m) => write!(f, "loop options: {m}"),
            LoopError::Data(m) => write!(f, "measured data: {m}"),
            LoopError::Simulator(m) => write!(f, "simulation: {m}"),
        }
    }
}

impl std::error::Error for LoopError {}

/// The loop's conclusion (contracts.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// One effect explains the residual and passes the held-out test.
    Effect,
    /// A residual no single catalogued effect explains (or a numerical problem, or a tie).
    Unexplained,
    /// The baseline is consistent with the data and no effect beats the null.
    NothingToExplain,
    /// Fewer fitted points than parameters + 2.
    InsufficientData,
}

impl Verdict {
    /// The contract word.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Effect => "effect",
            Verdict::Unexplained => "unexplained",
            Verdict::NothingToExplain => "nothing_to_explain",
            Verdict::InsufficientData => "insufficient_data",
        }
    }
}

/// One measured point (row x observable) through the loop.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PointResult {
    /// Row index in the data set.
    pub row: usize,
    /// CSV line.
    pub line: usize,
    /// Its condition.
    pub condition: Condition,
    /// Its observable.
    pub observable: Observable,
    /// Whether it was held out.
    pub held_out: bool,
    /// Measured value (N or kPa).
    pub measured: f64,
    /// Its stated sd (None: not given).
    pub sd_measured: Option<f64>,
    /// Mean of the base model over the seeds.
    pub simulated_before: f64,
    /// Between-seed sd of one base run at this point (pooled).
    pub sd_model_before: f64,
    /// Total sigma of the residual before (see the module doc).
    pub sigma_before: f64,
    /// Mean with the fitted effect (None: nothing was fitted).
    pub simulated_after: Option<f64>,
    /// Total sigma of the residual after.
    pub sigma_after: Option<f64>,
}

/// A ranked candidate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RankedEffect {
    /// Effect.
    pub name: EffectName,
    /// Unit of its magnitude.
    pub unit: &'static str,
    /// Leave-one-out chi^2 reduction [chi^2 units].
    pub score: f64,
    /// Weighted least-squares amplitude (magnitude, linearised, within the valid range).
    pub amplitude: f64,
    /// Family-wise p-value of the score against the best-of-K null.
    pub p_null: f64,
    /// Whether the score beats the null's `null_quantile`.
    pub passes_null: bool,
    /// The probe magnitudes the signature came from.
    pub probes: [f64; 2],
    /// Largest |response| at the upper probe over one run's sd [-].
    pub response_ratio: f64,
    /// Relative difference of the two probes' per-unit responses [-] (0: linear).
    pub nonlinearity: f64,
    /// Weighted cosine of its signature with the top-ranked one's.
    pub cos_with_top: f64,
}

/// Why a catalogued effect was not ranked.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum SkipReason {
    /// The data cannot excite it.
    NotApplicable {
        /// Why.
        reason: String,
    },
    /// The simulator cannot switch it on.
    NotSupported,
    /// Its response stayed below `response_factor` model sds at the largest probes.
    NoResponse {
        /// Largest |response| over one run's sd at the last upper probe [-].
        response_ratio: f64,
        /// The last probes.
        probes: [f64; 2],
    },
    /// A probe run failed.
    Failed {
        /// The simulator's message.
        message: String,
    },
}

/// A catalogued effect that was not ranked.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkippedEffect {
    /// Effect.
    pub name: EffectName,
    /// Why.
    pub why: SkipReason,
}

/// The fitted effect (contracts.md `effect`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FittedEffect {
    /// Effect.
    pub name: EffectName,
    /// Fitted magnitude, in `unit`.
    pub magnitude: f64,
    /// Unit.
    pub unit: &'static str,
    /// Standard uncertainty of the magnitude, in `unit`: sqrt(chi^2/dof) (when above 1)
    /// times the larger of the curvature's (delta chi^2 = 1) and the bootstrap's.
    pub std: f64,
    /// Relative likelihood of this effect among the candidates and the null [0, 1].
    pub confidence: f64,
}

/// One magnitude the fit simulated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FitEvaluation {
    /// Magnitude.
    pub magnitude: f64,
    /// chi^2 over the fitted points at that magnitude (the weights at the fit, see
    /// [`FitResult`]).
    pub chi2: f64,
    /// Whether it was run for the fit (false: the baseline or a signature probe).
    pub fit_run: bool,
}

/// Step 4: the magnitude by re-simulation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitResult {
    /// The effect fitted, with magnitude, std and confidence.
    pub effect: FittedEffect,
    /// Every magnitude with a chi^2, ascending.
    pub evaluations: Vec<FitEvaluation>,
    /// chi^2 at the minimum of the fitted parabola.
    pub chi2_min: f64,
    /// Degrees of freedom after the fit.
    pub dof: f64,
    /// Curvature d2chi^2/dm^2 / 2 of the parabola [1/unit^2].
    pub curvature: f64,
    /// sqrt(chi2_min / dof) when above 1, else 1: the std's inflation.
    pub inflation: f64,
    /// The std by parametric bootstrap of the measured values and the simulated means, each
    /// point drawn on its own (None: too few draws found a minimum); the stated std is the
    /// larger of `inflation` times the larger of this and the curvature's, and
    /// `std_packings`.
    pub std_bootstrap: Option<f64>,
    /// The jackknife std over the trace seeds (None: fewer than two, or a refit without a
    /// minimum): what the fit's own packings do to the magnitude, correlated across points.
    pub std_seed_jackknife: Option<f64>,
    /// The packings' and the measured sds' std: sqrt(std_measured^2 + (1 + n_trace)
    /// std_seed_jackknife^2), the measured data counted as on one packing (correlated across
    /// rows as a model seed is); the stated std is at least this.
    pub std_packings: Option<f64>,
    /// Whether a jackknife refit's minimum lay on its search window's edge, so that
    /// `std_packings` is a lower bound.
    pub std_packings_lower_bound: bool,
    /// Whether the minimum sits at the valid range's bound.
    pub at_bound: bool,
}

/// A chi^2 with its reference distribution.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Chi2Test {
    /// chi^2.
    pub value: f64,
    /// Points.
    pub n: usize,
    /// Degrees of freedom.
    pub dof: f64,
    /// Probability of the quantile below [-].
    pub quantile_p: f64,
    /// chi^2 quantile at `quantile_p`.
    pub quantile: f64,
    /// P(chi^2 > value).
    pub p_value: f64,
    /// value < quantile.
    pub passes: bool,
}

impl Chi2Test {
    fn new(value: f64, n: usize, dof: f64, quantile_p: f64) -> Self {
        let dof = dof.max(1.0);
        let quantile = chi2_quantile(quantile_p, dof);
        Chi2Test {
            value,
            n,
            dof,
            quantile_p,
            quantile,
            p_value: chi2_sf(value, dof),
            passes: value < quantile,
        }
    }
}

/// The best-of-K null test.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NullSummary {
    /// Candidates K.
    pub candidates: usize,
    /// Monte Carlo draws.
    pub draws: usize,
    /// Seed of the draws.
    pub seed: u64,
    /// Quantile used.
    pub quantile_p: f64,
    /// The best-of-K score at that quantile: a winner must beat it.
    pub threshold: f64,
}

/// The runner-up margin.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MarginSummary {
    /// Required lead [chi^2 units].
    pub required: f64,
    /// Top score minus the runner-up's (None: fewer than two ranked).
    pub observed: Option<f64>,
    /// The runner-up.
    pub runner_up: Option<EffectName>,
}

/// One adequacy comparison (one knob, one factor, one point).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AdequacyCheck {
    /// Knob.
    pub knob: NumericalKnob,
    /// Factor.
    pub factor: f64,
    /// Row.
    pub row: usize,
    /// Observable.
    pub observable: Observable,
    /// Mean at the default fidelity.
    pub base: f64,
    /// Mean with the knob changed (None: the runs failed).
    pub changed: Option<f64>,
    /// |change| over the sd of a difference of two seed means [-].
    pub z: Option<f64>,
    /// Whether it moved more than the noise (or failed).
    pub moved: bool,
    /// Why the changed run measures something other than the base's (then not counted as
    /// moved whatever its z), or None.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_comparable: Option<String>,
}

/// Step 1.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Adequacy {
    /// Whether any knob was checked.
    pub checked: bool,
    /// The comparisons.
    pub checks: Vec<AdequacyCheck>,
    /// Whether a result moved more than the noise: a numerical problem, not physics.
    pub problem: bool,
}

/// Error figures on the fitted and held-out points.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorPair {
    /// Fitted points.
    pub fitted: ErrorMetrics,
    /// Held-out points.
    pub held_out: ErrorMetrics,
}

/// Everything the loop found, for `report.json` and the readable report.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopOutcome {
    /// The verdict.
    pub verdict: Verdict,
    /// Why, in words.
    pub reason: String,
    /// The accepted effect (Some only for [`Verdict::Effect`]).
    pub effect: Option<FittedEffect>,
    /// Ranked candidates, best first.
    pub ranking: Vec<RankedEffect>,
    /// Catalogued effects not ranked, with why.
    pub skipped: Vec<SkippedEffect>,
    /// Effects the data cannot tell apart from the top one (empty when a winner stands).
    pub confounded_with: Vec<EffectName>,
    /// The split.
    pub split: Split,
    /// Every measured point.
    pub points: Vec<PointResult>,
    /// Errors of the base model.
    pub error_before: ErrorPair,
    /// Errors of the model the verdict stands on (the base one unless an effect is accepted).
    pub error_after: ErrorPair,
    /// Errors of a fitted candidate that was not accepted.
    pub candidate_error: Option<ErrorPair>,
    /// Baseline chi^2 on the fitted points against its gate quantile.
    pub chi2_before: Chi2Test,
    /// chi^2 on the fitted points after the fit, against the acceptance quantile.
    pub chi2_after_fitted: Option<Chi2Test>,
    /// Held-out chi^2 before (base model).
    pub chi2_held_out_before: Option<Chi2Test>,
    /// Held-out chi^2 after the fit, against the acceptance quantile (step 5).
    pub chi2_held_out_after: Option<Chi2Test>,
    /// The null test (None when nothing was ranked).
    pub null: Option<NullSummary>,
    /// The margin.
    pub margin: MarginSummary,
    /// The fit (None when nothing was fitted).
    pub fit: Option<FitResult>,
    /// Step 1.
    pub adequacy: Adequacy,
    /// Pooled scatter per observable.
    pub scatter: Vec<(Observable, ScatterModel)>,
    /// Pooled scatter per observable of the rerun with the fitted effect (fitted rows only);
    /// empty without a fit. The points' `sigma_after` use it.
    pub scatter_after: Vec<(Observable, ScatterModel)>,
    /// Effects ranked or skipped: everything tried.
    pub effects_tried: Vec<EffectName>,
    /// Runs the simulator did.
    pub runs: usize,
    /// Runs per stage.
    pub runs_by_stage: BTreeMap<LoopStage, usize>,
    /// Wall time of the loop [s].
    pub wall_time_s: f64,
    /// The options used.
    pub options: LoopOptions,
    /// Things the reader should know.
    pub notes: Vec<String>,
}

/// One measured point, flattened.
#[derive(Clone, Copy, Debug)]
struct Pt {
    row: usize,
    obs: Observable,
    value: f64,
    sd: Option<f64>,
}

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
struct RunKey {
    row: usize,
    effect: Option<(EffectName, u64)>,
    seed: u64,
    numerics: Option<(NumericalKnob, u64)>,
}

impl RunKey {
    fn of(r: &RunRequest) -> Self {
        RunKey {
            row: r.row,
            effect: r.effect.map(|e| (e.name, e.magnitude.to_bits())),
            seed: r.seed,
            numerics: r.numerics.map(|n| (n.knob, n.factor.to_bits())),
        }
    }
}

/// Per row: mean and sd over seeds of each observable (indexed as [`Observable::ALL`]).
type RowStats = [Option<(f64, f64)>; 4];

fn obs_index(o: Observable) -> usize {
    Observable::ALL.iter().position(|x| *x == o).unwrap_or(0)
}

/// An ensemble to simulate: rows x seeds with one setting.
struct Spec {
    rows: Vec<usize>,
    effect: Option<EffectSetting>,
    numerics: Option<NumericsChange>,
    seeds: Vec<u64>,
}

struct Runner<'a, S: Simulator + ?Sized> {
    sim: &'a mut S,
    data: &'a MeasuredData,
    observables: Vec<Observable>,
    cache: HashMap<RunKey, Observed>,
    runs: usize,
    by_stage: BTreeMap<LoopStage, usize>,
}

impl<S: Simulator + ?Sized> Runner<'_, S> {
    /// Simulate every spec in one batch; per spec, per row: the stats or the first failure.
    fn ensembles(
        &mut self,
        stage: LoopStage,
        specs: &[Spec],
        message: &str,
    ) -> Result<Vec<Vec<Result<RowStats, String>>>, LoopError> {
        let mut reqs = Vec::new();
        for sp in specs {
            for &row in &sp.rows {
                for &seed in &sp.seeds {
                    reqs.push(RunRequest {
                        row,
                        condition: self.data.rows[row].condition,
                        observables: self.observables.clone(),
                        effect: sp.effect,
                        seed,
                        numerics: sp.numerics,
                    });
                }
            }
        }
        let mut todo: Vec<RunRequest> = Vec::new();
        let mut queued: HashMap<RunKey, ()> = HashMap::new();
        for r in &reqs {
            let k = RunKey::of(r);
            if !self.cache.contains_key(&k) && queued.insert(k, ()).is_none() {
                todo.push(r.clone());
            }
        }
        let mut failures: HashMap<RunKey, String> = HashMap::new();
        if !todo.is_empty() {
            self.sim.progress(&LoopProgress {
                stage,
                runs_done: self.runs,
                batch: todo.len(),
                message,
            });
            let out = self.sim.simulate(&todo);
            if out.len() != todo.len() {
                return Err(LoopError::Simulator(format!(
                    "the simulator returned {} results for {} runs",
                    out.len(),
                    todo.len()
                )));
            }
            self.runs += todo.len();
            *self.by_stage.entry(stage).or_insert(0) += todo.len();
            // A failure's message, prefixed with the run it came from.
            let at = |r: &RunRequest, m: &str| {
                format!(
                    "row {} (line {}), seed {}: {m}",
                    r.row, self.data.rows[r.row].line, r.seed
                )
            };
            for (r, o) in todo.iter().zip(out) {
                let k = RunKey::of(r);
                match o {
                    Ok(obs) => {
                        if let Some(missing) = self
                            .observables
                            .iter()
                            .find(|x| obs.get(**x).is_none_or(|v| !v.is_finite()))
                        {
                            failures.insert(
                                k,
                                format!(
                                    "no finite {} at row {} (line {}), seed {}",
                                    missing.column(),
                                    r.row,
                                    self.data.rows[r.row].line,
                                    r.seed
                                ),
                            );
                        } else if let Some(why) = (r.effect.is_some() && r.numerics.is_none())
                            .then(|| self.sim.not_comparable(r))
                            .flatten()
                        {
                            failures.insert(k, at(r, &why));
                        } else {
                            self.cache.insert(k, obs);
                        }
                    }
                    Err(m) => {
                        failures.insert(k, at(r, &m));
                    }
                }
            }
        }
        let mut result = Vec::with_capacity(specs.len());
        let mut it = reqs.iter();
        for sp in specs {
            let mut per_row = Vec::with_capacity(sp.rows.len());
            for _ in &sp.rows {
                let mut vals: Vec<Observed> = Vec::with_capacity(sp.seeds.len());
                let mut fail: Option<String> = None;
                for _ in &sp.seeds {
                    let Some(r) = it.next() else {
                        return Err(LoopError::Simulator("internal: request bookkeeping".into()));
                    };
                    let k = RunKey::of(r);
                    match self.cache.get(&k) {
                        Some(o) => vals.push(*o),
                        None => {
                            if fail.is_none() {
                                fail = Some(
                                    failures
                                        .get(&k)
                                        .cloned()
                                        .unwrap_or_else(|| "run failed".into()),
                                );
                            }
                        }
                    }
                }
                per_row.push(match fail {
                    Some(m) => Err(m),
                    None => Ok(stats_of(&vals)),
                });
            }
            result.push(per_row);
        }
        Ok(result)
    }
}

fn stats_of(vals: &[Observed]) -> RowStats {
    let mut s: RowStats = [None; 4];
    for o in Observable::ALL {
        let v: Vec<f64> = vals.iter().filter_map(|x| x.get(o)).collect();
        if v.len() == vals.len() && !v.is_empty() {
            s[obs_index(o)] = Some(mean_sd(&v));
        }
    }
    s
}

/// Rows -> stats, from one ensemble's per-row results.
fn collect_rows(
    rows: &[usize],
    res: Vec<Result<RowStats, String>>,
) -> Result<HashMap<usize, RowStats>, String> {
    let mut m = HashMap::new();
    for (row, r) in rows.iter().zip(res) {
        m.insert(*row, r?);
    }
    Ok(m)
}

/// The between-seed scatter of each observable pooled over `rows` of every map in `stats`
/// ([`ScatterModel::pool`]); an observable without values there is left out.
fn pool_scatter(
    observables: &[Observable],
    rows: &[usize],
    stats: &[&HashMap<usize, RowStats>],
) -> Vec<(Observable, ScatterModel)> {
    let mut out = Vec::new();
    for &o in observables {
        let (means, sds): (Vec<f64>, Vec<f64>) = stats
            .iter()
            .flat_map(|st| {
                rows.iter()
                    .filter_map(|r| st.get(r).and_then(|s| s[obs_index(o)]))
            })
            .unzip();
        if !means.is_empty() {
            out.push((o, ScatterModel::pool(&means, &sds)));
        }
    }
    out
}

fn mean_at(stats: &HashMap<usize, RowStats>, p: &Pt) -> f64 {
    stats
        .get(&p.row)
        .and_then(|s| s[obs_index(p.obs)])
        .map(|x| x.0)
        .unwrap_or(f64::NAN)
}

/// The winning effect, its linearised amplitude, and the magnitudes already simulated.
type Winner = (Effect, f64, Vec<Known>);

/// Run the loop on `data` with `sim`.
pub fn run_loop<S: Simulator + ?Sized>(
    sim: &mut S,
    data: &MeasuredData,
    options: &LoopOptions,
) -> Result<LoopOutcome, LoopError> {
    sim.start_loop();
    let mut outcome = run_stages(sim, data, options)?;
    outcome.notes.extend(sim.notes());
    Ok(outcome)
}

/// The loop's stages, from the split to the held-out test ([`run_loop`]).
fn run_stages<S: Simulator + ?Sized>(
    sim: &mut S,
    data: &MeasuredData,
    options: &LoopOptions,
) -> Result<LoopOutcome, LoopError> {
    let start = Instant::now();
    check_options(options)?;
    if let Some(why) = sim.check_data(data) {
        return Err(LoopError::Data(why));
    }
    let opts = options.clone();
    let mut notes = Vec::new();
    if opts.seeds.len() < 3 {
        notes.push(format!(
            "only {} packing seeds: closing-the-loop.md asks for at least 3",
            opts.seeds.len()
        ));
    }
    let n_seeds = opts.seeds.len() as f64;
    let model_factor = (1.0 + 1.0 / n_seeds).sqrt();

    // Step 0: the split, before anything else.
    let sp = split(&data.conditions(), &opts.split).map_err(LoopError::Options)?;
    let pts: Vec<Pt> = data
        .rows
        .iter()
        .enumerate()
        .flat_map(|(row, r)| {
            r.values.iter().map(move |m| Pt {
                row,
                obs: m.observable,
                value: m.value,
                sd: m.sd,
            })
        })
        .collect();
    // Points without a stated sd weigh by the model's scatter alone: say so, per observable.
    let no_sd: Vec<&str> = pts
        .iter()
        .filter(|p| p.sd.is_none())
        .map(|p| p.obs.column())
        .collect();
    if !no_sd.is_empty() {
        let mut columns = no_sd.clone();
        columns.sort_unstable();
        columns.dedup();
        notes.push(format!(
            "no measured sd for {} at {} of {} points: their sigma is the model's scatter between packings alone, as if measured without error",
            columns.join(", "),
            no_sd.len(),
            pts.len()
        ));
    }
    let fit_idx: Vec<usize> = (0..pts.len())
        .filter(|&i| !sp.is_held_out(pts[i].row))
        .collect();
    let fit_rows = sp.fitted.clone();
    let observables = data.observables();

    let mut runner = Runner {
        sim,
        data,
        observables: observables.clone(),
        cache: HashMap::new(),
        runs: 0,
        by_stage: BTreeMap::new(),
    };

    // Steps 1 and 2 in one batch: the baseline on the fitted rows, and the numerical knobs
    // halved and doubled at the shallowest and deepest fitted rows.
    let knobs = runner.sim.numerical_knobs();
    let adequacy_rows = extreme_rows(data, &fit_rows);
    let adequacy_seeds: Vec<u64> =
        opts.seeds[..opts.adequacy_seeds.unwrap_or(opts.seeds.len())].to_vec();
    let mut specs = vec![Spec {
        rows: fit_rows.clone(),
        effect: None,
        numerics: None,
        seeds: opts.seeds.clone(),
    }];
    let mut knob_specs = Vec::new();
    for &knob in &knobs {
        for factor in [0.5, 2.0] {
            knob_specs.push(NumericsChange { knob, factor });
            specs.push(Spec {
                rows: adequacy_rows.clone(),
                effect: None,
                numerics: Some(NumericsChange { knob, factor }),
                seeds: adequacy_seeds.clone(),
            });
        }
    }
    let mut batch = runner.ensembles(LoopStage::Baseline, &specs, "baseline and adequacy")?;
    // Count the knob runs under adequacy.
    let knob_runs = knob_specs.len() * adequacy_rows.len() * adequacy_seeds.len();
    let knob_runs = knob_runs.min(*runner.by_stage.get(&LoopStage::Baseline).unwrap_or(&0));
    if knob_runs > 0 {
        *runner.by_stage.entry(LoopStage::Baseline).or_insert(0) -= knob_runs;
        *runner.by_stage.entry(LoopStage::Adequacy).or_insert(0) += knob_runs;
    }
    let knob_results: Vec<Vec<Result<RowStats, String>>> = batch.split_off(1);
    let base_fit = collect_rows(&fit_rows, batch.remove(0))
        .map_err(|m| LoopError::Simulator(format!("baseline run failed: {m}")))?;

    // Pooled scatter per observable, from the fitted rows only.
    let scatter = pool_scatter(&observables, &fit_rows, &[&base_fit]);
    let sd_model = |o: Observable, mean: f64| -> f64 {
        scatter
            .iter()
            .find(|(x, _)| *x == o)
            .map(|(_, s)| s.sd_at(mean))
            .unwrap_or(0.0)
    };
    let sigma_of = |p: &Pt, mean: f64| -> f64 {
        let m = sd_model(p.obs, mean) * model_factor;
        (p.sd.unwrap_or(0.0).powi(2) + m * m).sqrt()
    };

    let base_mean_fit: Vec<f64> = fit_idx
        .iter()
        .map(|&i| mean_at(&base_fit, &pts[i]))
        .collect();
    let sigma_fit: Vec<f64> = fit_idx
        .iter()
        .zip(&base_mean_fit)
        .map(|(&i, &m)| sigma_of(&pts[i], m))
        .collect();
    if let Some(k) = sigma_fit.iter().position(|s| !(*s > 0.0 && s.is_finite())) {
        let p = &pts[fit_idx[k]];
        return Err(LoopError::Data(format!(
            "no uncertainty at line {} ({}): the data give no sd and the model does not scatter between seeds",
            data.rows[p.row].line,
            p.obs.column()
        )));
    }
    let w_fit: Vec<f64> = sigma_fit.iter().map(|s| 1.0 / (s * s)).collect();
    let r_fit: Vec<f64> = fit_idx
        .iter()
        .zip(&base_mean_fit)
        .map(|(&i, m)| pts[i].value - m)
        .collect();
    let n_fit = fit_idx.len();
    let chi2_base = chi2(&r_fit, &w_fit);
    let dof_base = n_fit as f64 - opts.calibrated_parameters as f64;
    let chi2_before = Chi2Test::new(chi2_base, n_fit, dof_base, opts.gate_quantile);

    // Step 1's verdict.
    let mut adequacy = Adequacy {
        checked: !knob_specs.is_empty(),
        checks: Vec::new(),
        problem: false,
    };
    for (spec, res) in knob_specs.iter().zip(knob_results) {
        for (row, r) in adequacy_rows.iter().zip(res) {
            let not_comparable = adequacy_seeds.iter().find_map(|&seed| {
                runner.sim.not_comparable(&RunRequest {
                    row: *row,
                    condition: data.rows[*row].condition,
                    observables: observables.clone(),
                    effect: None,
                    seed,
                    numerics: Some(*spec),
                })
            });
            for &o in &observables {
                let Some((base, _)) = base_fit.get(row).and_then(|s| s[obs_index(o)]) else {
                    continue;
                };
                let noise =
                    sd_model(o, base) * (1.0 / adequacy_seeds.len() as f64 + 1.0 / n_seeds).sqrt();
                let (changed, z) = match &r {
                    Ok(s) => match s[obs_index(o)] {
                        Some((m, _)) => {
                            let z = if noise > 0.0 {
                                (m - base).abs() / noise
                            } else if m == base {
                                0.0
                            } else {
                                f64::INFINITY
                            };
                            (Some(m), Some(z))
                        }
                        None => (None, None),
                    },
                    Err(_) => (None, None),
                };
                let moved = not_comparable.is_none() && z.is_none_or(|z| z > opts.adequacy_z);
                adequacy.problem |= moved;
                adequacy.checks.push(AdequacyCheck {
                    knob: spec.knob,
                    factor: spec.factor,
                    row: *row,
                    observable: o,
                    base,
                    changed,
                    z,
                    moved,
                    not_comparable: not_comparable.clone(),
                });
            }
        }
    }
    if !adequacy.checked {
        notes.push(
            "numerical adequacy not checked: the simulator offers no knob to halve and double"
                .into(),
        );
    }

    // Signatures and the fit run on the first `trace_seeds` seeds; their responses are
    // differences from the baseline on those same seeds (common random numbers), added to
    // the all-seed baseline mean.
    let trace_seeds: Vec<u64> = opts.seeds[..opts.trace_seeds.unwrap_or(opts.seeds.len())].to_vec();
    let base_trace_mean_fit: Vec<f64> = if trace_seeds.len() == opts.seeds.len() {
        base_mean_fit.clone()
    } else {
        let spec = [Spec {
            rows: fit_rows.clone(),
            effect: None,
            numerics: None,
            seeds: trace_seeds.clone(),
        }];
        let mut r = runner.ensembles(LoopStage::Baseline, &spec, "baseline on the trace seeds")?;
        let stats = collect_rows(&fit_rows, r.pop().unwrap_or_default())
            .map_err(|m| LoopError::Simulator(format!("baseline run failed: {m}")))?;
        fit_idx.iter().map(|&i| mean_at(&stats, &pts[i])).collect()
    };
    // The null's draws: the error of the model's mean is the seeds' deviations from it,
    // correlated across the points (every row of a seed runs on that seed's beds), and the
    // data, counted as on one packing (as the weights count one packing's scatter in each
    // value, and as the fit's std does), carry one more such deviation. Each point's
    // standardised deviations (sum of squares 1) carry the correlation; the pooled one-run sd
    // times sqrt(1 + 1/n) their size, as in the weights. The measured sd stays independent.
    let n_s = opts.seeds.len();
    let sd_one: Vec<f64> = fit_idx
        .iter()
        .zip(&base_mean_fit)
        .map(|(&i, &m)| sd_model(pts[i].obs, m))
        .collect();
    let null_sd_independent: Vec<f64> = fit_idx.iter().map(|&i| pts[i].sd.unwrap_or(0.0)).collect();
    let per_seed: Option<Vec<Vec<f64>>> = opts
        .seeds
        .iter()
        .map(|&seed| {
            fit_idx
                .iter()
                .map(|&i| {
                    let p = &pts[i];
                    runner
                        .cache
                        .get(&RunKey {
                            row: p.row,
                            effect: None,
                            seed,
                            numerics: None,
                        })
                        .and_then(|o| o.get(p.obs))
                })
                .collect()
        })
        .collect();
    let null_modes: Vec<Vec<f64>> = match per_seed {
        Some(v) if n_s >= 2 => {
            let dev: Vec<Vec<f64>> = v
                .iter()
                .map(|y| y.iter().zip(&base_mean_fit).map(|(a, m)| a - m).collect())
                .collect();
            let ss: Vec<f64> = (0..fit_idx.len())
                .map(|k| dev.iter().map(|d| d[k] * d[k]).sum::<f64>())
                .collect();
            dev.iter()
                .map(|d| {
                    (0..fit_idx.len())
                        .map(|k| {
                            if ss[k] > 0.0 {
                                sd_one[k]
                                    * d[k]
                                    * ((1.0 + n_s as f64) / (ss[k] * n_s as f64)).sqrt()
                            } else {
                                0.0
                            }
                        })
                        .collect()
                })
                .collect()
        }
        _ => Vec::new(),
    };
    let st = State {
        pts: &pts,
        fit_idx: &fit_idx,
        split: sp.clone(),
        opts: &opts,
        w_fit: &w_fit,
        base_mean_fit: &base_mean_fit,
        base_trace_mean_fit: &base_trace_mean_fit,
        trace_seeds,
        null_sd_independent,
        null_modes,
    };

    let n_params = 1 + opts.calibrated_parameters;
    let mut outcome = LoopOutcome {
        verdict: Verdict::InsufficientData,
        reason: String::new(),
        effect: None,
        ranking: Vec::new(),
        skipped: Vec::new(),
        confounded_with: Vec::new(),
        split: sp.clone(),
        points: Vec::new(),
        error_before: empty_pair(),
        error_after: empty_pair(),
        candidate_error: None,
        chi2_before,
        chi2_after_fitted: None,
        chi2_held_out_before: None,
        chi2_held_out_after: None,
        null: None,
        margin: MarginSummary {
            required: opts.margin,
            observed: None,
            runner_up: None,
        },
        fit: None,
        adequacy,
        scatter: scatter.clone(),
        scatter_after: Vec::new(),
        effects_tried: Vec::new(),
        runs: 0,
        runs_by_stage: BTreeMap::new(),
        wall_time_s: 0.0,
        options: opts.clone(),
        notes,
    };

    let mut winner: Option<Winner> = None;
    if n_fit < n_params + 2 {
        outcome.verdict = Verdict::InsufficientData;
        outcome.reason = format!(
            "{n_fit} fitted points for {n_params} parameter(s) ({} calibrated on these data + 1 effect magnitude): at least {} are needed",
            opts.calibrated_parameters,
            n_params + 2
        );
    } else {
        // Step 3: trace.
        let shape = DataShape::of(
            &fit_rows
                .iter()
                .map(|&r| data.rows[r].condition)
                .collect::<Vec<_>>(),
            &observables,
            data.offset_stated(),
        );
        let wanted: Vec<EffectName> = opts
            .effects
            .clone()
            .unwrap_or_else(|| EffectName::ALL.to_vec());
        let mut applicable = Vec::new();
        for e in catalogue().into_iter().filter(|e| wanted.contains(&e.name)) {
            outcome.effects_tried.push(e.name);
            if !runner.sim.supports(e.name) {
                outcome.skipped.push(SkippedEffect {
                    name: e.name,
                    why: SkipReason::NotSupported,
                });
                continue;
            }
            match e.applicability(&shape) {
                Applicability::Applicable => applicable.push(even_without_lateral(e, &observables)),
                Applicability::NotApplicable { reason } => outcome.skipped.push(SkippedEffect {
                    name: e.name,
                    why: SkipReason::NotApplicable { reason },
                }),
            }
        }
        let sd_model_fit: Vec<f64> = fit_idx
            .iter()
            .zip(&base_mean_fit)
            .map(|(&i, &m)| sd_model(pts[i].obs, m))
            .collect();
        let cands = st.signatures(
            &mut runner,
            &applicable,
            &sd_model_fit,
            &mut outcome.skipped,
            &mut outcome.notes,
        )?;
        let trace = st.rank(&cands, &r_fit);
        outcome.null = trace.null.clone();
        outcome.ranking = trace.ranking.clone();
        outcome.margin.observed = trace.margin;
        outcome.margin.runner_up = trace.ranking.get(1).map(|r| r.name);

        let top_passes = trace.ranking.first().is_some_and(|t| t.passes_null);
        if !top_passes {
            if chi2_before.passes {
                outcome.verdict = Verdict::NothingToExplain;
                outcome.reason = format!(
                    "chi^2 {:.2} on {} points is below its {:.0}% quantile {:.2}, and no candidate beats the {:.0}th percentile of the best-of-{} null{}",
                    chi2_base,
                    n_fit,
                    100.0 * opts.gate_quantile,
                    chi2_before.quantile,
                    100.0 * opts.null_quantile,
                    trace.ranking.len(),
                    if outcome.adequacy.problem {
                        format!(
                            " (but halving or doubling a numerical knob moved the result by more than {} sds: the agreement may be numerical)",
                            opts.adequacy_z
                        )
                    } else {
                        String::new()
                    }
                );
            } else {
                outcome.verdict = Verdict::Unexplained;
                outcome.reason = format!(
                    "{}chi^2 {:.2} on {} points is above its {:.0}% quantile {:.2}, but no candidate effect beats the {:.0}th percentile of the best-of-{} null",
                    numerics_first(outcome.adequacy.problem, opts.adequacy_z),
                    chi2_base,
                    n_fit,
                    100.0 * opts.gate_quantile,
                    chi2_before.quantile,
                    100.0 * opts.null_quantile,
                    trace.ranking.len()
                );
            }
        } else if trace.margin.is_some_and(|m| m < opts.margin) {
            let top = &trace.ranking[0];
            let mut set = vec![top.name];
            for (k, r) in trace.ranking.iter().enumerate().skip(1) {
                // The runner-up is the tie the margin found, whether or not it beats the
                // null on its own; any later candidate that beats it and lies within the
                // margin is tied too.
                let within = top.score - r.score < opts.margin;
                let tied = within && (k == 1 || r.passes_null);
                if tied || r.cos_with_top.abs() > opts.confounded_cos {
                    set.push(r.name);
                }
            }
            outcome.confounded_with = set.clone();
            outcome.verdict = Verdict::Unexplained;
            outcome.reason = format!(
                "{} leads {} by {:.2} in leave-one-out score, less than the margin {:.2}: the data cannot tell {} apart",
                top.name,
                trace.ranking[1].name,
                trace.margin.unwrap_or(0.0),
                opts.margin,
                set.iter()
                    .map(|e| e.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        } else if outcome.adequacy.problem {
            outcome.verdict = Verdict::Unexplained;
            outcome.reason = format!(
                "{} would win, but halving or doubling a numerical knob moved the result by more than {} sds: a numerical problem first, not fitted as physics",
                trace.ranking[0].name, opts.adequacy_z
            );
        } else {
            let top = &trace.ranking[0];
            // A rival whose signature is nearly the winner's, beaten by the margin all the
            // same (its amplitude held by its valid range, say): named, not hidden.
            for r in trace.ranking.iter().skip(1) {
                if r.cos_with_top.abs() > opts.confounded_cos {
                    outcome.notes.push(format!(
                        "{}'s signature is nearly {}'s (|cos| {:.3} > {}), yet it scores {:.2} lower (the margin is {:.2}): the data's size, not its shape, tells them apart",
                        r.name,
                        top.name,
                        r.cos_with_top.abs(),
                        opts.confounded_cos,
                        top.score - r.score,
                        opts.margin
                    ));
                }
            }
            let cand = cands.iter().find(|c| c.effect.name == top.name);
            // The candidate's own range: narrowed below a magnitude whose runs failed.
            let eff = cand.map_or_else(|| top.name.effect(), |c| c.effect.clone());
            let mut known: Vec<Known> = cand.map(|c| c.known.clone()).unwrap_or_default();
            known.push((0.0, chi2_base, base_mean_fit.clone()));
            winner = Some((eff, top.amplitude, known));
        }
        outcome.runs = runner.runs;
    }

    // Step 4: fit the winner by re-simulation.
    let mut fitted: Option<(FitResult, f64)> = None;
    if let Some((eff, guess, known)) = winner {
        match st.fit(&mut runner, &eff, guess, known) {
            Ok(f) => {
                let conf = confidence(&outcome.ranking, outcome.null.as_ref().map(|n| n.threshold));
                let mut f = f;
                f.effect.confidence = conf;
                let n_trace = st.trace_seeds.len();
                if f.std_seed_jackknife.is_none() {
                    outcome.notes.push(format!(
                        "the fit's std has no packings' share (the jackknife over the trace seeds, \
                         which counts a bed that moves every point at once): {}; the stated std \
                         treats each point's packing scatter as its own and may be too small",
                        if n_trace < 2 {
                            "fewer than two trace seeds".to_string()
                        } else if n_trace < opts.seeds.len() {
                            format!("the fit ran on {n_trace} of the {} seeds", opts.seeds.len())
                        } else {
                            "a refit without a seed had no minimum".to_string()
                        }
                    ));
                } else if f.std_packings_lower_bound {
                    outcome.notes.push(
                        "the packings' std of the fit is a lower bound: a refit without one seed \
                         found its minimum on the edge of the magnitudes simulated"
                            .to_string(),
                    );
                }
                let m = f.effect.magnitude;
                fitted = Some((f, m));
            }
            Err(m) => {
                outcome.verdict = Verdict::Unexplained;
                outcome.reason = format!("{} won the ranking but its fit failed: {m}", eff.name);
            }
        }
    }

    // Steps 4-5: every point rerun (with the effect), and the held-out baseline.
    let all_rows: Vec<usize> = (0..data.rows.len()).collect();
    let mut specs = vec![Spec {
        rows: sp.held_out.clone(),
        effect: None,
        numerics: None,
        seeds: opts.seeds.clone(),
    }];
    if let Some((f, m)) = &fitted {
        specs.push(Spec {
            rows: all_rows.clone(),
            effect: Some(EffectSetting {
                name: f.effect.name,
                magnitude: *m,
            }),
            numerics: None,
            seeds: opts.seeds.clone(),
        });
    }
    let mut res = runner.ensembles(LoopStage::Rerun, &specs, "every point rerun")?;
    let after_res = if fitted.is_some() { res.pop() } else { None };
    // A held-out row whose base run failed cannot be tested: it leaves the acceptance test,
    // with a note, rather than ending a loop whose runs are all done.
    let mut base_all = base_fit.clone();
    let mut failed_held: Vec<usize> = Vec::new();
    for (&row, r) in sp.held_out.iter().zip(res.remove(0)) {
        match r {
            Ok(st) => {
                base_all.insert(row, st);
            }
            Err(m) => {
                failed_held.push(row);
                outcome.notes.push(format!(
                    "held-out line {}: the base run failed; the row is left out of the acceptance test ({m})",
                    data.rows[row].line
                ));
            }
        }
    }

    // A held-out row whose base run failed may fail with the effect too: it is out already.
    let after_res = after_res.map(|r| {
        let (rows, res): (Vec<usize>, Vec<_>) = all_rows
            .iter()
            .zip(r)
            .filter(|(row, r)| !(r.is_err() && failed_held.contains(row)))
            .map(|(row, r)| (*row, r))
            .unzip();
        (rows, res)
    });
    let after_all = match after_res {
        Some((rows, r)) => match collect_rows(&rows, r) {
            Ok(m) => Some(m),
            Err(m) => {
                outcome.verdict = Verdict::Unexplained;
                outcome.reason = format!("the rerun with the fitted effect failed: {m}");
                fitted = None;
                None
            }
        },
        None => None,
    };

    // The model's scatter where the fitted effect puts it, pooled (as the baseline's) over
    // the fitted rows of the rerun only: the held-out rows take no part in it.
    let scatter_after = after_all
        .as_ref()
        .map(|a| pool_scatter(&observables, &fit_rows, &[a]))
        .unwrap_or_default();
    let sigma_after_of = |p: &Pt, mean: f64| -> f64 {
        let m = scatter_after
            .iter()
            .find(|(x, _)| *x == p.obs)
            .map(|(_, s)| s.sd_at(mean))
            .unwrap_or_else(|| sd_model(p.obs, mean))
            * model_factor;
        (p.sd.unwrap_or(0.0).powi(2) + m * m).sqrt()
    };
    outcome.scatter_after = scatter_after.clone();

    // Points and errors.
    for p in pts.iter().filter(|p| !failed_held.contains(&p.row)) {
        let before = mean_at(&base_all, p);
        let after = after_all.as_ref().map(|a| mean_at(a, p));
        outcome.points.push(PointResult {
            row: p.row,
            line: data.rows[p.row].line,
            condition: data.rows[p.row].condition,
            observable: p.obs,
            held_out: sp.is_held_out(p.row),
            measured: p.value,
            sd_measured: p.sd,
            simulated_before: before,
            sd_model_before: sd_model(p.obs, before),
            sigma_before: sigma_of(p, before),
            simulated_after: after,
            sigma_after: after.map(|a| sigma_after_of(p, a)),
        });
    }
    let pr = &outcome.points;
    // Indices into the points, not into `pts`: those of failed held-out rows are not among
    // them. `held_chi`: the held-out points the chi^2 tests take.
    let fit_pr: Vec<usize> = (0..pr.len()).filter(|&i| !pr[i].held_out).collect();
    let held_pr: Vec<usize> = (0..pr.len()).filter(|&i| pr[i].held_out).collect();
    let errs = |idx: &[usize], after: bool| -> ErrorMetrics {
        let m: Vec<f64> = idx.iter().map(|&i| pr[i].measured).collect();
        let s: Vec<f64> = idx
            .iter()
            .map(|&i| {
                if after {
                    pr[i].simulated_after.unwrap_or(pr[i].simulated_before)
                } else {
                    pr[i].simulated_before
                }
            })
            .collect();
        let u: Vec<&str> = idx.iter().map(|&i| pr[i].observable.unit()).collect();
        error_metrics(&m, &s, &u)
    };
    let chi = |idx: &[usize], after: bool| -> f64 {
        idx.iter()
            .map(|&i| {
                let p = &pr[i];
                let (s, sig) = if after {
                    (
                        p.simulated_after.unwrap_or(f64::NAN),
                        p.sigma_after.unwrap_or(f64::NAN),
                    )
                } else {
                    (p.simulated_before, p.sigma_before)
                };
                ((p.measured - s) / sig).powi(2)
            })
            .sum()
    };
    outcome.error_before = ErrorPair {
        fitted: errs(&fit_pr, false),
        held_out: errs(&held_pr, false),
    };
    outcome.error_after = outcome.error_before.clone();
    // A held-out point with no uncertainty (no sd, and the model's pooled scatter there is
    // 0) has no place in a chi^2; the fitted points were checked for it before the ranking.
    let usable = |s: Option<f64>| s.is_none_or(|s| s > 0.0 && s.is_finite());
    let (held_chi, no_sigma): (Vec<usize>, Vec<usize>) = held_pr
        .iter()
        .partition(|&&i| usable(Some(pr[i].sigma_before)) && usable(pr[i].sigma_after));
    for &i in &no_sigma {
        outcome.notes.push(format!(
            "held-out line {} ({}): no uncertainty (no sd given, and the model does not scatter there): left out of the held-out chi^2",
            pr[i].line,
            pr[i].observable.column()
        ));
    }
    let n_held = held_chi.len();
    if n_held > 0 {
        outcome.chi2_held_out_before = Some(Chi2Test::new(
            chi(&held_chi, false),
            n_held,
            n_held as f64,
            opts.accept_quantile,
        ));
    }

    // Step 5: accept only if the held-out (and the fitted) chi^2 stay below their quantiles.
    if let Some((f, _)) = fitted {
        let cand = ErrorPair {
            fitted: errs(&fit_pr, true),
            held_out: errs(&held_pr, true),
        };
        let fit_test = Chi2Test::new(chi(&fit_pr, true), n_fit, f.dof, opts.accept_quantile);
        outcome.chi2_after_fitted = Some(fit_test);
        let held_test = (n_held > 0).then(|| {
            Chi2Test::new(
                chi(&held_chi, true),
                n_held,
                n_held as f64,
                opts.accept_quantile,
            )
        });
        outcome.chi2_held_out_after = held_test;
        let name = f.effect.name;
        // A bound inside the catalogue's range: 0 for an angle whose sign the data cannot
        // give, else one the signatures drew below failed runs.
        let (lo, hi) = name.effect().valid_range;
        let tol = 1e-9 * (hi - lo);
        let m = f.effect.magnitude;
        let edge_words = if m <= lo + tol || m >= hi - tol {
            "the valid range"
        } else if m.abs() <= tol {
            "its range, which starts at 0 (without a lateral force the data do not give the angle's sign)"
        } else {
            "its range, which ends below magnitudes whose runs failed (see the notes)"
        };
        // Each test the fit can fail gives its reason; the first that fails rejects it.
        let accepted: Result<Chi2Test, String> = match held_test {
            None if sp.held_out.is_empty() => Err(format!(
                "{name} was fitted, but no rows are held out: without the held-out test no effect is accepted"
            )),
            None => Err(format!(
                "{name} was fitted, but no held-out point could be tested (see the notes): without the held-out test no effect is accepted"
            )),
            Some(h) if f.at_bound => Err(format!(
                "{name} won the ranking, but its fit stops at the edge of {}, {:.4} [{}]: the minimum lies beyond the range, so neither the magnitude nor its sd is measured (held-out chi^2/n {:.3})",
                edge_words,
                f.effect.magnitude,
                f.effect.unit,
                h.value / h.n as f64
            )),
            Some(h)
                if f.effect.std.is_nan()
                    || f.effect.magnitude.abs() < MIN_MAGNITUDE_SDS * f.effect.std =>
            {
                Err(format!(
                    "{name} won the ranking, but its fitted magnitude {:.4} +- {:.4} [{}] lies within {MIN_MAGNITUDE_SDS} sds of absent (0): the fit does not show the effect (held-out chi^2/n {:.3})",
                    f.effect.magnitude,
                    f.effect.std,
                    f.effect.unit,
                    h.value / h.n as f64
                ))
            }
            Some(h) if !h.passes => Err(format!(
                "{name} fitted at {:.4} [{}], but the held-out chi^2/n {:.3} is above its {:.0}% quantile {:.3}",
                f.effect.magnitude,
                f.effect.unit,
                h.value / h.n as f64,
                100.0 * opts.accept_quantile,
                h.quantile / h.n as f64
            )),
            Some(h) if !fit_test.passes => Err(format!(
                "{name} explains part of the residual, but the fitted points' chi^2 {:.2} stays above its {:.0}% quantile {:.2} on {} dof (held-out chi^2/n {:.3})",
                fit_test.value,
                100.0 * opts.accept_quantile,
                fit_test.quantile,
                fit_test.dof,
                h.value / h.n as f64
            )),
            Some(h) => Ok(h),
        };
        match accepted {
            Err(reason) => {
                outcome.verdict = Verdict::Unexplained;
                outcome.reason = reason;
                outcome.candidate_error = Some(cand);
            }
            Ok(h) => {
                outcome.verdict = Verdict::Effect;
                outcome.reason = format!(
                    "{name} = {:.4} +- {:.4} [{}]: beats the best-of-{} null (p = {:.4}) and the runner-up by {}; held-out chi^2/n {:.3} below its {:.0}% quantile {:.3}",
                    f.effect.magnitude,
                    f.effect.std,
                    f.effect.unit,
                    outcome.null.as_ref().map(|n| n.candidates).unwrap_or(0),
                    outcome.ranking.first().map(|r| r.p_null).unwrap_or(1.0),
                    outcome
                        .margin
                        .observed
                        .map(|m| format!("{m:.2}"))
                        .unwrap_or_else(|| "default (no runner-up)".into()),
                    h.value / h.n as f64,
                    100.0 * opts.accept_quantile,
                    h.quantile / h.n as f64
                );
                outcome.effect = Some(f.effect.clone());
                outcome.error_after = cand;
            }
        }
        outcome.fit = Some(f);
    }
    outcome.runs = runner.runs;
    outcome.runs_by_stage = runner.by_stage.clone();
    outcome.wall_time_s = start.elapsed().as_secs_f64();
    Ok(outcome)
}

/// How many of its own sds a fitted magnitude must lie from absent (0) for the effect to be
/// accepted: a fit that cannot tell the effect from its absence has not shown it, whatever
/// the ranking's linearised amplitude said (an offset angle, even in its draft, can rank
/// on a draft deficit a negative angle seems to explain, then fit near 0).
pub const MIN_MAGNITUDE_SDS: f64 = 2.0;

/// An offset angle raises the draft and the vertical force whichever way the tool turns
/// (about as 1 / cos theta): only the lateral force, odd in it, tells its sign. Without a
/// lateral force in the data its magnitudes are those from 0 up (the probes' side), so a
/// negative linearised amplitude, a deficit no angle explains, ranks as none rather than as a
/// negative angle that a fit would then bring back to 0.
fn even_without_lateral(mut e: Effect, observables: &[Observable]) -> Effect {
    if e.name == EffectName::OffsetAngle && !observables.contains(&Observable::Lateral) {
        e.valid_range.0 = e.valid_range.0.max(0.0);
    }
    e
}

/// The start of a reason when the adequacy check flagged a numerical problem.
fn numerics_first(problem: bool, z: f64) -> String {
    if problem {
        format!(
            "halving or doubling a numerical knob moved the result by more than {z} sds (a numerical problem first); "
        )
    } else {
        String::new()
    }
}

fn empty_pair() -> ErrorPair {
    let e = error_metrics(&[], &[], &[]);
    ErrorPair {
        fitted: e.clone(),
        held_out: e,
    }
}

fn check_options(o: &LoopOptions) -> Result<(), LoopError> {
    let bad = |m: String| Err(LoopError::Options(m));
    if o.seeds.len() < 2 {
        return bad(format!(
            "seeds: {} given; at least 2 packing seeds are needed for the model's scatter (3 recommended)",
            o.seeds.len()
        ));
    }
    if let Some(k) = o.trace_seeds
        && (k == 0 || k > o.seeds.len())
    {
        return bad(format!(
            "trace_seeds: {k}; must be in 1..={} (the number of seeds)",
            o.seeds.len()
        ));
    }
    if let Some(k) = o.adequacy_seeds
        && (k == 0 || k > o.seeds.len())
    {
        return bad(format!(
            "adequacy_seeds: {k}; must be in 1..={} (the number of seeds)",
            o.seeds.len()
        ));
    }
    let mut s = o.seeds.clone();
    s.sort_unstable();
    s.dedup();
    if s.len() != o.seeds.len() {
        return bad("seeds: a seed is given twice".into());
    }
    for (name, v) in [
        ("null_quantile", o.null_quantile),
        ("gate_quantile", o.gate_quantile),
        ("accept_quantile", o.accept_quantile),
    ] {
        if !(v > 0.0 && v < 1.0) {
            return bad(format!("{name}: {v}; must be in (0, 1)"));
        }
    }
    if !(o.confounded_cos > 0.0 && o.confounded_cos <= 1.0) {
        return bad(format!(
            "confounded_cos: {}; must be in (0, 1]",
            o.confounded_cos
        ));
    }
    if !(o.margin >= 0.0 && o.margin.is_finite()) {
        return bad(format!("margin: {}; must be >= 0", o.margin));
    }
    if !(o.response_factor > 0.0 && o.response_factor.is_finite()) {
        return bad(format!(
            "response_factor: {}; must be > 0",
            o.response_factor
        ));
    }
    if o.adequacy_z.is_nan() || o.adequacy_z <= 0.0 {
        return bad(format!("adequacy_z: {}; must be > 0", o.adequacy_z));
    }
    if o.null_draws < 100 {
        return bad(format!("null_draws: {}; at least 100", o.null_draws));
    }
    if o.max_fit_evaluations < 3 {
        return bad(format!(
            "max_fit_evaluations: {}; at least 3 (a minimum and its curvature)",
            o.max_fit_evaluations
        ));
    }
    Ok(())
}

/// The shallowest and deepest fitted rows (one row when they coincide).
fn extreme_rows(data: &MeasuredData, fit_rows: &[usize]) -> Vec<usize> {
    let depth = |r: &usize| data.rows[*r].condition.depth.representative_m();
    let lo = fit_rows.iter().min_by(|a, b| depth(a).total_cmp(&depth(b)));
    let hi = fit_rows.iter().max_by(|a, b| depth(a).total_cmp(&depth(b)));
    let mut v: Vec<usize> = lo.into_iter().chain(hi).copied().collect();
    v.dedup();
    v
}

/// A candidate with its signature over the fitted points.
struct Candidate {
    effect: Effect,
    probes: [f64; 2],
    signature: Vec<f64>,
    response_ratio: f64,
    nonlinearity: f64,
    /// (magnitude, chi^2 over the fitted points, simulated means of the fitted points) at
    /// each probe magnitude, for the fit's start.
    known: Vec<Known>,
}

/// A magnitude already simulated: (magnitude, chi^2, simulated means of the fitted points).
type Known = (f64, f64, Vec<f64>);

struct Trace {
    ranking: Vec<RankedEffect>,
    null: Option<NullSummary>,
    margin: Option<f64>,
}

struct State<'a> {
    pts: &'a [Pt],
    fit_idx: &'a [usize],
    split: Split,
    opts: &'a LoopOptions,
    w_fit: &'a [f64],
    /// Baseline means over all seeds at the fitted points.
    base_mean_fit: &'a [f64],
    /// Baseline means over the trace seeds at the fitted points.
    base_trace_mean_fit: &'a [f64],
    /// Seeds of the signature and fit runs.
    trace_seeds: Vec<u64>,
    /// The null's draws: each point's independent sd (the measured sd) [point unit].
    null_sd_independent: Vec<f64>,
    /// The null's correlated part: one vector over the fitted points per seed, so that
    /// sum_s g_s m_s (g_s standard normal) has the error of the model's mean and of the data's
    /// one packing, correlated across the points as shared beds make them (empty: the
    /// independent draws of the weights' sigmas only).
    null_modes: Vec<Vec<f64>>,
}

impl State<'_> {
    fn fit_rows(&self) -> Vec<usize> {
        self.split.fitted.clone()
    }

    fn chi2_of(&self, stats: &HashMap<usize, RowStats>) -> (f64, Vec<f64>) {
        // The all-seed baseline plus the effect's response on the trace seeds.
        let means: Vec<f64> = self
            .fit_idx
            .iter()
            .zip(self.base_mean_fit.iter().zip(self.base_trace_mean_fit))
            .map(|(&i, (all, trace))| all + (mean_at(stats, &self.pts[i]) - trace))
            .collect();
        let c = self
            .fit_idx
            .iter()
            .zip(&means)
            .zip(self.w_fit)
            .map(|((&i, m), w)| w * (self.pts[i].value - m).powi(2))
            .sum();
        (c, means)
    }

    /// Step 3a: each candidate at two probe magnitudes on the fitted rows (the baseline's
    /// seeds); while the response stays below `response_factor` sds the upper probe is
    /// tripled and the old upper probe becomes the lower one (its runs reused), or, where
    /// tripling passes the valid range, the probes scale up to end there. A probe run that
    /// fails (an unstable run, or one the simulator says does not compare) is retried
    /// smaller, as often, the upper probe halfway from the largest that ran to the failure,
    /// and the effect's range (the ranking's, the fit's) then ends at that upper probe.
    fn signatures<S: Simulator + ?Sized>(
        &self,
        runner: &mut Runner<'_, S>,
        applicable: &[Effect],
        sd_model_fit: &[f64],
        skipped: &mut Vec<SkippedEffect>,
        notes: &mut Vec<String>,
    ) -> Result<Vec<Candidate>, LoopError> {
        let rows = self.fit_rows();
        let mut probes: Vec<[f64; 2]> = applicable.iter().map(|e| e.probes).collect();
        let mut pending: Vec<usize> = (0..applicable.len()).collect();
        // Per effect: where its range ends (the catalogue's end, or below a failed probe),
        // and the probe magnitudes whose runs succeeded.
        let mut cap: Vec<f64> = applicable.iter().map(|e| e.valid_range.1).collect();
        let mut ran_ok: Vec<Vec<f64>> = vec![Vec::new(); applicable.len()];
        let mut out: Vec<(usize, Candidate)> = Vec::new();
        for round in 0..=self.opts.probe_escalations {
            if pending.is_empty() {
                break;
            }
            let mut specs = Vec::new();
            for &k in &pending {
                for m in probes[k] {
                    specs.push(Spec {
                        rows: rows.clone(),
                        effect: Some(EffectSetting {
                            name: applicable[k].name,
                            magnitude: m,
                        }),
                        numerics: None,
                        seeds: self.trace_seeds.clone(),
                    });
                }
            }
            let mut res = runner
                .ensembles(LoopStage::Signatures, &specs, "signatures")?
                .into_iter();
            let mut next = Vec::new();
            for &k in &pending {
                let e = &applicable[k];
                let (r1, r2) = match (res.next(), res.next()) {
                    (Some(a), Some(b)) => (collect_rows(&rows, a), collect_rows(&rows, b)),
                    _ => {
                        return Err(LoopError::Simulator(
                            "internal: signature bookkeeping".into(),
                        ));
                    }
                };
                let [m1, m2] = probes[k];
                let (s1, s2) = match (r1, r2) {
                    (Ok(a), Ok(b)) => (a, b),
                    (r1, r2) => {
                        let lower_ok = r1.is_ok();
                        let (failed, m) = match (r1, r2) {
                            (Err(m), _) => (m1, m),
                            (_, Err(m)) => (m2, m),
                            _ => unreachable!("one of the probes failed"),
                        };
                        if lower_ok {
                            ran_ok[k].push(m1);
                        }
                        // The largest probe below the failure that ran.
                        let good = ran_ok[k]
                            .iter()
                            .copied()
                            .filter(|&g| g < failed)
                            .fold(f64::NAN, f64::max);
                        if round < self.opts.probe_escalations {
                            // Retried smaller: the upper probe halfway from the largest probe
                            // that ran (its runs in the memo) to the failure, or, where none
                            // ran, both below the failure; the range then ends at that upper
                            // probe, so neither a later probe nor the fit goes further.
                            probes[k] = if good.is_finite() {
                                [good, 0.5 * (good + failed)]
                            } else {
                                [0.25 * failed, 0.5 * failed]
                            };
                            cap[k] = cap[k].min(probes[k][1]);
                            notes.push(format!(
                                "{}: a signature run at {failed} [{}] failed ({m}); probed again at {} and {}, and its range now ends at {} (nothing at or beyond {failed} is run)",
                                e.name,
                                e.unit,
                                probes[k][0],
                                probes[k][1],
                                cap[k]
                            ));
                            next.push(k);
                        } else {
                            skipped.push(SkippedEffect {
                                name: e.name,
                                why: SkipReason::Failed { message: m },
                            });
                        }
                        continue;
                    }
                };
                let (c1, y1) = self.chi2_of(&s1);
                let (c2, y2) = self.chi2_of(&s2);
                let d1: Vec<f64> = y1
                    .iter()
                    .zip(self.base_mean_fit)
                    .map(|(y, b)| y - b)
                    .collect();
                let d2: Vec<f64> = y2
                    .iter()
                    .zip(self.base_mean_fit)
                    .map(|(y, b)| y - b)
                    .collect();
                let ratio = d2
                    .iter()
                    .zip(sd_model_fit)
                    .map(|(d, s)| {
                        if *s > 0.0 {
                            d.abs() / s
                        } else if *d != 0.0 {
                            f64::INFINITY
                        } else {
                            0.0
                        }
                    })
                    .fold(0.0, f64::max);
                if ratio >= self.opts.response_factor {
                    let den = m1 * m1 + m2 * m2;
                    let sig: Vec<f64> = d1
                        .iter()
                        .zip(&d2)
                        .map(|(a, b)| (m1 * a + m2 * b) / den)
                        .collect();
                    let u1: Vec<f64> = d1.iter().map(|d| d / m1).collect();
                    let u2: Vec<f64> = d2.iter().map(|d| d / m2).collect();
                    let diff: Vec<f64> = u1.iter().zip(&u2).map(|(a, b)| a - b).collect();
                    let nl = (chi2(&diff, self.w_fit) / chi2(&u2, self.w_fit).max(1e-300)).sqrt();
                    let mut effect = e.clone();
                    effect.valid_range.1 = cap[k];
                    out.push((
                        k,
                        Candidate {
                            effect,
                            probes: [m1, m2],
                            signature: sig,
                            response_ratio: ratio,
                            nonlinearity: nl,
                            known: vec![(m1, c1, y1.clone()), (m2, c2, y2.clone())],
                        },
                    ));
                } else {
                    ran_ok[k].extend([m1, m2]);
                    let hi = cap[k];
                    let can_grow = round < self.opts.probe_escalations && m2 < hi * (1.0 - 1e-9);
                    if can_grow {
                        // The upper probe tripled; the old upper probe, whose runs are in the
                        // memo, is the new lower one (no run repeated). Where tripling passes
                        // the valid range, the range's end and the old ratio instead: two
                        // probes crowded at the end would leave the fit nothing between.
                        probes[k] = if 3.0 * m2 <= hi {
                            [m2, 3.0 * m2]
                        } else {
                            [hi * m1 / m2, hi]
                        };
                        next.push(k);
                    } else {
                        skipped.push(SkippedEffect {
                            name: e.name,
                            why: SkipReason::NoResponse {
                                response_ratio: ratio,
                                probes: [m1, m2],
                            },
                        });
                    }
                }
            }
            pending = next;
        }
        out.sort_by_key(|(k, _)| *k);
        Ok(out.into_iter().map(|(_, c)| c).collect())
    }

    /// Step 3b: amplitudes, leave-one-out scores, the best-of-K null and the ranking.
    fn rank(&self, cands: &[Candidate], r: &[f64]) -> Trace {
        if cands.is_empty() {
            return Trace {
                ranking: Vec::new(),
                null: None,
                margin: None,
            };
        }
        let sigma: Vec<f64> = self.w_fit.iter().map(|w| 1.0 / w.sqrt()).collect();
        let sigs: Vec<(Vec<f64>, (f64, f64))> = cands
            .iter()
            .map(|c| (c.signature.clone(), c.effect.valid_range))
            .collect();
        // Independent draws, and draws correlated as the seeds' shared beds make the errors;
        // three seeds sample that correlation in two directions only (none elsewhere), so the
        // bar is the higher of the two at every quantile.
        let mut null =
            NullDistribution::simulate(&sigs, &sigma, self.opts.null_draws, self.opts.null_seed);
        if !self.null_modes.is_empty() {
            null = null.at_least(&NullDistribution::simulate_correlated(
                &sigs,
                self.w_fit,
                &self.null_sd_independent,
                &self.null_modes,
                self.opts.null_draws,
                self.opts.null_seed ^ 0xc0,
            ));
        }
        let threshold = null.quantile(self.opts.null_quantile);
        let mut ranked: Vec<(usize, RankedEffect)> = cands
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let score = loo_score(r, &c.signature, self.w_fit, c.effect.valid_range);
                let amplitude =
                    wls_amplitude(r, &c.signature, self.w_fit, c.effect.valid_range).unwrap_or(0.0);
                (
                    k,
                    RankedEffect {
                        name: c.effect.name,
                        unit: c.effect.unit,
                        score,
                        amplitude,
                        p_null: null.p_value(score),
                        passes_null: score > threshold,
                        probes: c.probes,
                        response_ratio: c.response_ratio,
                        nonlinearity: c.nonlinearity,
                        cos_with_top: 0.0,
                    },
                )
            })
            .collect();
        ranked.sort_by(|a, b| {
            b.1.score
                .total_cmp(&a.1.score)
                .then(a.1.name.cmp(&b.1.name))
        });
        let top_sig = &cands[ranked[0].0].signature;
        for (k, re) in &mut ranked {
            re.cos_with_top = weighted_cosine(top_sig, &cands[*k].signature, self.w_fit);
        }
        let margin = (ranked.len() >= 2).then(|| ranked[0].1.score - ranked[1].1.score);
        Trace {
            ranking: ranked.into_iter().map(|(_, r)| r).collect(),
            null: Some(NullSummary {
                candidates: cands.len(),
                draws: self.opts.null_draws,
                seed: self.opts.null_seed,
                quantile_p: self.opts.null_quantile,
                threshold,
            }),
            margin,
        }
    }

    /// One run's between-seed sd at each fitted point, pooled over all the fit's own runs
    /// (`stats`, one map per run; they lie around the fitted magnitude) and taken at the
    /// surrogate's means at `m`; None when the fit ran on fewer than two seeds or left no
    /// usable scatter.
    fn run_sd_at_fit(
        &self,
        observables: &[Observable],
        stats: &[HashMap<usize, RowStats>],
        evals: &[(FitEvaluation, Vec<f64>)],
        m: f64,
    ) -> Option<Vec<f64>> {
        if self.trace_seeds.len() < 2 || stats.is_empty() {
            return None;
        }
        let sg = Surrogate::fit(evals, m)?;
        let maps: Vec<&HashMap<usize, RowStats>> = stats.iter().collect();
        let scatter = pool_scatter(observables, &self.fit_rows(), &maps);
        let sd: Vec<f64> = self
            .fit_idx
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let p = &self.pts[i];
                scatter
                    .iter()
                    .find(|(o, _)| *o == p.obs)
                    .map(|(_, s)| s.sd_at(sg.mean(k, m)))
                    .unwrap_or(0.0)
            })
            .collect();
        sd.iter().all(|x| x.is_finite()).then_some(sd)
    }

    /// Step 4: the magnitude minimising chi^2 over the fitted points, by re-simulation.
    ///
    /// Every simulated magnitude (the baseline, the two probes and the fit's own runs) gives
    /// the means of the fitted points; a per-point quadratic in the magnitude, fitted by least
    /// squares to the magnitudes nearest the current estimate, is a smooth surrogate of the
    /// simulator whose chi^2 is minimised instead of the jagged chi^2 of single runs (a
    /// re-simulated packing scatters). The next run goes to the surrogate's minimum, then a
    /// step h either side of it (h = [`FIT_STEP_SIGMAS`] estimated stds, at most a quarter of
    /// the valid range), until the budget is spent or the minimum (a run within 0.3 h) and
    /// both sides (a run 0.5-1.5 h out, probes included) are covered. The std comes from the
    /// surrogate's curvature (delta chi^2 = 1),
    /// inflated by sqrt(chi^2/dof) when above 1, or from a parametric bootstrap of the data
    /// and the simulated means ([`bootstrap_std`]) when that is larger. The runs are placed
    /// with the baseline's weights; the final minimum, its chi^2 and its std use the weights
    /// at the fit ([`State::run_sd_at_fit`]).
    fn fit<S: Simulator + ?Sized>(
        &self,
        runner: &mut Runner<'_, S>,
        effect: &Effect,
        guess: f64,
        known: Vec<Known>,
    ) -> Result<FitResult, String> {
        let (lo, hi) = effect.valid_range;
        let width = hi - lo;
        let rows = self.fit_rows();
        let mut evals: Vec<(FitEvaluation, Vec<f64>)> = known
            .into_iter()
            .map(|(m, c, y)| {
                (
                    FitEvaluation {
                        magnitude: m,
                        chi2: c,
                        fit_run: false,
                    },
                    y,
                )
            })
            .collect();
        let budget = self.opts.max_fit_evaluations;
        let observables = runner.observables.clone();
        let mut used = 0usize;
        // Each fit run's per-row stats over the trace seeds, for the scatter at the fit.
        let mut fit_stats: Vec<HashMap<usize, RowStats>> = Vec::new();
        let mut eval = |m: f64,
                        evals: &mut Vec<(FitEvaluation, Vec<f64>)>,
                        used: &mut usize,
                        fit_stats: &mut Vec<HashMap<usize, RowStats>>|
         -> Result<(), String> {
            let spec = [Spec {
                rows: rows.clone(),
                effect: Some(EffectSetting {
                    name: effect.name,
                    magnitude: m,
                }),
                numerics: None,
                seeds: self.trace_seeds.clone(),
            }];
            let res = runner
                .ensembles(LoopStage::Fit, &spec, "fit")
                .map_err(|e| e.to_string())?
                .pop()
                .ok_or("internal: fit bookkeeping")?;
            let stats = collect_rows(&rows, res)?;
            let (c, y) = self.chi2_of(&stats);
            fit_stats.push(stats);
            *used += 1;
            evals.push((
                FitEvaluation {
                    magnitude: m,
                    chi2: c,
                    fit_run: true,
                },
                y,
            ));
            Ok(())
        };
        let yd: Vec<f64> = self.fit_idx.iter().map(|&i| self.pts[i].value).collect();
        let estimate = |evals: &[(FitEvaluation, Vec<f64>)], centre: f64, w: &[f64]| {
            Surrogate::fit(evals, centre).and_then(|sg| sg.minimum(&yd, w, lo, hi))
        };
        let guess = guess.clamp(lo, hi);
        let mut centre = guess;
        while used < budget {
            let searched = centre;
            let Some((m_hat, _, sd)) = estimate(&evals, centre, self.w_fit) else {
                // No surrogate yet (fewer than two magnitudes): run the linearised guess.
                if evals
                    .iter()
                    .any(|(e, _)| (e.magnitude - centre).abs() <= 1e-9 * width)
                {
                    break;
                }
                eval(centre, &mut evals, &mut used, &mut fit_stats)?;
                continue;
            };
            centre = m_hat;
            let h = (FIT_STEP_SIGMAS * sd).clamp(1e-4 * width, 0.25 * width);
            let covered = |a: f64, b: f64| {
                evals.iter().any(|(e, _)| {
                    e.magnitude >= a.min(b) - 1e-12 && e.magnitude <= a.max(b) + 1e-12
                })
            };
            // A minimum on the edge of the window the surrogate is searched in lies beyond
            // the magnitudes run so far: go to the linearised guess when that lies further
            // out (rather than a quarter of the span at a time), else to the edge.
            let edge = Surrogate::fit(&evals, searched).and_then(|sg| sg.edge_of(m_hat, lo, hi));
            let jump = match edge {
                Some(Edge::High) if guess > m_hat => Some(guess),
                Some(Edge::Low) if guess < m_hat => Some(guess),
                _ => None,
            }
            .filter(|&g| !covered(g - 0.3 * h, g + 0.3 * h));
            let next = if let Some(g) = jump {
                Some(g)
            } else if !covered(m_hat - 0.3 * h, m_hat + 0.3 * h) {
                Some(m_hat)
            } else if m_hat - h >= lo && !covered(m_hat - 1.5 * h, m_hat - 0.5 * h) {
                Some(m_hat - h)
            } else if m_hat + h <= hi && !covered(m_hat + 0.5 * h, m_hat + 1.5 * h) {
                Some(m_hat + h)
            } else {
                None
            };
            match next {
                Some(m) => eval(m.clamp(lo, hi), &mut evals, &mut used, &mut fit_stats)?,
                None => break,
            }
        }
        let seen = |evals: &[(FitEvaluation, Vec<f64>)]| {
            let mut v: Vec<&FitEvaluation> = evals.iter().map(|(e, _)| e).collect();
            v.sort_by(|a, b| a.magnitude.total_cmp(&b.magnitude));
            v.iter()
                .map(|e| format!("{:.4} -> {:.2}", e.magnitude, e.chi2))
                .collect::<Vec<_>>()
                .join(", ")
        };
        // The weights at the fit: the model's scatter where the effect is on can differ from
        // the baseline's (a rolling resistance that stiffens the soil also makes its failure
        // burstier), so it is pooled afresh from the fit runs' own between-seed sds.
        // sigma^2 = sd_meas^2 + sd_run^2 (1 + 1/k): one packing's scatter in the measured
        // value and that of the fit's means, over its k trace seeds.
        let mf2 = 1.0 + 1.0 / self.trace_seeds.len().max(1) as f64;
        let sd_meas: Vec<f64> = self
            .fit_idx
            .iter()
            .map(|&i| self.pts[i].sd.unwrap_or(0.0))
            .collect();
        let at_fit: Option<(Vec<f64>, Vec<f64>)> = estimate(&evals, centre, self.w_fit)
            .and_then(|(m0, _, _)| self.run_sd_at_fit(&observables, &fit_stats, &evals, m0))
            .map(|sd_run| {
                let w: Vec<f64> = sd_meas
                    .iter()
                    .zip(&sd_run)
                    .map(|(a, b)| 1.0 / (a * a + b * b * mf2))
                    .collect();
                (w, sd_run)
            })
            .filter(|(w, _)| w.iter().all(|x: &f64| x.is_finite() && *x > 0.0));
        let (w_at_fit, sd_run) = match at_fit {
            Some((w, sd)) => (Some(w), sd),
            // The baseline's: sigma^2 = sd_meas^2 + sd_run^2 (1 + 1/n), n every seed.
            None => {
                let mf2_base = 1.0 + 1.0 / self.opts.seeds.len().max(1) as f64;
                (
                    None,
                    self.w_fit
                        .iter()
                        .zip(&sd_meas)
                        .map(|(w, a)| ((1.0 / w - a * a).max(0.0) / mf2_base).sqrt())
                        .collect::<Vec<f64>>(),
                )
            }
        };
        let w: &[f64] = w_at_fit.as_deref().unwrap_or(self.w_fit);
        if w_at_fit.is_some() {
            for (e, y) in evals.iter_mut() {
                let r: Vec<f64> = yd.iter().zip(y.iter()).map(|(v, m)| v - m).collect();
                e.chi2 = chi2(&r, w);
            }
        }
        let Some((m_hat, chi2_min, _)) = estimate(&evals, centre, w) else {
            return Err(format!(
                "chi^2 has no minimum near {centre:.4} [{}] within the valid range [{lo}, {hi}] (magnitude -> chi^2: {})",
                effect.unit,
                seen(&evals)
            ));
        };
        let on_edge = Surrogate::fit(&evals, centre).and_then(|sg| sg.edge_of(m_hat, lo, hi));
        if on_edge.is_some() {
            return Err(format!(
                "the fit did not converge: chi^2 still falls at {m_hat:.4} [{}], beyond the \
                 magnitudes simulated after {used} fit runs of {budget} (magnitude -> chi^2: \
                 {}); the effect may lie further out than the runs reached",
                effect.unit,
                seen(&evals)
            ));
        }
        let sg = Surrogate::fit(&evals, m_hat).ok_or("internal: surrogate lost")?;
        let curvature = sg.curvature(&yd, w, m_hat, width);
        if !(curvature.is_finite() && curvature > 0.0) {
            return Err(format!(
                "chi^2 has no minimum near {m_hat:.4} [{}] within the valid range [{lo}, {hi}] (magnitude -> chi^2: {})",
                effect.unit,
                seen(&evals)
            ));
        }
        let dof =
            (self.fit_idx.len() as f64 - 1.0 - self.opts.calibrated_parameters as f64).max(1.0);
        let inflation = (chi2_min / dof).sqrt().max(1.0);
        // The measured points scatter by sd_meas and one packing's sd_run; each simulated
        // magnitude's means (a fresh chaotic realisation on the trace seeds) by
        // sd_run / sqrt(trace seeds).
        let n_trace = self.trace_seeds.len().max(1) as f64;
        let sd_data: Vec<f64> = sd_meas
            .iter()
            .zip(&sd_run)
            .map(|(a, b)| (a * a + b * b).sqrt())
            .collect();
        let sd_mean: Vec<f64> = sd_run.iter().map(|b| b / n_trace.sqrt()).collect();
        let std_bootstrap = bootstrap_std(
            &evals,
            &yd,
            w,
            &sd_data,
            &sd_mean,
            m_hat,
            (lo, hi),
            self.opts.null_seed ^ 0xb007,
        );
        // The packings, correlated across the points: a bed stiffer than the average raises
        // every point at once, which draws of independent points average away. A jackknife
        // over the trace seeds gives what the fit's seeds do to the magnitude; the measured
        // data, counted as on one packing (as the weights count one packing's scatter in each
        // value), carry n_trace times that variance. With the measured sds' own share (a
        // bootstrap of those alone), it bounds the stated std from below.
        let jackknife =
            self.seed_jackknife(&runner.cache, effect.name, &evals, &yd, w, m_hat, (lo, hi));
        let std_seed_jackknife = jackknife.map(|j| j.0);
        let std_packings_lower_bound = jackknife.is_some_and(|j| j.1);
        let std_packings = std_seed_jackknife.map(|j| {
            let zeros = vec![0.0; yd.len()];
            let std_measured = bootstrap_std(
                &evals,
                &yd,
                w,
                &sd_meas,
                &zeros,
                m_hat,
                (lo, hi),
                self.opts.null_seed ^ 0x5eed,
            );
            (std_measured.unwrap_or(0.0).powi(2) + (1.0 + n_trace) * j * j).sqrt()
        });
        let std = (inflation * (1.0 / curvature.sqrt()).max(std_bootstrap.unwrap_or(0.0)))
            .max(std_packings.unwrap_or(0.0));
        let at_bound = m_hat <= lo + 1e-9 * width || m_hat >= hi - 1e-9 * width;
        let mut evaluations: Vec<FitEvaluation> = evals.into_iter().map(|(e, _)| e).collect();
        evaluations.sort_by(|a, b| a.magnitude.total_cmp(&b.magnitude));
        Ok(FitResult {
            effect: FittedEffect {
                name: effect.name,
                magnitude: m_hat,
                unit: effect.unit,
                std,
                confidence: 0.0,
            },
            evaluations,
            chi2_min,
            dof,
            curvature,
            inflation,
            std_bootstrap,
            std_seed_jackknife,
            std_packings,
            std_packings_lower_bound,
            at_bound,
        })
    }

    /// The jackknife std of the fitted magnitude over the trace seeds: each seed left out in
    /// turn from every evaluation's means (and from the baseline's), the surrogate refitted
    /// near `centre` and its minimum found again; sqrt((n - 1) / n sum (m_k - mean)^2), and
    /// whether a refit's minimum lay on its search window's edge (then a lower bound). None
    /// with fewer than two trace seeds, with fewer trace seeds than seeds (the seeds outside
    /// them weigh in the baseline alone, and the (1 + n) factor of [`State::fit`] would not
    /// hold), a run missing from `cache`, or a refit without a minimum.
    #[allow(clippy::too_many_arguments)]
    fn seed_jackknife(
        &self,
        cache: &HashMap<RunKey, Observed>,
        name: EffectName,
        evals: &[(FitEvaluation, Vec<f64>)],
        yd: &[f64],
        w: &[f64],
        centre: f64,
        range: (f64, f64),
    ) -> Option<(f64, bool)> {
        let trace = &self.trace_seeds;
        if trace.len() < 2 || trace.len() < self.opts.seeds.len() {
            return None;
        }
        // Mean over `seeds` but `out` of every fitted point, with `effect`.
        let means = |effect: Option<(EffectName, u64)>, seeds: &[u64], out: u64| {
            let kept: Vec<u64> = seeds.iter().copied().filter(|s| *s != out).collect();
            self.fit_idx
                .iter()
                .map(|&i| {
                    let p = &self.pts[i];
                    let mut sum = 0.0;
                    for &seed in &kept {
                        let key = RunKey {
                            row: p.row,
                            effect,
                            seed,
                            numerics: None,
                        };
                        sum += cache.get(&key)?.get(p.obs)?;
                    }
                    (!kept.is_empty()).then(|| sum / kept.len() as f64)
                })
                .collect::<Option<Vec<f64>>>()
        };
        let mut found = Vec::with_capacity(trace.len());
        let mut on_edge = false;
        for &out in trace {
            // The trace seeds are every seed here, so `chi2_of`'s all-seed baseline plus the
            // response on the trace seeds is each evaluation's own mean.
            let mut ev = Vec::with_capacity(evals.len());
            for (e, _) in evals {
                // The baseline's evaluation: magnitude 0, not a fit run.
                let effect =
                    (e.fit_run || e.magnitude != 0.0).then(|| (name, e.magnitude.to_bits()));
                ev.push((*e, means(effect, trace, out)?));
            }
            let sg = Surrogate::fit(&ev, centre)?;
            let (m, _, _) = sg.minimum(yd, w, range.0, range.1)?;
            on_edge |= sg.edge_of(m, range.0, range.1).is_some();
            found.push(m);
        }
        let n = found.len() as f64;
        let mean = found.iter().sum::<f64>() / n;
        let sd = ((n - 1.0) / n * found.iter().map(|m| (m - mean).powi(2)).sum::<f64>()).sqrt();
        Some((sd, on_edge))
    }
}

/// How far from the surrogate's minimum the fit's side runs go, in the minimum's std from
/// the surrogate's curvature: two, so that on each side some run (a probe counts) lies one
/// to three stds out and the stated 2-sigma interval is bracketed by runs. With one (a run
/// half a std to a std and a half out), on runs whose means scatter afresh at every
/// magnitude (a DEM run's chaos) and a response that bends, the truth fell outside 2 stated
/// sigmas more often than it should (`the_fit_follows_a_bending_response_through_chaotic_runs`,
/// tests/loop_core.rs).
const FIT_STEP_SIGMAS: f64 = 2.0;

/// Draws of the parametric bootstrap of the fit.
const BOOTSTRAP_DRAWS: usize = 200;

/// The fit's std by parametric bootstrap: the measured values `yd` redrawn with sds
/// `sd_data` and every evaluation's means with `sd_mean`, the surrogate refitted and its
/// minimum found again, [`BOOTSTRAP_DRAWS`] times from `seed`; half the central 68% range
/// of those minima. It widens the std where the chi^2 is flat against the noise of the
/// simulated means, which a curvature read off one noisy surrogate can miss. Each minimum is
/// sought where the surrogate holds (its span widened by a quarter each way, inside the
/// valid range), so where many draws end on that window's edge the figure is a lower
/// bound. None when fewer than half the draws find a minimum.
#[allow(clippy::too_many_arguments)]
fn bootstrap_std(
    evals: &[(FitEvaluation, Vec<f64>)],
    yd: &[f64],
    w: &[f64],
    sd_data: &[f64],
    sd_mean: &[f64],
    centre: f64,
    (lo, hi): (f64, f64),
    seed: u64,
) -> Option<f64> {
    let mut rng = crate::scenario::rng::Rng::new(seed);
    let mut found = Vec::with_capacity(BOOTSTRAP_DRAWS);
    for _ in 0..BOOTSTRAP_DRAWS {
        let y: Vec<f64> = yd
            .iter()
            .zip(sd_data)
            .map(|(v, s)| v + s * gaussian(&mut rng))
            .collect();
        let ev: Vec<(FitEvaluation, Vec<f64>)> = evals
            .iter()
            .map(|(e, means)| {
                let m = means
                    .iter()
                    .zip(sd_mean)
                    .map(|(x, s)| x + s * gaussian(&mut rng))
                    .collect();
                (*e, m)
            })
            .collect();
        if let Some((m, _, _)) =
            Surrogate::fit(&ev, centre).and_then(|sg| sg.minimum(&y, w, lo, hi))
        {
            found.push(m);
        }
    }
    if found.len() * 2 < BOOTSTRAP_DRAWS {
        return None;
    }
    found.sort_by(f64::total_cmp);
    Some(0.5 * (quantile_sorted(&found, 0.841_344_7) - quantile_sorted(&found, 0.158_655_3)))
}

/// The fit's surrogate: per fitted point, the simulated mean as a polynomial in the magnitude
/// (quadratic with three or more distinct magnitudes, linear with two), fitted by least
/// squares to the (at most [`Surrogate::NEAREST`]) simulated magnitudes nearest a centre.
struct Surrogate {
    /// Per point: coefficients of 1, m, m^2.
    coef: Vec<[f64; 3]>,
    /// The range of magnitudes it was fitted on.
    span: (f64, f64),
}

/// Which edge of its search window a surrogate's minimum lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Edge {
    Low,
    High,
}

impl Surrogate {
    /// Magnitudes a surrogate is fitted on at most.
    const NEAREST: usize = 8;

    /// The window [`Surrogate::minimum`] searches: the span fitted on, widened by a quarter
    /// of it each way, inside the valid range.
    fn window(&self, lo: f64, hi: f64) -> (f64, f64) {
        let span = self.span.1 - self.span.0;
        (
            (self.span.0 - 0.25 * span).max(lo),
            (self.span.1 + 0.25 * span).min(hi),
        )
    }

    /// Whether `m` lies on an edge of the search window that is not an end of the valid
    /// range [lo, hi] (there the minimum is the range's, reported as at its bound).
    fn edge_of(&self, m: f64, lo: f64, hi: f64) -> Option<Edge> {
        let (a, b) = self.window(lo, hi);
        let tol = 1e-6 * (b - a).max(f64::MIN_POSITIVE);
        let tol_range = 1e-9 * (hi - lo);
        if m >= b - tol && b < hi - tol_range {
            Some(Edge::High)
        } else if m <= a + tol && a > lo + tol_range {
            Some(Edge::Low)
        } else {
            None
        }
    }

    fn fit(evals: &[(FitEvaluation, Vec<f64>)], centre: f64) -> Option<Surrogate> {
        let mut near: Vec<&(FitEvaluation, Vec<f64>)> = evals.iter().collect();
        near.sort_by(|a, b| {
            (a.0.magnitude - centre)
                .abs()
                .total_cmp(&(b.0.magnitude - centre).abs())
        });
        near.truncate(Self::NEAREST);
        let mut ms: Vec<f64> = near.iter().map(|e| e.0.magnitude).collect();
        ms.sort_by(f64::total_cmp);
        ms.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * (1.0 + b.abs()));
        if ms.len() < 2 {
            return None;
        }
        let span = (ms[0], ms[ms.len() - 1]);
        let order = if ms.len() >= 3 { 3 } else { 2 };
        // Scale the magnitude to [-1, 1] over the span for a well-conditioned system.
        let mid = 0.5 * (span.0 + span.1);
        let half = 0.5 * (span.1 - span.0);
        let n_pts = near[0].1.len();
        let mut ata = [[0.0; 3]; 3];
        for e in &near {
            let t = (e.0.magnitude - mid) / half;
            let b = [1.0, t, t * t];
            for r in 0..order {
                for c in 0..order {
                    ata[r][c] += b[r] * b[c];
                }
            }
        }
        let mut coef = Vec::with_capacity(n_pts);
        for i in 0..n_pts {
            let mut atb = [0.0; 3];
            for e in &near {
                let t = (e.0.magnitude - mid) / half;
                let b = [1.0, t, t * t];
                for r in 0..order {
                    atb[r] += b[r] * e.1[i];
                }
            }
            let x = solve_small(&ata, &atb, order)?;
            // Back to powers of m: y = x0 + x1 t + x2 t^2, t = (m - mid) / half.
            let (a, b, c) = (x[0], x[1] / half, x[2] / (half * half));
            coef.push([a - b * mid + c * mid * mid, b - 2.0 * c * mid, c]);
        }
        Some(Surrogate { coef, span })
    }

    /// chi^2 of the surrogate's means at magnitude `m` against the fitted points.
    fn chi2(&self, yd: &[f64], w: &[f64], m: f64) -> f64 {
        yd.iter()
            .zip(w)
            .enumerate()
            .map(|(k, (v, w))| w * (v - self.mean(k, m)).powi(2))
            .sum()
    }

    /// (magnitude, chi^2, std from the curvature) of the surrogate's minimum over the span it
    /// was fitted on, widened by a quarter of it each way, inside the valid range.
    fn minimum(&self, yd: &[f64], w: &[f64], lo: f64, hi: f64) -> Option<(f64, f64, f64)> {
        let (a, b) = self.window(lo, hi);
        if b.partial_cmp(&a) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        const GRID: usize = 400;
        let mut best = (a, f64::INFINITY);
        for k in 0..=GRID {
            let m = a + (b - a) * k as f64 / GRID as f64;
            let c = self.chi2(yd, w, m);
            if c < best.1 {
                best = (m, c);
            }
        }
        // Golden-section refinement inside the neighbouring grid cells.
        let step = (b - a) / GRID as f64;
        let (mut x0, mut x1) = ((best.0 - step).max(a), (best.0 + step).min(b));
        let g = 0.618_033_988_749_895;
        for _ in 0..60 {
            let (p, q) = (x1 - g * (x1 - x0), x0 + g * (x1 - x0));
            if self.chi2(yd, w, p) < self.chi2(yd, w, q) {
                x1 = q;
            } else {
                x0 = p;
            }
        }
        let golden = 0.5 * (x0 + x1);
        let at_golden = self.chi2(yd, w, golden);
        let (m, c) = if at_golden <= best.1 {
            (golden, at_golden)
        } else {
            best
        };
        let curv = self.curvature(yd, w, m, hi - lo);
        let sd = if curv > 0.0 {
            1.0 / curv.sqrt()
        } else {
            0.05 * (hi - lo)
        };
        c.is_finite().then_some((m, c, sd))
    }

    /// Half the second derivative of the surrogate's chi^2 at `m` (the m^2 coefficient of
    /// its local parabola) [1/unit^2].
    fn curvature(&self, yd: &[f64], w: &[f64], m: f64, width: f64) -> f64 {
        let d = 1e-4 * width.max(f64::MIN_POSITIVE);
        (self.chi2(yd, w, m + d) - 2.0 * self.chi2(yd, w, m) + self.chi2(yd, w, m - d))
            / (2.0 * d * d)
    }

    /// The surrogate's mean of fitted point `k` at magnitude `m`.
    fn mean(&self, k: usize, m: f64) -> f64 {
        let c = &self.coef[k];
        c[0] + c[1] * m + c[2] * m * m
    }
}

/// Solve the leading `n` x `n` block of `a x = b` (n <= 3) by Gaussian elimination with
/// partial pivoting; None when singular.
fn solve_small(a: &[[f64; 3]; 3], b: &[f64; 3], n: usize) -> Option<[f64; 3]> {
    let mut m = [[0.0; 4]; 3];
    for r in 0..n {
        m[r][..n].copy_from_slice(&a[r][..n]);
        m[r][3] = b[r];
    }
    for col in 0..n {
        let piv = (col..n).max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))?;
        if m[piv][col].abs() < 1e-300 {
            return None;
        }
        m.swap(col, piv);
        let pivot_row = m[col];
        for (r, row) in m.iter_mut().enumerate().take(n) {
            if r != col {
                let f = row[col] / pivot_row[col];
                for (x, p) in row.iter_mut().zip(&pivot_row).skip(col) {
                    *x -= f * p;
                }
            }
        }
    }
    let mut x = [0.0; 3];
    for r in 0..n {
        x[r] = m[r][3] / m[r][r];
    }
    Some(x)
}

/// The winner's relative likelihood among the ranked candidates and the null: with scores S_k
/// (leave-one-out chi^2 reductions, so S/2 is a log-likelihood ratio) and the null's bar T,
/// exp(S_top/2) / (exp(T/2) + sum_k exp(S_k/2)).
pub fn confidence(ranking: &[RankedEffect], null_threshold: Option<f64>) -> f64 {
    let Some(top) = ranking.first() else {
        return 0.0;
    };
    let logits: Vec<f64> = ranking
        .iter()
        .map(|r| 0.5 * r.score)
        .chain(null_threshold.map(|t| 0.5 * t))
        .collect();
    let mx = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = logits.iter().map(|l| (l - mx).exp()).sum();
    (0.5 * top.score - mx).exp() / sum
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Simulated magnitudes with the means of the fitted points.
    type Evals = Vec<(FitEvaluation, Vec<f64>)>;

    /// Points whose mean is a_i + b_i m exactly, simulated at `ms`, measured at m = 1 with
    /// sd 0.5 each: (evaluations, measured values, weights, slopes).
    fn linear_case(ms: &[f64]) -> (Evals, Vec<f64>, Vec<f64>, Vec<f64>) {
        let n = 12;
        let a: Vec<f64> = (0..n).map(|i| 10.0 + i as f64).collect();
        let b: Vec<f64> = (0..n).map(|i| 2.0 + 0.1 * i as f64).collect();
        let evals = ms
            .iter()
            .map(|&m| {
                (
                    FitEvaluation {
                        magnitude: m,
                        chi2: 0.0,
                        fit_run: true,
                    },
                    a.iter().zip(&b).map(|(a, b)| a + b * m).collect(),
                )
            })
            .collect();
        let y = a.iter().zip(&b).map(|(a, b)| a + b).collect();
        (evals, y, vec![4.0; n], b)
    }

    /// A linear response with exact simulated means: the bootstrap std equals the
    /// least-squares one, 1 / sqrt(sum b_i^2 / sd^2), within 15% (200 draws estimate a sd
    /// to about 7%).
    #[test]
    fn bootstrap_std_matches_least_squares_on_a_linear_response() {
        let (evals, y, w, b) = linear_case(&[0.0, 0.5, 1.0, 1.5, 2.0]);
        let sd = vec![0.5; y.len()];
        let exact = 1.0 / b.iter().map(|b| b * b / 0.25).sum::<f64>().sqrt();
        let got = bootstrap_std(
            &evals,
            &y,
            &w,
            &sd,
            &vec![0.0; y.len()],
            1.0,
            (-10.0, 10.0),
            7,
        )
        .unwrap();
        assert!(
            (got / exact - 1.0).abs() < 0.15,
            "bootstrap {got} against {exact}"
        );
    }

    /// Noisy simulated means widen it: two magnitudes (0 and 2, a straight-line surrogate)
    /// whose means scatter by the data's sd put the prediction at m = 1 off by sd / sqrt(2),
    /// so the std grows by sqrt(1 + 1/2) over the one with exact means on the same draws
    /// (within 10%).
    #[test]
    fn bootstrap_std_counts_the_noise_of_the_simulated_means() {
        let (evals, y, w, _) = linear_case(&[0.0, 2.0]);
        let sd = vec![0.5; y.len()];
        let zero = vec![0.0; y.len()];
        let exact = bootstrap_std(&evals, &y, &w, &sd, &zero, 1.0, (-10.0, 10.0), 11).unwrap();
        let noisy = bootstrap_std(&evals, &y, &w, &sd, &sd, 1.0, (-10.0, 10.0), 11).unwrap();
        let ratio = noisy / exact / 1.5f64.sqrt();
        assert!(
            (ratio - 1.0).abs() < 0.1,
            "noisy / exact = {} x sqrt(1.5)",
            ratio
        );
    }
}
