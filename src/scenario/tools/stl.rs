//! Tools from STL files, binary or ASCII.
//!
//! The format is detected from the content, not the name: a binary file is 84 + 50 n bytes
//! for the n triangles its header announces, and some binary files begin with the word
//! `solid` too, so the size rule is checked first; otherwise a file beginning with `solid`
//! is read as ASCII. Vertices are merged where their coordinates are bit-identical (as read,
//! before scaling; -0 and +0 are the same), triangles keep the file's vertex order (STL's
//! counter-clockwise-from-outside convention) and the stored facet normals are ignored.
//! Triangles with a repeated vertex or zero area are dropped and counted. Coordinates are
//! scaled by the file's `units` to metres.

use super::bbox;
use crate::engine::geometry::is_sliver;
use glam::DVec3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;

/// Length unit of an STL file's coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum StlUnits {
    /// Metres (default).
    #[default]
    M,
    /// Millimetres.
    Mm,
}

impl StlUnits {
    /// Metres per file unit.
    pub fn scale_to_m(self) -> f64 {
        match self {
            StlUnits::M => 1.0,
            StlUnits::Mm => 1e-3,
        }
    }
}

/// Which STL encoding a file used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StlFormat {
    /// 80-byte header, triangle count, 50 bytes per triangle (little-endian f32).
    Binary,
    /// `solid` / `facet normal` / `outer loop` / `vertex` text.
    Ascii,
}

/// A mesh read from an STL file, in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StlMesh {
    /// Distinct vertices [m].
    pub vertices: Vec<DVec3>,
    /// Triangles as vertex indices, in the file's order (degenerate ones removed).
    pub triangles: Vec<[u32; 3]>,
    /// Lower corner of the bounding box of the kept vertices [m].
    pub bbox_min: DVec3,
    /// Upper corner of the bounding box of the kept vertices [m].
    pub bbox_max: DVec3,
    /// Triangles the file held.
    pub triangles_read: usize,
    /// Degenerate triangles dropped (a repeated vertex or zero area).
    pub degenerate_dropped: usize,
    /// The encoding detected.
    pub format: StlFormat,
}

/// The largest coordinate an STL vertex may have, after its units [m] (as an inline mesh).
pub const MAX_COORDINATE_M: f64 = 1e4;

/// Why an STL file could not be read.
#[derive(Clone, Debug, PartialEq)]
pub enum StlError {
    /// The file ends early: `expected_bytes` needed (binary) or an unfinished facet (ASCII).
    Truncated {
        /// What was being read.
        what: String,
        /// Bytes the binary layout needs (0 for ASCII).
        expected_bytes: usize,
        /// Bytes present.
        actual_bytes: usize,
    },
    /// A coordinate is NaN or infinite.
    NonFinite {
        /// Index of the triangle in the file.
        triangle: usize,
    },
    /// A vertex lies further from the origin than any tool may reach (after the units).
    OutOfRange {
        /// Index of the triangle in the file.
        triangle: usize,
        /// The largest coordinate's magnitude [m].
        coordinate_m: f64,
    },
    /// The file holds no triangles.
    NoTriangles,
    /// Every triangle was degenerate.
    AllDegenerate {
        /// How many were dropped.
        dropped: usize,
    },
    /// ASCII syntax error.
    Syntax {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// More vertices than 32-bit indices can address.
    TooLarge,
    /// More triangles than a mesh tool may have.
    TooManyTriangles {
        /// Triangles the file holds.
        count: usize,
    },
    /// The file could not be read (path and OS message).
    Io(String),
}

impl fmt::Display for StlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StlError::Truncated {
                what,
                expected_bytes,
                actual_bytes,
            } => {
                if *expected_bytes > 0 {
                    write!(
                        f,
                        "STL file truncated in {what}: {expected_bytes} bytes expected, \
                         {actual_bytes} present"
                    )
                } else {
                    write!(f, "STL file truncated in {what} ({actual_bytes} bytes)")
                }
            }
            StlError::NonFinite { triangle } => {
                write!(
                    f,
                    "STL triangle {triangle} has a NaN or infinite coordinate"
                )
            }
            StlError::OutOfRange {
                triangle,
                coordinate_m,
            } => write!(
                f,
                "STL triangle {triangle} has a coordinate of {coordinate_m:e} m, beyond the \
                 {MAX_COORDINATE_M:e} m any tool may reach (check `units`)"
            ),
            StlError::NoTriangles => write!(f, "STL file holds no triangles"),
            StlError::AllDegenerate { dropped } => write!(
                f,
                "all {dropped} STL triangles are degenerate (repeated vertex or zero area)"
            ),
            StlError::Syntax { line, message } => {
                write!(f, "ASCII STL syntax error on line {line}: {message}")
            }
            StlError::TooLarge => write!(f, "STL file has more vertices than 2^32"),
            StlError::TooManyTriangles { count } => write!(
                f,
                "STL file holds {count} triangles; a mesh tool may have at most {}",
                crate::engine::geometry::MAX_MESH_TRIANGLES
            ),
            StlError::Io(m) => write!(f, "cannot read STL file: {m}"),
        }
    }
}

impl std::error::Error for StlError {}

/// Read an STL file's bytes (binary or ASCII, detected), scaling by `units` to metres.
pub fn read_stl(bytes: &[u8], units: StlUnits) -> Result<StlMesh, StlError> {
    let (format, raw) = if let Some(n) = binary_count(bytes) {
        (StlFormat::Binary, read_binary(bytes, n)?)
    } else if starts_with_solid(bytes) && (bytes.len() < 84 || is_text(bytes)) {
        (StlFormat::Ascii, read_ascii(bytes)?)
    } else if bytes.len() < 84 {
        return Err(StlError::Truncated {
            what: "the binary header".into(),
            expected_bytes: 84,
            actual_bytes: bytes.len(),
        });
    } else {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        (StlFormat::Binary, read_binary(bytes, n)?)
    };
    assemble(raw, units, format)
}

/// Read an STL file from disk (see [`read_stl`]).
pub fn read_stl_file(
    path: impl AsRef<std::path::Path>,
    units: StlUnits,
) -> Result<StlMesh, StlError> {
    let p = path.as_ref();
    let bytes = std::fs::read(p).map_err(|e| StlError::Io(format!("{}: {e}", p.display())))?;
    read_stl(&bytes, units)
}

/// Encode a mesh as binary STL (coordinates as written, f32; facet normals computed).
pub fn write_binary_stl(vertices: &[DVec3], triangles: &[[u32; 3]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(84 + 50 * triangles.len());
    let mut header = [b' '; 80];
    let tag = b"binary STL written by soilbin";
    header[..tag.len()].copy_from_slice(tag);
    out.extend_from_slice(&header);
    out.extend_from_slice(&(triangles.len() as u32).to_le_bytes());
    for t in triangles {
        let v = t.map(|k| vertices.get(k as usize).copied().unwrap_or(DVec3::ZERO));
        let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
        for p in [n, v[0], v[1], v[2]] {
            for c in p.to_array() {
                out.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

/// Encode a mesh as ASCII STL (coordinates in Rust's shortest round-trip form).
pub fn write_ascii_stl(name: &str, vertices: &[DVec3], triangles: &[[u32; 3]]) -> String {
    use std::fmt::Write;
    let mut s = format!("solid {name}\n");
    for t in triangles {
        let v = t.map(|k| vertices.get(k as usize).copied().unwrap_or(DVec3::ZERO));
        let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
        let _ = writeln!(s, "  facet normal {:e} {:e} {:e}", n.x, n.y, n.z);
        s.push_str("    outer loop\n");
        for p in v {
            let _ = writeln!(s, "      vertex {:e} {:e} {:e}", p.x, p.y, p.z);
        }
        s.push_str("    endloop\n  endfacet\n");
    }
    let _ = writeln!(s, "endsolid {name}");
    s
}

/// Triangles as read, in file units.
struct RawTriangles {
    corners: Vec<[DVec3; 3]>,
}

/// The triangle count when the size matches the binary layout exactly.
fn binary_count(bytes: &[u8]) -> Option<usize> {
    if bytes.len() < 84 {
        return None;
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
    (n.checked_mul(50)?.checked_add(84)? == bytes.len()).then_some(n)
}

fn starts_with_solid(bytes: &[u8]) -> bool {
    let start = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(bytes.len());
    bytes[start..].starts_with(b"solid")
}

/// No control bytes other than whitespace: a binary file that begins with `solid` has them
/// in its count or coordinates (almost surely), an ASCII file never.
fn is_text(bytes: &[u8]) -> bool {
    !bytes
        .iter()
        .any(|&b| (b < 0x20 && !b.is_ascii_whitespace()) || b == 0x7f)
}

fn read_binary(bytes: &[u8], n: usize) -> Result<RawTriangles, StlError> {
    let need = n.saturating_mul(50).saturating_add(84);
    if bytes.len() < need {
        return Err(StlError::Truncated {
            what: format!("the binary triangle list ({n} triangles announced)"),
            expected_bytes: need,
            actual_bytes: bytes.len(),
        });
    }
    // Bytes after the announced triangles are ignored.
    let f = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    let mut corners = Vec::with_capacity(n);
    for k in 0..n {
        let base = 84 + 50 * k + 12;
        let mut tri = [DVec3::ZERO; 3];
        for (j, c) in tri.iter_mut().enumerate() {
            let o = base + 12 * j;
            *c = DVec3::new(f(o) as f64, f(o + 4) as f64, f(o + 8) as f64);
        }
        corners.push(tri);
    }
    Ok(RawTriangles { corners })
}

fn read_ascii(bytes: &[u8]) -> Result<RawTriangles, StlError> {
    let text = String::from_utf8_lossy(bytes);
    let mut corners = Vec::new();
    let mut current: Option<Vec<DVec3>> = None;
    let mut in_solid = false;
    let mut last_line = 0;
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        last_line = ln;
        let mut tok = line.split_whitespace();
        let Some(kw) = tok.next() else { continue };
        let syntax = |m: &str| StlError::Syntax {
            line: ln,
            message: m.to_string(),
        };
        match kw {
            "solid" => {
                if in_solid {
                    return Err(syntax("`solid` inside a solid"));
                }
                in_solid = true;
            }
            "endsolid" => {
                if current.is_some() {
                    return Err(syntax("`endsolid` inside a facet"));
                }
                in_solid = false;
            }
            "facet" => {
                if !in_solid || current.is_some() {
                    return Err(syntax("`facet` outside a solid or inside another facet"));
                }
                current = Some(Vec::with_capacity(3));
            }
            "vertex" => {
                let Some(v) = current.as_mut() else {
                    return Err(syntax("`vertex` outside a facet"));
                };
                let mut c = [0.0; 3];
                for x in &mut c {
                    let t = tok
                        .next()
                        .ok_or_else(|| syntax("a vertex needs 3 numbers"))?;
                    *x = t
                        .parse::<f64>()
                        .map_err(|_| syntax(&format!("`{t}` is not a number")))?;
                }
                v.push(DVec3::from_array(c));
            }
            "endfacet" => {
                let v = current
                    .take()
                    .ok_or_else(|| syntax("`endfacet` outside a facet"))?;
                if v.len() != 3 {
                    return Err(syntax(&format!(
                        "a facet needs exactly 3 vertices, got {}",
                        v.len()
                    )));
                }
                corners.push([v[0], v[1], v[2]]);
            }
            "outer" | "endloop" => {}
            other => return Err(syntax(&format!("unexpected `{other}`"))),
        }
    }
    if current.is_some() || in_solid {
        return Err(StlError::Truncated {
            what: format!(
                "the ASCII text (no `{}` by line {last_line})",
                if current.is_some() {
                    "endfacet"
                } else {
                    "endsolid"
                }
            ),
            expected_bytes: 0,
            actual_bytes: bytes.len(),
        });
    }
    Ok(RawTriangles { corners })
}

fn key(v: DVec3) -> [u64; 3] {
    // +0.0 for -0.0, so the two zeros merge.
    v.to_array().map(|c| (c + 0.0).to_bits())
}

fn assemble(raw: RawTriangles, units: StlUnits, format: StlFormat) -> Result<StlMesh, StlError> {
    let triangles_read = raw.corners.len();
    if triangles_read == 0 {
        return Err(StlError::NoTriangles);
    }
    if triangles_read > crate::engine::geometry::MAX_MESH_TRIANGLES {
        return Err(StlError::TooManyTriangles {
            count: triangles_read,
        });
    }
    let scale = units.scale_to_m();
    let mut index: HashMap<[u64; 3], u32> = HashMap::new();
    let mut vertices: Vec<DVec3> = Vec::new();
    let mut triangles = Vec::with_capacity(triangles_read);
    let mut degenerate_dropped = 0;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (k, tri) in raw.corners.iter().enumerate() {
        if tri.iter().any(|c| !c.is_finite()) {
            return Err(StlError::NonFinite { triangle: k });
        }
        let far = tri
            .iter()
            .map(|c| c.abs().max_element())
            .fold(0.0, f64::max)
            * scale;
        if far > MAX_COORDINATE_M {
            return Err(StlError::OutOfRange {
                triangle: k,
                coordinate_m: far,
            });
        }
        for c in tri {
            lo = lo.min(*c);
            hi = hi.max(*c);
        }
    }
    // A sliver (the rule an inline mesh is held to) is dropped with the degenerate ones.
    let size2 = (hi - lo).length_squared();
    for tri in raw.corners.iter() {
        let sliver = is_sliver(tri[0], tri[1], tri[2], size2);
        let mut ids = [0u32; 3];
        for (j, c) in tri.iter().enumerate() {
            let next = u32::try_from(vertices.len()).map_err(|_| StlError::TooLarge)?;
            ids[j] = *index.entry(key(*c)).or_insert_with(|| {
                vertices.push(*c * scale);
                next
            });
        }
        if ids[0] == ids[1] || ids[1] == ids[2] || ids[0] == ids[2] || sliver {
            degenerate_dropped += 1;
            continue;
        }
        triangles.push(ids);
    }
    if triangles.is_empty() {
        return Err(StlError::AllDegenerate {
            dropped: degenerate_dropped,
        });
    }
    // Keep only the vertices that the kept triangles use, in first-use order.
    let mut remap = vec![u32::MAX; vertices.len()];
    let mut kept = Vec::with_capacity(vertices.len());
    for t in &mut triangles {
        for id in t.iter_mut() {
            let r = &mut remap[*id as usize];
            if *r == u32::MAX {
                *r = kept.len() as u32;
                kept.push(vertices[*id as usize]);
            }
            *id = *r;
        }
    }
    let (bbox_min, bbox_max) = bbox(&kept);
    Ok(StlMesh {
        vertices: kept,
        triangles,
        bbox_min,
        bbox_max,
        triangles_read,
        degenerate_dropped,
        format,
    })
}
