//! `api/scenario.schema.json`: generated from the scenario types, committed, and in agreement
//! with what the loader accepts. Every example validates; documents mutated from the examples
//! (an unknown key at every level, each key removed, every `kind` word changed, a number
//! where an object belongs) are accepted by the schema exactly when the loader's parser
//! accepts them.

use serde_json::{Value, json};
use soilbin::scenario::Scenario;
use soilbin::scenario::schema::{scenario_file_schema_text, sidecar_schema_text};
use soilbin::study::sweep::{SweepSpec, is_sweep};
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn schema() -> Value {
    serde_json::from_str(&scenario_file_schema_text()).unwrap()
}

/// Does the loader's parser (before range checks) take this document?
fn parser_accepts(doc: &Value) -> bool {
    if is_sweep(doc) {
        serde_json::from_value::<SweepSpec>(doc.clone()).is_ok_and(|s| s.check_base().is_ok())
    } else if soilbin::study::soil_tests::spec::is_soil_test(doc) {
        serde_json::from_value::<soilbin::study::soil_tests::spec::SoilTestFile>(doc.clone())
            .is_ok()
    } else {
        serde_json::from_value::<Scenario>(doc.clone()).is_ok()
    }
}

fn examples() -> Vec<(String, Value)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(root().join("examples")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().and_then(|x| x.to_str()) == Some("json") {
            let doc: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            out.push((p.file_name().unwrap().to_string_lossy().into_owned(), doc));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(out.len() >= 5, "examples/ holds {} scenarios", out.len());
    out
}

/// The committed `api/<file>` as text, checked equal to the generated `text` (`flags`: what
/// `soilbin schema` prints it with).
fn committed_as_generated(file: &str, text: &str, flags: &str) -> String {
    let committed = std::fs::read_to_string(root().join("api").join(file)).unwrap();
    assert!(
        committed == text,
        "api/{file} is stale: regenerate it with \
         `cargo run --release -- schema{flags} > api/{file}`"
    );
    committed
}

#[test]
fn committed_scenario_schema_is_the_generated_one() {
    committed_as_generated("scenario.schema.json", &scenario_file_schema_text(), "");
}

/// The measured-data sidecar's schema is committed as generated, the repository's own data
/// set's sidecar validates against it, and it refuses what the loader refuses (an unknown
/// field, an sd method outside the list).
#[test]
fn committed_sidecar_schema_is_the_generated_one_and_holds_the_data_sidecar() {
    let committed =
        committed_as_generated("sidecar.schema.json", &sidecar_schema_text(), " --sidecar");
    let schema: Value = serde_json::from_str(&committed).unwrap();
    let v = jsonschema::validator_for(&schema).expect("the schema compiles");
    let text = std::fs::read_to_string(root().join("data/field-cone-index-summary.json")).unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    let errors: Vec<String> = v.iter_errors(&doc).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{errors:?}");
    let mut stray = doc.clone();
    stray["colour"] = json!("brown");
    assert!(!v.is_valid(&stray), "an unknown field is refused");
    let mut method = doc.clone();
    method["sd"]["cone_index_kpa_sd"]["method"] = json!("guessed");
    assert!(
        !v.is_valid(&method),
        "an sd method outside the list is refused"
    );
}

#[test]
fn every_example_validates_against_the_scenario_schema() {
    let v = jsonschema::validator_for(&schema()).expect("the schema compiles");
    for (name, doc) in examples() {
        let errors: Vec<String> = v
            .iter_errors(&doc)
            .map(|e| format!("{} at {}", e, e.instance_path()))
            .collect();
        assert!(errors.is_empty(), "{name}: {errors:?}");
        assert!(parser_accepts(&doc), "{name}: the parser rejects it");
    }
    // A sweep's base validates as a scenario on its own when it is complete.
    for (name, doc) in examples() {
        if let Some(base) = doc
            .get("base")
            .filter(|b| is_sweep(&doc) && parser_accepts(b))
        {
            assert!(v.is_valid(base), "{name}: its base");
        }
    }
}

/// Every document made by one small change to `doc`, with where the change was made.
fn mutations(doc: &Value, path: &str, out: &mut Vec<(String, Value)>) {
    match doc {
        Value::Object(m) => {
            let mut extra = m.clone();
            extra.insert("no_such_field_xyz".into(), Value::from(1));
            out.push((format!("{path} + unknown key"), Value::Object(extra)));
            for (k, child) in m {
                let mut less = m.clone();
                less.remove(k);
                out.push((format!("{path} - {k}"), Value::Object(less)));
                if k == "kind" {
                    let mut other = m.clone();
                    other.insert(k.clone(), Value::from("no_such_kind"));
                    out.push((format!("{path}.kind = no_such_kind"), Value::Object(other)));
                }
                if child.is_object() {
                    let mut num = m.clone();
                    num.insert(k.clone(), Value::from(2.5));
                    out.push((format!("{path}.{k} = 2.5"), Value::Object(num)));
                }
                if let Some(x) = child.as_u64() {
                    // Too large for any unsigned field it may be, or negative.
                    for bad in [Value::from(u64::MAX), Value::from(-1)] {
                        let mut num = m.clone();
                        num.insert(k.clone(), bad.clone());
                        out.push((format!("{path}.{k} = {bad} (was {x})"), Value::Object(num)));
                    }
                }
                if child.is_string() && k != "kind" {
                    let mut num = m.clone();
                    num.insert(k.clone(), Value::from(7));
                    out.push((format!("{path}.{k} = 7"), Value::Object(num)));
                }
                let mut sub = Vec::new();
                mutations(child, &format!("{path}.{k}"), &mut sub);
                for (what, changed) in sub {
                    let mut m2 = m.clone();
                    m2.insert(k.clone(), changed);
                    out.push((what, Value::Object(m2)));
                }
            }
        }
        Value::Array(a) => {
            for (i, child) in a.iter().enumerate() {
                let mut sub = Vec::new();
                mutations(child, &format!("{path}[{i}]"), &mut sub);
                for (what, changed) in sub {
                    let mut a2 = a.clone();
                    a2[i] = changed;
                    out.push((what, Value::Array(a2)));
                }
            }
        }
        _ => {}
    }
}

#[test]
fn scenario_schema_accepts_exactly_what_the_parser_accepts() {
    let v = jsonschema::validator_for(&schema()).expect("the schema compiles");
    let mut checked = 0;
    let mut rejected = 0;
    // The sweeps once more with their base inline (the examples give it by path).
    let mut docs = examples();
    for (name, doc) in examples() {
        if let Some(p) = doc.get("base_path").and_then(Value::as_str) {
            let base: Value = serde_json::from_str(
                &std::fs::read_to_string(root().join("examples").join(p)).unwrap(),
            )
            .unwrap();
            let mut inline = doc.clone();
            inline.as_object_mut().unwrap().remove("base_path");
            inline["base"] = base;
            let mut both = inline.clone();
            both["base_path"] = Value::from(p);
            assert!(
                !parser_accepts(&both) && !v.is_valid(&both),
                "{name}: base and base_path"
            );
            let mut number = inline.clone();
            number["base"] = Value::from(5);
            assert!(
                !parser_accepts(&number) && !v.is_valid(&number),
                "{name}: base 5"
            );
            docs.push((format!("{name} (base inline)"), inline));
        }
    }
    for (name, doc) in docs {
        let mut muts = Vec::new();
        // A sweep's `vary` is free-form: mutate the scenario part.
        mutations(&doc, "", &mut muts);
        for (what, m) in muts {
            if what.starts_with(".vary") {
                continue;
            }
            let by_parser = parser_accepts(&m);
            let by_schema = v.is_valid(&m);
            assert_eq!(
                by_schema, by_parser,
                "{name}: `{what}`: schema says {by_schema}, parser says {by_parser}"
            );
            checked += 1;
            rejected += usize::from(!by_parser);
        }
    }
    // The mutations must actually exercise both answers.
    assert!(
        checked > 200 && rejected > 100,
        "{checked} checked, {rejected} rejected"
    );
    println!("{checked} mutated documents agree, {rejected} of them rejected");
}

/// `{"kind": "none", "beta_n": 0.3}` was taken and its `beta_n` dropped without a word: the
/// dashpot's `none` was a unit variant, which serde lets take unknown keys.
#[test]
fn dashpot_none_with_a_stray_field_is_rejected() {
    let (_, mut doc) = examples()
        .into_iter()
        .find(|(_, d)| !is_sweep(d) && d.get("contact").is_some())
        .expect("an example with a contact section");
    doc["contact"]["dashpot"] = serde_json::json!({"kind": "none"});
    assert!(parser_accepts(&doc));
    doc["contact"]["dashpot"] = serde_json::json!({"kind": "none", "beta_n": 0.3});
    assert!(
        !parser_accepts(&doc),
        "a stray beta_n beside kind none was accepted"
    );
    let v = jsonschema::validator_for(&schema()).unwrap();
    assert!(!v.is_valid(&doc));
}
