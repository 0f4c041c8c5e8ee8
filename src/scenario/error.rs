//! Validation errors that name the field and the allowed range.

use std::fmt;

/// A scenario value outside its allowed range, or otherwise unusable.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldError {
    /// Dotted path of the field, e.g. `balls.radius_m.min`.
    pub field: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "field `{}`: {}", self.field, self.message)
    }
}

impl std::error::Error for FieldError {}

/// Build a [`FieldError`].
pub fn field_err(field: impl Into<String>, message: impl Into<String>) -> FieldError {
    FieldError {
        field: field.into(),
        message: message.into(),
    }
}

/// Check `lo <= x <= hi` (and finiteness); `unit` is printed with the range.
pub fn in_range(field: &str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<(), FieldError> {
    if !x.is_finite() || x < lo || x > hi {
        return Err(field_err(
            field,
            format!("must be in [{lo}, {hi}]{}, got {x}", unit_suffix(unit)),
        ));
    }
    Ok(())
}

/// Check `lo < x <= hi`.
pub fn in_range_open_low(
    field: &str,
    x: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> Result<(), FieldError> {
    if !x.is_finite() || x <= lo || x > hi {
        return Err(field_err(
            field,
            format!("must be in ({lo}, {hi}]{}, got {x}", unit_suffix(unit)),
        ));
    }
    Ok(())
}

/// Check every component of a vector is finite and within `[-lim, lim]`.
pub fn finite_vec(field: &str, v: [f64; 3], lim: f64, unit: &str) -> Result<(), FieldError> {
    for (k, x) in v.iter().enumerate() {
        if !x.is_finite() || x.abs() > lim {
            return Err(field_err(
                format!("{field}[{k}]"),
                format!(
                    "must be finite and in [-{lim}, {lim}]{}, got {x}",
                    unit_suffix(unit)
                ),
            ));
        }
    }
    Ok(())
}

fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

/// Parse JSON text into `T`; an error names the field it stopped at as a path
/// (`tools[0].parts[0]`), then serde's message with the line and column.
pub fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    let mut de = serde_json::Deserializer::from_str(text);
    let v = serde_path_to_error::deserialize(&mut de).map_err(path_message)?;
    de.end().map_err(|e| e.to_string())?;
    Ok(v)
}

/// Convert a JSON value into `T`; an error names the field it stopped at as a path.
pub fn parse_value<T: serde::de::DeserializeOwned>(v: serde_json::Value) -> Result<T, String> {
    serde_path_to_error::deserialize(v).map_err(path_message)
}

fn path_message(e: serde_path_to_error::Error<serde_json::Error>) -> String {
    let path = e.path().to_string();
    if path.is_empty() || path == "." {
        e.inner().to_string()
    } else {
        format!("at `{path}`: {}", e.inner())
    }
}
