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
}

/// The schema of a scenario file (JSON Schema 2020-12), as `api/scenario.schema.json`
/// holds it.
pub fn scenario_file_schema() -> Value {
    let generated = schemars::schema_for!(ScenarioFile).to_value();
    let mut out = serde_json::Map::new();
    out.insert(
        "$schema".into(),
        Value::from("https://json-schema.org/draft/2020-12/schema"),
    );
    out.insert("title".into(), Value::from("soilbin scenario file"));
    out.insert(
        "description".into(),
        Value::from(
            "One run (a Scenario) or a sweep of one (a SweepSpec, \"kind\": \"sweep\"). SI \
             units, named in the field names. Unknown fields are rejected. Value ranges are \
             checked when the file is loaded (`soilbin run`, or POST /jobs), with a message \
             that names the field and the allowed range.",
        ),
    );
    if let Value::Object(m) = generated {
        for (k, v) in m {
            if !out.contains_key(&k) {
                out.insert(k, v);
            }
        }
    }
    Value::Object(out)
}

/// The schema as pretty-printed JSON with a final newline, byte for byte as committed.
pub fn scenario_file_schema_text() -> String {
    let mut s = serde_json::to_string_pretty(&scenario_file_schema()).expect("serialisable");
    s.push('\n');
    s
}
