//! Parameters of a run: the contact law, damping, time step and neighbour search.
//! All quantities are SI.

use glam::DVec3;

/// How a normal dashpot's force may act.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum DashpotMode {
    /// The total normal force (spring plus dashpot) is clipped at zero: no tension
    /// (PFC dashpot mode 1, LIGGGHTS `limitForce on`).
    #[default]
    NoTension,
    /// The total normal force may become tensile; the contact ends when the overlap does.
    Full,
}

/// Contact dashpots, normal and shear.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Dashpot {
    /// No viscous contact damping.
    #[default]
    None,
    /// Critical-damping ratios: c = 2 beta sqrt(m_eff K) per contact.
    Critical {
        /// Normal ratio beta_n [-].
        beta_n: f64,
        /// Shear ratio beta_s [-].
        beta_s: f64,
    },
    /// Absolute coefficients, the same for every contact.
    Absolute {
        /// Normal coefficient c_n [N s/m].
        cn: f64,
        /// Shear coefficient c_s [N s/m].
        cs: f64,
    },
}

/// The linear contact law shared by ball-ball and ball-tool contacts.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ContactLaw {
    /// Viscous dashpots.
    pub dashpot: Dashpot,
    /// Whether the dashpot may pull.
    pub mode: DashpotMode,
    /// Rolling-resistance coefficient mu_r [-]; 0 switches rolling resistance off.
    pub rolling_mu: f64,
}

/// Which dashpot ratio scales which term of the automatic time step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum DashpotRule {
    /// One factor f(beta_max), beta_max the largest ratio, normal or shear, on both terms
    /// (the default).
    #[default]
    Largest,
    /// Each term its own dashpot's factor: f(beta_n) on the translation sqrt(m / k_t),
    /// f(sqrt(3.5) beta_s) on the rotation sqrt(I / k_r), whose k_r then also counts the
    /// bonds' shear springs on their lever. A normal dashpot exerts no torque on a sphere, so
    /// it does not bear on the rotation term's stability; with beta_s well below beta_n the
    /// step is longer (see [`crate::engine::timestep::estimate`]).
    PerTerm,
}

/// How the time step is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeStep {
    /// dt = safety * f * min sqrt(m/k_t), sqrt(I/k_r), re-evaluated at every neighbour build.
    Auto {
        /// Safety factor s (0.8 by default).
        safety: f64,
        /// Which dashpot factor scales which term.
        rule: DashpotRule,
    },
    /// A fixed step [s], checked against the automatic estimate.
    Fixed(f64),
}

impl TimeStep {
    /// The automatic step with safety factor `safety` and the default dashpot rule.
    pub fn auto(safety: f64) -> Self {
        TimeStep::Auto {
            safety,
            rule: DashpotRule::Largest,
        }
    }
}

impl Default for TimeStep {
    fn default() -> Self {
        TimeStep::auto(0.8)
    }
}

/// Parameters of the whole run.
#[derive(Clone, Debug, PartialEq)]
pub struct SimParams {
    /// Gravitational acceleration [m/s^2].
    pub gravity: DVec3,
    /// Cundall local damping alpha [-], 0 <= alpha < 1.
    pub local_damping: f64,
    /// Linear contact law.
    pub law: ContactLaw,
    /// Time-step rule.
    pub time_step: TimeStep,
    /// Verlet skin of the neighbour lists [m].
    pub skin: f64,
    /// Keep an energy ledger (slower; off for production runs).
    pub track_energy: bool,
    /// A ball faster than this [m/s] marks the run unstable.
    pub max_speed: f64,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            gravity: DVec3::new(0.0, 0.0, -9.81),
            local_damping: 0.0,
            law: ContactLaw::default(),
            time_step: TimeStep::default(),
            skin: 1e-3,
            track_energy: false,
            max_speed: 1e3,
        }
    }
}
