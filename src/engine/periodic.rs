//! Horizontal periodic boundaries.

use glam::DVec3;

/// A box periodic in x and/or y. Balls are wrapped back into it at each neighbour build; in
/// between, pairs across the boundary carry the image shift found at the build.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodicBox {
    /// Lower corner (x, y used) [m].
    pub lo: DVec3,
    /// Upper corner (x, y used) [m].
    pub hi: DVec3,
    /// Periodic in x.
    pub x: bool,
    /// Periodic in y.
    pub y: bool,
}

impl PeriodicBox {
    /// Box lengths [m].
    pub fn lengths(&self) -> DVec3 {
        self.hi - self.lo
    }

    /// Wrap a position into the box along the periodic directions.
    #[inline]
    pub fn wrap(&self, p: DVec3) -> DVec3 {
        let mut q = p;
        let l = self.lengths();
        if self.x {
            q.x = self.lo.x + (q.x - self.lo.x).rem_euclid(l.x);
            if q.x >= self.hi.x {
                q.x = self.lo.x;
            }
        }
        if self.y {
            q.y = self.lo.y + (q.y - self.lo.y).rem_euclid(l.y);
            if q.y >= self.hi.y {
                q.y = self.lo.y;
            }
        }
        q
    }

    /// The image shift to add to `b` so that `b + shift - a` is the shortest vector.
    #[inline]
    pub fn min_image_shift(&self, a: DVec3, b: DVec3) -> DVec3 {
        let l = self.lengths();
        let d = b - a;
        let mut s = DVec3::ZERO;
        if self.x {
            s.x = -(d.x / l.x).round() * l.x;
        }
        if self.y {
            s.y = -(d.y / l.y).round() * l.y;
        }
        s
    }
}
