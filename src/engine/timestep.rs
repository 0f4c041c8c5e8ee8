//! The automatic time step: dt = s f min over balls of sqrt(m / k_t) and sqrt(I / k_r), one
//! dashpot factor f on both, or, with [`DashpotRule::PerTerm`], each term its own.

use super::params::DashpotRule;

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
    /// Dashpot factor f = sqrt(1 + beta^2) - beta on the term that set the estimate (beta
    /// the largest ratio, or that term's own with [`DashpotRule::PerTerm`]).
    pub dashpot_factor: f64,
    /// Largest critical-damping ratio among contacts, normal or shear.
    pub beta_max: f64,
    /// Largest normal ratio.
    pub beta_n_max: f64,
    /// Largest shear ratio.
    pub beta_s_max: f64,
    /// Which dashpot factor scaled which term.
    pub rule: DashpotRule,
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
    /// k_t: normal springs (contacts' K^n, bonds' kn_bar A).
    pub kt: f64,
    /// k_r: rotation (contacts' K^s R^2, bonds' kn_bar I + ks_bar J, rolling).
    pub kr: f64,
    /// The bonds' shear springs on their lever, ks_bar A R^2 [N m/rad]: added to k_r by
    /// [`DashpotRule::PerTerm`] only (the single-factor rule counts a bond's bending and
    /// twisting springs alone).
    pub kr_bond_shear: f64,
}

/// The largest dashpot ratios among the contacts, normal and shear.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DashpotRatios {
    /// Normal [-].
    pub beta_n: f64,
    /// Shear [-].
    pub beta_s: f64,
}

/// What [`estimate`] found: (critical step f min(...) [s], automatic step s f min(...) [s],
/// the term, the ball, the factor on that term).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// f min(...) [s].
    pub critical: f64,
    /// s f min(...) [s].
    pub auto: f64,
    /// The term that set it.
    pub term: TimeStepTerm,
    /// The ball that set it.
    pub ball: usize,
    /// The dashpot factor on that term.
    pub factor: f64,
}

/// How much more a contact's shear dashpot damps the shear-and-spin swing than the sliding it
/// is scaled on: c_s = 2 beta_s sqrt(m_eff K^s) is set on the translational mass, while the
/// swing of a ball on its contact point (omega^2 = K^s (1 / m + R^2 / I) = 3.5 K^s / m for a
/// solid sphere, for a ball on a wall and for two equal balls alike) has a modal mass 3.5
/// times smaller, so its damping ratio is sqrt(3.5) beta_s.
pub const SWING_DAMPING_GAIN: f64 = 1.870_828_693_386_970_7; // sqrt(3.5)

/// Minimum over balls. `mass` yields (m, I, kn, ks, R) per ball; a ball whose sums are zero
/// uses `kn` and `ks R^2`.
///
/// [`DashpotRule::Largest`]: f(max(beta_n, beta_s)) on both terms. [`DashpotRule::PerTerm`]:
/// f(beta_n) on the translation (the normal springs; a normal dashpot exerts no torque on a
/// sphere) and f(sqrt(3.5) beta_s) on the rotation, whose k_r then also counts the bonds'
/// shear springs on their lever ([`BallStiffness::kr_bond_shear`]), so that the rotation term
/// bounds every shear-and-spin swing, bonded or not, and a separate shear translation term
/// sqrt(m / k_ts) is never the smaller (I / (K^s R^2) = 0.4 m / K^s).
pub fn estimate(
    mass: impl Iterator<Item = (f64, f64, f64, f64, f64)>,
    stiff: &[BallStiffness],
    beta: DashpotRatios,
    rule: DashpotRule,
    safety: f64,
) -> Estimate {
    let per_term = rule == DashpotRule::PerTerm;
    let (f_t, f_r) = if per_term {
        (
            dashpot_factor(beta.beta_n),
            dashpot_factor(SWING_DAMPING_GAIN * beta.beta_s),
        )
    } else {
        let f = dashpot_factor(beta.beta_n.max(beta.beta_s));
        (f, f)
    };
    // The terms compare as f sqrt(...); under one factor, as sqrt(...) alone (the same
    // order, and the same arithmetic as the single-factor rule always had).
    let mut best_key = f64::INFINITY;
    let mut best = f64::INFINITY;
    let mut term = TimeStepTerm::Translation;
    let mut factor = f_t;
    let mut ball = 0;
    let mut consider = |t: f64, f: f64, which: TimeStepTerm, b: usize| {
        let key = if per_term { f * t } else { t };
        if key < best_key {
            best_key = key;
            best = t;
            term = which;
            factor = f;
            ball = b;
        }
    };
    for (b, (m, inertia, kn, ks, r)) in mass.enumerate() {
        let s = stiff[b];
        let kt = if s.kt > 0.0 { s.kt } else { kn };
        let kr = if s.kr > 0.0 { s.kr } else { ks * r * r };
        let kr = if per_term { kr + s.kr_bond_shear } else { kr };
        if kt > 0.0 {
            consider((m / kt).sqrt(), f_t, TimeStepTerm::Translation, b);
        }
        if kr > 0.0 {
            consider((inertia / kr).sqrt(), f_r, TimeStepTerm::Rotation, b);
        }
    }
    Estimate {
        critical: factor * best,
        auto: safety * factor * best,
        term,
        ball,
        factor,
    }
}
