//! The JSON Schema of a scenario file, generated from the scenario types themselves (so it
//! cannot drift from what `soilbin run` accepts) and committed as `api/scenario.schema.json`.
//!
//! The schema states the structure: field names, types, which are required, defaults, the
//! allowed words of every `kind` and the rejection of unknown fields. Value ranges (positive
//! radii, porosity in (0, 1), ...) are checked when a scenario is loaded, with a message
//! naming the field and the range; they are not repeated here.

use super::Scenario;
use crate::study::sweep::SweepSpec;
use schemars::JsonSchema;
use serde_json::Value;

/// What a scenario file holds: one run, or a sweep of a base run.
#[derive(JsonSchema)]
#[serde(untagged)]
#[allow(dead_code)]
enum ScenarioFile {
    /// One run.
    Scenario(Box<Scenario>),
    /// A sweep (`"kind": "sweep"`) of a base scenario over lists of parameter values.
    Sweep(Box<SweepSpec>),
    /// A soil test (`"kind": "direct_shear"` or `"angle_of_repose"`): the DEM soil's own
    /// c and phi, or its angle of repose.
    SoilTest(Box<crate::study::soil_tests::spec::SoilTestFile>),
}

/// The schema of a measured data set's JSON sidecar (JSON Schema 2020-12), as
/// `api/sidecar.schema.json` holds it: generated from the sidecar type, with the allowed
/// words of `sd.<column>.method`. The CSV's columns and units are checked when the data are
/// loaded (`soilbin loop`, or a loop job), with a message that names the line or column.
pub fn sidecar_schema() -> Value {
    let mut schema = headed(
        schemars::schema_for!(crate::study::measured::Sidecar).to_value(),
        "soilbin measured-data sidecar",
        "The JSON beside a measured data set's CSV: the tool and soil measured, the unit of \
         every CSV column, the source, how each `<name>_sd` column was derived, and ranges the \
         source states (kept apart from sds). Unknown fields are rejected.",
    );
    if let Some(method) = schema
        .pointer_mut("/$defs/SdDerivation/properties/method")
        .and_then(Value::as_object_mut)
    {
        method.insert(
            "enum".into(),
            Value::from(crate::study::measured::SD_METHODS.to_vec()),
        );
    }
    schema
}

/// [`sidecar_schema`] as the committed file holds it (pretty, with a final newline).
pub fn sidecar_schema_text() -> String {
    committed_text(&sidecar_schema())
}

/// The schema of a scenario file (JSON Schema 2020-12), as `api/scenario.schema.json`
/// holds it.
pub fn scenario_file_schema() -> Value {
    let mut schema = headed(
        schemars::schema_for!(ScenarioFile).to_value(),
        "soilbin scenario file",
        "One run (a Scenario), a sweep of one (a SweepSpec, \"kind\": \"sweep\") or a soil test \
         (a SoilTestFile, \"kind\": \"direct_shear\" or \"angle_of_repose\"). SI units, \
         named in the field names. Unknown fields are rejected. Value ranges are checked when \
         the file is loaded (`soilbin run`, or POST /jobs for runs and sweeps; soil tests run \
         with `soilbin run` only), with a message that names the field and the allowed range. \
         Integer fields take integers written without a fraction (4, \
         not 4.0).",
    );
    // A sweep gives its base inline or by path: exactly one of the two.
    if let Some(sweep) = schema
        .pointer_mut("/$defs/SweepSpec")
        .and_then(Value::as_object_mut)
    {
        sweep.insert(
            "oneOf".into(),
            serde_json::json!([{"required": ["base"]}, {"required": ["base_path"]}]),
        );
    }
    schema
}

/// Give every unsigned integer its upper bound (schemars states only `minimum: 0`), so that
/// a count too large for its field fails the schema as it fails the loader.
fn bound_unsigned_integers(v: &mut Value) {
    match v {
        Value::Object(m) => {
            let max: Option<Value> = match m.get("format").and_then(Value::as_str) {
                Some("uint8") => Some(u8::MAX.into()),
                Some("uint16") => Some(u16::MAX.into()),
                Some("uint32") => Some(u32::MAX.into()),
                Some("uint64" | "uint") => Some(u64::MAX.into()),
                _ => None,
            };
            if let Some(max) = max {
                m.entry("maximum").or_insert(max);
            }
            for x in m.values_mut() {
                bound_unsigned_integers(x);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(bound_unsigned_integers),
        _ => {}
    }
}

/// The schema as pretty-printed JSON with a final newline, byte for byte as committed.
pub fn scenario_file_schema_text() -> String {
    committed_text(&scenario_file_schema())
}

/// A generated schema under the project's head: `$schema` (2020-12), `title` and
/// `description` first, then what schemars gave, every unsigned integer bounded.
fn headed(generated: Value, title: &str, description: &str) -> Value {
    let mut out = serde_json::Map::new();
    out.insert(
        "$schema".into(),
        Value::from("https://json-schema.org/draft/2020-12/schema"),
    );
    out.insert("title".into(), Value::from(title));
    out.insert("description".into(), Value::from(description));
    if let Value::Object(m) = generated {
        for (k, v) in m {
            if !out.contains_key(&k) {
                out.insert(k, v);
            }
        }
    }
    let mut schema = Value::Object(out);
    bound_unsigned_integers(&mut schema);
    schema
}

/// A schema as its committed file holds it: pretty, with a final newline.
fn committed_text(schema: &Value) -> String {
    let mut s = serde_json::to_string_pretty(schema).expect("serialisable");
    s.push('\n');
    s
}
