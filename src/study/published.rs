//! The reference study's published results of its own DEM model
//! (`data/study-dem-results.csv`, compiled in): what a reproduction prints beside its runs.
//! A peer's results, not measurements.

/// The CSV, as the repository holds it.
pub const STUDY_DEM_RESULTS_CSV: &str = include_str!("../../data/study-dem-results.csv");

/// One row: a quantity over a depth band, as a value or a range.
#[derive(Clone, Debug, PartialEq)]
pub struct PublishedValue {
    /// What was reported (e.g. `draft_relative_error`).
    pub quantity: String,
    /// Depth band it applies to [m], when it has one.
    pub depth_m: Option<(f64, f64)>,
    /// Lower end of the value (equal to `high` for a single value).
    pub low: f64,
    /// Upper end of the value.
    pub high: f64,
    /// Unit as the CSV states it.
    pub unit: String,
    /// The text's qualification.
    pub note: String,
}

impl PublishedValue {
    /// The value as the text gives it: `60.4`, or a range `13.4-16.0`.
    pub fn value_text(&self) -> String {
        if self.low == self.high {
            format!("{:.1}", self.low)
        } else {
            format!("{:.1}-{:.1}", self.low, self.high)
        }
    }

    /// Whether its depth band holds `z` [m] (to 1e-6 m).
    pub fn covers(&self, z: f64) -> bool {
        self.depth_m
            .is_some_and(|(a, b)| z >= a - 1e-6 && z <= b + 1e-6)
    }
}

/// Parse the published-results CSV (the measured data's CSV reader); an error names the line
/// and the field.
pub fn parse(text: &str) -> Result<Vec<PublishedValue>, String> {
    let records =
        super::measured::parse_csv("study-dem-results.csv", text).map_err(|e| e.to_string())?;
    let mut records = records.into_iter();
    let head = records.next().map(|r| r.fields).unwrap_or_default();
    let want = [
        "quantity",
        "depth_from_m",
        "depth_to_m",
        "value_low",
        "value_high",
        "unit",
        "note",
    ];
    if head != want {
        return Err(format!("header {head:?}, expected {want:?}"));
    }
    let mut out = Vec::new();
    for r in records {
        let (line, f) = (r.line, r.fields);
        if f.len() != want.len() {
            return Err(format!("line {line}: {} fields, expected 7", f.len()));
        }
        let num = |i: usize| -> Result<Option<f64>, String> {
            if f[i].trim().is_empty() {
                return Ok(None);
            }
            f[i].trim()
                .parse::<f64>()
                .map(Some)
                .map_err(|_| format!("line {line}: `{}` is not a number in {}", f[i], want[i]))
        };
        let depth = match (num(1)?, num(2)?) {
            (Some(a), Some(b)) => Some((a, b)),
            (None, None) => None,
            _ => return Err(format!("line {line}: a depth band needs both ends")),
        };
        let (Some(low), Some(high)) = (num(3)?, num(4)?) else {
            return Err(format!(
                "line {line}: value_low and value_high are required"
            ));
        };
        out.push(PublishedValue {
            quantity: f[0].clone(),
            depth_m: depth,
            low,
            high,
            unit: f[5].clone(),
            note: f[6].clone(),
        });
    }
    Ok(out)
}

/// The study's published results, from the compiled-in CSV (parsed once).
pub fn study_dem_results() -> &'static [PublishedValue] {
    static ROWS: std::sync::OnceLock<Vec<PublishedValue>> = std::sync::OnceLock::new();
    ROWS.get_or_init(|| {
        parse(STUDY_DEM_RESULTS_CSV).expect("data/study-dem-results.csv parses (tested)")
    })
}

/// The first published value of `quantity` (whose band holds `z`, when given).
pub fn find(rows: &[PublishedValue], quantity: &str, z: Option<f64>) -> Option<PublishedValue> {
    rows.iter()
        .find(|r| r.quantity == quantity && z.is_none_or(|z| r.covers(z)))
        .cloned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The repository's copy parses, and holds the numbers the study's text states.
    #[test]
    fn the_study_results_parse_with_the_texts_numbers() {
        let rows = study_dem_results();
        assert_eq!(rows.len(), 9);
        let cal = find(rows, "cone_calibration_relative_error", None).unwrap();
        assert_eq!((cal.low, cal.unit.as_str()), (7.7, "percent"));
        let d = |z| find(rows, "draft_relative_error", Some(z)).unwrap();
        assert_eq!(d(0.075).value_text(), "60.4");
        assert_eq!(d(0.1).value_text(), "13.4-16.0");
        assert_eq!(d(0.125).value_text(), "13.4-16.0");
        assert_eq!(d(0.15).value_text(), "31.2");
        assert_eq!(d(0.2).value_text(), "30.7");
        assert!(d(0.2).note.contains("extended regression"));
        let v = find(rows, "vertical_force_per_tine", None).unwrap();
        assert_eq!(
            (v.low, v.high, v.depth_m),
            (350.0, 700.0, Some((0.075, 0.15)))
        );
        assert!(find(rows, "draft_relative_error", Some(0.05)).is_none());
    }

    /// Quoted fields keep their commas; a bad number or a short line names its line.
    #[test]
    fn bad_rows_are_refused_with_their_line() {
        let head = "quantity,depth_from_m,depth_to_m,value_low,value_high,unit,note\n";
        let ok = parse(&format!("{head}q,0.1,0.2,1,2,N,\"a, b\"\n")).unwrap();
        assert_eq!(ok[0].note, "a, b");
        let e = parse(&format!("{head}q,0.1,0.2,x,2,N,n\n")).unwrap_err();
        assert!(e.contains("line 2") && e.contains("value_low"), "{e}");
        let e = parse(&format!("{head}q,0.1,,1,2,N,n\n")).unwrap_err();
        assert!(e.contains("both ends"), "{e}");
        let e = parse(&format!("{head}q,0.1\n")).unwrap_err();
        assert!(e.contains("fields"), "{e}");
    }
}
