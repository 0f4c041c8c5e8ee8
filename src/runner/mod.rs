//! Running one scenario: settling, bonding, the run, and what is recorded along the way.
//! The CLI, the service and the tests all watch a run through the same [`Observer`].

pub mod ball_track;
pub mod bed;
pub mod bed_metrics;
pub mod sanity;
pub mod series;

pub use ball_track::BallTrack;
pub use series::{MeanWindow, PassStats, TimeSeries};

use crate::engine::World;
use crate::scenario::build::{BuiltScenario, ToolMeta, install_bonds};
use std::time::Instant;

/// Which stage a run is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Settling under gravity.
    Settle,
    /// The run proper.
    Run,
}

/// What an observer sees every so often.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Stage.
    pub stage: Stage,
    /// Steps done in this stage.
    pub step: u64,
    /// Steps this stage will take (an upper bound while settling).
    pub steps_total: u64,
    /// Simulated time in this stage [s].
    pub time_s: f64,
    /// Fraction of the whole job done, 0..1.
    pub fraction: f64,
    /// Current draft of the travelling tool [N] (interval mean).
    pub draft_n: f64,
    /// Current vertical force [N].
    pub vertical_n: f64,
    /// Current lateral force [N].
    pub lateral_n: f64,
    /// Bonds broken so far.
    pub bonds_broken: usize,
    /// Kinetic energy [J].
    pub ke_j: f64,
    /// Wall-clock seconds since the start.
    pub elapsed_s: f64,
}

/// What an observer asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Stop the run now.
    Cancel,
}

/// Watches a run.
pub trait Observer {
    /// Called at every recorded row and at stage changes.
    fn progress(&mut self, p: &Progress) -> Control;

    /// Called at the start of the run stage and every `run.vtk_every` steps, with the
    /// world to draw.
    fn frame(&mut self, _world: &World) {}

    /// Polled every [`CANCEL_POLL_STEPS`] steps in every stage: true stops the run at once
    /// (a service's cancel flag), whatever the recording interval.
    fn cancelled(&self) -> bool {
        false
    }
}

/// How often (in steps) a run polls [`Observer::cancelled`].
pub const CANCEL_POLL_STEPS: u64 = 50;

/// An observer that watches nothing.
pub struct Quiet;
impl Observer for Quiet {
    fn progress(&mut self, _: &Progress) -> Control {
        Control::Continue
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// Finished.
    Done,
    /// Stopped as unstable.
    Unstable(String),
    /// Cancelled by the observer.
    Cancelled,
}

/// What settling achieved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SettleReport {
    /// Simulated settling time [s].
    pub time_s: f64,
    /// Steps.
    pub steps: u64,
    /// Mean kinetic energy per ball at the end [J].
    pub ke_per_ball_j: f64,
    /// Whether the criterion was met (false: stopped at max_s).
    pub converged: bool,
}

/// Everything a finished (or stopped) run produced.
#[derive(Clone, Debug)]
pub struct RunOutput {
    /// Status.
    pub status: Status,
    /// The world at the end.
    pub world: World,
    /// The time series.
    pub series: TimeSeries,
    /// Settling, if any.
    pub settle: Option<SettleReport>,
    /// Steps of the run stage.
    pub run_steps: u64,
    /// Tool metadata.
    pub tools: Vec<ToolMeta>,
    /// Wall-clock seconds.
    pub wall_time_s: f64,
    /// Bonds installed.
    pub bonds_installed: usize,
    /// The generated bed's report, when the soil is a generated bed.
    pub bed: Option<crate::scenario::bed::BedReport>,
    /// The tracked balls' histories (`run.track_balls`; empty when none).
    pub track: BallTrack,
    /// The largest overlap over the smaller radius after the first step (of settling, or of
    /// the run when there is none) [-]: balls placed inside each other show here.
    pub start_overlap_max: f64,
}

/// The overlap over the smaller radius of every touching pair of the list [-].
pub fn overlap_ratios(world: &World) -> impl Iterator<Item = f64> + '_ {
    let b = &world.balls;
    (0..world.pairs.len()).filter_map(move |k| {
        let (i, j) = (world.pairs.i[k] as usize, world.pairs.j[k] as usize);
        let ov = world.pair_overlap(k);
        (ov > 0.0).then(|| ov / b.radius[i].min(b.radius[j]))
    })
}

/// The largest overlap of touching balls over the smaller radius [-] (0 when none touch).
pub fn max_overlap_ratio(world: &World) -> f64 {
    overlap_ratios(world).fold(0.0, f64::max)
}

/// Run a built scenario to the end.
pub fn run(built: BuiltScenario, obs: &mut dyn Observer) -> RunOutput {
    let start = Instant::now();
    let BuiltScenario {
        mut world,
        settle,
        bonds,
        tools,
        run_damping,
        run_steps,
        run_duration_s,
        record_every,
        vtk_every,
        bed,
        track_balls,
        active_zone_ahead_m,
    } = built;
    let mut track = BallTrack::new(track_balls);
    let mut start_overlap: Option<f64> = None;
    let n = world.balls.len().max(1) as f64;
    let mut settle_report = None;
    let mut status = Status::Done;
    let dt0 = world.dt_info.dt;
    let est_run_steps = run_steps
        .unwrap_or_else(|| (run_duration_s.unwrap_or(0.0) / dt0).ceil() as u64)
        .max(1);
    let est_settle_steps = settle.map(|s| (s.max_s / dt0).ceil() as u64).unwrap_or(0);
    let total = (est_run_steps + est_settle_steps).max(1) as f64;

    // Settling runs with its own rolling resistance (none by default); a change of the
    // law is picked up, with the time step, at the next neighbour build.
    let run_rolling_mu = world.params.law.rolling_mu;
    let set_rolling_mu = |world: &mut World, mu: f64| {
        if world.params.law.rolling_mu != mu {
            world.params.law.rolling_mu = mu;
            world.invalidate_neighbours();
        }
    };
    if let Some(st) = settle {
        set_rolling_mu(&mut world, st.rolling_mu.unwrap_or(0.0));
        let check_every = 100u64;
        let mut steps = 0u64;
        let mut converged = false;
        let mut ke = world.balls.kinetic_energy();
        while world.time < st.max_s {
            if let Err(e) = world.step() {
                status = Status::Unstable(e.to_string());
                break;
            }
            if start_overlap.is_none() {
                start_overlap = Some(max_overlap_ratio(&world));
            }
            steps += 1;
            if steps.is_multiple_of(CANCEL_POLL_STEPS) && obs.cancelled() {
                status = Status::Cancelled;
                break;
            }
            if steps.is_multiple_of(check_every) {
                ke = world.balls.kinetic_energy();
                if let Some(lim) = st.ke_per_ball_j
                    && ke / n < lim
                    && world.time > 0.05 * st.max_s
                {
                    converged = true;
                    break;
                }
                let p = Progress {
                    stage: Stage::Settle,
                    step: steps,
                    steps_total: est_settle_steps,
                    time_s: world.time,
                    fraction: steps as f64 / total,
                    draft_n: 0.0,
                    vertical_n: 0.0,
                    lateral_n: 0.0,
                    bonds_broken: 0,
                    ke_j: ke,
                    elapsed_s: start.elapsed().as_secs_f64(),
                };
                if obs.progress(&p) == Control::Cancel {
                    status = Status::Cancelled;
                    break;
                }
            }
        }
        settle_report = Some(SettleReport {
            time_s: world.time,
            steps,
            ke_per_ball_j: ke / n,
            converged,
        });
        set_rolling_mu(&mut world, run_rolling_mu);
        // The run starts from rest in time, with the tools' motions restored.
        world.time = 0.0;
        for (t, m) in world.tools.iter_mut().zip(&tools) {
            t.motion = m.motion;
        }
    }
    world.params.local_damping = run_damping;
    let mut bonds_installed = 0;
    if status == Status::Done
        && let Some(b) = &bonds
    {
        install_bonds(&mut world, b);
        bonds_installed = world.bonds.len();
    }
    // The zone starts from the run's first positions (settling held the tools still).
    if status == Status::Done
        && let Err(e) = world.set_active_zone(active_zone_ahead_m)
    {
        status = Status::Unstable(format!("run.active_zone: {e}"));
    }
    let dt = world.dt_info.dt;
    // Run length: a step count, or simulated time (the automatic step may change on the way).
    let steps_est =
        run_steps.unwrap_or_else(|| (run_duration_s.unwrap_or(0.0) / dt).round().max(1.0) as u64);
    let every = record_every.unwrap_or((steps_est / 1000).max(1));
    let mut series = TimeSeries::new(&world, &tools);
    let mut done = 0u64;
    let settle_steps = settle_report.map(|r| r.steps).unwrap_or(0);
    let finished = |w: &World, done: u64| match (run_steps, run_duration_s) {
        (Some(n), _) => done >= n,
        (None, Some(d)) => w.time >= d - 0.5 * w.dt_info.dt,
        (None, None) => true,
    };
    if status == Status::Done {
        if vtk_every.is_some() {
            obs.frame(&world);
        }
        track.record(&world);
        while !finished(&world, done) {
            if let Err(e) = world.step() {
                status = Status::Unstable(e.to_string());
                break;
            }
            if start_overlap.is_none() {
                start_overlap = Some(max_overlap_ratio(&world));
            }
            series.accumulate(&world);
            done += 1;
            if done.is_multiple_of(CANCEL_POLL_STEPS) && obs.cancelled() {
                status = Status::Cancelled;
                break;
            }
            if vtk_every.is_some_and(|k| done.is_multiple_of(k)) {
                obs.frame(&world);
            }
            let last = finished(&world, done);
            if done.is_multiple_of(every) || last {
                let row = series.push_row(&world);
                track.record(&world);
                let frac = match (run_steps, run_duration_s) {
                    (Some(n), _) => done as f64 / n as f64,
                    (None, Some(d)) => (world.time / d).min(1.0),
                    _ => 1.0,
                };
                let p = Progress {
                    stage: Stage::Run,
                    step: done,
                    steps_total: steps_est.max(done),
                    time_s: world.time,
                    fraction: (settle_steps as f64 + frac * steps_est as f64)
                        / (settle_steps + steps_est) as f64,
                    draft_n: row.draft_n,
                    vertical_n: row.vertical_n,
                    lateral_n: row.lateral_n,
                    bonds_broken: world.breaks.len(),
                    ke_j: row.ke_j,
                    elapsed_s: start.elapsed().as_secs_f64(),
                };
                if obs.progress(&p) == Control::Cancel {
                    status = Status::Cancelled;
                    break;
                }
            }
        }
    }
    RunOutput {
        status,
        world,
        series,
        settle: settle_report,
        run_steps: done,
        tools,
        wall_time_s: start.elapsed().as_secs_f64(),
        bonds_installed,
        bed,
        track,
        start_overlap_max: start_overlap.unwrap_or(0.0),
    }
}
