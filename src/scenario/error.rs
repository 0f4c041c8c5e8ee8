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
