//! The world and its step.
//!
//! One step, always in this order (velocity Verlet, which is PFC's central-difference scheme
//! with velocities also kept at whole steps):
//! 1. first half-kick of velocities and spins, drift of positions (the force sums are
//!    cleared on the way);
//! 2. tool poses and surface velocities at the new time (they depend on the time alone, so
//!    they are set before step 1, which on several threads runs in the force pass's parallel
//!    region, going on to step 4 when no build is due);
//! 3. neighbour build when a ball moved more than half the skin, or a ball and a tool
//!    surface together closed more than the skin, since the last build;
//! 4. ball-ball contacts and bonds: the balls are cut into blocks so that a pair reaches at
//!    most one block ahead; even blocks run in parallel, then odd ones, each adding its
//!    pairs' forces straight into both balls' sums (no two blocks of a phase share a ball). Common pairs go four at a time through the SIMD lanes, the rest through the
//!    general kernel, with identical arithmetic;
//! 5. ball-tool contacts, in parallel over candidates, each writing its own slot;
//! 6. each ball adds gravity and its tool slots in a fixed order, then local damping, and
//!    gets its second half-kick;
//! 7. tool loads summed in candidate order; bond breaks recorded in block order;
//!    stability check.
//!
//! Every sum has an order fixed by the data (blocks, pair order, candidate order), never by
//! the threads, so the same input gives bitwise the same state on any number of threads.

use super::active_zone::ActiveZone;
use super::balls::{BallSpec, Balls};
use super::contact::{ContactConstants, series};
use super::drift::{DriftChunk, DriftInputs, DriftPlan, DriftSlices, drift_chunk, lists_hold};
use super::energy::{EnergyLedger, EnergyState};
#[cfg(target_arch = "x86_64")]
use super::lanes::{BondIn, F, LaneIn, V, pairs4, touching};
use super::math::sgn0;
use super::neighbor::{BuildInput, NO_BOND, PairList, build_pairs};
use super::pair_kernel::{PairBalls, PairDissipation, PairForce, pair_interaction};
use super::parallel_bond::{BondProps, BreakMode, ContactBondProps, ParallelBond};
use super::params::{Dashpot, DashpotRule, SimParams, TimeStep};
use super::periodic::PeriodicBox;
use super::region::{Claims, SpinBarrier};
use super::timestep::{self, BallStiffness, DashpotRatios, TimeStepInfo, TimeStepTerm};
use super::tool::{PartLoad, Pose, Shape, Tool};
use super::tool_contacts::{
    BallState, ToolContactList, ToolEnergy, ToolSlot, build_tool_candidates, tool_interaction,
};
use glam::DVec3;
use rayon::prelude::*;
use std::sync::atomic::Ordering;

/// Balls per parallel work unit.
const BALL_CHUNK: usize = 1024;
/// Pairs per lane group.
const LANE_W: usize = 4;
/// Phases of the pair pass (see [`World::forces`]). More phases allow smaller blocks, but
/// each phase ends in a barrier; two measured fastest.
const PHASES: usize = 2;

/// A bond that broke.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BondBreak {
    /// Index into [`World::bonds`].
    pub bond: u32,
    /// Tension or shear.
    pub mode: BreakMode,
    /// Step at which it broke.
    pub step: u64,
    /// Time of that step (the time the step's forces are evaluated at) [s].
    pub time: f64,
    /// Midpoint of the two balls then [m].
    pub position: DVec3,
    /// Largest tensile stress in the bond when it broke [Pa].
    pub sigma_max: f64,
    /// Largest shear stress in the bond when it broke [Pa].
    pub tau_max: f64,
}

/// Which kind of bond the world's bond records are.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum BondModel {
    /// Parallel bonds (Potyondy & Cundall 2004).
    #[default]
    Parallel,
    /// Contact bonds with the given strengths.
    Contact(ContactBondProps),
}

/// Why a run was stopped as unstable.
#[derive(Clone, Debug, PartialEq)]
pub struct Unstable {
    /// Step at which it was detected.
    pub step: u64,
    /// Simulated time [s].
    pub time: f64,
    /// What happened.
    pub reason: String,
}

impl std::fmt::Display for Unstable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "unstable at step {} (t = {:.6} s): {}",
            self.step, self.time, self.reason
        )
    }
}

/// A configuration the engine refuses.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfigError(pub String);

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ConfigError {}

#[derive(Clone, Copy)]
struct SyncPtr<T>(*mut T);
unsafe impl<T> Send for SyncPtr<T> {}
unsafe impl<T> Sync for SyncPtr<T> {}
impl<T> SyncPtr<T> {
    /// # Safety
    /// `k` must be in bounds and no other task may touch element `k` at the same time.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn at(&self, k: usize) -> &mut T {
        unsafe { &mut *self.0.add(k) }
    }

    /// # Safety
    /// `start..start + len` must be in bounds and no other task may touch those elements
    /// while the slice lives.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice_mut(&self, start: usize, len: usize) -> &mut [T] {
        unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
    }
    /// # Safety
    /// `0..len` must be in bounds and no task may write those elements while it lives.
    #[inline(always)]
    unsafe fn slice(&self, len: usize) -> &[T] {
        unsafe { std::slice::from_raw_parts(self.0, len) }
    }
}

/// The simulated world: balls, bonds, tools and their state.
#[derive(Clone, Debug)]
pub struct World {
    /// Run parameters.
    pub params: SimParams,
    /// Balls.
    pub balls: Balls,
    /// Bonds, sorted by (i, j), never re-formed once broken.
    pub bonds: Vec<ParallelBond>,
    /// Kind of the bond records.
    pub bond_model: BondModel,
    bond_start: Vec<u32>,
    /// Tools and walls.
    pub tools: Vec<Tool>,
    /// Periodic sides.
    pub periodic: Option<PeriodicBox>,
    /// Ball-ball pairs.
    pub pairs: PairList,
    /// Ball-tool candidates.
    pub tool_list: ToolContactList,
    /// Balls per block of the pair pass (at least the widest index span of a pair).
    block: usize,
    /// (kn, ks, mu) when every ball has the same.
    uniform_material: Option<(f64, f64, f64)>,
    diss: Vec<PairDissipation>,
    tool_slots: Vec<ToolSlot>,
    tool_energy: Vec<ToolEnergy>,
    damp_diss: Vec<f64>,
    poses: Vec<Pose>,
    poses_build: Vec<Pose>,
    tool_reach: Vec<f64>,
    /// Ball centres at the last pair-list build [m].
    x_build: Vec<DVec3>,
    /// Largest ball displacement since the last pair-list build [m].
    max_disp: f64,
    /// Ball centres at the last tool-candidate build [m].
    x_tool_build: Vec<DVec3>,
    /// Simulated time [s].
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// The time step and what set it.
    pub dt_info: TimeStepInfo,
    /// Force and moment on every tool part in the last step, `[tool][part]`.
    pub part_loads: Vec<Vec<PartLoad>>,
    /// Bonds broken so far, in order.
    pub breaks: Vec<BondBreak>,
    /// Energy ledger (kept when `params.track_energy`).
    pub energy: EnergyLedger,
    /// Neighbour builds so far (the ball-ball pair list, with the tool candidates).
    pub rebuilds: u64,
    /// Builds of the tool candidates alone (a tool moved the width of the skin while the
    /// balls stayed within theirs), so far.
    pub tool_rebuilds: u64,
    primed: bool,
    needs_build: bool,
    /// Whether the pair pass may use the SIMD lanes (where the processor has them).
    lanes: bool,
    /// Largest squared ball speed and whether any velocity or spin was not finite, from
    /// the last force evaluation.
    last_speed: (f64, bool),
    /// The balls held still ahead of the moving tools (none without a zone).
    zone: Option<ActiveZone>,
}

impl World {
    /// A world of balls and tools. Checks what the engine itself needs; the scenario layer
    /// checks ranges with user-facing messages.
    pub fn new(
        params: SimParams,
        balls: &[BallSpec],
        tools: Vec<Tool>,
        periodic: Option<PeriodicBox>,
    ) -> Result<Self, ConfigError> {
        if !(params.skin > 0.0 && params.skin.is_finite()) {
            return Err(ConfigError(format!(
                "skin must be > 0 m, got {}",
                params.skin
            )));
        }
        if !(0.0..1.0).contains(&params.local_damping) {
            return Err(ConfigError(format!(
                "local_damping must be in [0, 1), got {}",
                params.local_damping
            )));
        }
        if let TimeStep::Fixed(dt) = params.time_step
            && !(dt > 0.0 && dt.is_finite())
        {
            return Err(ConfigError(format!(
                "dt must be > 0 s and finite, got {dt}"
            )));
        }
        for (k, b) in balls.iter().enumerate() {
            let ok = b.radius > 0.0
                && b.density > 0.0
                && b.kn > 0.0
                && b.ks >= 0.0
                && b.mu >= 0.0
                && b.pos.is_finite()
                && b.vel.is_finite()
                && b.omega.is_finite();
            if !ok {
                return Err(ConfigError(format!(
                    "ball {k}: radius, density and kn must be > 0, ks and mu >= 0, all finite"
                )));
            }
        }
        let b = Balls::from_specs(balls);
        if let Some(p) = &periodic {
            let cut = 2.0 * b.max_radius() + params.skin;
            let l = p.lengths();
            if (p.x && l.x < 3.0 * cut) || (p.y && l.y < 3.0 * cut) {
                return Err(ConfigError(format!(
                    "periodic box must be at least 3 x (2 R_max + skin) = {:.4} m wide",
                    3.0 * cut
                )));
            }
        }
        let n = b.len();
        let poses: Vec<Pose> = tools.iter().map(|t| t.motion.pose(0.0)).collect();
        let part_loads = tools
            .iter()
            .map(|t| vec![PartLoad::default(); t.parts.len()])
            .collect();
        let mut w = World {
            params,
            balls: b,
            bonds: Vec::new(),
            bond_model: BondModel::Parallel,
            bond_start: Vec::new(),
            tools,
            periodic,
            pairs: PairList::default(),
            tool_list: ToolContactList::default(),
            block: 1,
            uniform_material: None,
            diss: Vec::new(),
            tool_slots: Vec::new(),
            tool_energy: Vec::new(),
            damp_diss: vec![0.0; n],
            poses_build: poses.clone(),
            poses,
            tool_reach: Vec::new(),
            x_build: Vec::new(),
            max_disp: 0.0,
            x_tool_build: Vec::new(),
            time: 0.0,
            step: 0,
            dt_info: TimeStepInfo {
                dt: 0.0,
                auto_dt: 0.0,
                critical_dt: 0.0,
                safety: 0.8,
                dashpot_factor: 1.0,
                beta_max: 0.0,
                beta_n_max: 0.0,
                beta_s_max: 0.0,
                rule: DashpotRule::Largest,
                term: TimeStepTerm::Translation,
                ball: 0,
                fixed: false,
            },
            part_loads,
            breaks: Vec::new(),
            energy: EnergyLedger::default(),
            rebuilds: 0,
            tool_rebuilds: 0,
            primed: false,
            needs_build: true,
            lanes: true,
            last_speed: (0.0, false),
            zone: None,
        };
        w.tool_reach = w.compute_tool_reach();
        w.uniform_material = w.balls.mat.first().and_then(|m0| {
            w.balls
                .mat
                .iter()
                .all(|m| m.kn == m0.kn && m.ks == m0.ks && m.mu == m0.mu)
                .then_some((m0.kn, m0.ks, m0.mu))
        });
        w.build();
        Ok(w)
    }

    fn compute_tool_reach(&self) -> Vec<f64> {
        // Unbounded parts (planes) reach as far as the balls' bounding box.
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in &self.balls.pos {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        self.tools
            .iter()
            .map(|t| {
                let mut r = t.reach_about_pivot();
                if t.parts.iter().any(|p| matches!(p.shape, Shape::Plane(_))) && lo.x.is_finite() {
                    let c = t.motion.pivot;
                    let far = (lo - c).abs().max((hi - c).abs()).length();
                    r = r.max(far + self.balls.max_radius());
                }
                r
            })
            .collect()
    }

    /// Allow (the default) or forbid the pair pass's SIMD lanes. The lanes compute the same
    /// numbers as the general path, bit for bit; forbidding them is for checking that.
    pub fn set_simd_lanes(&mut self, allowed: bool) {
        self.lanes = allowed;
    }

    /// Hold the balls more than `ahead` [m] beyond the moving tools' foremost reach still
    /// until the tools come near ([`ActiveZone`]); `None` moves every ball (the default).
    /// The zone starts afresh from the balls' and tools' current positions; the balls it
    /// holds are set at rest (a held ball's contacts see it still). Refused as
    /// [`World::check_active_zone`] says.
    pub fn set_active_zone(&mut self, ahead: Option<f64>) -> Result<(), ConfigError> {
        let Some(a) = ahead else {
            self.zone = None;
            return Ok(());
        };
        self.check_active_zone(a)?;
        let mut z = ActiveZone::new(a);
        z.update(&self.balls.pos, &self.tools, &self.poses);
        // A held ball does not move, and its contacts must see it so: its velocity and spin
        // are zero until it is released (it starts again from rest).
        let n = self.balls.len();
        for i in z.n_move.min(n)..n {
            self.balls.vel[i] = DVec3::ZERO;
            self.balls.omega[i] = DVec3::ZERO;
        }
        self.zone = Some(z);
        Ok(())
    }

    /// Whether an active zone of `ahead` [m] may be set on this world: [`ActiveZone::check`]
    /// on its periodic sides, its tools' motions, its largest radius and its skin.
    pub fn check_active_zone(&self, ahead: f64) -> Result<(), ConfigError> {
        ActiveZone::check(
            ahead,
            self.periodic.is_some_and(|p| p.x),
            self.tools.iter().map(|t| (t.name.as_str(), &t.motion)),
            self.balls.max_radius(),
            self.params.skin,
        )
        .map_err(|e| ConfigError(e.to_string()))
    }

    /// The active zone, if one is set.
    pub fn active_zone(&self) -> Option<&ActiveZone> {
        self.zone.as_ref()
    }

    /// Balls moved (and whose listed pairs are evaluated): all of them without a zone.
    fn live_balls(&self) -> usize {
        let n = self.balls.len();
        self.zone.as_ref().map_or(n, |z| z.n_move.min(n))
    }

    fn update_zone(&mut self) {
        if let Some(z) = &mut self.zone {
            z.update(&self.balls.pos, &self.tools, &self.poses);
        }
    }

    /// Force a neighbour build before the next force evaluation (after moving balls or
    /// tools by hand).
    pub fn invalidate_neighbours(&mut self) {
        self.needs_build = true;
    }

    /// Number of intact bonds.
    pub fn intact_bonds(&self) -> usize {
        self.bonds.iter().filter(|b| b.broken.is_none()).count()
    }

    /// Current pose of tool `t`.
    pub fn pose(&self, t: usize) -> &Pose {
        &self.poses[t]
    }

    /// Install parallel bonds between every pair whose gap is at most `gap_tol` [m]; each
    /// bond's properties come from `props_at(midpoint)`. Existing bonds are replaced.
    pub fn install_parallel_bonds(&mut self, gap_tol: f64, props_at: impl Fn(DVec3) -> BondProps) {
        self.install_bonds(gap_tol, props_at, BondModel::Parallel);
    }

    /// Install contact bonds (point bonds with strengths in newtons, no moment).
    pub fn install_contact_bonds(&mut self, gap_tol: f64, props: ContactBondProps) {
        let dummy = BondProps {
            kn: 0.0,
            ks: 0.0,
            tensile: f64::INFINITY,
            shear: f64::INFINITY,
            radius_mult: 0.0,
        };
        self.install_bonds(gap_tol, |_| dummy, BondModel::Contact(props));
    }

    fn install_bonds(
        &mut self,
        gap_tol: f64,
        props_at: impl Fn(DVec3) -> BondProps,
        model: BondModel,
    ) {
        self.bonds.clear();
        self.bond_start.clear();
        // Make sure the list reaches the gap tolerance.
        let skin = self.params.skin;
        if gap_tol > skin {
            self.params.skin = gap_tol * 1.01;
        }
        self.build();
        self.params.skin = skin;
        let n = self.balls.len();
        self.bond_start = vec![0; n + 1];
        for k in 0..self.pairs.len() {
            let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
            let xj = self.balls.pos[j] + self.pair_shift(k);
            let gap =
                (xj - self.balls.pos[i]).length() - self.balls.radius[i] - self.balls.radius[j];
            if gap <= gap_tol {
                let mid = 0.5 * (self.balls.pos[i] + xj);
                self.bonds.push(ParallelBond::new(
                    i as u32,
                    j as u32,
                    self.balls.radius[i],
                    self.balls.radius[j],
                    props_at(mid),
                ));
                self.bond_start[i + 1] += 1;
            }
        }
        for k in 0..n {
            self.bond_start[k + 1] += self.bond_start[k];
        }
        self.bond_model = model;
        self.needs_build = true;
        self.primed = false;
        self.build();
    }

    /// Overlap of listed pair `k` now, R_i + R_j - distance [m] (negative: a gap).
    #[inline]
    pub fn pair_overlap(&self, k: usize) -> f64 {
        let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
        let xj = self.balls.pos[j] + self.pair_shift(k);
        self.balls.radius[i] + self.balls.radius[j] - (xj - self.balls.pos[i]).length()
    }

    #[inline]
    fn pair_shift(&self, k: usize) -> DVec3 {
        if self.pairs.shift.is_empty() {
            DVec3::ZERO
        } else {
            self.pairs.shift[k]
        }
    }

    /// Neighbour build: wrap, pair list, tool candidates, time step.
    fn build(&mut self) {
        if let Some(p) = self.periodic {
            self.balls.pos.par_iter_mut().for_each(|x| *x = p.wrap(*x));
        }
        let bond_ij: Vec<(u32, u32)> = self.bonds.iter().map(|b| (b.i, b.j)).collect();
        let bond_intact: Vec<bool> = self.bonds.iter().map(|b| b.broken.is_none()).collect();
        let inp = BuildInput {
            pos: &self.balls.pos,
            radius: &self.balls.radius,
            skin: self.params.skin,
            pbc: self.periodic.as_ref(),
            bond_ij: &bond_ij,
            bond_intact: &bond_intact,
            bond_start: &self.bond_start,
        };
        let old = std::mem::take(&mut self.pairs);
        self.pairs = build_pairs(&inp, &old);
        self.build_tools();
        let span = (0..self.pairs.len())
            .map(|k| (self.pairs.j[k] - self.pairs.i[k]) as usize)
            .max()
            .unwrap_or(0);
        // Blocks of span / (PHASES - 1) balls: a block's pairs reach at most PHASES - 1 blocks
        // ahead, so blocks PHASES apart never share a ball.
        self.block = span.div_ceil(PHASES - 1).max(256);
        if self.params.track_energy {
            self.diss
                .resize(self.pairs.len(), PairDissipation::default());
        }
        self.x_build.clone_from(&self.balls.pos);
        self.max_disp = 0.0;
        self.rebuilds += 1;
        self.needs_build = false;
        self.update_time_step();
    }

    /// Tool-candidate build: the balls within the skin of every tool part, with their
    /// contact history carried over. The pair list is left as it is.
    fn build_tools(&mut self) {
        let old_tools = std::mem::take(&mut self.tool_list);
        self.tool_list = build_tool_candidates(
            &self.balls,
            &self.tools,
            &self.poses,
            self.params.skin,
            &old_tools,
        );
        self.tool_slots
            .resize(self.tool_list.cands.len(), ToolSlot::default());
        if self.params.track_energy {
            self.tool_energy
                .resize(self.tool_list.cands.len(), ToolEnergy::default());
        }
        self.x_tool_build.clone_from(&self.balls.pos);
        self.poses_build.clone_from(&self.poses);
        self.update_zone();
    }

    /// Re-evaluate the automatic time step from the current contacts and bonds.
    pub fn update_time_step(&mut self) {
        let n = self.balls.len();
        let mut stiff = vec![BallStiffness::default(); n];
        let law = self.params.law;
        // The largest ratios, normal and shear (an absolute coefficient's per contact).
        let mut beta = match law.dashpot {
            Dashpot::Critical { beta_n, beta_s } => DashpotRatios { beta_n, beta_s },
            Dashpot::None | Dashpot::Absolute { .. } => DashpotRatios::default(),
        };
        let mut any_contact = false;
        for k in 0..self.pairs.len() {
            let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
            let (ri, rj) = (self.balls.radius[i], self.balls.radius[j]);
            let overlap = self.pair_overlap(k);
            let (mi, mj) = (&self.balls.mat[i], &self.balls.mat[j]);
            if overlap > 0.0 {
                any_contact = true;
                let kn = series(mi.kn, mj.kn);
                let ks = series(mi.ks, mj.ks);
                let kr_roll = if law.rolling_mu > 0.0 {
                    let re = ri * rj / (ri + rj);
                    ks * re * re
                } else {
                    0.0
                };
                stiff[i].kt += kn;
                stiff[j].kt += kn;
                // The lever taken as the radius, at least the contact's lever R - U / 2: a
                // rotational stiffness no smaller than with the lever, so a step no longer.
                stiff[i].kr += ks * ri * ri + kr_roll;
                stiff[j].kr += ks * rj * rj + kr_roll;
                if let Dashpot::Absolute { cn, cs } = law.dashpot {
                    let meff = mi.mass * mj.mass / (mi.mass + mj.mass);
                    let bn = cn / (2.0 * (meff * kn).sqrt());
                    let bs = if ks > 0.0 {
                        cs / (2.0 * (meff * ks).sqrt())
                    } else {
                        0.0
                    };
                    beta.beta_n = beta.beta_n.max(bn);
                    beta.beta_s = beta.beta_s.max(bs);
                }
            }
            let b = self.pairs.bond[k];
            if b != NO_BOND {
                let bd = &self.bonds[b as usize];
                let (ka, kr) = bd.stiffness_terms();
                let ks_lever = bd.shear_stiffness_term();
                stiff[i].kt += ka;
                stiff[j].kt += ka;
                stiff[i].kr += kr;
                stiff[j].kr += kr;
                stiff[i].kr_bond_shear += ks_lever * ri * ri;
                stiff[j].kr_bond_shear += ks_lever * rj * rj;
            }
        }
        for (c, st) in self.tool_list.cands.iter().zip(&self.tool_list.state) {
            if st.len == 0 {
                continue;
            }
            any_contact = true;
            let b = c.ball as usize;
            let part = &self.tools[c.tool as usize].parts[c.part as usize];
            let m = &self.balls.mat[b];
            let kn = series(part.material.kn, m.kn) * st.len as f64;
            let ks = series(part.material.ks, m.ks) * st.len as f64;
            let r = self.balls.radius[b];
            stiff[b].kt += kn;
            stiff[b].kr += ks * r * r * if law.rolling_mu > 0.0 { 2.0 } else { 1.0 };
            if let Dashpot::Absolute { cn, cs } = law.dashpot {
                let len = st.len as f64;
                beta.beta_n = beta.beta_n.max(cn / (2.0 * (m.mass * kn / len).sqrt()));
                if ks > 0.0 {
                    beta.beta_s = beta.beta_s.max(cs / (2.0 * (m.mass * ks / len).sqrt()));
                }
            }
        }
        if let (Dashpot::Absolute { cn, cs }, false) = (law.dashpot, any_contact) {
            // No contacts yet, with balls or tools: two equal balls of each size.
            for m in &self.balls.mat {
                beta.beta_n = beta
                    .beta_n
                    .max(cn / (2.0 * (0.5 * m.mass * 0.5 * m.kn).sqrt()));
                if m.ks > 0.0 {
                    beta.beta_s = beta
                        .beta_s
                        .max(cs / (2.0 * (0.5 * m.mass * 0.5 * m.ks).sqrt()));
                }
            }
        }
        let beta_max = beta.beta_n.max(beta.beta_s);
        let balls = &self.balls;
        let iter = (0..n).map(|b| {
            let m = &balls.mat[b];
            (m.mass, m.inertia, m.kn, m.ks, balls.radius[b])
        });
        let (safety, rule) = match self.params.time_step {
            TimeStep::Auto { safety, rule } => (safety, rule),
            TimeStep::Fixed(_) => (0.8, DashpotRule::Largest),
        };
        let est = timestep::estimate(iter, &stiff, beta, rule, safety);
        let (crit, auto, term, ball) = (est.critical, est.auto, est.term, est.ball);
        let (dt, fixed) = match self.params.time_step {
            TimeStep::Auto { .. } => (auto, false),
            TimeStep::Fixed(dt) => (dt, true),
        };
        // A run keeps its first step when the estimate is not finite (no balls).
        let dt = if dt.is_finite() {
            dt
        } else {
            self.dt_info.dt.max(1e-6)
        };
        self.dt_info = TimeStepInfo {
            dt,
            auto_dt: auto,
            critical_dt: crit,
            safety,
            dashpot_factor: est.factor,
            beta_max,
            beta_n_max: beta.beta_n,
            beta_s_max: beta.beta_s,
            rule,
            term,
            ball,
            fixed,
        };
    }

    /// Compute the forces of the current state without advancing any history (the state
    /// before the first step).
    pub fn prime(&mut self) {
        if self.needs_build || self.pairs.start.len() != self.balls.len() + 1 {
            self.build();
        }
        if self.params.track_energy {
            self.forces::<true>(0.0, false, None);
        } else {
            self.forces::<false>(0.0, false, None);
        }
        self.primed = true;
        // The tool contacts are known only now.
        self.update_time_step();
    }

    /// Advance one step. Run from a worker of a rayon pool (`ThreadPool::install`), the
    /// step uses that pool's threads and expects the pool to run nothing else meanwhile (its
    /// force pass waits for every thread of the pool at a barrier); run from any other
    /// thread, it uses rayon's global pool through ordinary parallel loops.
    pub fn step(&mut self) -> Result<(), Unstable> {
        if !self.primed {
            self.prime();
        }
        if self.params.track_energy {
            self.step_impl::<true>()
        } else {
            self.step_impl::<false>()
        }
    }

    /// Advance `n` steps, stopping at the first instability.
    pub fn run(&mut self, n: u64) -> Result<(), Unstable> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    fn step_impl<const E: bool>(&mut self) -> Result<(), Unstable> {
        let dt = self.dt_info.dt;
        let (time0, step0) = (self.time, self.step);
        // 2. Tool poses at the new time (they depend on the time alone, so they come first:
        // a step run in one parallel region needs them before its drift).
        let time1 = self.time + dt;
        for (k, t) in self.tools.iter().enumerate() {
            self.poses[k] = t.motion.pose(time1);
        }
        let mut tool_disp: f64 = 0.0;
        for k in 0..self.tools.len() {
            if self.tools[k].moves() {
                tool_disp = tool_disp.max(
                    self.poses[k].max_displacement_from(&self.poses_build[k], self.tool_reach[k]),
                );
            }
        }
        self.time = time1;
        self.step += 1;
        // Without a moving tool the candidates need no test of their own: the pair list's
        // (balls within half the skin since its build) covers them.
        let tools_move = self.tools.iter().any(|t| t.moves());
        let plan = DriftPlan {
            tools_move,
            tool_disp,
            needs_build: self.needs_build,
        };
        // 1. First half-kick and drift: inside a pool of several threads, in the force
        // pass's parallel region, which goes on to the forces when the lists hold;
        // otherwise on its own (see `forces`).
        let (d, forces_done) = self
            .forces::<E>(dt, true, Some(plan))
            .expect("a drift plan gives its outcome");
        if E {
            self.energy.work_gravity += d.work_gravity;
        }
        if d.bad {
            // Back to the state before the step, as the error reports it.
            (self.time, self.step) = (time0, step0);
            for (k, t) in self.tools.iter().enumerate() {
                self.poses[k] = t.motion.pose(time0);
            }
            return Err(self.unstable("a ball position became NaN or infinite".into()));
        }
        // 3. Neighbour build.
        self.max_disp = d.maxd2.sqrt();
        if !forces_done {
            // The pair list holds while no two balls can have closed the skin between them;
            // the tool candidates while no ball and tool surface can have (each measured
            // since its own last build).
            let skin = self.params.skin;
            if 2.0 * self.max_disp > skin || self.needs_build {
                self.build();
            } else if d.maxt2.sqrt() + tool_disp > skin {
                self.build_tools();
                self.tool_rebuilds += 1;
            }
            self.forces::<E>(dt, true, None);
        }
        // 7. Stability.
        let (vmax2, anybad) = self.last_speed;
        if anybad {
            return Err(self.unstable("a ball velocity became NaN or infinite".into()));
        }
        if vmax2 > self.params.max_speed * self.params.max_speed {
            return Err(self.unstable(format!(
                "runaway kinetic energy: a ball reached {:.3e} m/s (limit {:.3e} m/s); \
                 the time step {:.3e} s may be too large for the stiffness",
                vmax2.sqrt(),
                self.params.max_speed,
                dt
            )));
        }
        Ok(())
    }

    /// Step 1 on its own: the first half-kick and drift of every ball, in parallel over
    /// ball chunks, their reports folded in chunk order.
    fn drift<const E: bool>(&mut self, dt: f64, tools_move: bool) -> DriftChunk {
        // Balls `n_move..` are held still (an active zone): their sums are cleared alone.
        let n_move = self.live_balls();
        let b = &mut self.balls;
        let inp = DriftInputs {
            dt,
            gravity: self.params.gravity,
            inv: &b.inv,
            x_build: &self.x_build,
            x_tool_build: &self.x_tool_build,
            tools_move,
            n_move,
        };
        let chunks: Vec<DriftChunk> = b
            .pos
            .par_chunks_mut(BALL_CHUNK)
            .zip(b.vel.par_chunks_mut(BALL_CHUNK))
            .zip(b.omega.par_chunks_mut(BALL_CHUNK))
            .zip(b.force.par_chunks_mut(BALL_CHUNK))
            .zip(b.torque.par_chunks_mut(BALL_CHUNK))
            .enumerate()
            .map(|(c, ((((pos, vel), omega), force), torque))| {
                let s = DriftSlices {
                    pos,
                    vel,
                    omega,
                    force,
                    torque,
                };
                drift_chunk::<E>(s, c * BALL_CHUNK, &inp)
            })
            .collect();
        DriftChunk::fold(&chunks)
    }

    fn unstable(&self, reason: String) -> Unstable {
        Unstable {
            step: self.step,
            time: self.time,
            reason,
        }
    }

    /// Steps 4-7: contacts, bonds, tools, sums and the second half-kick (when `kick`).
    ///
    /// With a `plan`, step 1 (the first half-kick and drift) runs first, in the same
    /// parallel region, and the force pass goes on only when the lists hold after it
    /// ([`lists_hold`]). It then returns the drift's report and whether the forces were
    /// done (when not, the caller builds the lists and calls again without a plan).
    fn forces<const E: bool>(
        &mut self,
        dt: f64,
        kick: bool,
        plan: Option<DriftPlan>,
    ) -> Option<(DriftChunk, bool)> {
        // The drift's half-kick reads the last evaluation's sums, which a first evaluation
        // would clear.
        debug_assert!(plan.is_none() || kick, "a drift plan needs a kicking step");
        // One parallel region for the whole pass needs a pool that runs only this world (as
        // every run does: see `step`); elsewhere the drift runs on its own first.
        let threads = rayon::current_num_threads();
        let region = threads > 1 && rayon::current_thread_index().is_some();
        if let Some(p) = plan
            && !region
        {
            return Some((self.drift::<E>(dt, p.tools_move), false));
        }
        let law = self.params.law;
        let np = self.pairs.len();
        // Balls `n_move..` are held still (an active zone), and the pairs listed under them
        // (pairs of two held balls) are not evaluated. Every ball's tool contacts are, so
        // that a wall's load counts the held balls (constant while they are held).
        let n_move = self.live_balls();
        let nb = self.balls.len();
        let contact_bond = match self.bond_model {
            BondModel::Parallel => None,
            BondModel::Contact(p) => Some(p),
        };
        if E && self.diss.len() != np {
            self.diss.resize(np, PairDissipation::default());
        }
        if E && self.tool_energy.len() != self.tool_list.cands.len() {
            self.tool_energy
                .resize(self.tool_list.cands.len(), ToolEnergy::default());
        }
        // 4. Pairs.
        // Pair forces are added straight into the balls' sums. Blocks of `block` balls are
        // done in PHASES phases, block b in phase b % PHASES: a pair's second ball lies at
        // most PHASES - 1 blocks after its first ball's (the build sizes blocks so), so tasks
        // running together never touch the same ball, and every ball receives its
        // contributions in an order fixed by the blocks, not by the threads.
        if !kick {
            // Stepping zeroes the sums in its first pass; a first evaluation does it here.
            for f in self.balls.force.iter_mut() {
                *f = DVec3::ZERO;
            }
            for t in self.balls.torque.iter_mut() {
                *t = DVec3::ZERO;
            }
        }
        let st = SyncPtr(self.pairs.state.as_mut_ptr());
        let active = SyncPtr(self.pairs.active.as_mut_ptr());
        let bp = SyncPtr(self.bonds.as_mut_ptr());
        let dp = SyncPtr(self.diss.as_mut_ptr());
        let fo = SyncPtr(self.balls.force.as_mut_ptr());
        let to = SyncPtr(self.balls.torque.as_mut_ptr());
        let vel = SyncPtr(self.balls.vel.as_mut_ptr());
        let om = SyncPtr(self.balls.omega.as_mut_ptr());
        let pos = SyncPtr(self.balls.pos.as_mut_ptr());
        let pairs = &self.pairs;
        let balls = &self.balls;
        let periodic = !pairs.shift.is_empty();
        let pass = PairPass {
            pairs,
            balls,
            periodic,
            law,
            contact_bond,
            dt,
            st,
            bp,
            dp,
            fo,
            to,
            active,
            uniform: self.uniform_material,
            has_bonds: !self.bonds.is_empty(),
        };
        let simd = self.lanes && cpu_has_avx2();
        let block = self.block.max(1);
        // The pairs listed under balls `n_move..` join two held balls (a pair is listed under
        // its lower index) and are skipped.
        let nblocks = n_move.div_ceil(block);
        // Each block's broken bonds and each ball chunk's (largest v^2, non-finite) go to
        // their own slots, read afterwards in a fixed order.
        let mut broken: Vec<Vec<(u32, BreakMode, u32)>> = vec![Vec::new(); nblocks];
        let nchunks = nb.div_ceil(BALL_CHUNK);
        let mut speeds: Vec<(f64, bool)> = vec![(0.0, false); nchunks];
        let broken_at = SyncPtr(broken.as_mut_ptr());
        let speed_at = SyncPtr(speeds.as_mut_ptr());
        // 1. (with a plan) The drift, each chunk's report in its own slot.
        let mut drifts = vec![DriftChunk::default(); if plan.is_some() { nchunks } else { 0 }];
        let drift_at = SyncPtr(drifts.as_mut_ptr());
        let drift_in = DriftInputs {
            dt,
            gravity: self.params.gravity,
            inv: &balls.inv,
            x_build: &self.x_build,
            x_tool_build: &self.x_tool_build,
            tools_move: plan.is_some_and(|p| p.tools_move),
            n_move,
        };
        let drift_one = |c: usize| {
            let base = c * BALL_CHUNK;
            let len = (base + BALL_CHUNK).min(nb) - base;
            // SAFETY: the balls of chunk c are this task's alone, and no other stage reads
            // or writes any ball until every chunk's drift is done (the barrier after it).
            let s = unsafe {
                DriftSlices {
                    pos: pos.slice_mut(base, len),
                    vel: vel.slice_mut(base, len),
                    omega: om.slice_mut(base, len),
                    force: fo.slice_mut(base, len),
                    torque: to.slice_mut(base, len),
                }
            };
            let r = drift_chunk::<E>(s, base, &drift_in);
            // SAFETY: chunk c's slot is written by its task only.
            unsafe { *drift_at.at(c) = r };
        };
        let skin = self.params.skin;
        // Whether the force pass may go on after the drift (every thread that asks reads
        // the same reports, so all decide alike).
        let go_on = |reports: &[DriftChunk]| {
            plan.is_none_or(|p| {
                lists_hold(&DriftChunk::fold(reports), skin, p.needs_build, p.tool_disp)
            })
        };
        let pair_block = |blk: usize| {
            let b0 = blk * block;
            let b1 = (b0 + block).min(n_move);
            let out = pass.run::<E>(b0, b1, simd);
            // SAFETY: block blk's slot is written by its task only.
            unsafe { *broken_at.at(blk) = out };
        };
        // 5. Tools (inside 6).
        let tl = &mut self.tool_list;
        let tools = &self.tools;
        let poses = &self.poses;
        let refs: Vec<DVec3> = tools
            .iter()
            .zip(poses)
            .map(|(t, p)| p.to_world(t.reference))
            .collect();
        let tris = &tl.tris;
        let cands = &tl.cands;
        let te = SyncPtr(self.tool_energy.as_mut_ptr());
        let tstate = SyncPtr(tl.state.as_mut_ptr());
        let tslot = SyncPtr(self.tool_slots.as_mut_ptr());
        // 6. Sums, gravity, damping, second half-kick.
        let g = self.params.gravity;
        let alpha = self.params.local_damping;
        let h = 0.5 * dt;
        let tstart = &tl.ball_start;
        let b = &self.balls;
        let inv = &b.inv;
        let (bpos, brad, bmat) = (&b.pos, &b.radius, &b.mat);
        let damp = SyncPtr(self.damp_diss.as_mut_ptr());
        let ball_chunk = |c: usize| {
            let base = c * BALL_CHUNK;
            let end = (base + BALL_CHUNK).min(nb);
            let mut vmax2: f64 = 0.0;
            let mut bad = false;
            // Stands in for the ledger outside energy mode (never read there).
            let mut scratch = ToolEnergy::default();
            for i in base..end {
                let iv = &inv[i];
                // SAFETY: ball i belongs to chunk c, which is this task's alone; the pair
                // pass that also wrote its sums has finished.
                let (vel, om, fo, to) = unsafe { (vel.at(i), om.at(i), fo.at(i), to.at(i)) };
                let mut f = *fo + g * iv.mass;
                let mut t = *to;
                // 5. The ball's tool contacts, with its half-step velocity.
                let ball = BallState {
                    pos: bpos[i],
                    vel: *vel,
                    omega: *om,
                    radius: brad[i],
                    mat: &bmat[i],
                };
                let c0 = tstart[i] as usize;
                let c1 = tstart[i + 1] as usize;
                for (off, cand) in cands[c0..c1].iter().enumerate() {
                    let c = c0 + off;
                    let ti = cand.tool as usize;
                    // SAFETY: candidate c belongs to ball i, which is this task's; the
                    // ledger exists in energy mode.
                    let (st, energy) =
                        unsafe { (tstate.at(c), if E { te.at(c) } else { &mut scratch }) };
                    let s = tool_interaction::<E>(
                        cand, st, tris, &ball, &tools[ti], &poses[ti], refs[ti], &law, dt, energy,
                    );
                    f += s.f;
                    t += s.t;
                    // SAFETY: as above.
                    unsafe { *tslot.at(c) = s };
                }
                let mut fd = DVec3::ZERO;
                let mut td = DVec3::ZERO;
                if alpha > 0.0 {
                    let v = *vel;
                    let w = *om;
                    fd = DVec3::new(
                        -alpha * f.x.abs() * sgn0(v.x),
                        -alpha * f.y.abs() * sgn0(v.y),
                        -alpha * f.z.abs() * sgn0(v.z),
                    );
                    td = DVec3::new(
                        -alpha * t.x.abs() * sgn0(w.x),
                        -alpha * t.y.abs() * sgn0(w.y),
                        -alpha * t.z.abs() * sgn0(w.z),
                    );
                    f += fd;
                    t += td;
                }
                *fo = f;
                *to = t;
                // Work on registers and store once (no reload of a value just stored).
                let (mut v, mut w) = (*vel, *om);
                // A held ball stays at rest (and in its place).
                let kick = kick && i < n_move;
                if kick {
                    v += f * (h * iv.inv_mass);
                    w += t * (h * iv.inv_inertia);
                    *vel = v;
                    *om = w;
                }
                if E && alpha > 0.0 {
                    let work = if kick {
                        -(fd.dot(v) + td.dot(w)) * dt
                    } else {
                        0.0
                    };
                    // SAFETY: ball i is this task's.
                    unsafe { *damp.at(i) = work };
                }
                let v2 = v.length_squared();
                vmax2 = vmax2.max(v2);
                bad |= !(v2.is_finite() && w.is_finite());
            }
            // SAFETY: chunk c's slot is written by its task only.
            unsafe { *speed_at.at(c) = (vmax2, bad) };
        };
        let drift_out = if threads <= 1 {
            for phase in 0..PHASES {
                (phase..nblocks).step_by(PHASES).for_each(pair_block);
            }
            (0..nchunks).for_each(ball_chunk);
            None
        } else if region {
            // Inside a pool that runs only this world (as every run does: see `step`): one
            // region for the whole pass, its threads taking the blocks of a phase, then the
            // ball chunks, in turn, with a barrier between the stages (the work per block is
            // the same whoever does it). Each stage's items are claimed in per-thread
            // segments (`Claims`), so a thread works the same balls in every stage and step.
            let barrier = SpinBarrier::new(threads);
            // A panic in a task must not leave the others waiting at the barrier: it is
            // caught, the remaining work is skipped, and it is raised again once all are out.
            let failed = std::sync::atomic::AtomicBool::new(false);
            let panic: std::sync::Mutex<Option<Box<dyn std::any::Any + Send>>> =
                std::sync::Mutex::new(None);
            let guarded = |work: &dyn Fn()| {
                if failed.load(Ordering::Relaxed) {
                    return;
                }
                if let Err(p) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(work)) {
                    failed.store(true, Ordering::Relaxed);
                    if let Ok(mut slot) = panic.lock() {
                        slot.get_or_insert(p);
                    }
                }
            };
            let drift_claims = Claims::new(nchunks, threads);
            // Phase p's blocks are p, p + PHASES, ...: item q is block p + PHASES q.
            let phase_claims: [Claims; PHASES] = std::array::from_fn(|p| {
                Claims::new(nblocks.saturating_sub(p).div_ceil(PHASES), threads)
            });
            let chunk_claims = Claims::new(nchunks, threads);
            rayon::broadcast(|ctx| {
                let me = ctx.index();
                if plan.is_some() {
                    guarded(&|| {
                        while let Some(c) = drift_claims.take(me) {
                            drift_one(c);
                        }
                    });
                    barrier.wait();
                    // SAFETY: the barrier has passed: every slot is written (or, after a
                    // panic in a drift chunk, left at its default) and seen, and no task
                    // writes one any more.
                    let reports = unsafe { drift_at.slice(nchunks) };
                    // The decision reads only the settled reports, so every thread takes
                    // the same one. (Not `failed`: a thread already in the pair phase may
                    // set it while another is still here, and the one that left would
                    // leave the rest waiting at the phase's barrier. After a panic the
                    // threads go on, every stage skips its work, and it is raised below.)
                    if !go_on(reports) {
                        return;
                    }
                }
                for (phase, claims) in phase_claims.iter().enumerate() {
                    guarded(&|| {
                        while let Some(q) = claims.take(me) {
                            pair_block(phase + PHASES * q);
                        }
                    });
                    barrier.wait();
                }
                guarded(&|| {
                    while let Some(c) = chunk_claims.take(me) {
                        ball_chunk(c);
                    }
                });
            });
            if let Some(p) = panic.into_inner().ok().flatten() {
                std::panic::resume_unwind(p);
            }
            let d = plan.map(|_| DriftChunk::fold(&drifts));
            if d.is_some() && !go_on(&drifts) {
                return d.map(|d| (d, false));
            }
            d
        } else {
            for phase in 0..PHASES {
                let blocks: Vec<usize> = (phase..nblocks).step_by(PHASES).collect();
                blocks.into_par_iter().for_each(pair_block);
            }
            (0..nchunks).into_par_iter().for_each(ball_chunk);
            None
        };
        self.last_speed = speeds
            .into_iter()
            .fold((0.0, false), |a, x| (a.0.max(x.0), a.1 | x.1));
        // Bond breaks, in block order within each phase, phase by phase.
        let order = (0..PHASES).flat_map(|p| (p..nblocks).step_by(PHASES));
        for (bidx, mode, k) in order.flat_map(|blk| std::mem::take(&mut broken[blk])) {
            let shift = self.pair_shift(k as usize);
            let bd = &mut self.bonds[bidx as usize];
            let mid = 0.5 * (self.balls.pos[bd.i as usize] + self.balls.pos[bd.j as usize] + shift);
            self.breaks.push(BondBreak {
                bond: bidx,
                mode,
                step: self.step,
                time: self.time,
                position: mid,
                sigma_max: bd.sigma_max(),
                tau_max: bd.tau_max(),
            });
            // A broken bond carries nothing.
            bd.fn_ = 0.0;
            bd.fs = DVec3::ZERO;
            bd.mn = 0.0;
            bd.ms = DVec3::ZERO;
        }
        // 7. Tool loads and the ledger, in fixed order.
        for loads in self.part_loads.iter_mut() {
            for l in loads.iter_mut() {
                *l = PartLoad::default();
            }
        }
        let mut power = 0.0;
        let mut slip = 0.0;
        let mut dash = 0.0;
        for (k, (c, s)) in self
            .tool_list
            .cands
            .iter()
            .zip(&self.tool_slots)
            .enumerate()
        {
            if s.contacts == 0 {
                continue;
            }
            let l = &mut self.part_loads[c.tool as usize][c.part as usize];
            l.force -= s.f;
            l.torque += s.t_tool;
            l.contacts += s.contacts;
            if E {
                let e = &self.tool_energy[k];
                power += e.power;
                slip += e.slip;
                // Dashpot loss: its force times the whole-step relative velocity.
                let b = c.ball as usize;
                for q in 0..s.contacts as usize {
                    let dv = self.balls.vel[b] + self.balls.omega[b].cross(-e.nl[q]) - e.vs[q];
                    dash += -e.fd[q].dot(dv) * dt;
                }
            }
        }
        if E && kick {
            // The pairs listed under balls `n_move..` were not evaluated.
            let np_live = self.pairs.start.get(n_move).map_or(np, |&p| p as usize);
            for (k, d) in self.diss.iter().enumerate().take(np_live) {
                slip += d.slip;
                if d.fd != DVec3::ZERO {
                    let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
                    let b = &self.balls;
                    let vci = b.vel[i] + b.omega[i].cross(d.n * d.li);
                    let vcj = b.vel[j] - b.omega[j].cross(d.n * d.lj);
                    dash += -d.fd.dot(vcj - vci) * dt;
                }
            }
            self.energy.work_tools += power * dt;
            self.energy.slip += slip;
            self.energy.dashpot += dash;
            if alpha > 0.0 {
                self.energy.local_damping += self.damp_diss.iter().sum::<f64>();
            }
        }
        drift_out.map(|d| (d, true))
    }

    /// Energy stored now: kinetic and strain.
    pub fn energy_state(&self) -> EnergyState {
        let law = self.params.law;
        let mut contact = 0.0;
        for k in 0..self.pairs.len() {
            let s = &self.pairs.state[k];
            if s.n_prev == DVec3::ZERO {
                continue;
            }
            let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
            let (ri, rj) = (self.balls.radius[i], self.balls.radius[j]);
            let overlap = self.pair_overlap(k);
            let (mi, mj) = (&self.balls.mat[i], &self.balls.mat[j]);
            let k = ContactConstants::resolve(
                &law,
                mi.kn,
                mj.kn,
                mi.ks,
                mj.ks,
                0.0,
                || 1.0,
                || ri * rj / (ri + rj),
            );
            contact += strain(&k, overlap, s.hist.fs, s.hist.mr);
        }
        for (c, s) in self.tool_list.cands.iter().zip(&self.tool_list.state) {
            let b = c.ball as usize;
            let part = &self.tools[c.tool as usize].parts[c.part as usize];
            let m = &self.balls.mat[b];
            let r = self.balls.radius[b];
            let k = ContactConstants::resolve(
                &law,
                part.material.kn,
                m.kn,
                part.material.ks,
                m.ks,
                0.0,
                || 1.0,
                || r,
            );
            for q in 0..s.len as usize {
                contact += strain(&k, s.c[q].overlap, s.c[q].hist.fs, s.c[q].hist.mr);
            }
        }
        EnergyState {
            kinetic: self.balls.kinetic_energy(),
            contact_strain: contact,
            bond_strain: self.bonds.iter().map(|b| b.strain_energy()).sum(),
        }
    }

    /// A bit-for-bit hash of the balls as they are: positions, velocities, spins, radii and
    /// materials (stiffnesses, friction, mass), in storage order. Names a bed that was not
    /// generated (a lattice, a data file) the way a generated bed's cache key does.
    pub fn ball_set_hash(&self) -> u64 {
        let mut h = Fnv::new();
        for k in 0..self.balls.len() {
            h.v(self.balls.pos[k]);
            h.v(self.balls.vel[k]);
            h.v(self.balls.omega[k]);
            h.f(self.balls.radius[k]);
            let m = &self.balls.mat[k];
            for x in [m.kn, m.ks, m.mu, m.mass] {
                h.f(x);
            }
        }
        h.0
    }

    /// A hash (FNV-1a, 64 bits) of the state: time and step, positions, velocities, spins and
    /// force sums, the pairs with their contact history, the bonds with their loads and
    /// breaks (each event's bond, step, time, mode, position and stresses), the tool contacts' shear,
    /// rolling moment and normals, and the tool loads. The moment sums and
    /// the energy ledger are not in it. Different hashes mean different states; equal hashes
    /// mean equal states but for a collision (about 2^-64).
    pub fn state_hash(&self) -> u64 {
        let mut h = Fnv::new();
        h.f(self.time);
        h.u(self.step);
        for k in 0..self.balls.len() {
            h.v(self.balls.pos[k]);
            h.v(self.balls.vel[k]);
            h.v(self.balls.omega[k]);
            h.v(self.balls.force[k]);
        }
        for k in 0..self.pairs.len() {
            h.u(self.pairs.i[k] as u64);
            h.u(self.pairs.j[k] as u64);
            let s = &self.pairs.state[k];
            h.v(s.hist.fs);
            h.v(s.hist.mr);
            h.v(s.n_prev);
        }
        for b in &self.bonds {
            h.f(b.fn_);
            h.v(b.fs);
            h.f(b.mn);
            h.v(b.ms);
            h.u(mode_code(b.broken));
        }
        for s in &self.tool_list.state {
            for q in 0..s.len as usize {
                h.v(s.c[q].hist.fs);
                h.v(s.c[q].hist.mr);
                h.v(s.c[q].n_prev);
            }
        }
        for loads in &self.part_loads {
            for l in loads {
                h.v(l.force);
                h.v(l.torque);
            }
        }
        for e in &self.breaks {
            h.u(e.bond as u64);
            h.u(e.step);
            h.f(e.time);
            h.u(mode_code(Some(e.mode)));
            h.v(e.position);
            h.f(e.sigma_max);
            h.f(e.tau_max);
        }
        h.0
    }
}

/// A bond's break mode as a number for the state hash: 0 unbroken, 1 tension, 2 shear.
fn mode_code(m: Option<BreakMode>) -> u64 {
    match m {
        None => 0,
        Some(BreakMode::Tension) => 1,
        Some(BreakMode::Shear) => 2,
    }
}

fn strain(k: &ContactConstants, overlap: f64, fs: DVec3, mr: DVec3) -> f64 {
    let mut e = 0.0;
    if overlap > 0.0 {
        e += 0.5 * k.kn * overlap * overlap;
    }
    if k.ks > 0.0 {
        e += 0.5 * fs.length_squared() / k.ks;
        let kr = k.ks * k.r_eff * k.r_eff;
        if kr > 0.0 {
            e += 0.5 * mr.length_squared() / kr;
        }
    }
    e
}

/// The ball-ball pass over one range of first balls: each task owns the pairs of its balls.
struct PairPass<'a> {
    pairs: &'a PairList,
    balls: &'a Balls,
    periodic: bool,
    law: super::params::ContactLaw,
    contact_bond: Option<ContactBondProps>,
    dt: f64,
    st: SyncPtr<super::neighbor::PairState>,
    fo: SyncPtr<DVec3>,
    to: SyncPtr<DVec3>,
    bp: SyncPtr<ParallelBond>,
    dp: SyncPtr<PairDissipation>,
    active: SyncPtr<u8>,
    /// (kn, ks, mu) when every ball has the same.
    uniform: Option<(f64, f64, f64)>,
    /// Whether the world has bonds at all.
    has_bonds: bool,
}

/// Whether this processor runs the AVX2 build of the hot loops (same results bit for bit:
/// no fused multiply-adds are formed).
fn cpu_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

// Four lanes from an expression in the lane index `l`, written out lane by lane (macros, not
// closures: a closure does not inherit its enclosing function's AVX2, and lane types used in
// one become calls).
#[cfg(target_arch = "x86_64")]
macro_rules! f4 {
    (|$l:ident| $e:expr) => {
        F::new([
            {
                let $l = 0;
                $e
            },
            {
                let $l = 1;
                $e
            },
            {
                let $l = 2;
                $e
            },
            {
                let $l = 3;
                $e
            },
        ])
    };
}
#[cfg(target_arch = "x86_64")]
macro_rules! v4 {
    (|$l:ident| $e:expr) => {
        V {
            x: f4!(|$l| ($e).x),
            y: f4!(|$l| ($e).y),
            z: f4!(|$l| ($e).z),
        }
    };
}

impl PairPass<'_> {
    fn run<const E: bool>(&self, b0: usize, b1: usize, simd: bool) -> Vec<(u32, BreakMode, u32)> {
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: the processor has AVX2 (checked by the caller).
            return unsafe { self.run_avx2::<E>(b0, b1) };
        }
        let _ = simd;
        self.run_plain::<E, false>(b0, b1)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2<const E: bool>(&self, b0: usize, b1: usize) -> Vec<(u32, BreakMode, u32)> {
        self.run_plain::<E, true>(b0, b1)
    }

    /// Add a pair's force and moments to its two balls.
    #[inline(always)]
    fn scatter(&self, i: usize, j: usize, pf: &PairForce) {
        // SAFETY: balls i and j lie in this task's block or the next, which no task of the
        // same phase touches (see `World::forces`).
        unsafe {
            *self.fo.at(i) -= pf.f;
            *self.to.at(i) += pf.ti;
            *self.fo.at(j) += pf.f;
            *self.to.at(j) += pf.tj;
        }
    }

    /// One pair through the general path.
    #[inline(always)]
    fn scalar_pair<const E: bool>(&self, k: usize, out: &mut Vec<(u32, BreakMode, u32)>) {
        let b = self.balls;
        let i = self.pairs.i[k] as usize;
        let j = self.pairs.j[k] as usize;
        let xj = if self.periodic {
            b.pos[j] + self.pairs.shift[k]
        } else {
            b.pos[j]
        };
        let pb = PairBalls {
            xi: b.pos[i],
            xj,
            vi: b.vel[i],
            vj: b.vel[j],
            wi: b.omega[i],
            wj: b.omega[j],
            ri: b.radius[i],
            rj: b.radius[j],
            mi: &b.mat[i],
            mj: &b.mat[j],
        };
        let bidx = self.pairs.bond[k];
        // SAFETY: pair k belongs to this task only, and each bond to exactly one pair.
        let s = unsafe { self.st.at(k) };
        let bond = if bidx == NO_BOND {
            None
        } else {
            Some(unsafe { self.bp.at(bidx as usize) })
        };
        let mut local = PairDissipation::default();
        let (pf, brk) = pair_interaction::<E>(
            s,
            bond,
            self.contact_bond,
            &pb,
            &self.law,
            self.dt,
            &mut local,
        );
        // SAFETY: as above.
        unsafe { *self.active.at(k) = u8::from(s.n_prev != DVec3::ZERO) };
        self.scatter(i, j, &pf);
        if E {
            // SAFETY: as above, slot k is this task's.
            unsafe { *self.dp.at(k) = local };
        }
        if let Some(m) = brk {
            out.push((bidx, m, k as u32));
        }
    }

    /// Four pairs, one after the other, through the general path.
    #[inline(always)]
    fn group_general(&self, ks: &[u32; LANE_W], out: &mut Vec<(u32, BreakMode, u32)>) {
        for &k in ks {
            self.scalar_pair::<false>(k as usize, out);
        }
    }

    /// Four pairs: through the lane path with `LANES` (the general path when a lane needs
    /// it), otherwise through the general path. Either way their sums are added in lane order,
    /// so both give the same state bit for bit. `LANES` only in code compiled with AVX2, on a
    /// processor that has it.
    #[inline(always)]
    fn group<const LANES: bool>(
        &self,
        ks: &[u32; LANE_W],
        bonded: bool,
        out: &mut Vec<(u32, BreakMode, u32)>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if LANES {
            self.group_lanes(ks, bonded, out);
            return;
        }
        let _ = bonded;
        self.group_general(ks, out);
    }

    /// Four pairs through the lane path (the general path when a lane needs it).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn group_lanes(&self, ks: &[u32; LANE_W], bonded: bool, out: &mut Vec<(u32, BreakMode, u32)>) {
        let b = self.balls;
        // Build each lane vector from its four values at once (no store-to-load stalls).
        let kk = ks.map(|k| k as usize);
        // SAFETY: the group's pair indices come from this task's range of the list.
        let ii = kk.map(|k| unsafe { *self.pairs.i.get_unchecked(k) } as usize);
        let jj = kk.map(|k| unsafe { *self.pairs.j.get_unchecked(k) } as usize);
        let shift = |l: usize| {
            if self.periodic {
                self.pairs.shift[kk[l]]
            } else {
                DVec3::ZERO
            }
        };
        let sh = [shift(0), shift(1), shift(2), shift(3)];
        // SAFETY (for the reads below): the pairs and bonds of this group belong to this
        // task only.
        let st = kk.map(|k| unsafe { &*self.st.at(k) });
        // SAFETY: pair indices and their ball indices are in range by construction of the
        // pair list.
        let pos = |x: usize| unsafe { *b.pos.get_unchecked(x) };
        let vel = |x: usize| unsafe { *b.vel.get_unchecked(x) };
        let om = |x: usize| unsafe { *b.omega.get_unchecked(x) };
        let rad = |x: usize| unsafe { *b.radius.get_unchecked(x) };
        let mat = |x: usize| unsafe { b.mat.get_unchecked(x) };
        let critical = matches!(self.law.dashpot, super::params::Dashpot::Critical { .. });
        let inp = LaneIn {
            xi: v4!(|l| pos(ii[l])),
            xj: v4!(|l| pos(jj[l]) + sh[l]),
            vi: v4!(|l| vel(ii[l])),
            vj: v4!(|l| vel(jj[l])),
            wi: v4!(|l| om(ii[l])),
            wj: v4!(|l| om(jj[l])),
            ri: f4!(|l| rad(ii[l])),
            rj: f4!(|l| rad(jj[l])),
            kni: match self.uniform {
                Some(u) => F::splat(u.0),
                None => f4!(|l| mat(ii[l]).kn),
            },
            knj: match self.uniform {
                Some(u) => F::splat(u.0),
                None => f4!(|l| mat(jj[l]).kn),
            },
            ksi: match self.uniform {
                Some(u) => F::splat(u.1),
                None => f4!(|l| mat(ii[l]).ks),
            },
            ksj: match self.uniform {
                Some(u) => F::splat(u.1),
                None => f4!(|l| mat(jj[l]).ks),
            },
            mui: match self.uniform {
                Some(u) => F::splat(u.2),
                None => f4!(|l| mat(ii[l]).mu),
            },
            muj: match self.uniform {
                Some(u) => F::splat(u.2),
                None => f4!(|l| mat(jj[l]).mu),
            },
            // Masses matter only to critical-ratio dashpots.
            mi: if critical {
                f4!(|l| mat(ii[l]).mass)
            } else {
                F::splat(1.0)
            },
            mj: if critical {
                f4!(|l| mat(jj[l]).mass)
            } else {
                F::splat(1.0)
            },
            fs: v4!(|l| st[l].hist.fs),
            n_prev: v4!(|l| st[l].n_prev),
        };
        let bin = if bonded {
            let bd = kk.map(|k| unsafe { &*self.bp.at(self.pairs.bond[k] as usize) });
            BondIn {
                radius: f4!(|l| bd[l].radius),
                kn: f4!(|l| bd[l].props.kn),
                ks: f4!(|l| bd[l].props.ks),
                tensile: f4!(|l| bd[l].props.tensile),
                shear: f4!(|l| bd[l].props.shear),
                fn_: f4!(|l| bd[l].fn_),
                fs: v4!(|l| bd[l].fs),
                mn: f4!(|l| bd[l].mn),
                ms: v4!(|l| bd[l].ms),
            }
        } else {
            BondIn::default()
        };
        let Some(o) = pairs4(&inp, bonded.then_some(&bin), &self.law, self.dt) else {
            self.group_general(ks, out);
            return;
        };
        let g3 = |v: &V| {
            let (x, y, z) = (v.x.get(), v.y.get(), v.z.get());
            [0, 1, 2, 3].map(|l| DVec3::new(x[l], y[l], z[l]))
        };
        let (of, oti, otj, ofs, on) = (g3(&o.f), g3(&o.ti), g3(&o.tj), g3(&o.fs), g3(&o.n));
        let (bfn, bmn) = (o.bond.fn_.get(), o.bond.mn.get());
        let (bfs, bms) = (g3(&o.bond.fs), g3(&o.bond.ms));
        let (tension, shear) = (o.tension.get(), o.shear.get());
        for (l, &k) in ks.iter().enumerate() {
            let k = k as usize;
            // SAFETY: pair k and its bond belong to this task only.
            let st = unsafe { self.st.at(k) };
            let pf = PairForce {
                f: of[l],
                ti: oti[l],
                tj: otj[l],
            };
            self.scatter(ii[l], jj[l], &pf);
            st.hist.fs = ofs[l];
            st.n_prev = on[l];
            // SAFETY: as above.
            unsafe { *self.active.at(k) = 1 };
            if bonded {
                let bidx = self.pairs.bond[k];
                let bd = unsafe { self.bp.at(bidx as usize) };
                bd.fn_ = bfn[l];
                bd.fs = bfs[l];
                bd.mn = bmn[l];
                bd.ms = bms[l];
                let mode = if tension[l] {
                    Some(BreakMode::Tension)
                } else if shear[l] {
                    Some(BreakMode::Shear)
                } else {
                    None
                };
                if let Some(m) = mode {
                    bd.broken = Some(m);
                    out.push((bidx, m, k as u32));
                }
            }
        }
    }

    /// The lane path's screen of pairs `p0..p1` in a world without bonds: four listed pairs
    /// at a time, their test of touching in lanes, and the touching ones put into groups by
    /// counting rather than by a branch per pair (in a loose bed the outcome follows no
    /// order). Groups fill, and are evaluated, in the same order as in the general screen
    /// (`run_plain`), so the state comes out the same bit for bit. A bonded world keeps the
    /// general screen: nearly all its touching pairs are bonded, found by the bond's flag
    /// before any distance, and the lanes' test measured slower there.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn screen_lanes(&self, p0: usize, p1: usize, out: &mut Vec<(u32, BreakMode, u32)>) {
        let b = self.balls;
        let list = self.pairs;
        let mut plain = [0u32; 2 * LANE_W];
        let mut np = 0usize;
        let mut k = p0;
        while k < p1 {
            let n = (p1 - k).min(LANE_W);
            let valid = (1u32 << n) - 1;
            // Lanes past the end repeat the first pair and are masked out.
            let kk: [usize; LANE_W] = std::array::from_fn(|l| if l < n { k + l } else { k });
            // SAFETY: every kk[l] lies in p0..p1, within the list, and the list's ball
            // indices are in range.
            let ii = kk.map(|q| unsafe { *list.i.get_unchecked(q) } as usize);
            let jj = kk.map(|q| unsafe { *list.j.get_unchecked(q) } as usize);
            let pos = |x: usize| unsafe { *b.pos.get_unchecked(x) };
            let rad = |x: usize| unsafe { *b.radius.get_unchecked(x) };
            let xi = ii.map(pos);
            let xj: [DVec3; LANE_W] = std::array::from_fn(|l| {
                if self.periodic {
                    pos(jj[l]) + list.shift[kk[l]]
                } else {
                    pos(jj[l])
                }
            });
            let touch = touching(
                v4!(|l| xi[l]),
                v4!(|l| xj[l]),
                f4!(|l| rad(ii[l])),
                f4!(|l| rad(jj[l])),
            ) & valid;
            // Pairs apart that touched at the last step lose their history.
            let mut was = 0u32;
            for (l, &q) in kk.iter().enumerate() {
                // SAFETY: pair q belongs to this task only.
                was |= u32::from(unsafe { *self.active.at(q) } != 0) << l;
            }
            let reset = valid & !touch & was;
            if reset != 0 {
                for (l, &q) in kk.iter().enumerate() {
                    if reset >> l & 1 != 0 {
                        // SAFETY: as above.
                        unsafe {
                            *self.active.at(q) = 0;
                            *self.st.at(q) = super::neighbor::PairState::default();
                        }
                    }
                }
            }
            for (l, &q) in kk.iter().enumerate() {
                plain[np] = q as u32;
                np += (touch >> l & 1) as usize;
            }
            if np >= LANE_W {
                let g = [plain[0], plain[1], plain[2], plain[3]];
                self.group_lanes(&g, false, out);
                // What is left past the group (at most three) moves to the front.
                for q in 0..LANE_W {
                    plain[q] = plain[q + LANE_W];
                }
                np -= LANE_W;
            }
            k += n;
        }
        for &k in &plain[..np] {
            self.scalar_pair::<false>(k as usize, out);
        }
    }

    #[inline(always)]
    fn run_plain<const E: bool, const LANES: bool>(
        &self,
        b0: usize,
        b1: usize,
    ) -> Vec<(u32, BreakMode, u32)> {
        let mut out = Vec::new();
        let p0 = self.pairs.start[b0] as usize;
        let p1 = self.pairs.start[b1] as usize;
        // The pairs the lanes can take go in groups of four, in the order the groups fill up,
        // whether or not the lanes are used, so that the sums come out the same on processors
        // with and without them.
        let grouped = !E && self.law.rolling_mu == 0.0 && self.contact_bond.is_none();
        if !grouped {
            for k in p0..p1 {
                self.scalar_pair::<E>(k, &mut out);
            }
            return out;
        }
        #[cfg(target_arch = "x86_64")]
        if LANES && !self.has_bonds {
            self.screen_lanes(p0, p1, &mut out);
            return out;
        }
        let b = self.balls;
        let mut plain = [0u32; LANE_W];
        let mut np = 0;
        let mut bonded = [0u32; LANE_W];
        let mut nbd = 0;
        let has_bonds = self.has_bonds;
        for i in b0..b1 {
            // SAFETY: i < balls.len(); the pairs of i and their second balls are in range by
            // construction of the list.
            let (xi, ri) = unsafe { (*b.pos.get_unchecked(i), *b.radius.get_unchecked(i)) };
            let k0 = self.pairs.start[i] as usize;
            let k1 = self.pairs.start[i + 1] as usize;
            for k in k0..k1 {
                let j = unsafe { *self.pairs.j.get_unchecked(k) } as usize;
                let (xj, rj) = unsafe { (*b.pos.get_unchecked(j), *b.radius.get_unchecked(j)) };
                let xj = if self.periodic {
                    xj + self.pairs.shift[k]
                } else {
                    xj
                };
                let d2 = (xj - xi).length_squared();
                let sum_r = ri + rj;
                let bidx = if has_bonds {
                    self.pairs.bond[k]
                } else {
                    NO_BOND
                };
                // SAFETY: each bond belongs to exactly one pair of this task.
                let intact =
                    bidx != NO_BOND && unsafe { self.bp.at(bidx as usize) }.broken.is_none();
                if intact {
                    bonded[nbd] = k as u32;
                    nbd += 1;
                    if nbd == LANE_W {
                        self.group::<LANES>(&bonded, true, &mut out);
                        nbd = 0;
                    }
                } else if d2 < sum_r * sum_r {
                    plain[np] = k as u32;
                    np += 1;
                    if np == LANE_W {
                        self.group::<LANES>(&plain, false, &mut out);
                        np = 0;
                    }
                } else {
                    // SAFETY: pair k belongs to this task only.
                    let act = unsafe { self.active.at(k) };
                    if *act != 0 {
                        *act = 0;
                        *unsafe { self.st.at(k) } = super::neighbor::PairState::default();
                    }
                }
            }
        }
        for &k in plain[..np].iter().chain(&bonded[..nbd]) {
            self.scalar_pair::<false>(k as usize, &mut out);
        }
        out
    }
}

struct Fnv(u64);
impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn u(&mut self, x: u64) {
        for byte in x.to_le_bytes() {
            self.0 ^= byte as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn f(&mut self, x: f64) {
        self.u(x.to_bits());
    }
    fn v(&mut self, v: DVec3) {
        self.f(v.x);
        self.f(v.y);
        self.f(v.z);
    }
}
