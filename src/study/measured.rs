//! Measured data sets for the loop: a CSV with unit-suffixed columns and a JSON sidecar
//! (contracts.md, "Measured data"), validated with errors that name the file, the line, the
//! column and what is allowed.
//!
//! Columns (unknown ones are rejected):
//! - conditions: `depth_m`, or a band `depth_from_m` and `depth_to_m` [m below the surface];
//!   `speed_m_s` [m/s]; `offset_deg` [deg];
//! - observables: `draft_n`, `vertical_n`, `lateral_n` [N], `cone_index_kpa` [kPa], each with
//!   an optional `<name>_sd` (the standard uncertainty of that row's value, in its unit);
//! - `note`: free text, ignored by the loop.
//!
//! The sidecar (`DATA.json` beside `DATA.csv`) states `tool`, `soil`, `units` (one entry per
//! column), `source`, and under `sd` how each `<name>_sd` column was derived. A range such as
//! 450-600 kPa is not an sd: it goes under `ranges`, and an observable without an sd says so
//! under `sd` with method `none`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// Version of the sidecar format.
pub const SIDECAR_SCHEMA_VERSION: u32 = 1;

/// The deepest stated depth a row may have [m] (a tool preset's limit).
pub const MAX_DEPTH_M: f64 = 10.0;

/// The fastest stated travel speed a row may have [m/s] (a tool preset's limit).
pub const MAX_SPEED_M_S: f64 = 50.0;

/// The narrowest measured sd accepted, as a share of its value.
pub const MIN_RELATIVE_SD: f64 = 1e-9;

/// A measured quantity the loop can compare with a simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Observable {
    /// Draft on the tool [N], positive when the soil resists travel.
    #[serde(rename = "draft_n")]
    Draft,
    /// Vertical force on the tool [N], positive when the soil pushes it up.
    #[serde(rename = "vertical_n")]
    Vertical,
    /// Lateral force on the tool [N], along z x travel.
    #[serde(rename = "lateral_n")]
    Lateral,
    /// Cone index [kPa]: axial force over the cone's base area.
    #[serde(rename = "cone_index_kpa")]
    ConeIndex,
}

impl Observable {
    /// Every observable, in column order.
    pub const ALL: [Observable; 4] = [
        Observable::Draft,
        Observable::Vertical,
        Observable::Lateral,
        Observable::ConeIndex,
    ];

    /// Its CSV column, e.g. `draft_n`.
    pub fn column(self) -> &'static str {
        match self {
            Observable::Draft => "draft_n",
            Observable::Vertical => "vertical_n",
            Observable::Lateral => "lateral_n",
            Observable::ConeIndex => "cone_index_kpa",
        }
    }

    /// Its sd column, e.g. `draft_n_sd`.
    pub fn sd_column(self) -> &'static str {
        match self {
            Observable::Draft => "draft_n_sd",
            Observable::Vertical => "vertical_n_sd",
            Observable::Lateral => "lateral_n_sd",
            Observable::ConeIndex => "cone_index_kpa_sd",
        }
    }

    /// Its unit as the sidecar writes it: `N` or `kPa`.
    pub fn unit(self) -> &'static str {
        match self {
            Observable::ConeIndex => "kPa",
            _ => "N",
        }
    }

    /// The observable of a column name (value column only).
    pub fn from_column(name: &str) -> Option<Observable> {
        Observable::ALL.into_iter().find(|o| o.column() == name)
    }

    /// Whether a measured tool travels (forces) rather than penetrates (cone).
    pub fn is_tool_force(self) -> bool {
        !matches!(self, Observable::ConeIndex)
    }
}

/// Depth of a measurement below the soil surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Depth {
    /// One depth [m]: the tine tips' reach, or the cone base's depth.
    At {
        /// Depth [m].
        depth_m: f64,
    },
    /// A band [m]: the value is a mean over `from_m..to_m`.
    Band {
        /// Top of the band [m].
        from_m: f64,
        /// Bottom of the band [m].
        to_m: f64,
    },
}

impl Depth {
    /// The depth a plot or a split uses [m]: the point, or the middle of the band.
    pub fn representative_m(&self) -> f64 {
        match *self {
            Depth::At { depth_m } => depth_m,
            Depth::Band { from_m, to_m } => 0.5 * (from_m + to_m),
        }
    }
}

impl fmt::Display for Depth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Depth::At { depth_m } => write!(f, "{depth_m} m"),
            Depth::Band { from_m, to_m } => write!(f, "{from_m}-{to_m} m"),
        }
    }
}

/// The conditions of one measured row: what a simulation must reproduce.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    /// Depth or depth band.
    pub depth: Depth,
    /// Travel speed [m/s] (None: the data do not state it; the base scenario's holds).
    pub speed_m_s: Option<f64>,
    /// Offset (gang) angle of the tool to the travel direction [deg] (None: not stated).
    pub offset_deg: Option<f64>,
}

impl fmt::Display for Condition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "depth {}", self.depth)?;
        if let Some(v) = self.speed_m_s {
            write!(f, ", speed {v} m/s")?;
        }
        if let Some(a) = self.offset_deg {
            write!(f, ", offset {a} deg")?;
        }
        Ok(())
    }
}

/// One measured value with its standard uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// What was measured.
    pub observable: Observable,
    /// Value, in the observable's unit (N or kPa).
    pub value: f64,
    /// Standard uncertainty of the value, same unit (None: not given).
    pub sd: Option<f64>,
}

/// One data row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasuredRow {
    /// Line of the CSV the row starts on (the header is line 1).
    pub line: usize,
    /// Its conditions.
    pub condition: Condition,
    /// Its values (an empty cell is a value not measured at this row).
    pub values: Vec<Measurement>,
    /// The `note` cell, if any.
    pub note: Option<String>,
}

/// How an sd column was derived, as the sidecar states it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SdDerivation {
    /// One of [`SD_METHODS`].
    pub method: String,
    /// The derivation in words (readings, instrument, formula).
    pub text: String,
}

/// Allowed `sd.<column>.method` values: `none` only for an sd column the CSV lacks.
pub const SD_METHODS: [&str; 6] = [
    "repeat_readings",
    "standard_error",
    "instrument",
    "stated_by_source",
    "synthetic",
    "none",
];

/// A range the source states (min and max of readings): kept for provenance, never an sd.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StatedRange {
    /// Observable column, e.g. `cone_index_kpa`.
    pub observable: String,
    /// Top of the depth band [m].
    pub depth_from_m: f64,
    /// Bottom of the depth band [m].
    pub depth_to_m: f64,
    /// Lower end, in the observable's unit.
    pub min: f64,
    /// Upper end, in the observable's unit.
    pub max: f64,
    /// What the source says.
    #[serde(default)]
    pub note: String,
}

fn one() -> u32 {
    1
}

/// The JSON sidecar of a measured data set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    /// The JSON Schema the file names for its editor (`api/sidecar.schema.json`), not read.
    #[serde(rename = "$schema", default, skip_serializing_if = "Option::is_none")]
    pub json_schema: Option<String>,
    /// Format version (1).
    #[serde(default = "one")]
    pub schema_version: u32,
    /// The tool measured (tine, blade, cone: geometry and settings).
    pub tool: String,
    /// The soil (texture, moisture, density, site).
    pub soil: String,
    /// Unit of every CSV column but `note`: `m`, `m/s`, `deg`, `N`, `kPa`.
    pub units: BTreeMap<String, String>,
    /// Where the numbers come from.
    pub source: String,
    /// How each sd was derived, keyed by sd column (`draft_n_sd`).
    #[serde(default)]
    pub sd: BTreeMap<String, SdDerivation>,
    /// Ranges the source states (not sds).
    #[serde(default)]
    pub ranges: Vec<StatedRange>,
    /// Anything else the source says that is not a number in the CSV.
    #[serde(default)]
    pub notes: Vec<String>,
}

/// A validated measured data set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasuredData {
    /// The CSV's name (path or label) as errors and reports print it.
    pub csv_name: String,
    /// The sidecar's name.
    pub sidecar_name: String,
    /// CSV columns in file order.
    pub columns: Vec<String>,
    /// Rows in file order.
    pub rows: Vec<MeasuredRow>,
    /// The sidecar.
    pub sidecar: Sidecar,
}

impl MeasuredData {
    /// Observables the CSV has a value of in at least one row, in [`Observable::ALL`] order
    /// (a column left empty in every row measures nothing).
    pub fn observables(&self) -> Vec<Observable> {
        Observable::ALL
            .into_iter()
            .filter(|o| {
                self.rows
                    .iter()
                    .any(|r| r.values.iter().any(|m| m.observable == *o))
            })
            .collect()
    }

    /// Whether the data state the offset angle (an `offset_deg` column).
    pub fn offset_stated(&self) -> bool {
        self.columns.iter().any(|c| c == "offset_deg")
    }

    /// The rows' conditions, in row order.
    pub fn conditions(&self) -> Vec<Condition> {
        self.rows.iter().map(|r| r.condition).collect()
    }

    /// Number of distinct stated speeds (0 without a `speed_m_s` column).
    pub fn distinct_speeds(&self) -> usize {
        distinct(self.rows.iter().filter_map(|r| r.condition.speed_m_s))
    }

    /// Number of distinct depths (a band counts by its middle).
    pub fn distinct_depths(&self) -> usize {
        distinct(
            self.rows
                .iter()
                .map(|r| r.condition.depth.representative_m()),
        )
    }

    /// Number of measured values (row x observable cells that hold a number).
    pub fn value_count(&self) -> usize {
        self.rows.iter().map(|r| r.values.len()).sum()
    }
}

fn distinct(vals: impl Iterator<Item = f64>) -> usize {
    let mut v: Vec<f64> = vals.collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0));
    v.len()
}

/// A measured data set that cannot be used, with where and why.
#[derive(Clone, Debug, PartialEq)]
pub struct MeasuredError {
    /// File (CSV or sidecar) as given.
    pub file: String,
    /// Line in that file (1-based), when the problem has one.
    pub line: Option<usize>,
    /// Column or sidecar field, when the problem has one.
    pub field: Option<String>,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl fmt::Display for MeasuredError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(c) = &self.field {
            write!(f, ": `{c}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for MeasuredError {}

fn err(
    file: &str,
    line: Option<usize>,
    field: Option<&str>,
    msg: impl Into<String>,
) -> MeasuredError {
    MeasuredError {
        file: file.to_string(),
        line,
        field: field.map(str::to_string),
        message: msg.into(),
    }
}

/// The columns a measured CSV may have.
pub fn allowed_columns() -> Vec<&'static str> {
    let mut v = vec![
        "depth_m",
        "depth_from_m",
        "depth_to_m",
        "speed_m_s",
        "offset_deg",
    ];
    for o in Observable::ALL {
        v.push(o.column());
        v.push(o.sd_column());
    }
    v.push("note");
    v
}

/// The unit a column's suffix promises, as the sidecar must write it.
pub fn column_unit(column: &str) -> Option<&'static str> {
    match column {
        "depth_m" | "depth_from_m" | "depth_to_m" => Some("m"),
        "speed_m_s" => Some("m/s"),
        "offset_deg" => Some("deg"),
        _ => Observable::ALL
            .into_iter()
            .find(|o| o.column() == column || o.sd_column() == column)
            .map(|o| o.unit()),
    }
}

/// One CSV record: its first line and its fields.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvRecord {
    /// Line the record starts on (1-based).
    pub line: usize,
    /// Fields, unquoted (`""` inside quotes is one `"`).
    pub fields: Vec<String>,
}

/// Split CSV text into records (RFC 4180: commas, double-quoted fields that may hold commas,
/// quotes and line breaks; CRLF or LF). Blank lines are skipped, and so are lines of nothing
/// but commas and spaces.
pub fn parse_csv(file: &str, text: &str) -> Result<Vec<CsvRecord>, MeasuredError> {
    // A byte-order mark (spreadsheets' "CSV UTF-8" export writes one) is not part of the
    // first column's name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut out = Vec::new();
    let mut fields: Vec<String> = Vec::new();
    let mut cur = String::new();
    let mut line = 1usize;
    let mut start_line = 1usize;
    let mut in_quotes = false;
    let mut was_quoted = false;
    let mut chars = text.chars().peekable();
    let mut record_started = false;
    // Whether the record has a quoted field: a row of empty unquoted fields (`,,,` as
    // spreadsheets write after the data) is blank, one with `""` is not.
    let mut any_quoted = false;
    while let Some(c) = chars.next() {
        if in_quotes {
            match c {
                '"' if chars.peek() == Some(&'"') => {
                    chars.next();
                    cur.push('"');
                }
                '"' => in_quotes = false,
                '\n' => {
                    line += 1;
                    cur.push('\n');
                }
                _ => cur.push(c),
            }
            continue;
        }
        match c {
            '"' => {
                if !cur.trim().is_empty() || was_quoted {
                    return Err(err(
                        file,
                        Some(line),
                        None,
                        "a quote inside an unquoted field: quote the whole field and double inner quotes",
                    ));
                }
                cur.clear();
                in_quotes = true;
                was_quoted = true;
                any_quoted = true;
                record_started = true;
            }
            ',' => {
                fields.push(finish_field(&mut cur, was_quoted));
                was_quoted = false;
                record_started = true;
            }
            '\r' => {}
            '\n' => {
                if record_started || !cur.trim().is_empty() {
                    fields.push(finish_field(&mut cur, was_quoted));
                    let fields = std::mem::take(&mut fields);
                    if any_quoted || fields.iter().any(|f| !f.is_empty()) {
                        out.push(CsvRecord {
                            line: start_line,
                            fields,
                        });
                    }
                }
                cur.clear();
                was_quoted = false;
                any_quoted = false;
                record_started = false;
                line += 1;
                start_line = line;
            }
            _ => {
                if was_quoted {
                    if !c.is_whitespace() {
                        return Err(err(
                            file,
                            Some(line),
                            None,
                            "text after a closing quote: quote the whole field",
                        ));
                    }
                } else {
                    cur.push(c);
                    record_started = true;
                }
            }
        }
    }
    if in_quotes {
        return Err(err(
            file,
            Some(start_line),
            None,
            "a quoted field is not closed before the end of the file",
        ));
    }
    if record_started || !cur.trim().is_empty() {
        fields.push(finish_field(&mut cur, was_quoted));
        if any_quoted || fields.iter().any(|f| !f.is_empty()) {
            out.push(CsvRecord {
                line: start_line,
                fields,
            });
        }
    }
    Ok(out)
}

fn finish_field(cur: &mut String, quoted: bool) -> String {
    let s = std::mem::take(cur);
    if quoted { s } else { s.trim().to_string() }
}

/// The sidecar path beside a CSV: `DATA.csv` -> `DATA.json`.
pub fn sidecar_beside(csv: &Path) -> PathBuf {
    csv.with_extension("json")
}

/// Read and validate a CSV and its sidecar (`sidecar`, or the `.json` beside the CSV).
pub fn load(csv: &Path, sidecar: Option<&Path>) -> Result<MeasuredData, MeasuredError> {
    let csv_name = csv.display().to_string();
    let side_path = sidecar
        .map(Path::to_path_buf)
        .unwrap_or_else(|| sidecar_beside(csv));
    let side_name = side_path.display().to_string();
    let csv_text = std::fs::read_to_string(csv)
        .map_err(|e| err(&csv_name, None, None, format!("cannot read: {e}")))?;
    let side_text = std::fs::read_to_string(&side_path).map_err(|e| {
        err(
            &side_name,
            None,
            None,
            format!(
                "cannot read the sidecar ({e}); every data set needs one stating tool, soil, units, source and how each sd was derived"
            ),
        )
    })?;
    parse(&csv_name, &csv_text, &side_name, &side_text)
}

/// Validate a CSV and its sidecar given as text (the service receives them inline); the names
/// appear in errors.
pub fn parse(
    csv_name: &str,
    csv_text: &str,
    sidecar_name: &str,
    sidecar_text: &str,
) -> Result<MeasuredData, MeasuredError> {
    // A byte-order mark is no part of the sidecar's JSON either (the CSV's: `parse_csv`).
    let sidecar_text = sidecar_text
        .strip_prefix('\u{feff}')
        .unwrap_or(sidecar_text);
    let records = parse_csv(csv_name, csv_text)?;
    let (columns, rows) = parse_rows(csv_name, &records)?;
    let sidecar = parse_sidecar(sidecar_name, sidecar_text, &columns)?;
    Ok(MeasuredData {
        csv_name: csv_name.to_string(),
        sidecar_name: sidecar_name.to_string(),
        columns,
        rows,
        sidecar,
    })
}

/// What a data set given without a sidecar says about its tool, soil and source.
pub const NOT_STATED: &str = "not stated (no sidecar was given)";

/// Validate a CSV given as text without a sidecar (a service calibration may omit it): the
/// units are the columns' suffixes, tool, soil and source are [`NOT_STATED`], and no sd
/// column is allowed (an sd needs a sidecar saying how it was derived).
pub fn parse_without_sidecar(
    csv_name: &str,
    csv_text: &str,
) -> Result<MeasuredData, MeasuredError> {
    let records = parse_csv(csv_name, csv_text)?;
    let (columns, rows) = parse_rows(csv_name, &records)?;
    if let Some(c) = columns
        .iter()
        .find(|c| Observable::ALL.iter().any(|o| o.sd_column() == c.as_str()))
    {
        return Err(err(
            csv_name,
            records.first().map(|r| r.line),
            Some(c),
            "an sd column needs a sidecar stating how it was derived: give the sidecar or drop the column",
        ));
    }
    let units = columns
        .iter()
        .filter(|c| *c != "note")
        .filter_map(|c| column_unit(c).map(|u| (c.clone(), u.to_string())))
        .collect();
    Ok(MeasuredData {
        csv_name: csv_name.to_string(),
        sidecar_name: String::new(),
        columns,
        rows,
        sidecar: Sidecar {
            json_schema: None,
            schema_version: SIDECAR_SCHEMA_VERSION,
            tool: NOT_STATED.into(),
            soil: NOT_STATED.into(),
            units,
            source: NOT_STATED.into(),
            sd: BTreeMap::new(),
            ranges: Vec::new(),
            notes: Vec::new(),
        },
    })
}

fn check_header(file: &str, header: &CsvRecord) -> Result<Vec<String>, MeasuredError> {
    let allowed = allowed_columns();
    let mut cols: Vec<String> = Vec::new();
    for name in &header.fields {
        if name.is_empty() {
            return Err(err(file, Some(header.line), None, "an empty column name"));
        }
        if !allowed.contains(&name.as_str()) {
            let hint = if name.starts_with('#') {
                " (comment lines are not part of the format: put the text in the sidecar's `notes`)"
            } else if name.contains(';') || name.contains('\t') {
                " (the columns must be separated by commas, not semicolons or tabs)"
            } else {
                ""
            };
            return Err(err(
                file,
                Some(header.line),
                Some(name),
                format!("unknown column{hint}; allowed: {}", allowed.join(", ")),
            ));
        }
        if cols.contains(name) {
            return Err(err(
                file,
                Some(header.line),
                Some(name),
                "column given twice",
            ));
        }
        cols.push(name.clone());
    }
    let has = |c: &str| cols.iter().any(|x| x == c);
    match (has("depth_m"), has("depth_from_m"), has("depth_to_m")) {
        (true, false, false) | (false, true, true) => {}
        (true, _, _) => {
            return Err(err(
                file,
                Some(header.line),
                Some("depth_m"),
                "give either `depth_m` or the band `depth_from_m`, `depth_to_m`, not both",
            ));
        }
        (false, true, false) | (false, false, true) => {
            let missing = if has("depth_from_m") {
                "depth_to_m"
            } else {
                "depth_from_m"
            };
            return Err(err(
                file,
                Some(header.line),
                Some(missing),
                "a depth band needs both `depth_from_m` and `depth_to_m`",
            ));
        }
        (false, false, false) => {
            return Err(err(
                file,
                Some(header.line),
                Some("depth_m"),
                "missing: give `depth_m` or the band `depth_from_m`, `depth_to_m`",
            ));
        }
    }
    let mut any_obs = false;
    for o in Observable::ALL {
        if has(o.sd_column()) && !has(o.column()) {
            return Err(err(
                file,
                Some(header.line),
                Some(o.sd_column()),
                format!("an sd column without its value column `{}`", o.column()),
            ));
        }
        any_obs |= has(o.column());
    }
    if !any_obs {
        return Err(err(
            file,
            Some(header.line),
            None,
            "no observable column: give at least one of draft_n, vertical_n, lateral_n, cone_index_kpa",
        ));
    }
    Ok(cols)
}

/// Whether a cell reads as a range of two numbers (`450-600`, `450 - 600`, an en dash,
/// `450..600`, `450 to 600`), which the sources give for readings and which is not an sd.
fn is_range(cell: &str) -> bool {
    let t = cell.trim();
    let split = [" to ", "..", "\u{2013}", "-"].iter().find_map(|sep| {
        // A minus sign or an exponent's sign is not a separator: the separator follows a digit.
        t.char_indices()
            .filter(|(i, _)| t[*i..].starts_with(sep))
            .find(|(i, _)| t[..*i].trim_end().ends_with(|c: char| c.is_ascii_digit()))
            .map(|(i, _)| (&t[..i], &t[i + sep.len()..]))
    });
    split.is_some_and(|(a, b)| {
        a.trim().parse::<f64>().is_ok_and(f64::is_finite)
            && b.trim().parse::<f64>().is_ok_and(f64::is_finite)
    })
}

fn number(file: &str, line: usize, col: &str, cell: &str) -> Result<f64, MeasuredError> {
    // A quoted cell keeps its spaces (`" 0.1"`); a number does not need them.
    match cell.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(err(
            file,
            Some(line),
            Some(col),
            format!("`{cell}` is not a number (a finite decimal such as 0.125 or 1.5e3)"),
        )),
    }
}

fn parse_rows(
    file: &str,
    records: &[CsvRecord],
) -> Result<(Vec<String>, Vec<MeasuredRow>), MeasuredError> {
    let Some((header, body)) = records.split_first() else {
        return Err(err(
            file,
            None,
            None,
            "empty file: a header and at least one row are needed",
        ));
    };
    let cols = check_header(file, header)?;
    if body.is_empty() {
        return Err(err(
            file,
            Some(header.line + 1),
            None,
            "no data rows after the header",
        ));
    }
    let mut rows = Vec::with_capacity(body.len());
    for rec in body {
        // A `#` first is a comment unless the first column is the free-text `note`.
        if cols.first().is_some_and(|c| c != "note")
            && rec.fields.first().is_some_and(|f| f.starts_with('#'))
        {
            return Err(err(
                file,
                Some(rec.line),
                None,
                "a comment line: comments are not part of the format; put the text in the sidecar's `notes` or the row's `note` column",
            ));
        }
        if rec.fields.len() != cols.len() {
            return Err(err(
                file,
                Some(rec.line),
                None,
                format!(
                    "{} fields, but the header has {} columns ({})",
                    rec.fields.len(),
                    cols.len(),
                    cols.join(", ")
                ),
            ));
        }
        let cell = |name: &str| -> Option<&str> {
            cols.iter()
                .position(|c| c == name)
                .map(|k| rec.fields[k].as_str())
        };
        let required = |name: &str| -> Result<Option<f64>, MeasuredError> {
            match cell(name) {
                None => Ok(None),
                Some("") => Err(err(
                    file,
                    Some(rec.line),
                    Some(name),
                    "empty: every row needs this condition",
                )),
                Some(s) => number(file, rec.line, name, s).map(Some),
            }
        };
        let depth = if let Some(d) = required("depth_m")? {
            if !(0.0..=MAX_DEPTH_M).contains(&d) {
                return Err(err(
                    file,
                    Some(rec.line),
                    Some("depth_m"),
                    format!("{d} m: a depth below the surface must be in [0, {MAX_DEPTH_M}] m"),
                ));
            }
            Depth::At { depth_m: d }
        } else {
            let from = required("depth_from_m")?.unwrap_or(0.0);
            let to = required("depth_to_m")?.unwrap_or(0.0);
            if !(0.0..=MAX_DEPTH_M).contains(&from) {
                return Err(err(
                    file,
                    Some(rec.line),
                    Some("depth_from_m"),
                    format!("{from} m: a depth below the surface must be in [0, {MAX_DEPTH_M}] m"),
                ));
            }
            if to > MAX_DEPTH_M {
                return Err(err(
                    file,
                    Some(rec.line),
                    Some("depth_to_m"),
                    format!("{to} m: a depth below the surface must be at most {MAX_DEPTH_M} m"),
                ));
            }
            if to <= from {
                return Err(err(
                    file,
                    Some(rec.line),
                    Some("depth_to_m"),
                    format!("{to} m: the band's bottom must be below its top ({from} m)"),
                ));
            }
            Depth::Band {
                from_m: from,
                to_m: to,
            }
        };
        let speed = required("speed_m_s")?;
        if let Some(v) = speed
            && !(v > 0.0 && v <= MAX_SPEED_M_S)
        {
            return Err(err(
                file,
                Some(rec.line),
                Some("speed_m_s"),
                format!("{v} m/s: a speed must be in (0, {MAX_SPEED_M_S}] m/s"),
            ));
        }
        let offset = required("offset_deg")?;
        if let Some(a) = offset
            && !(-90.0..=90.0).contains(&a)
        {
            return Err(err(
                file,
                Some(rec.line),
                Some("offset_deg"),
                format!("{a} deg: an offset angle must be in [-90, 90] deg"),
            ));
        }
        let mut values = Vec::new();
        for o in Observable::ALL {
            let Some(vcell) = cell(o.column()) else {
                continue;
            };
            let sd = match cell(o.sd_column()) {
                None | Some("") => None,
                Some(s) if is_range(s) => {
                    return Err(err(
                        file,
                        Some(rec.line),
                        Some(o.sd_column()),
                        format!(
                            "`{s}` is a range, not an sd: give the sd, or put the range under the sidecar's `ranges` (min and max of the readings)"
                        ),
                    ));
                }
                Some(s) => {
                    let sd = number(file, rec.line, o.sd_column(), s)?;
                    if sd <= 0.0 {
                        return Err(err(
                            file,
                            Some(rec.line),
                            Some(o.sd_column()),
                            format!(
                                "{sd} {}: an sd must be > 0 (leave the cell empty when there is none)",
                                o.unit()
                            ),
                        ));
                    }
                    Some(sd)
                }
            };
            if vcell.is_empty() {
                if sd.is_some() {
                    return Err(err(
                        file,
                        Some(rec.line),
                        Some(o.sd_column()),
                        format!("an sd without a value in `{}`", o.column()),
                    ));
                }
                continue;
            }
            let value = number(file, rec.line, o.column(), vcell)?;
            if o == Observable::ConeIndex && value < 0.0 {
                return Err(err(
                    file,
                    Some(rec.line),
                    Some(o.column()),
                    format!("{value} kPa: a cone index must be >= 0"),
                ));
            }
            if let Some(sd) = sd
                && (sd < MIN_RELATIVE_SD * value.abs() || !(sd * sd).is_normal())
            {
                return Err(err(
                    file,
                    Some(rec.line),
                    Some(o.sd_column()),
                    format!(
                        "{sd} {}: an sd must be at least {MIN_RELATIVE_SD:e} of its value ({value}) \
                         and its square a normal number (> {:e}); a narrower one is below any \
                         instrument's resolution and would weigh the point infinitely",
                        o.unit(),
                        f64::MIN_POSITIVE
                    ),
                ));
            }
            values.push(Measurement {
                observable: o,
                value,
                sd,
            });
        }
        if values.is_empty() {
            return Err(err(
                file,
                Some(rec.line),
                None,
                "no measured value in this row",
            ));
        }
        let note = cell("note").filter(|s| !s.is_empty()).map(str::to_string);
        rows.push(MeasuredRow {
            line: rec.line,
            condition: Condition {
                depth,
                speed_m_s: speed,
                offset_deg: offset,
            },
            values,
            note,
        });
    }
    Ok((cols, rows))
}

fn parse_sidecar(file: &str, text: &str, columns: &[String]) -> Result<Sidecar, MeasuredError> {
    // Type errors and unknown keys name the field they stopped at (`sd.draft_n_sd.method`).
    let mut de = serde_json::Deserializer::from_str(text);
    let sc: Sidecar = serde_path_to_error::deserialize(&mut de)
        .map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let line = (inner.line() > 0).then_some(inner.line());
            let field = (!path.is_empty() && path != ".").then_some(path);
            err(file, line, field.as_deref(), inner.to_string())
        })
        .and_then(|sc| {
            de.end().map_err(|e| {
                err(
                    file,
                    Some(e.line()),
                    None,
                    format!("after the sidecar's object: {e}"),
                )
            })?;
            Ok(sc)
        })?;
    if sc.schema_version != SIDECAR_SCHEMA_VERSION {
        return Err(err(
            file,
            None,
            Some("schema_version"),
            format!(
                "{}: only {SIDECAR_SCHEMA_VERSION} is known",
                sc.schema_version
            ),
        ));
    }
    for (name, v) in [
        ("tool", &sc.tool),
        ("soil", &sc.soil),
        ("source", &sc.source),
    ] {
        if v.trim().is_empty() {
            return Err(err(file, None, Some(name), "empty: state it"));
        }
    }
    for c in columns.iter().filter(|c| *c != "note") {
        let expected = column_unit(c).unwrap_or("");
        match sc.units.get(c) {
            None => {
                return Err(err(
                    file,
                    None,
                    Some(&format!("units.{c}")),
                    format!("missing: the unit of column `{c}` (allowed: {expected})"),
                ));
            }
            Some(u) if u != expected => {
                return Err(err(
                    file,
                    None,
                    Some(&format!("units.{c}")),
                    format!("`{u}` does not match the column's suffix (allowed: {expected})"),
                ));
            }
            Some(_) => {}
        }
    }
    for k in sc.units.keys() {
        if !columns.iter().any(|c| c == k) {
            return Err(err(
                file,
                None,
                Some(&format!("units.{k}")),
                format!(
                    "no such column in the CSV (columns: {})",
                    columns.join(", ")
                ),
            ));
        }
    }
    for o in Observable::ALL {
        let col = o.sd_column();
        let present = columns.iter().any(|c| c == col);
        let field = format!("sd.{col}");
        match sc.sd.get(col) {
            None if present => {
                return Err(err(
                    file,
                    None,
                    Some(&field),
                    format!(
                        "missing: state how `{col}` was derived (method one of {}, and text)",
                        SD_METHODS[..5].join(", ")
                    ),
                ));
            }
            None => {}
            Some(d) => check_derivation(file, &field, d, present)?,
        }
    }
    for k in sc.sd.keys() {
        if !Observable::ALL.iter().any(|o| o.sd_column() == k) {
            let allowed: Vec<&str> = Observable::ALL.iter().map(|o| o.sd_column()).collect();
            return Err(err(
                file,
                None,
                Some(&format!("sd.{k}")),
                format!("not an sd column; allowed: {}", allowed.join(", ")),
            ));
        }
    }
    for (i, r) in sc.ranges.iter().enumerate() {
        let field = format!("ranges[{i}]");
        if Observable::from_column(&r.observable).is_none() {
            return Err(err(
                file,
                None,
                Some(&format!("{field}.observable")),
                format!(
                    "`{}` is not an observable; allowed: draft_n, vertical_n, lateral_n, cone_index_kpa",
                    r.observable
                ),
            ));
        }
        let finite = [r.depth_from_m, r.depth_to_m, r.min, r.max]
            .iter()
            .all(|v| v.is_finite());
        if !finite || r.depth_from_m < 0.0 || r.depth_to_m < r.depth_from_m || r.max < r.min {
            return Err(err(
                file,
                None,
                Some(&field),
                "needs 0 <= depth_from_m <= depth_to_m and min <= max",
            ));
        }
    }
    Ok(sc)
}

fn check_derivation(
    file: &str,
    field: &str,
    d: &SdDerivation,
    column_present: bool,
) -> Result<(), MeasuredError> {
    let method_field = format!("{field}.method");
    if d.method.contains("range") {
        return Err(err(
            file,
            None,
            Some(&method_field),
            "a range (the lowest and highest reading) is not an sd: put it under `ranges` and give the sd only if it can be derived",
        ));
    }
    if !SD_METHODS.contains(&d.method.as_str()) {
        return Err(err(
            file,
            None,
            Some(&method_field),
            format!("`{}`; allowed: {}", d.method, SD_METHODS.join(", ")),
        ));
    }
    if column_present && d.method == "none" {
        return Err(err(
            file,
            None,
            Some(&method_field),
            "`none` for an sd column the CSV has: state how the sd was derived",
        ));
    }
    if !column_present && d.method != "none" {
        return Err(err(
            file,
            None,
            Some(field),
            "a derivation for an sd column the CSV lacks (use method `none` to say why there is none)",
        ));
    }
    if d.text.trim().is_empty() {
        return Err(err(
            file,
            None,
            Some(&format!("{field}.text")),
            "empty: state the derivation in words",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_fields_keep_commas_and_quotes() {
        let recs = parse_csv("t.csv", "a,b\n1,\"x, \"\"y\"\"\"\r\n\n2,\"multi\nline\"\n").unwrap();
        assert_eq!(recs.len(), 3);
        assert_eq!(recs[1].fields, vec!["1", "x, \"y\""]);
        assert_eq!(recs[2].line, 4);
        assert_eq!(recs[2].fields[1], "multi\nline");
    }

    #[test]
    fn unclosed_quote_is_an_error() {
        let e = parse_csv("t.csv", "a,b\n1,\"x\n").unwrap_err();
        assert_eq!(e.line, Some(2));
    }
}
