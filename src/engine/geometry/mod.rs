//! Rigid surfaces in their own body frame: infinite planes, solids of revolution (finite
//! cylinders, cones, cone-and-shaft) and triangle meshes.
//!
//! Every shape reports, for a ball centre `y` (body frame), the closest surface points within
//! reach. Several points are possible in concave places (a corner, a cone meeting its shaft);
//! [`select_contacts`] keeps those that are distinct contacts and drops the duplicates that a
//! tessellated flat or convex surface produces at its edges and vertices.

mod plane;
mod revolved;
mod trimesh;

pub use plane::Plane;
pub use revolved::Revolved;
pub use trimesh::{MAX_MESH_TRIANGLES, TriMesh, closest_point_on_triangle, is_sliver};

use glam::DVec3;

/// The most contacts one ball can have with one tool part.
pub const MAX_PART_CONTACTS: usize = 4;

/// A closest surface point of a shape, in the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// The point [m].
    pub p: DVec3,
    /// Unit normal from the surface towards the ball centre.
    pub n: DVec3,
    /// Signed distance of the ball centre from the surface along `n` [m].
    pub dist: f64,
}

/// A fixed-capacity list of surface points.
#[derive(Clone, Copy, Debug)]
pub struct PointSet {
    /// Storage.
    pub pts: [SurfacePoint; 8],
    /// Used length.
    pub len: usize,
}

impl Default for PointSet {
    fn default() -> Self {
        Self {
            pts: [SurfacePoint {
                p: DVec3::ZERO,
                n: DVec3::Z,
                dist: 0.0,
            }; 8],
            len: 0,
        }
    }
}

impl PointSet {
    /// Offer a candidate; when full, the farthest one is replaced by a nearer one.
    #[inline]
    pub fn push(&mut self, s: SurfacePoint) {
        if self.len < self.pts.len() {
            self.pts[self.len] = s;
            self.len += 1;
        } else {
            let (k, far) = self
                .pts
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.dist.total_cmp(&b.1.dist))
                .map(|(k, p)| (k, p.dist))
                .unwrap_or((0, 0.0));
            if s.dist < far {
                self.pts[k] = s;
            }
        }
    }
}

/// Keep the distinct contacts among candidate surface points.
///
/// Candidates are taken nearest first. A candidate is dropped when its point does not lie in
/// front of the tangent plane of a contact already kept (within `tol` [m]): on a flat or convex
/// surface every other point lies on or behind that plane, so a ball gets exactly one contact
/// there, whichever triangles or segments report it; in a concave corner the other face lies in
/// front and gives a second contact.
pub fn select_contacts(
    cands: &PointSet,
    tol: f64,
    out: &mut [SurfacePoint; MAX_PART_CONTACTS],
) -> usize {
    let mut idx = [0usize; 8];
    let m = cands.len;
    for (k, v) in idx.iter_mut().enumerate().take(m) {
        *v = k;
    }
    let c = &cands.pts;
    idx[..m].sort_by(|&a, &b| c[a].dist.total_cmp(&c[b].dist).then(a.cmp(&b)));
    let mut n = 0;
    for &k in &idx[..m] {
        let s = c[k];
        let dup = out[..n].iter().any(|a| (s.p - a.p).dot(a.n) < tol);
        if !dup && n < MAX_PART_CONTACTS {
            out[n] = s;
            n += 1;
        }
    }
    n
}
