//! VTK files for ParaView: balls (radius, velocity, spin, broken bonds), intact bonds as
//! lines, tool surfaces as triangles, each frame a VTK XML PolyData file (`.vtp`, ASCII), and
//! `.pvd` collections that open them as time series.

use crate::engine::{Shape, World};
use glam::DVec3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A VTK XML PolyData (`.vtp`) document, ASCII.
struct Vtp {
    points: Vec<DVec3>,
    verts: usize,
    lines: Vec<[usize; 2]>,
    polys: Vec<[usize; 3]>,
    point_data: String,
    cell_data: String,
}

impl Vtp {
    fn new(points: Vec<DVec3>) -> Self {
        Self {
            points,
            verts: 0,
            lines: Vec::new(),
            polys: Vec::new(),
            point_data: String::new(),
            cell_data: String::new(),
        }
    }

    fn scalars(out: &mut String, name: &str, ty: &str, vals: impl Iterator<Item = String>) {
        let _ = writeln!(
            out,
            "<DataArray type=\"{ty}\" Name=\"{name}\" format=\"ascii\">"
        );
        for v in vals {
            out.push_str(&v);
            out.push(' ');
        }
        out.push_str("\n</DataArray>\n");
    }

    fn vectors(out: &mut String, name: &str, vals: &[DVec3]) {
        let _ = writeln!(
            out,
            "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">"
        );
        for v in vals {
            let _ = write!(out, "{:.9e} {:.9e} {:.9e} ", v.x, v.y, v.z);
        }
        out.push_str("\n</DataArray>\n");
    }

    fn cells(out: &mut String, tag: &str, conn: &[usize], per: usize) {
        if conn.is_empty() {
            return;
        }
        let _ = writeln!(out, "<{tag}>");
        Self::scalars(
            out,
            "connectivity",
            "Int64",
            conn.iter().map(|c| c.to_string()),
        );
        Self::scalars(
            out,
            "offsets",
            "Int64",
            (1..=conn.len() / per).map(|k| (k * per).to_string()),
        );
        let _ = writeln!(out, "</{tag}>");
    }

    fn finish(self) -> String {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\" byte_order=\"LittleEndian\">\n<PolyData>\n",
        );
        let _ = writeln!(
            s,
            "<Piece NumberOfPoints=\"{}\" NumberOfVerts=\"{}\" NumberOfLines=\"{}\" NumberOfStrips=\"0\" NumberOfPolys=\"{}\">",
            self.points.len(),
            self.verts,
            self.lines.len(),
            self.polys.len()
        );
        let _ = writeln!(s, "<PointData>\n{}</PointData>", self.point_data);
        let _ = writeln!(s, "<CellData>\n{}</CellData>", self.cell_data);
        s.push_str("<Points>\n");
        Self::vectors(&mut s, "points", &self.points);
        s.push_str("</Points>\n");
        let verts: Vec<usize> = (0..self.verts).collect();
        Self::cells(&mut s, "Verts", &verts, 1);
        let lines: Vec<usize> = self.lines.iter().flatten().copied().collect();
        Self::cells(&mut s, "Lines", &lines, 2);
        let polys: Vec<usize> = self.polys.iter().flatten().copied().collect();
        Self::cells(&mut s, "Polys", &polys, 3);
        s.push_str("</Piece>\n</PolyData>\n</VTKFile>\n");
        s
    }
}

/// The balls as points with radius [m], velocity [m/s], spin [rad/s] and the number of
/// their bonds that broke. In ParaView, a Glyph filter with sphere glyphs scaled by
/// `radius_m` (scale factor 2) draws them.
pub fn balls_vtp(w: &World) -> String {
    let b = &w.balls;
    let n = b.len();
    let mut broken = vec![0u32; n];
    for e in &w.breaks {
        let bd = &w.bonds[e.bond as usize];
        broken[bd.i as usize] += 1;
        broken[bd.j as usize] += 1;
    }
    let mut v = Vtp::new(b.pos.clone());
    v.verts = n;
    let mut pd = String::new();
    Vtp::scalars(
        &mut pd,
        "radius_m",
        "Float64",
        b.radius.iter().map(|r| format!("{r:.9e}")),
    );
    Vtp::scalars(
        &mut pd,
        "broken_bonds",
        "Int32",
        broken.iter().map(|c| c.to_string()),
    );
    Vtp::vectors(&mut pd, "velocity_m_s", &b.vel);
    Vtp::vectors(&mut pd, "spin_rad_s", &b.omega);
    v.point_data = pd;
    v.finish()
}

/// Intact bonds as lines between ball centres, with their normal force [N] (compression
/// positive).
pub fn bonds_vtp(w: &World) -> String {
    let intact: Vec<_> = w.bonds.iter().filter(|x| x.broken.is_none()).collect();
    let mut v = Vtp::new(w.balls.pos.clone());
    v.lines = intact
        .iter()
        .map(|x| [x.i as usize, x.j as usize])
        .collect();
    let mut cd = String::new();
    Vtp::scalars(
        &mut cd,
        "normal_force_n",
        "Float64",
        intact.iter().map(|x| format!("{:.9e}", x.fn_)),
    );
    v.cell_data = cd;
    v.finish()
}

/// Tool surfaces at their current pose: meshes as they are, solids of revolution
/// tessellated (48 segments), planes as a square of `plane_size` [m] about their point.
pub fn tools_vtp(w: &World, plane_size: f64) -> String {
    let mut pts: Vec<DVec3> = Vec::new();
    let mut tris: Vec<[usize; 3]> = Vec::new();
    let mut part_of: Vec<usize> = Vec::new();
    let mut part_index = 0;
    for (t, tool) in w.tools.iter().enumerate() {
        let pose = w.pose(t);
        for part in &tool.parts {
            let base = pts.len();
            match &part.shape {
                Shape::Mesh(m) => {
                    pts.extend(m.vertices.iter().map(|v| pose.to_world(*v)));
                    tris.extend(m.triangles.iter().map(|t| t.map(|k| base + k as usize)));
                }
                Shape::Plane(p) => {
                    let u = p.normal.any_orthonormal_vector() * (0.5 * plane_size);
                    let v = p.normal.cross(u);
                    for c in [-u - v, u - v, u + v, -u + v] {
                        pts.push(pose.to_world(p.point + c));
                    }
                    tris.push([base, base + 1, base + 2]);
                    tris.push([base, base + 2, base + 3]);
                }
                Shape::Revolved(r) => {
                    let seg = 48;
                    let u = r.axis.any_orthonormal_vector();
                    let v = r.axis.cross(u);
                    for q in &r.profile {
                        for k in 0..seg {
                            let a = 2.0 * std::f64::consts::PI * k as f64 / seg as f64;
                            let y = r.base + r.axis * q.x + (u * a.cos() + v * a.sin()) * q.y;
                            pts.push(pose.to_world(y));
                        }
                    }
                    for ring in 0..r.profile.len().saturating_sub(1) {
                        for k in 0..seg {
                            let a0 = base + ring * seg + k;
                            let a1 = base + ring * seg + (k + 1) % seg;
                            tris.push([a0, a1, a1 + seg]);
                            tris.push([a0, a1 + seg, a0 + seg]);
                        }
                    }
                }
            }
            part_of.resize(tris.len(), part_index);
            part_index += 1;
        }
    }
    let mut v = Vtp::new(pts);
    v.polys = tris;
    let mut cd = String::new();
    Vtp::scalars(
        &mut cd,
        "part",
        "Int32",
        part_of.iter().map(|p| p.to_string()),
    );
    v.cell_data = cd;
    v.finish()
}

/// Writes numbered frames into a folder and the `.pvd` collections that list them.
#[derive(Debug)]
pub struct VtkSeries {
    dir: PathBuf,
    frames: Vec<(f64, usize)>,
    plane_size: f64,
}

impl VtkSeries {
    /// A series in `dir` (created); planes are drawn `plane_size` [m] wide.
    pub fn new(dir: &Path, plane_size: f64) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            frames: Vec::new(),
            plane_size,
        })
    }

    /// Write one frame at simulated time `t` [s].
    pub fn frame(&mut self, w: &World, t: f64) -> std::io::Result<()> {
        let k = self.frames.len();
        std::fs::write(self.dir.join(format!("balls_{k:05}.vtp")), balls_vtp(w))?;
        if !w.bonds.is_empty() {
            std::fs::write(self.dir.join(format!("bonds_{k:05}.vtp")), bonds_vtp(w))?;
        }
        if !w.tools.is_empty() {
            std::fs::write(
                self.dir.join(format!("tools_{k:05}.vtp")),
                tools_vtp(w, self.plane_size),
            )?;
        }
        self.frames.push((t, k));
        Ok(())
    }

    /// Write the `.pvd` files (balls.pvd, bonds.pvd, tools.pvd) for the frames so far.
    pub fn finish(&self, has_bonds: bool, has_tools: bool) -> std::io::Result<()> {
        let mut kinds = vec!["balls"];
        if has_bonds {
            kinds.push("bonds");
        }
        if has_tools {
            kinds.push("tools");
        }
        for kind in kinds {
            let mut s = String::from(
                "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
            );
            for (t, k) in &self.frames {
                let _ = writeln!(
                    s,
                    "  <DataSet timestep=\"{t:.9e}\" part=\"0\" file=\"{kind}_{k:05}.vtp\"/>"
                );
            }
            s.push_str("</Collection>\n</VTKFile>\n");
            std::fs::write(self.dir.join(format!("{kind}.pvd")), s)?;
        }
        Ok(())
    }
}
