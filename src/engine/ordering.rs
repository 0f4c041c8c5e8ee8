//! Spatial ordering of balls for the pair pass.
//!
//! The pair pass runs blocks of consecutive balls in parallel, and a block must be at least as
//! long as the largest index distance between two balls of a listed pair (see
//! [`crate::engine::world`]). Balls stored in pour order (layer by layer) have partners a whole
//! layer away, which leaves two or three blocks for the whole bed and one core idle. Stored in
//! slabs along the bed's longest open axis, a ball's partners lie at most one slab away, so
//! blocks are short and many.

use glam::DVec3;

/// The axes to order along: the longest axis that is not periodic first (a periodic axis
/// joins its two ends, which would put partners a whole bed apart), then the remaining axes by
/// decreasing extent. `extent` is the bin's size [m]; `periodic` flags the x and y axes.
pub fn slab_axes(extent: DVec3, periodic: [bool; 2]) -> [usize; 3] {
    let open = |a: usize| a == 2 || !periodic[a];
    let mut axes = [0usize, 1, 2];
    // Open axes before periodic ones, then by decreasing extent, then by index.
    axes.sort_by(|&a, &b| {
        open(b)
            .cmp(&open(a))
            .then(extent[b].total_cmp(&extent[a]))
            .then(a.cmp(&b))
    });
    axes
}

/// The permutation that stores balls slab by slab: by the cell of width `cell` [m] along
/// `axes[0]`, then along `axes[1]`, then by the coordinate along `axes[2]`, ties by index.
/// Deterministic: the same positions give the same order on any machine.
pub fn slab_order(pos: &[DVec3], lo: DVec3, cell: f64, axes: [usize; 3]) -> Vec<usize> {
    let cell = if cell > 0.0 && cell.is_finite() {
        cell
    } else {
        1.0
    };
    let key = |p: DVec3| {
        let c = |a: usize| ((p[a] - lo[a]) / cell).floor() as i64;
        (c(axes[0]), c(axes[1]), p[axes[2]])
    };
    let keys: Vec<(i64, i64, f64)> = pos.iter().map(|&p| key(p)).collect();
    let mut order: Vec<usize> = (0..pos.len()).collect();
    order.sort_by(|&a, &b| {
        let (ka, kb) = (keys[a], keys[b]);
        ka.0.cmp(&kb.0)
            .then(ka.1.cmp(&kb.1))
            .then(ka.2.total_cmp(&kb.2))
            .then(a.cmp(&b))
    });
    order
}

/// The slab order of balls at `pos` [m] with largest radius `rmax` [m]: slabs of one ball
/// diameter along the longest open axis of their bounding box; `periodic` flags the x and y
/// axes.
pub fn slab_permutation(pos: &[DVec3], rmax: f64, periodic: [bool; 2]) -> Vec<usize> {
    if pos.is_empty() {
        return Vec::new();
    }
    let lo = pos.iter().copied().fold(DVec3::INFINITY, DVec3::min);
    let hi = pos.iter().copied().fold(DVec3::NEG_INFINITY, DVec3::max);
    slab_order(pos, lo, 2.0 * rmax, slab_axes(hi - lo, periodic))
}

/// The largest index distance |i - j| over the pairs of balls closer than `reach` [m]
/// (brute force: for tests and checks on small sets).
pub fn max_partner_distance(pos: &[DVec3], reach: f64) -> usize {
    let mut span = 0;
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            if (pos[j] - pos[i]).length_squared() < reach * reach {
                span = span.max(j - i);
            }
        }
    }
    span
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_axes_go_last_and_long_axes_first() {
        let e = DVec3::new(2.0, 0.4, 0.4);
        assert_eq!(slab_axes(e, [false, false]), [0, 1, 2]);
        assert_eq!(slab_axes(e, [true, false]), [1, 2, 0]);
        assert_eq!(slab_axes(e, [true, true]), [2, 0, 1]);
        assert_eq!(
            slab_axes(DVec3::new(0.3, 1.0, 0.5), [false, false]),
            [1, 2, 0]
        );
    }

    /// A layered lattice (z slowest, as poured) ordered in x slabs: partners come much closer
    /// in index, to within two slabs' worth of balls.
    #[test]
    fn slab_order_shortens_partner_distances_of_a_layered_lattice() {
        let (nx, ny, nz) = (40usize, 6usize, 6usize);
        let d = 1.0;
        let mut pos = Vec::new();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    pos.push(DVec3::new(i as f64, j as f64, k as f64) * d);
                }
            }
        }
        let reach = 1.5 * d;
        let before = max_partner_distance(&pos, reach);
        let order = slab_order(
            &pos,
            DVec3::ZERO,
            reach,
            slab_axes(DVec3::new(40.0, 6.0, 6.0), [false, false]),
        );
        let sorted: Vec<DVec3> = order.iter().map(|&k| pos[k]).collect();
        let after = max_partner_distance(&sorted, reach);
        // Pour order: the farthest partner, one layer up and one row over, is nx * ny + nx
        // balls away (the diagonal one more over lies beyond the reach).
        assert_eq!(before, nx * ny + nx);
        // Slabs of width 1.5 hold one or two lattice columns of ny * nz balls each.
        assert!(after <= 3 * ny * nz, "span {after}");
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..pos.len()).collect::<Vec<_>>());
    }
}
