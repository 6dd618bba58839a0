//! The shipped parameter files against the structs they map to, key by key: every key of every TOML under
//! `params/` is a field (and reads back as written), and every field of a defaults file's struct is a key in
//! it with the compiled-in default as its value (a field whose default is "absent" must be shown as a
//! commented-out key, `# key = …` or `# [section.key]`, so the file still documents it).

#![cfg(test)]

use crate::config::controller::ControllerConfig;
use crate::config::mission::MissionFile;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn params_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../params")
}

/// Dotted paths of the keys and tables a file shows commented out, in the table they are written in.
fn commented_keys(text: &str) -> BTreeSet<String> {
    let mut table = String::new();
    let mut out = BTreeSet::new();
    let ident = |s: &str| {
        !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '.')
    };
    for line in text.lines() {
        let l = line.trim();
        if let Some(rest) = l.strip_prefix('[') {
            table = rest
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
        } else if let Some(c) = l.strip_prefix('#') {
            let c = c.trim();
            if let Some(h) = c.strip_prefix('[') {
                let h = h.split(']').next().unwrap_or("").trim();
                if ident(h) {
                    out.insert(h.to_string());
                }
            } else if let Some((k, _)) = c.split_once('=') {
                let k = k.trim();
                if ident(k) && !k.contains('.') {
                    out.insert(if table.is_empty() {
                        k.to_string()
                    } else {
                        format!("{table}.{k}")
                    });
                }
            }
        }
    }
    out
}

fn same_number(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => false,
    }
}

/// Compares the struct's JSON (`fields`) with the file's (`file`) below `path`. With `defaults`, every field
/// must be a key (or a commented one where its default is absent) with the same value; without, the file's
/// keys must be fields holding what the file wrote.
fn compare(
    fields: &Value,
    file: &Value,
    path: &str,
    commented: &BTreeSet<String>,
    defaults: bool,
    exempt: &[&str],
    errors: &mut Vec<String>,
) {
    let at = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match (fields, file) {
        (Value::Object(f), Value::Object(t)) => {
            for (k, v) in t {
                match f.get(k) {
                    None => errors.push(format!("key {} is no field of the struct", at(k))),
                    Some(fv) => compare(fv, v, &at(k), commented, defaults, exempt, errors),
                }
            }
            if defaults {
                for (k, v) in f {
                    let p = at(k);
                    if t.contains_key(k) || exempt.contains(&p.as_str()) {
                        continue;
                    }
                    // Absent by default: none, or an empty table of overrides.
                    if v.is_null() || v.as_object().is_some_and(|o| o.is_empty()) {
                        if !commented.contains(&p) {
                            errors.push(format!(
                                "field {p} (absent by default) is not shown as `# {k} = …` in the file"
                            ));
                        }
                    } else {
                        errors.push(format!("field {p} = {v} is not a key of the file"));
                    }
                }
            }
        }
        (Value::Array(f), Value::Array(t)) if f.len() == t.len() => {
            for (i, (a, b)) in f.iter().zip(t).enumerate() {
                compare(
                    a,
                    b,
                    &format!("{path}[{i}]"),
                    commented,
                    defaults,
                    exempt,
                    errors,
                );
            }
        }
        (a, b) if a == b || same_number(a, b) => {}
        (a, b) => errors.push(format!("{path}: the file says {b}, the struct holds {a}")),
    }
}

/// Checks `file` against `fields` (the struct's JSON); panics with every mismatch.
fn check(file: &Path, fields: Value, defaults: bool, exempt: &[&str]) {
    let text = std::fs::read_to_string(file).unwrap();
    let table: toml::Table =
        toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let file_json = serde_json::to_value(&table).unwrap();
    let mut errors = Vec::new();
    compare(
        &fields,
        &file_json,
        "",
        &commented_keys(&text),
        defaults,
        exempt,
        &mut errors,
    );
    assert!(
        errors.is_empty(),
        "{} against its struct:\n  {}",
        file.display(),
        errors.join("\n  ")
    );
}

#[test]
fn every_shipped_key_is_a_field_and_every_default_a_key() {
    let p = params_dir();
    let mut checked: BTreeSet<PathBuf> = BTreeSet::new();

    // The controller file is the compiled-in controller.
    let f = p.join("controller/ppc.toml");
    assert_eq!(
        crate::config::controller::load(&f).unwrap(),
        ControllerConfig::default()
    );
    check(
        &f,
        serde_json::to_value(ControllerConfig::default()).unwrap(),
        true,
        &[],
    );
    checked.insert(f);

    // defaults.toml is the compiled-in mission sections; its [planner] is planner/default.toml's.
    let f = p.join("missions/defaults.toml");
    let text = std::fs::read_to_string(&f).unwrap();
    assert_eq!(
        MissionFile::from_toml_str(&text, &f).unwrap(),
        MissionFile::default()
    );
    let mut fields = serde_json::to_value(MissionFile::default()).unwrap();
    fields["workspace"] = Value::Null;
    check(&f, fields, true, &["planner"]);
    checked.insert(f);

    // planner/default.toml: `[planner]` (PlanOptions) and `[replan]` (ReplanOptions).
    let f = p.join("planner/default.toml");
    let section = planner::pipeline::PlannerSection::default();
    assert_eq!(
        planner::pipeline::PlanOptions::from_toml_file(&f).unwrap(),
        section.planner
    );
    let replan = planner::replan::ReplanOptions::default();
    assert_eq!(
        planner::replan::ReplanOptions::from_toml_file(&f).unwrap(),
        replan
    );
    let mut fields = serde_json::to_value(&section).unwrap();
    fields["replan"] = serde_json::to_value(&replan).unwrap();
    check(&f, fields, true, &[]);
    checked.insert(f);

    let f = p.join("vehicle/bluerov2.toml");
    let v = vehicle_emu::model::params::VehicleParams::default();
    assert_eq!(vehicle_emu::model::params::load(&f).unwrap(), v);
    check(&f, serde_json::to_value(&v).unwrap(), true, &[]);
    checked.insert(f);

    // Other vehicle files (e.g. bluerov2-14v.toml, thrusters off the table): every key a field, read
    // back as written.
    for e in std::fs::read_dir(p.join("vehicle")).unwrap() {
        let f = e.unwrap().path();
        if checked.contains(&f) || f.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let v = vehicle_emu::model::params::load(&f).unwrap_or_else(|e| panic!("{e}"));
        check(&f, serde_json::to_value(&v).unwrap(), false, &[]);
        checked.insert(f);
    }

    // The SITL JSON backend's file is its compiled-in `[json]`.
    let f = p.join("sitl/json.toml");
    let json = vehicle_emu::sitl_json::params::JsonBackendFile::default();
    assert_eq!(vehicle_emu::sitl_json::params::load(&f).unwrap(), json.json);
    check(&f, serde_json::to_value(&json).unwrap(), true, &[]);
    checked.insert(f);

    // World files: the emulator's loader refuses unknown keys.
    for e in std::fs::read_dir(p.join("worlds")).unwrap() {
        let f = e.unwrap().path();
        let sim = vehicle_emu::sim::SimConfig::default();
        let origin = geodesy::GeoOrigin {
            lat_deg: sim.origin_lat_deg,
            lon_deg: sim.origin_lon_deg,
        };
        vehicle_emu::model::world::load(&f, origin)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        checked.insert(f);
    }

    // Mission files: every key a field, read back as written.
    for e in std::fs::read_dir(p.join("missions")).unwrap() {
        let f = e.unwrap().path();
        if checked.contains(&f) || f.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        let m = MissionFile::from_toml_str(&text, &f).unwrap_or_else(|e| panic!("{e}"));
        assert!(m.workspace.is_some(), "{}: no workspace", f.display());
        check(&f, serde_json::to_value(&m).unwrap(), false, &[]);
        checked.insert(f);
    }

    // Workspaces: the planner's loader refuses unknown keys.
    for e in std::fs::read_dir(p.join("workspaces")).unwrap() {
        let f = e.unwrap().path();
        planner::workspace::load(&f, &Default::default())
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        checked.insert(f);
    }

    // Campaign files: default.toml is the compiled-in `[campaign]`; the others read back as written.
    let f = p.join("campaign/default.toml");
    let c = crate::config::campaign::CampaignFile::default();
    assert_eq!(crate::config::campaign::load(&f).unwrap(), c.campaign);
    check(&f, serde_json::to_value(&c).unwrap(), true, &[]);
    checked.insert(f);
    for e in std::fs::read_dir(p.join("campaign")).unwrap() {
        let f = e.unwrap().path();
        if checked.contains(&f) || f.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let campaign = crate::config::campaign::load(&f).unwrap_or_else(|e| panic!("{e}"));
        let file = crate::config::campaign::CampaignFile { campaign };
        check(&f, serde_json::to_value(&file).unwrap(), false, &[]);
        checked.insert(f);
    }

    // Nothing shipped goes unchecked.
    fn all_files(d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap() {
            let q = e.unwrap().path();
            if q.is_dir() {
                all_files(&q, out);
            } else {
                out.push(q);
            }
        }
    }
    let mut all = Vec::new();
    all_files(&p, &mut all);
    let unknown: Vec<_> = all.iter().filter(|f| !checked.contains(*f)).collect();
    assert!(
        unknown.is_empty(),
        "shipped parameter files no test maps to a struct (add them to {}): {unknown:?}",
        file!()
    );
}

/// The checker itself: it finds a key that is no field, a field that is no key, a wrong value and a
/// commented-out optional key.
#[test]
fn the_checker_finds_each_kind_of_mismatch() {
    let fields = serde_json::json!({"a": 1.0, "b": null, "s": {"c": "x", "d": null}});
    let run = |text: &str| {
        let table: toml::Table = toml::from_str(text).unwrap();
        let mut errors = Vec::new();
        compare(
            &fields,
            &serde_json::to_value(&table).unwrap(),
            "",
            &commented_keys(text),
            true,
            &[],
            &mut errors,
        );
        errors
    };
    assert!(run("a = 1\n# b = 2\n[s]\nc = \"x\"\n# d = 1\n").is_empty());
    let e = run("a = 1\nz = 2\n# b = 2\n[s]\nc = \"x\"\n# d = 1\n");
    assert!(e.len() == 1 && e[0].contains("key z"), "{e:?}");
    let e = run("# b = 2\n[s]\nc = \"x\"\n# d = 1\n");
    assert!(e.len() == 1 && e[0].contains("field a"), "{e:?}");
    let e = run("a = 2.5\n# b = 2\n[s]\nc = \"x\"\n# d = 1\n");
    assert!(e.len() == 1 && e[0].contains("the file says 2.5"), "{e:?}");
    let e = run("a = 1\n# b = 2\n[s]\nc = \"x\"\n");
    assert!(e.len() == 1 && e[0].contains("s.d"), "{e:?}");
    // A commented key in another table does not count for this one.
    let e = run("a = 1\n[s]\nc = \"x\"\n# d = 1\n# b = 2\n");
    assert!(e.len() == 1 && e[0].contains("field b"), "{e:?}");
}
