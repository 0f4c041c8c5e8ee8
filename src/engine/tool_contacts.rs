//! Ball-tool contacts: candidates found at each neighbour build, and the contact kernel that
//! uses the tool's surface velocity at the contact point.

use super::balls::Balls;
use super::contact::{ContactConstants, ContactHistory, ContactMotion, linear_contact};
use super::geometry::{MAX_PART_CONTACTS, PointSet, SurfacePoint, select_contacts};
use super::math::PlaneRotation;
use super::params::ContactLaw;
use super::tool::{Pose, Shape, Tool, ToolPart};
use glam::DVec3;
use rayon::prelude::*;

const BUILD_CHUNK: usize = 512;

/// One ball-tool contact's history.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartContact {
    /// Normal (world frame) at the last step.
    pub n_prev: DVec3,
    /// Shear force and rolling moment.
    pub hist: ContactHistory,
    /// Overlap at the last step [m].
    pub overlap: f64,
}

/// The contacts one ball has with one tool part, with their history.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartContacts {
    /// Number in use.
    pub len: u8,
    /// The contacts; the first `len` are in use.
    pub c: [PartContact; MAX_PART_CONTACTS],
}

/// A ball near a tool part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolCandidate {
    /// Ball.
    pub ball: u32,
    /// Tool.
    pub tool: u16,
    /// Part of the tool.
    pub part: u16,
    /// Candidate triangles `tris[tri_start..tri_end]` (meshes only).
    pub tri_start: u32,
    /// End of the candidate triangles.
    pub tri_end: u32,
}

/// All ball-tool candidates, sorted by (ball, tool, part).
#[derive(Clone, Debug, Default)]
pub struct ToolContactList {
    /// Candidates.
    pub cands: Vec<ToolCandidate>,
    /// History per candidate.
    pub state: Vec<PartContacts>,
    /// Candidate triangles of mesh parts.
    pub tris: Vec<u32>,
    /// Candidates of ball b are `ball_start[b]..ball_start[b + 1]`.
    pub ball_start: Vec<u32>,
}

/// What one candidate contributes in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ToolSlot {
    /// Force on the ball [N] (the part gets the opposite).
    pub f: DVec3,
    /// Moment on the ball about its centre [N m].
    pub t: DVec3,
    /// Moment on the tool about its reference point [N m].
    pub t_tool: DVec3,
    /// Number of touching contacts.
    pub contacts: u32,
}

/// What the energy ledger needs of one candidate in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ToolEnergy {
    /// Power the tool delivers to the ball [W].
    pub power: f64,
    /// Slip dissipation this step [J].
    pub slip: f64,
    /// Dashpot force on the ball per contact [N].
    pub fd: [DVec3; MAX_PART_CONTACTS],
    /// Normal times lever per contact [m].
    pub nl: [DVec3; MAX_PART_CONTACTS],
    /// Tool surface velocity at each contact [m/s].
    pub vs: [DVec3; MAX_PART_CONTACTS],
}

/// The extra reach of a part beyond touching: the adhesion rupture gap [m].
fn part_gap(tool: &Tool, part: usize) -> f64 {
    tool.parts[part]
        .material
        .adhesion
        .map(|a| a.rupture_gap)
        .unwrap_or(0.0)
}

/// Find the ball-tool candidates within `skin` and carry over the history.
pub fn build_tool_candidates(
    balls: &Balls,
    tools: &[Tool],
    poses: &[Pose],
    skin: f64,
    old: &ToolContactList,
) -> ToolContactList {
    let n = balls.len();
    // Bounding spheres in world frame, per (tool, part).
    let spheres: Vec<Vec<Option<(DVec3, f64)>>> = tools
        .iter()
        .zip(poses)
        .map(|(t, pose)| {
            t.parts
                .iter()
                .map(|p| {
                    p.shape
                        .bounding_sphere()
                        .map(|(c, r)| (pose.to_world(c), r))
                })
                .collect()
        })
        .collect();
    struct Chunk {
        counts: Vec<u32>,
        cands: Vec<ToolCandidate>,
        state: Vec<PartContacts>,
        tris: Vec<u32>,
    }
    let chunks: Vec<Chunk> = (0..n.div_ceil(BUILD_CHUNK))
        .into_par_iter()
        .map(|c| {
            let lo = c * BUILD_CHUNK;
            let hi = (lo + BUILD_CHUNK).min(n);
            let mut out = Chunk {
                counts: Vec::with_capacity(hi - lo),
                cands: Vec::new(),
                state: Vec::new(),
                tris: Vec::new(),
            };
            for b in lo..hi {
                let x = balls.pos[b];
                let r = balls.radius[b];
                let before = out.cands.len();
                let (o0, o1) = if b + 1 < old.ball_start.len() {
                    (old.ball_start[b] as usize, old.ball_start[b + 1] as usize)
                } else {
                    (0, 0)
                };
                for (ti, tool) in tools.iter().enumerate() {
                    let pose = &poses[ti];
                    for (pi, part) in tool.parts.iter().enumerate() {
                        let reach = r + skin + part_gap(tool, pi);
                        if let Some((c, rad)) = spheres[ti][pi]
                            && (x - c).length_squared() > (rad + reach) * (rad + reach)
                        {
                            continue;
                        }
                        let y = pose.to_body(x);
                        let tri_start = out.tris.len() as u32;
                        let near = match &part.shape {
                            Shape::Plane(p) => p.closest(y, reach).is_some(),
                            Shape::Revolved(rv) => {
                                let mut ps = PointSet::default();
                                rv.closest(y, reach, &mut ps);
                                ps.len > 0
                            }
                            Shape::Mesh(m) => {
                                m.candidates(y, reach, &mut out.tris);
                                out.tris.len() as u32 > tri_start
                            }
                        };
                        if !near {
                            continue;
                        }
                        let key = (ti as u16, pi as u16);
                        let st = (o0..o1)
                            .find(|&k| (old.cands[k].tool, old.cands[k].part) == key)
                            .map(|k| old.state[k])
                            .unwrap_or_default();
                        out.cands.push(ToolCandidate {
                            ball: b as u32,
                            tool: key.0,
                            part: key.1,
                            tri_start,
                            tri_end: out.tris.len() as u32,
                        });
                        out.state.push(st);
                    }
                }
                out.counts.push((out.cands.len() - before) as u32);
            }
            out
        })
        .collect();
    let mut list = ToolContactList {
        ball_start: Vec::with_capacity(n + 1),
        ..Default::default()
    };
    list.ball_start.push(0);
    for c in chunks {
        let off = list.tris.len() as u32;
        for &cnt in &c.counts {
            let last = *list.ball_start.last().unwrap_or(&0);
            list.ball_start.push(last + cnt);
        }
        list.cands.extend(c.cands.into_iter().map(|mut k| {
            k.tri_start += off;
            k.tri_end += off;
            k
        }));
        list.state.extend_from_slice(&c.state);
        list.tris.extend_from_slice(&c.tris);
    }
    list
}

/// What the tool kernel needs of its ball.
#[derive(Clone, Copy, Debug)]
pub struct BallState<'a> {
    /// Centre [m].
    pub pos: DVec3,
    /// Velocity [m/s] (at the half step, as the contact laws use).
    pub vel: DVec3,
    /// Spin [rad/s].
    pub omega: DVec3,
    /// Radius [m].
    pub radius: f64,
    /// Material.
    pub mat: &'a super::balls::BallMaterial,
}

/// Evaluate one ball-tool candidate.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn tool_interaction<const ENERGY: bool>(
    cand: &ToolCandidate,
    st: &mut PartContacts,
    tris: &[u32],
    ball: &BallState,
    tool: &Tool,
    pose: &Pose,
    reference: DVec3,
    law: &ContactLaw,
    dt: f64,
    energy: &mut ToolEnergy,
) -> ToolSlot {
    let part = &tool.parts[cand.part as usize];
    let x = ball.pos;
    let r = ball.radius;
    let gap = part.material.adhesion.map(|a| a.rupture_gap).unwrap_or(0.0);
    let reach = r + gap;
    let y = pose.to_body(x);
    if let Shape::Plane(p) = &part.shape {
        // A plane touches at one point at most: no point sets, no copies of the history.
        let hit = p.closest(y, reach);
        if ENERGY {
            *energy = ToolEnergy::default();
        }
        let mut slot = ToolSlot::default();
        let Some(sp) = hit else {
            if st.len != 0 {
                st.len = 0;
            }
            return slot;
        };
        let k = part_constants(part, ball, law);
        let ctx = ContactContext {
            ball,
            pose,
            reference,
            law,
            k: &k,
            extra: adhesion_pull(part, r),
            dt,
        };
        let n = pose.dir_to_world(sp.n);
        let prev = closest_old(&st.c[..st.len as usize], &[false; MAX_PART_CONTACTS], n)
            .map(|kk| st.c[kk]);
        st.c[0] = ctx.evaluate::<ENERGY>(&sp, n, prev, &mut slot, energy);
        st.len = 1;
        return slot;
    }
    let mut found = [SurfacePoint {
        p: DVec3::ZERO,
        n: DVec3::Z,
        dist: 0.0,
    }; MAX_PART_CONTACTS];
    let count = match &part.shape {
        Shape::Plane(_) => unreachable!("planes take the path above"),
        Shape::Revolved(rv) => {
            let mut ps = PointSet::default();
            rv.closest(y, reach, &mut ps);
            select_contacts(&ps, 1e-9 * r, &mut found)
        }
        Shape::Mesh(m) => {
            let mut ps = PointSet::default();
            m.closest(
                y,
                reach,
                &tris[cand.tri_start as usize..cand.tri_end as usize],
                &mut ps,
            );
            select_contacts(&ps, 1e-9 * r, &mut found)
        }
    };
    let mut slot = ToolSlot::default();
    if ENERGY {
        *energy = ToolEnergy::default();
    }
    if count == 0 {
        if st.len != 0 {
            st.len = 0;
        }
        return slot;
    }
    let k = part_constants(part, ball, law);
    let ctx = ContactContext {
        ball,
        pose,
        reference,
        law,
        k: &k,
        extra: adhesion_pull(part, r),
        dt,
    };
    let old_len = st.len as usize;
    // The old contacts, copied before they are overwritten in place.
    let mut old = [PartContact::default(); MAX_PART_CONTACTS];
    old[..old_len].copy_from_slice(&st.c[..old_len]);
    let mut used = [false; MAX_PART_CONTACTS];
    let mut len = 0usize;
    for sp in &found[..count] {
        let n = pose.dir_to_world(sp.n);
        let prev = closest_old(&old[..old_len], &used, n).map(|kk| {
            used[kk] = true;
            old[kk]
        });
        st.c[len] = ctx.evaluate::<ENERGY>(sp, n, prev, &mut slot, energy);
        len += 1;
    }
    st.len = len as u8;
    slot
}

/// The old contact to continue at a point with world normal `n`: the one not yet `taken` whose
/// normal is closest to `n`, if their dot product exceeds 0.5 (the first of equals). This is
/// what carries the shear history from triangle to triangle.
#[inline(always)]
fn closest_old(old: &[PartContact], taken: &[bool], n: DVec3) -> Option<usize> {
    let mut best = None;
    let mut best_dot = 0.5;
    for (kk, (c, &was_taken)) in old.iter().zip(taken).enumerate() {
        let dd = c.n_prev.dot(n);
        if !was_taken && dd > best_dot {
            best_dot = dd;
            best = Some(kk);
        }
    }
    best
}

/// The contact constants of a ball with a tool part (the part is side A).
#[inline(always)]
fn part_constants(part: &ToolPart, ball: &BallState, law: &ContactLaw) -> ContactConstants {
    let mat = ball.mat;
    ContactConstants::resolve(
        law,
        part.material.kn,
        mat.kn,
        part.material.ks,
        mat.ks,
        part.material.mu.min(mat.mu),
        || mat.mass,
        || ball.radius,
    )
}

/// Adhesion's pull on a ball of radius `r` [m], as a normal force added to the spring's [N]
/// (0 without adhesion).
#[inline(always)]
fn adhesion_pull(part: &ToolPart, r: f64) -> f64 {
    match part.material.adhesion {
        Some(a) => -a.stress * std::f64::consts::PI * r * r,
        None => 0.0,
    }
}

/// What every contact of one ball with one part shares.
struct ContactContext<'a> {
    ball: &'a BallState<'a>,
    pose: &'a Pose,
    reference: DVec3,
    law: &'a ContactLaw,
    k: &'a ContactConstants,
    /// Adhesion's pull, added to the normal spring force [N].
    extra: f64,
    dt: f64,
}

impl ContactContext<'_> {
    /// One contact at surface point `sp` with world normal `n`, continuing `prev` (the
    /// matched contact of the last step) if any. Adds its loads to `slot` and returns the
    /// contact's new history.
    #[inline(always)]
    fn evaluate<const ENERGY: bool>(
        &self,
        sp: &SurfacePoint,
        n: DVec3,
        prev: Option<PartContact>,
        slot: &mut ToolSlot,
        energy: &mut ToolEnergy,
    ) -> PartContact {
        let (pose, dt) = (self.pose, self.dt);
        let (x, r, v, w) = (
            self.ball.pos,
            self.ball.radius,
            self.ball.vel,
            self.ball.omega,
        );
        let overlap = r - sp.dist;
        let (mut hist, rot) = match prev {
            Some(old) => {
                let twist = 0.5 * (w + pose.omega).dot(n) * dt;
                (old.hist, PlaneRotation::new(old.n_prev, n, twist))
            }
            None => (ContactHistory::default(), PlaneRotation::identity(n)),
        };
        let lever = r - 0.5 * overlap;
        let xc = x - n * lever;
        let vs = pose.velocity_at(xc);
        let cm = ContactMotion {
            n,
            overlap,
            dv: v + w.cross(-n * lever) - vs,
            dw: w - pose.omega,
        };
        let cf = linear_contact::<ENERGY>(&mut hist, self.k, self.law, &cm, &rot, dt, self.extra);
        let tb = (-n * lever).cross(cf.f) + cf.m;
        slot.f += cf.f;
        slot.t += tb;
        slot.t_tool += (xc - self.reference).cross(-cf.f) - cf.m;
        if ENERGY {
            energy.power += cf.f.dot(vs) + cf.m.dot(pose.omega);
            energy.slip += cf.slip_j;
            let q = slot.contacts as usize;
            energy.fd[q] = cf.f_damp;
            energy.nl[q] = n * lever;
            energy.vs[q] = vs;
        }
        slot.contacts += 1;
        PartContact {
            n_prev: n,
            hist,
            overlap,
        }
    }
}
