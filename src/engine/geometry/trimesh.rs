use super::{PointSet, SurfacePoint};
use glam::DVec3;

/// Most triangles a mesh tool may have (a scenario with more is refused).
pub const MAX_MESH_TRIANGLES: usize = 2_000_000;

/// Most triangle entries the search grid holds (a triangle is listed in every cell its
/// bounding box meets; coarser cells are taken until the entries fit).
const MAX_GRID_ENTRIES: f64 = 1.6e7;

/// A triangle mesh with a uniform grid over its triangles (body frame).
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    /// Vertices [m].
    pub vertices: Vec<DVec3>,
    /// Triangles as vertex indices (counter-clockwise seen from the outside).
    pub triangles: Vec<[u32; 3]>,
    normals: Vec<DVec3>,
    closed: bool,
    grid_lo: DVec3,
    cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    cell_tris: Vec<u32>,
}

/// Whether triangle (a, b, c) is a sliver of a mesh whose bounding box has squared diagonal
/// `size2` [m^2]: twice its area at most 1e-12 of `size2` (or not a number). Such a triangle
/// has no reliable normal.
pub fn is_sliver(a: DVec3, b: DVec3, c: DVec3, size2: f64) -> bool {
    let area2_sq = (b - a).cross(c - a).length_squared();
    area2_sq.is_nan() || area2_sq <= 1e-24 * size2 * size2
}

/// The closest point of triangle (a, b, c) to p (Ericson, Real-Time Collision Detection 5.1.5).
#[inline]
pub fn closest_point_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    a + ab * v + ac * w
}

/// True when every undirected edge appears in exactly two triangles.
fn edges_closed(triangles: &[[u32; 3]]) -> bool {
    let mut edges: Vec<(u32, u32)> = triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    if edges.is_empty() {
        return false;
    }
    edges.sort_unstable();
    let mut k = 0;
    while k < edges.len() {
        let mut m = k;
        while m < edges.len() && edges[m] == edges[k] {
            m += 1;
        }
        if m - k != 2 {
            return false;
        }
        k = m;
    }
    true
}

impl TriMesh {
    /// Build a mesh and its grid. `cell` [m] is the grid's cell size (about a ball diameter).
    pub fn new(vertices: Vec<DVec3>, triangles: Vec<[u32; 3]>, cell: f64) -> Self {
        let normals = triangles
            .iter()
            .map(|t| {
                let (a, b, c) = (
                    vertices[t[0] as usize],
                    vertices[t[1] as usize],
                    vertices[t[2] as usize],
                );
                (b - a).cross(c - a).normalize_or_zero()
            })
            .collect();
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for v in &vertices {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        if vertices.is_empty() {
            lo = DVec3::ZERO;
            hi = DVec3::ZERO;
        }
        let ext = hi - lo;
        let mut cell = cell.max(1e-9);
        // At most ~2 million cells and MAX_GRID_ENTRIES triangle entries in them (a triangle
        // is listed in every cell its bounding box meets, so many large triangles could
        // otherwise list billions).
        let cells_of = |c: f64| {
            (ext / c)
                .floor()
                .to_array()
                .iter()
                .map(|x| x + 1.0)
                .product::<f64>()
        };
        let entries_of = |c: f64| {
            triangles
                .iter()
                .map(|t| {
                    let vs = t.map(|k| vertices[k as usize]);
                    let span = vs[0].max(vs[1]).max(vs[2]) - vs[0].min(vs[1]).min(vs[2]);
                    ((span / c).floor() + DVec3::splat(2.0))
                        .min((ext / c).floor() + DVec3::ONE)
                        .to_array()
                        .iter()
                        .product::<f64>()
                })
                .sum::<f64>()
        };
        // (One cell lists each triangle once: scenarios hold at most MAX_MESH_TRIANGLES.)
        while cells_of(cell) > 2e6 || (entries_of(cell) > MAX_GRID_ENTRIES && cells_of(cell) > 1.0)
        {
            cell *= 1.5;
        }
        let dims = [
            (ext.x / cell) as usize + 1,
            (ext.y / cell) as usize + 1,
            (ext.z / cell) as usize + 1,
        ];
        let closed = edges_closed(&triangles);
        let mut mesh = Self {
            vertices,
            triangles,
            normals,
            closed,
            grid_lo: lo,
            cell,
            dims,
            cell_start: Vec::new(),
            cell_tris: Vec::new(),
        };
        mesh.build_grid();
        mesh
    }

    fn cell_range(&self, lo: DVec3, hi: DVec3) -> Option<([usize; 3], [usize; 3])> {
        let a = (lo - self.grid_lo) / self.cell;
        let b = (hi - self.grid_lo) / self.cell;
        let mut l = [0usize; 3];
        let mut h = [0usize; 3];
        for k in 0..3 {
            if b[k] < 0.0 || a[k] >= self.dims[k] as f64 {
                return None;
            }
            l[k] = a[k].max(0.0) as usize;
            h[k] = (b[k] as usize).min(self.dims[k] - 1);
        }
        Some((l, h))
    }

    fn build_grid(&mut self) {
        let ncell = self.dims.iter().product::<usize>();
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); ncell];
        for (t, tri) in self.triangles.iter().enumerate() {
            let vs = tri.map(|k| self.vertices[k as usize]);
            let lo = vs[0].min(vs[1]).min(vs[2]);
            let hi = vs[0].max(vs[1]).max(vs[2]);
            if let Some((l, h)) = self.cell_range(lo, hi) {
                for z in l[2]..=h[2] {
                    for y in l[1]..=h[1] {
                        for x in l[0]..=h[0] {
                            lists[(z * self.dims[1] + y) * self.dims[0] + x].push(t as u32);
                        }
                    }
                }
            }
        }
        self.cell_start = Vec::with_capacity(ncell + 1);
        self.cell_start.push(0);
        for l in &lists {
            self.cell_tris.extend_from_slice(l);
            self.cell_start.push(self.cell_tris.len() as u32);
        }
    }

    /// Bounding sphere (centre, radius), body frame.
    pub fn bounding_sphere(&self) -> (DVec3, f64) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for v in &self.vertices {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        let c = 0.5 * (lo + hi);
        let r = self
            .vertices
            .iter()
            .map(|v| (*v - c).length())
            .fold(0.0, f64::max);
        (c, r)
    }

    /// Append to `out` the triangles whose grid cells meet the sphere (y, r), sorted, unique.
    pub fn candidates(&self, y: DVec3, r: f64, out: &mut Vec<u32>) {
        let start = out.len();
        if let Some((l, h)) = self.cell_range(y - DVec3::splat(r), y + DVec3::splat(r)) {
            for z in l[2]..=h[2] {
                for yy in l[1]..=h[1] {
                    for x in l[0]..=h[0] {
                        let c = (z * self.dims[1] + yy) * self.dims[0] + x;
                        let (a, b) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                        out.extend_from_slice(&self.cell_tris[a..b]);
                    }
                }
            }
        }
        out[start..].sort_unstable();
        let mut w = start;
        for k in start..out.len() {
            if k == start || out[k] != out[w - 1] {
                out[w] = out[k];
                w += 1;
            }
        }
        out.truncate(w);
    }

    /// Closest points of the listed triangles within `reach` of `y`.
    ///
    /// On a closed mesh a centre that has crossed the surface is recognised (by the face
    /// normals at its nearest point) and gets one contact, pushing it back out, with a
    /// negative distance.
    #[inline]
    pub fn closest(&self, y: DVec3, reach: f64, tris: &[u32], out: &mut PointSet) {
        let mut nearest: Option<(DVec3, f64)> = None;
        for &t in tris {
            let tri = self.triangles[t as usize];
            let a = self.vertices[tri[0] as usize];
            let b = self.vertices[tri[1] as usize];
            let c = self.vertices[tri[2] as usize];
            let p = closest_point_on_triangle(y, a, b, c);
            let diff = y - p;
            let d = diff.length();
            if self.closed && nearest.is_none_or(|(_, dn)| d < dn) {
                nearest = Some((p, d));
            }
            if d >= reach {
                continue;
            }
            let n = if d > 1e-12 * reach.max(1e-300) {
                diff / d
            } else {
                self.normals[t as usize]
            };
            out.push(SurfacePoint { p, n, dist: d });
        }
        let Some((p, d)) = nearest else {
            return;
        };
        if d >= reach {
            return;
        }
        // Sum the normals of the faces that share the nearest point (one face, an edge's
        // two, or a vertex's fan) and see which side of them the centre lies.
        let tol = 1e-9 * reach.max(1e-300);
        let mut sum = DVec3::ZERO;
        for &t in tris {
            let tri = self.triangles[t as usize];
            let q = closest_point_on_triangle(
                y,
                self.vertices[tri[0] as usize],
                self.vertices[tri[1] as usize],
                self.vertices[tri[2] as usize],
            );
            if (q - p).length() <= tol {
                sum += self.normals[t as usize];
            }
        }
        if (y - p).dot(sum) < 0.0 {
            out.len = 0;
            let n = if d > 1e-12 * reach {
                (p - y) / d
            } else {
                sum.normalize_or(DVec3::Z)
            };
            out.push(SurfacePoint { p, n, dist: -d });
        }
    }

    /// Whether `y` lies inside a closed mesh (ray parity along a skewed direction); always
    /// false for an open mesh.
    pub fn contains(&self, y: DVec3) -> bool {
        if !self.closed {
            return false;
        }
        let dir = DVec3::new(0.577_215_664_9, 0.267_949_192_4, 0.771_853_981_6).normalize();
        let mut crossings = 0;
        for tri in &self.triangles {
            let a = self.vertices[tri[0] as usize];
            let b = self.vertices[tri[1] as usize];
            let c = self.vertices[tri[2] as usize];
            // Moller-Trumbore.
            let e1 = b - a;
            let e2 = c - a;
            let pv = dir.cross(e2);
            let det = e1.dot(pv);
            if det.abs() < 1e-300 {
                continue;
            }
            let inv = 1.0 / det;
            let tv = y - a;
            let u = tv.dot(pv) * inv;
            if !(0.0..=1.0).contains(&u) {
                continue;
            }
            let qv = tv.cross(e1);
            let v = dir.dot(qv) * inv;
            if v < 0.0 || u + v > 1.0 {
                continue;
            }
            if e2.dot(qv) * inv > 0.0 {
                crossings += 1;
            }
        }
        crossings % 2 == 1
    }
}
