//! The active zone: balls far ahead of every moving tool held still until the tools come
//! near (the idea of EDEM's dynamic domain, kept deterministic and one-sided).
//!
//! A soil bin's tool works one end of a long bed at a time. Ahead of it the settled bed lies
//! at rest, and stepping it changes little but the cost. With a zone of `ahead` metres, a
//! ball whose centre lies more than `ahead` beyond the foremost point any moving tool can
//! reach (the bounding spheres of its parts, along +x, the presets' travel direction) is
//! held: set at rest, not moved, and the pairs between two held balls are not evaluated
//! (their contact and bond state stays as it is, as two balls at rest would keep it). A pair
//! of a held and a free ball is evaluated: the free ball meets the held one as a fixed
//! neighbour. Once a ball is released it stays free to the end of the run, so the disturbed
//! soil behind a tool always settles freely.
//!
//! Balls are stored in slabs along the bed's long axis ([`crate::engine::ordering`]), so the
//! free balls are a prefix of the ball indices, `0..n_move`, and the pairs to evaluate are
//! those listed under them (a pair is listed under its lower index). The zone is updated at
//! every neighbour build, which comes after a step's drift and before its forces: a ball
//! released there has all its pairs evaluated in that step and gets that step's second
//! half-kick, as a ball starting from rest at mid-step would. Between builds no tool moves
//! more than one skin, so a tool never reaches a held ball while `ahead` is at least the
//! largest radius plus two skins ([`ActiveZone::min_ahead`]). Every ball's tool contacts are
//! evaluated, held or not: a wall's load counts the held balls (constant while they are
//! held).

use super::tool::{Motion, Pose, Tool};
use glam::DVec3;

/// Why an active zone is refused.
#[derive(Clone, Debug, PartialEq)]
pub enum ZoneRefusal {
    /// The x sides are periodic: ahead would wrap round to behind.
    PeriodicX,
    /// This moving tool's velocity has a -x part: the soil the zone holds would be behind it.
    TravelsAlongMinusX(String),
    /// `ahead` [m] is not finite or is under `min` [m] ([`ActiveZone::min_ahead`]).
    TooClose { ahead: f64, min: f64 },
}

impl std::fmt::Display for ZoneRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ZoneRefusal::PeriodicX => write!(
                f,
                "an active zone needs walls along x, not periodic sides (ahead would wrap \
                 round to behind)"
            ),
            ZoneRefusal::TravelsAlongMinusX(name) => write!(
                f,
                "an active zone holds the balls ahead along +x, but tool `{name}` travels \
                 along -x"
            ),
            ZoneRefusal::TooClose { ahead, min } => write!(
                f,
                "the active zone's distance ahead must be finite and at least the largest \
                 ball radius plus two skins, {min} m, got {ahead}"
            ),
        }
    }
}

/// The balls held still ahead of the moving tools.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActiveZone {
    /// Distance ahead of the tools' foremost reach beyond which balls are held [m].
    pub ahead: f64,
    /// Balls `0..n_move` are moved, and the pairs listed under them evaluated.
    pub n_move: usize,
}

impl ActiveZone {
    /// A zone of `ahead` metres that holds nothing yet (the first [`ActiveZone::update`]
    /// sets it).
    pub fn new(ahead: f64) -> Self {
        Self { ahead, n_move: 0 }
    }

    /// The least `ahead` [m] that keeps every tool off the held balls: the largest ball
    /// radius `r_max` [m] plus two Verlet skins `skin` [m] (the tools move up to one skin
    /// between the zone's updates).
    pub fn min_ahead(r_max: f64, skin: f64) -> f64 {
        r_max + 2.0 * skin
    }

    /// Whether a zone of `ahead` [m] may be set on a world with periodic x sides or not,
    /// tools of these names and motions, balls of largest radius `r_max` [m] and a Verlet
    /// skin `skin` [m].
    pub fn check<'a>(
        ahead: f64,
        periodic_x: bool,
        motions: impl IntoIterator<Item = (&'a str, &'a Motion)>,
        r_max: f64,
        skin: f64,
    ) -> Result<(), ZoneRefusal> {
        if periodic_x {
            return Err(ZoneRefusal::PeriodicX);
        }
        if let Some((name, _)) = motions
            .into_iter()
            .find(|(_, m)| m.moves() && m.velocity.x < 0.0)
        {
            return Err(ZoneRefusal::TravelsAlongMinusX(name.to_string()));
        }
        let min = Self::min_ahead(r_max, skin);
        if !(ahead.is_finite() && ahead >= min) {
            return Err(ZoneRefusal::TooClose { ahead, min });
        }
        Ok(())
    }

    /// The foremost x any moving tool can reach at its current pose [m]: the largest x of
    /// the bounding spheres of its parts, carried by the pose. `None` when no tool moves;
    /// `f64::INFINITY` when a moving tool has an unbounded part (a plane), which frees every
    /// ball.
    pub fn tool_front(tools: &[Tool], poses: &[Pose]) -> Option<f64> {
        let mut front: Option<f64> = None;
        for (t, p) in tools.iter().zip(poses) {
            if !t.moves() {
                continue;
            }
            for q in &t.parts {
                let x = match q.shape.bounding_sphere() {
                    Some((c, r)) => p.to_world(c).x + r,
                    None => f64::INFINITY,
                };
                front = Some(front.map_or(x, |f: f64| f.max(x)));
            }
        }
        front
    }

    /// Widen the zone to the tools' current reach: every ball within `ahead` of it is
    /// moved from now on. The prefix only grows. Without a moving tool every ball is moved.
    pub fn update(&mut self, pos: &[DVec3], tools: &[Tool], poses: &[Pose]) {
        let n = pos.len();
        let Some(front) = Self::tool_front(tools, poses) else {
            self.n_move = n;
            return;
        };
        let x_move = front + self.ahead;
        // One past the last ball index at or behind the limit.
        let mut m = 0;
        for (i, p) in pos.iter().enumerate() {
            // A non-finite position is caught by the step's checks; it frees its ball here.
            if p.x.is_nan() || p.x <= x_move {
                m = i + 1;
            }
        }
        self.n_move = self.n_move.max(m);
    }

    /// Balls held still now.
    pub fn held(&self, n: usize) -> usize {
        n - self.n_move.min(n)
    }
}
