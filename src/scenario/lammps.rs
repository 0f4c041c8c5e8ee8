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
    // The header's atom count and its line (1-based).
    let mut declared: Option<(usize, usize)> = None;
    for (ln, line) in text.lines().enumerate() {
        let t = line.split('#').next().unwrap_or("").trim();
        if t.is_empty() {
            continue;
        }
        if t.ends_with(" atoms") && !in_atoms {
            let n = t
                .split_whitespace()
                .next()
                .and_then(|x| x.parse().ok())
                .ok_or_else(|| {
                    field_err(
                        field,
                        format!("line {}: expected `N atoms` with N a whole number", ln + 1),
                    )
                })?;
            if let Some((_, first)) = declared {
                return Err(field_err(
                    field,
                    format!(
                        "line {}: the header declares its atom count twice (first on line {first})",
                        ln + 1
                    ),
                ));
            }
            declared = Some((n, ln + 1));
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
        let id = cols[0].parse().map_err(|_| {
            field_err(
                field,
                format!(
                    "line {}: bad atom id `{}` (a whole number)",
                    ln + 1,
                    cols[0]
                ),
            )
        })?;
        atoms.push(DataAtom {
            id,
            radius: 0.5 * d,
            density: rho,
            pos: p,
        });
    }
    if let Some((n, _)) = declared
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

#[cfg(test)]
mod tests {
    use super::parse_granular_data;

    const ATOM: &str = "1 1 0.02 2650 0.1 0.1 0.1\n";

    /// Bug: a header that declared its atom count twice was read by its first line by the
    /// service's size limit and by its last here, so `3 atoms` then `1000000 atoms` passed
    /// the limit and built a million balls; an atom id that was not a number silently became
    /// its place in the file. Both are refused, naming the line.
    #[test]
    fn a_data_file_that_declares_its_atoms_twice_or_has_a_bad_id_is_refused() {
        let twice = format!("title\n\n1 atoms\n1000000 atoms\n\nAtoms\n\n{ATOM}");
        let e = parse_granular_data(&twice, "f").unwrap_err().to_string();
        assert!(
            e.contains("line 4") && e.contains("twice (first on line 3)"),
            "{e}"
        );
        let bad_id = "title\n\n1 atoms\n\nAtoms\n\n1.5 1 0.02 2650 0.1 0.1 0.1\n";
        let e = parse_granular_data(bad_id, "f").unwrap_err().to_string();
        assert!(
            e.contains("line 7") && e.contains("bad atom id `1.5`"),
            "{e}"
        );
        let bad_count = format!("title\n\nmany atoms\n\nAtoms\n\n{ATOM}");
        let e = parse_granular_data(&bad_count, "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3"), "{e}");
        let ok = format!("title\n\n1 atoms\n1 atom types\n\nAtoms\n\n{ATOM}");
        let atoms = parse_granular_data(&ok, "f").unwrap();
        assert_eq!((atoms.len(), atoms[0].id), (1, 1));
    }
}
