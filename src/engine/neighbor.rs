//! Neighbour search: a cell list with a Verlet skin, and the ball-ball pair list that carries
//! contact and bond history from one build to the next.

use super::contact::ContactHistory;
use super::periodic::PeriodicBox;
use glam::DVec3;
use rayon::prelude::*;

/// Marks a pair without a bond.
pub const NO_BOND: u32 = u32::MAX;

/// Balls per parallel work unit in the build (fixed, so results do not depend on threads).
const BUILD_CHUNK: usize = 256;

/// The history a ball-ball pair carries between steps.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairState {
    /// Contact history (shear force, rolling moment).
    pub hist: ContactHistory,
    /// Normal at the last step the pair interacted; zero when it did not.
    pub n_prev: DVec3,
}

/// The ball-ball pairs within reach, sorted by (i, j) with i < j.
#[derive(Clone, Debug, Default)]
pub struct PairList {
    /// First ball of each pair.
    pub i: Vec<u32>,
    /// Second ball of each pair.
    pub j: Vec<u32>,
    /// Periodic image shift added to ball j's position (empty without periodic sides).
    pub shift: Vec<DVec3>,
    /// History.
    pub state: Vec<PairState>,
    /// Bond index per pair, or [`NO_BOND`].
    pub bond: Vec<u32>,
    /// Whether the pair interacted at the last step (its `n_prev` is set), as bytes so the
    /// pass can skip the history of pairs that stay apart.
    pub active: Vec<u8>,
    /// Pairs with first ball b are `start[b]..start[b + 1]`.
    pub start: Vec<u32>,
}

impl PairList {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.i.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.i.is_empty()
    }
}

/// A uniform grid of cells holding ball indices.
struct CellGrid {
    dims: [usize; 3],
    periodic: [bool; 3],
    len: DVec3,
    start: Vec<u32>,
    items: Vec<u32>,
    /// Centre and radius of each item, in item order (the search reads them in sequence).
    packed: Vec<(DVec3, f64)>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    fn build(pos: &[DVec3], radius: &[f64], cutoff: f64, pbc: Option<&PeriodicBox>) -> Self {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in pos {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if pos.is_empty() {
            lo = DVec3::ZERO;
            hi = DVec3::ZERO;
        }
        let mut periodic = [false; 3];
        let mut len = DVec3::ZERO;
        if let Some(b) = pbc {
            if b.x {
                lo.x = b.lo.x;
                hi.x = b.hi.x;
                periodic[0] = true;
                len.x = b.hi.x - b.lo.x;
            }
            if b.y {
                lo.y = b.lo.y;
                hi.y = b.hi.y;
                periodic[1] = true;
                len.y = b.hi.y - b.lo.y;
            }
        }
        let mut cell = cutoff.max(1e-12);
        let ext = hi - lo;
        // Keep the grid under ~8 cells per ball and 16 million cells.
        let limit = (8 * pos.len()).clamp(64, 16_000_000) as f64;
        loop {
            let n: f64 = (0..3).map(|k| (ext[k] / cell).floor().max(1.0)).product();
            if n <= limit {
                break;
            }
            cell *= 1.25;
        }
        let mut dims = [1usize; 3];
        let mut csize = DVec3::splat(cell);
        for k in 0..3 {
            if periodic[k] {
                let n = (ext[k] / cell).floor().max(1.0) as usize;
                dims[k] = n;
                csize[k] = ext[k] / n as f64;
            } else {
                dims[k] = (ext[k] / cell).floor() as usize + 1;
            }
        }
        let inv_cell = DVec3::ONE / csize;
        let ncell = dims[0] * dims[1] * dims[2];
        let cell_of: Vec<u32> = pos
            .iter()
            .map(|p| {
                let c = ((*p - lo) * inv_cell).floor();
                let cx = (c.x.max(0.0) as usize).min(dims[0] - 1);
                let cy = (c.y.max(0.0) as usize).min(dims[1] - 1);
                let cz = (c.z.max(0.0) as usize).min(dims[2] - 1);
                ((cz * dims[1] + cy) * dims[0] + cx) as u32
            })
            .collect();
        let mut start = vec![0u32; ncell + 1];
        for &c in &cell_of {
            start[c as usize + 1] += 1;
        }
        for k in 0..ncell {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; pos.len()];
        let mut packed = vec![(DVec3::ZERO, 0.0); pos.len()];
        for (b, &c) in cell_of.iter().enumerate() {
            let at = fill[c as usize] as usize;
            items[at] = b as u32;
            packed[at] = (pos[b], radius[b]);
            fill[c as usize] += 1;
        }
        Self {
            dims,
            periodic,
            len,
            start,
            items,
            packed,
            cell_of,
        }
    }

    /// Calls `f(j, centre_j, radius_j, shift)` for every ball j > b in the 27 cells around
    /// ball `b`'s cell. A cell holds its balls in ascending order, so it is read from the top
    /// down to the first ball at or below b.
    #[inline]
    fn for_later_neighbours(&self, b: usize, mut f: impl FnMut(u32, DVec3, f64, DVec3)) {
        let c = self.cell_of[b] as usize;
        let cx = (c % self.dims[0]) as isize;
        let cy = ((c / self.dims[0]) % self.dims[1]) as isize;
        let cz = (c / (self.dims[0] * self.dims[1])) as isize;
        for dz in -1isize..=1 {
            let z = cz + dz;
            if z < 0 || z >= self.dims[2] as isize {
                continue;
            }
            for dy in -1isize..=1 {
                let (y, sy) = match self.wrap(1, cy + dy) {
                    Some(v) => v,
                    None => continue,
                };
                for dx in -1isize..=1 {
                    let (x, sx) = match self.wrap(0, cx + dx) {
                        Some(v) => v,
                        None => continue,
                    };
                    let cell = (z as usize * self.dims[1] + y) * self.dims[0] + x;
                    let shift = DVec3::new(sx, sy, 0.0);
                    let (a, e) = (self.start[cell] as usize, self.start[cell + 1] as usize);
                    for (&j, &(xj, rj)) in self.items[a..e].iter().zip(&self.packed[a..e]).rev() {
                        if j as usize <= b {
                            break;
                        }
                        f(j, xj, rj, shift);
                    }
                }
            }
        }
    }

    #[inline]
    fn wrap(&self, k: usize, c: isize) -> Option<(usize, f64)> {
        let n = self.dims[k] as isize;
        if c >= 0 && c < n {
            Some((c as usize, 0.0))
        } else if self.periodic[k] {
            if c < 0 {
                Some(((c + n) as usize, -self.len[k]))
            } else {
                Some(((c - n) as usize, self.len[k]))
            }
        } else {
            None
        }
    }
}

/// Inputs of a pair-list build.
pub struct BuildInput<'a> {
    /// Ball centres [m] (already wrapped into a periodic box).
    pub pos: &'a [DVec3],
    /// Radii [m].
    pub radius: &'a [f64],
    /// Verlet skin [m].
    pub skin: f64,
    /// Periodic sides.
    pub pbc: Option<&'a PeriodicBox>,
    /// Bonds as (i, j, intact), sorted by (i, j), with their per-ball ranges.
    pub bond_ij: &'a [(u32, u32)],
    /// Intact flags of the bonds.
    pub bond_intact: &'a [bool],
    /// Bonds with first ball b are `bond_start[b]..bond_start[b + 1]`.
    pub bond_start: &'a [u32],
}

/// Build a new pair list and carry over the history of pairs that stay listed.
pub fn build_pairs(inp: &BuildInput, old: &PairList) -> PairList {
    let n = inp.pos.len();
    let rmax = inp.radius.iter().copied().fold(0.0, f64::max);
    let grid = CellGrid::build(inp.pos, inp.radius, 2.0 * rmax + inp.skin, inp.pbc);
    let periodic = inp.pbc.is_some();

    /// Marks a pair new to the list in `Chunk::from`.
    const NEW: u32 = u32::MAX;
    struct Chunk {
        counts: Vec<u32>,
        j: Vec<u32>,
        shift: Vec<DVec3>,
        /// The pair's index in the old list (its history is carried over), or NEW.
        from: Vec<u32>,
        bond: Vec<u32>,
    }
    let chunks: Vec<Chunk> = (0..n.div_ceil(BUILD_CHUNK))
        .into_par_iter()
        .map(|c| {
            let lo = c * BUILD_CHUNK;
            let hi = (lo + BUILD_CHUNK).min(n);
            let mut out = Chunk {
                counts: Vec::with_capacity(hi - lo),
                j: Vec::new(),
                shift: Vec::new(),
                from: Vec::new(),
                bond: Vec::new(),
            };
            let mut cand: Vec<(u32, DVec3)> = Vec::new();
            let mut bonds_here: Vec<(u32, u32)> = Vec::new();
            for i in lo..hi {
                cand.clear();
                let xi = inp.pos[i];
                let ri = inp.radius[i];
                grid.for_later_neighbours(i, |j, xj, rj, shift| {
                    let d = xj + shift - xi;
                    let cut = ri + rj + inp.skin;
                    if d.length_squared() < cut * cut {
                        cand.push((j, shift));
                    }
                });
                cand.sort_unstable_by_key(|c| c.0);
                // Bond partners stay listed however far apart they are.
                let (b0, b1) = if inp.bond_start.is_empty() {
                    (0, 0)
                } else {
                    (inp.bond_start[i] as usize, inp.bond_start[i + 1] as usize)
                };
                bonds_here.clear();
                for b in b0..b1 {
                    if inp.bond_intact[b] {
                        bonds_here.push((inp.bond_ij[b].1, b as u32));
                    }
                }
                for &(j, _) in &bonds_here {
                    if cand.binary_search_by_key(&j, |c| c.0).is_err() {
                        let shift = inp
                            .pbc
                            .map(|p| p.min_image_shift(xi, inp.pos[j as usize]))
                            .unwrap_or(DVec3::ZERO);
                        let at = cand.partition_point(|c| c.0 < j);
                        cand.insert(at, (j, shift));
                    }
                }
                // Old history of ball i's pairs, sorted by j.
                let (o0, o1) = if i + 1 < old.start.len() {
                    (old.start[i] as usize, old.start[i + 1] as usize)
                } else {
                    (0, 0)
                };
                let mut o = o0;
                let mut bk = 0;
                for &(j, shift) in &cand {
                    while o < o1 && old.j[o] < j {
                        o += 1;
                    }
                    let from = if o < o1 && old.j[o] == j {
                        o as u32
                    } else {
                        NEW
                    };
                    while bk < bonds_here.len() && bonds_here[bk].0 < j {
                        bk += 1;
                    }
                    let bond = if bk < bonds_here.len() && bonds_here[bk].0 == j {
                        bonds_here[bk].1
                    } else {
                        NO_BOND
                    };
                    out.j.push(j);
                    if periodic {
                        out.shift.push(shift);
                    }
                    out.from.push(from);
                    out.bond.push(bond);
                }
                out.counts.push(cand.len() as u32);
            }
            out
        })
        .collect();

    let total: usize = chunks.iter().map(|c| c.j.len()).sum();
    let mut pl = PairList {
        i: Vec::with_capacity(total),
        j: Vec::with_capacity(total),
        shift: Vec::with_capacity(if periodic { total } else { 0 }),
        state: Vec::with_capacity(total),
        bond: Vec::with_capacity(total),
        active: Vec::with_capacity(total),
        start: Vec::with_capacity(n + 1),
    };
    pl.start.push(0);
    let mut b = 0u32;
    let mut at = 0u32;
    for c in &chunks {
        for &cnt in &c.counts {
            pl.i.extend(std::iter::repeat_n(b, cnt as usize));
            at += cnt;
            pl.start.push(at);
            b += 1;
        }
        pl.j.extend_from_slice(&c.j);
        pl.shift.extend_from_slice(&c.shift);
        // The history is copied once, from the old list.
        let s0 = pl.state.len();
        pl.state.extend(c.from.iter().map(|&o| {
            if o == NEW {
                PairState::default()
            } else {
                old.state[o as usize]
            }
        }));
        pl.active.extend(
            pl.state[s0..]
                .iter()
                .map(|s| u8::from(s.n_prev != DVec3::ZERO)),
        );
        pl.bond.extend_from_slice(&c.bond);
    }
    pl
}
