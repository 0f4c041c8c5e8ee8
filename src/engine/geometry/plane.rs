use super::SurfacePoint;
use glam::DVec3;

/// An infinite, one-sided plane: balls live on the side its normal points to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// A point of the plane [m].
    pub point: DVec3,
    /// Unit normal, pointing into the ball side.
    pub normal: DVec3,
}

impl Plane {
    /// A plane through `point` with normal `normal` (normalised here).
    pub fn new(point: DVec3, normal: DVec3) -> Self {
        Self {
            point,
            normal: normal.normalize(),
        }
    }

    /// The closest point to `y`, when `y` is within `reach` of the plane's front.
    #[inline(always)]
    pub fn closest(&self, y: DVec3, reach: f64) -> Option<SurfacePoint> {
        let d = (y - self.point).dot(self.normal);
        (d < reach).then(|| SurfacePoint {
            p: y - self.normal * d,
            n: self.normal,
            dist: d,
        })
    }
}
