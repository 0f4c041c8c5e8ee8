//! The first half of a velocity-Verlet step for one chunk of balls: the half-kick with the
//! last force, the drift to the new positions, and what the neighbour lists need to know
//! about it (how far the balls moved since each list's build).

use crate::engine::balls::MassProps;
use glam::DVec3;

/// What one chunk of balls reports from its first half-kick and drift.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct DriftChunk {
    /// Largest squared displacement since the pair list's build [m^2].
    pub maxd2: f64,
    /// Largest squared displacement since the tool candidates' build [m^2] (0 when no tool
    /// moves).
    pub maxt2: f64,
    /// Whether a position became NaN or infinite.
    pub bad: bool,
    /// Work of gravity over the drift [J] (energy mode only, else 0).
    pub work_gravity: f64,
}

impl DriftChunk {
    /// The chunks' reports folded in chunk order (largest displacements, any non-finite,
    /// the gravity work summed from the first chunk on).
    pub fn fold(chunks: &[DriftChunk]) -> DriftChunk {
        chunks
            .iter()
            .fold(DriftChunk::default(), |a, x| DriftChunk {
                maxd2: a.maxd2.max(x.maxd2),
                maxt2: a.maxt2.max(x.maxt2),
                bad: a.bad | x.bad,
                work_gravity: a.work_gravity + x.work_gravity,
            })
    }
}

/// The state of the balls of one chunk, for its drift: every slice is the chunk's own.
pub(crate) struct DriftSlices<'a> {
    pub pos: &'a mut [DVec3],
    pub vel: &'a mut [DVec3],
    pub omega: &'a mut [DVec3],
    pub force: &'a mut [DVec3],
    pub torque: &'a mut [DVec3],
}

/// What every chunk's drift shares: the step, gravity and the build positions.
pub(crate) struct DriftInputs<'a> {
    /// Time step [s].
    pub dt: f64,
    /// Gravity [m/s^2].
    pub gravity: DVec3,
    /// Reciprocals of mass and inertia, all balls.
    pub inv: &'a [MassProps],
    /// Ball centres at the last pair-list build [m], all balls.
    pub x_build: &'a [DVec3],
    /// Ball centres at the last tool-candidate build [m], all balls.
    pub x_tool_build: &'a [DVec3],
    /// Whether any tool moves (else the tool displacement is not tracked).
    pub tools_move: bool,
    /// Balls from this index on are held still (an active zone): their sums are cleared,
    /// nothing else.
    pub n_move: usize,
}

/// Half-kick and drift the balls of one chunk starting at ball `base`; zeroes their force
/// and moment sums for the step's evaluation.
#[inline(always)]
pub(crate) fn drift_chunk<const E: bool>(
    s: DriftSlices<'_>,
    base: usize,
    inp: &DriftInputs<'_>,
) -> DriftChunk {
    let dt = inp.dt;
    let h = 0.5 * dt;
    let g = inp.gravity;
    let mut out = DriftChunk::default();
    for k in 0..s.pos.len() {
        let i = base + k;
        if i >= inp.n_move {
            s.force[k] = DVec3::ZERO;
            s.torque[k] = DVec3::ZERO;
            continue;
        }
        let iv = &inp.inv[i];
        let v = s.vel[k] + s.force[k] * (h * iv.inv_mass);
        s.omega[k] += s.torque[k] * (h * iv.inv_inertia);
        // The sums start afresh for this step's force evaluation.
        s.force[k] = DVec3::ZERO;
        s.torque[k] = DVec3::ZERO;
        let x = s.pos[k] + v * dt;
        s.pos[k] = x;
        s.vel[k] = v;
        if E {
            out.work_gravity += iv.mass * g.dot(v) * dt;
        }
        let d2 = (x - inp.x_build[i]).length_squared();
        out.maxd2 = out.maxd2.max(d2);
        if inp.tools_move {
            out.maxt2 = out.maxt2.max((x - inp.x_tool_build[i]).length_squared());
        }
        out.bad |= !d2.is_finite();
    }
    out
}

/// Whether a step may go on to its force pass with the lists as they are: no position
/// went non-finite, no two balls can have closed the pair list's skin between them, and no
/// ball and tool surface the candidates' (each measured since its own last build).
pub(crate) fn lists_hold(d: &DriftChunk, skin: f64, needs_build: bool, tool_disp: f64) -> bool {
    // A non-finite displacement is `bad`, so the comparisons see numbers.
    !d.bad && !needs_build && 2.0 * d.maxd2.sqrt() <= skin && d.maxt2.sqrt() + tool_disp <= skin
}

/// A drift to be run inside a step's force pass (see [`crate::engine::World`]'s step): what
/// decides whether the lists still hold after it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct DriftPlan {
    /// Whether any tool moves.
    pub tools_move: bool,
    /// Largest displacement of a tool surface since the candidates' build [m].
    pub tool_disp: f64,
    /// Whether a build was asked for regardless of displacements.
    pub needs_build: bool,
}
