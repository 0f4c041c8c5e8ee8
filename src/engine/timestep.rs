//! The automatic time step: dt = s f min over balls of sqrt(m / k_t) and sqrt(I / k_r).

/// Which term set the time step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeStepTerm {
    /// sqrt(m / k_t): translation.
    Translation,
    /// sqrt(I / k_r): rotation.
    Rotation,
}

impl TimeStepTerm {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            TimeStepTerm::Translation => "translation",
            TimeStepTerm::Rotation => "rotation",
        }
    }
}

/// The time-step estimate and what set it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeStepInfo {
    /// The step in use [s].
    pub dt: f64,
    /// The automatic estimate s f min(...) [s].
    pub auto_dt: f64,
    /// The critical estimate f min(...) without the safety factor [s].
    pub critical_dt: f64,
    /// Safety factor s.
    pub safety: f64,
    /// Dashpot factor f = sqrt(1 + beta_max^2) - beta_max.
    pub dashpot_factor: f64,
    /// Largest critical-damping ratio among contacts.
    pub beta_max: f64,
    /// The term that set the estimate.
    pub term: TimeStepTerm,
    /// The ball that set it.
    pub ball: usize,
    /// True when the step was given, not computed.
    pub fixed: bool,
}

/// Dashpot factor f(beta) = sqrt(1 + beta^2) - beta: an explicit step with a dashpot is
/// stable for omega dt <= 2 f.
pub fn dashpot_factor(beta: f64) -> f64 {
    (1.0 + beta * beta).sqrt() - beta
}

/// Per-ball stiffness sums (translational [N/m], rotational [N m/rad]).
#[derive(Clone, Copy, Debug, Default)]
pub struct BallStiffness {
    /// k_t.
    pub kt: f64,
    /// k_r.
    pub kr: f64,
}

/// Minimum over balls. `mass`, `inertia` and the stiffness sums are per ball; a ball whose
/// sums are zero uses `own_kn` and `own_ks * R^2`.
pub fn estimate(
    mass: impl Iterator<Item = (f64, f64, f64, f64, f64)>,
    stiff: &[BallStiffness],
    beta_max: f64,
    safety: f64,
) -> (f64, f64, TimeStepTerm, usize) {
    let f = dashpot_factor(beta_max);
    let mut best = f64::INFINITY;
    let mut term = TimeStepTerm::Translation;
    let mut ball = 0;
    for (b, (m, inertia, kn, ks, r)) in mass.enumerate() {
        let s = stiff[b];
        let kt = if s.kt > 0.0 { s.kt } else { kn };
        let kr = if s.kr > 0.0 { s.kr } else { ks * r * r };
        if kt > 0.0 {
            let t = (m / kt).sqrt();
            if t < best {
                best = t;
                term = TimeStepTerm::Translation;
                ball = b;
            }
        }
        if kr > 0.0 {
            let t = (inertia / kr).sqrt();
            if t < best {
                best = t;
                term = TimeStepTerm::Rotation;
                ball = b;
            }
        }
    }
    (f * best, safety * f * best, term, ball)
}
