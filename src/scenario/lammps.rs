//! Reader of LAMMPS/LIGGGHTS granular data files (`atom_style granular`: id type diameter
//! density x y z).

use super::error::{FieldError, field_err};
use glam::DVec3;

/// One atom of a data file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataAtom {
    /// Atom id.
    pub id: u64,
    /// Radius = diameter / 2 [m].
    pub radius: f64,
    /// Density [kg/m^3].
    pub density: f64,
    /// Position [m].
    pub pos: DVec3,
}

/// Parse the text of a data file; atoms are returned in file order.
pub fn parse_granular_data(text: &str, field: &str) -> Result<Vec<DataAtom>, FieldError> {
    let mut atoms = Vec::new();
    let mut in_atoms = false;
    let mut declared: Option<usize> = None;
    for (ln, line) in text.lines().enumerate() {
        let t = line.split('#').next().unwrap_or("").trim();
        if t.is_empty() {
            continue;
        }
        if t.ends_with(" atoms") && !in_atoms {
            declared = t.split_whitespace().next().and_then(|x| x.parse().ok());
            continue;
        }
        if t == "Atoms" || t.starts_with("Atoms ") {
            in_atoms = true;
            continue;
        }
        if !in_atoms {
            continue;
        }
        if t.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) {
            // Next section (Velocities, ...).
            break;
        }
        let cols: Vec<&str> = t.split_whitespace().collect();
        if cols.len() < 7 {
            return Err(field_err(
                field,
                format!("line {}: expected `id type diameter density x y z`", ln + 1),
            ));
        }
        let num = |k: usize| -> Result<f64, FieldError> {
            cols[k]
                .parse::<f64>()
                .map_err(|_| field_err(field, format!("line {}: bad number `{}`", ln + 1, cols[k])))
        };
        let d = num(2)?;
        let rho = num(3)?;
        let p = DVec3::new(num(4)?, num(5)?, num(6)?);
        // The bounds of a ball listed in the scenario (radius <= 10 m, |x| <= 1e4 m) and of
        // a material's density.
        if !(d > 0.0 && d <= 20.0) {
            return Err(field_err(
                field,
                format!("line {}: diameter must be in (0, 20] m, got {d}", ln + 1),
            ));
        }
        if !(rho > 0.0 && rho <= 1e5) {
            return Err(field_err(
                field,
                format!(
                    "line {}: density must be in (0, 1e5] kg/m^3, got {rho}",
                    ln + 1
                ),
            ));
        }
        if !(p.is_finite() && p.abs().max_element() <= 1e4) {
            return Err(field_err(
                field,
                format!(
                    "line {}: position must be finite, each coordinate within +-1e4 m, got {p}",
                    ln + 1
                ),
            ));
        }
        atoms.push(DataAtom {
            id: cols[0].parse().unwrap_or(atoms.len() as u64 + 1),
            radius: 0.5 * d,
            density: rho,
            pos: p,
        });
    }
    if let Some(n) = declared
        && n != atoms.len()
    {
        return Err(field_err(
            field,
            format!(
                "header declares {n} atoms, the Atoms section has {}",
                atoms.len()
            ),
        ));
    }
    if atoms.is_empty() {
        return Err(field_err(field, "no atoms found"));
    }
    Ok(atoms)
}
