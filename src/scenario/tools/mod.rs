//! Tool geometry builders: the study's AerWay rolling tine, the ASABE S313.3 cone
//! penetrometer, the classic flat blade and tools read from STL files.
//!
//! Everything here is pure geometry in the tool's own LOCAL frame (documented per tool); the
//! scenario builder places the result in the world and gives it a motion. Lengths are metres,
//! angles in the parameter structs are degrees (`_deg`), every struct rejects unknown fields
//! and checks its ranges with [`FieldError`](crate::scenario::FieldError)s that name the field.

pub mod blade;
pub mod cone_penetrometer;
pub mod rolling_tine;
pub mod stl;

pub use blade::FlatBlade;
pub use cone_penetrometer::{ConePenetrometer, ConeSize};
pub use rolling_tine::{RollingTine, TineFrame};
pub use stl::{
    StlError, StlFormat, StlMesh, StlUnits, read_stl, read_stl_file, write_ascii_stl,
    write_binary_stl,
};

use crate::engine::geometry::TriMesh;
use glam::DVec3;

/// One named closed triangle mesh of a tool, in the tool's local frame.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshPart {
    /// Part name, used in outputs (`"tine_0"`, `"hub"`, `"blade"`, ...).
    pub name: String,
    /// Vertices [m], local frame.
    pub vertices: Vec<DVec3>,
    /// Triangles as vertex indices, counter-clockwise seen from outside (outward normals).
    pub triangles: Vec<[u32; 3]>,
}

impl MeshPart {
    /// Signed volume [m^3] by the divergence theorem: positive for a closed mesh whose
    /// triangles face outward.
    pub fn signed_volume_m3(&self) -> f64 {
        signed_volume_m3(&self.vertices, &self.triangles)
    }

    /// Whether every edge is shared by exactly two triangles that traverse it in opposite
    /// directions (a closed, consistently oriented surface).
    pub fn is_closed_oriented(&self) -> bool {
        is_closed_oriented(&self.triangles)
    }

    /// The engine's mesh shape, with grid cell `cell_m` [m] (about a ball diameter).
    pub fn to_trimesh(&self, cell_m: f64) -> TriMesh {
        TriMesh::new(self.vertices.clone(), self.triangles.clone(), cell_m)
    }

    /// Axis-aligned bounding box (min, max) [m]; zeros for an empty mesh.
    pub fn bbox_m(&self) -> (DVec3, DVec3) {
        bbox(&self.vertices)
    }
}

/// Signed volume [m^3] of a triangle mesh (positive when closed and outward-oriented).
pub fn signed_volume_m3(vertices: &[DVec3], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .filter_map(|t| {
            let a = vertices.get(t[0] as usize)?;
            let b = vertices.get(t[1] as usize)?;
            let c = vertices.get(t[2] as usize)?;
            Some(a.dot(b.cross(*c)))
        })
        .sum::<f64>()
        / 6.0
}

/// Whether every directed edge (a, b) of the triangles appears exactly once and its reverse
/// (b, a) exactly once too: closed and consistently oriented. False for no triangles.
pub fn is_closed_oriented(triangles: &[[u32; 3]]) -> bool {
    if triangles.is_empty() {
        return false;
    }
    let mut directed: Vec<(u32, u32)> = triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .collect();
    directed.sort_unstable();
    if directed.windows(2).any(|w| w[0] == w[1]) || directed.iter().any(|e| e.0 == e.1) {
        return false;
    }
    directed
        .iter()
        .all(|&(a, b)| directed.binary_search(&(b, a)).is_ok())
}

/// Axis-aligned bounding box (min, max) of points; zeros when empty.
pub fn bbox(points: &[DVec3]) -> (DVec3, DVec3) {
    if points.is_empty() {
        return (DVec3::ZERO, DVec3::ZERO);
    }
    points.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// `prefix.name`, or `name` when the prefix is empty: the dotted field path in errors.
pub(crate) fn field_path(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}
