//! The shipped config files say every key is shown with its default: each value written there
//! must be the value the code takes when the key is left out. Guards against a default changed in
//! one place only (one definition per key).

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every leaf key path of a table (arrays count as leaves).
fn leaves(t: &toml::Table, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    for (k, v) in t {
        prefix.push(k.clone());
        match v {
            toml::Value::Table(sub) => leaves(sub, prefix, out),
            _ => out.push(prefix.clone()),
        }
        prefix.pop();
    }
}

fn without(t: &toml::Table, path: &[String]) -> toml::Table {
    let mut t = t.clone();
    let mut cur = &mut t;
    for k in &path[..path.len() - 1] {
        cur = cur.get_mut(k).and_then(|v| v.as_table_mut()).unwrap();
    }
    cur.remove(&path[path.len() - 1]);
    t
}

/// For each key of `file`: leave it out, load the rest through `load` and compare with the whole
/// file. Keys without a default (loading fails) are listed apart, and must be few.
/// `optional` keys are limits that are off when left out (the file says so).
fn check(
    file: &str,
    load: impl Fn(&Path) -> Result<String, String>,
    max_required: usize,
    optional: &[&str],
) {
    let path = repo().join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    let table: toml::Table = toml::from_str(&text).unwrap();
    let whole = load(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
    let mut keys = Vec::new();
    leaves(&table, &mut Vec::new(), &mut keys);
    assert!(keys.len() > 10, "{file}: only {} keys", keys.len());
    // Same folder as the shipped file, so relative paths inside it resolve alike; one name per
    // file, as the tests run in parallel.
    let tmp = path.parent().unwrap().join(format!(
        ".defaults-{}-{}",
        std::process::id(),
        path.file_name().unwrap().to_string_lossy()
    ));
    let mut required = Vec::new();
    let mut differ = Vec::new();
    for key in &keys {
        std::fs::write(&tmp, toml::to_string(&without(&table, key)).unwrap()).unwrap();
        match load(&tmp) {
            Ok(_) if optional.contains(&key.join(".").as_str()) => {}
            Ok(cfg) if cfg != whole => {
                let at = cfg
                    .bytes()
                    .zip(whole.bytes())
                    .position(|(a, b)| a != b)
                    .unwrap_or(cfg.len().min(whole.len()));
                let from = at.saturating_sub(60);
                differ.push(format!(
                    "{} (default …{}… where the file has …{}…)",
                    key.join("."),
                    &cfg[from..(at + 20).min(cfg.len())],
                    &whole[from..(at + 20).min(whole.len())]
                ));
            }
            Ok(_) => {}
            Err(_) => required.push(key.join(".")),
        }
    }
    let _ = std::fs::remove_file(&tmp);
    assert!(
        differ.is_empty(),
        "{file}: these keys' shipped values are not their defaults: {differ:?}"
    );
    assert!(
        required.len() <= max_required,
        "{file}: keys without a default: {required:?}"
    );
}

#[test]
fn line_toml_shows_every_key_with_its_default() {
    check(
        "runtime-config/line.toml",
        |p| {
            filmcd::config::RuntimeConfig::load(p)
                .map(|mut c| {
                    c.file = PathBuf::new(); // where it was read from, not a key
                    format!("{c:?}")
                })
                .map_err(|e| e.to_string())
        },
        9, // line.id, and the keys of a written [control.industrial] / [control.imc]
        &["control.imc.max_move_pct"],
    );
}

#[test]
fn plant_files_show_every_key_with_its_default() {
    for file in [
        "runtime-config/plant-die-response.toml",
        "runtime-config/plant-fp-sc1.toml",
        "runtime-config/plant-fp-sc2.toml",
    ] {
        check(
            file,
            |p| {
                // [can] and [gauge] are read by the process: take their defaults as it does.
                let s =
                    filmcd_plant::process::PlantSetup::load(p, None).map_err(|e| e.to_string())?;
                Ok(format!(
                    "{:?} {:?} {:?} {} {:?} {} {:?}",
                    s.cfg.line,
                    s.cfg.time,
                    s.can,
                    s.can_listen,
                    s.gauge,
                    s.gauge_to,
                    s.cfg.line_plc
                ))
            },
            2, // line.model, line.fp.preset
            &[],
        );
    }
}

/// Sections shipped off (`enabled = false`) validate to nothing, so the check above cannot see
/// their other keys: turned on, each shipped key must equal its default.
#[test]
fn sections_shipped_off_show_their_defaults_when_turned_on() {
    let text = std::fs::read_to_string(repo().join("runtime-config/line.toml")).unwrap();
    let table: toml::Table = toml::from_str(&text).unwrap();
    let load = |t: &toml::Table, section: &str| {
        let c = filmcd::config::RuntimeConfig::from_toml(
            Path::new("line.toml"),
            &toml::to_string(t).unwrap(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        match section {
            "sparkplug" => format!("{:?}", c.sparkplug.expect("turned on")),
            "opcua" => format!("{:?}", c.opcua.expect("turned on")),
            _ => format!(
                "{:?}",
                c.historian.and_then(|h| h.postgres).expect("turned on")
            ),
        }
    };
    for section in ["sparkplug", "opcua", "historian.postgres"] {
        let path: Vec<&str> = section.split('.').collect();
        // The section's table inside a copy of the file.
        fn at<'a>(t: &'a mut toml::Table, path: &[&str]) -> &'a mut toml::Table {
            path.iter().fold(t, |t, k| t[*k].as_table_mut().unwrap())
        }
        let mut file = table.clone();
        let shipped = at(&mut file, &path).clone();
        assert!(shipped.len() > 5, "{section}: only {} keys", shipped.len());
        let mut on = shipped.clone();
        on.insert("enabled".into(), true.into());
        *at(&mut file, &path) = on;
        let whole = load(&file, section);
        let mut bare = toml::Table::new();
        bare.insert("enabled".into(), true.into());
        *at(&mut file, &path) = bare;
        assert_eq!(
            load(&file, section),
            whole,
            "[{section}]: a shipped value is not its default"
        );
    }
}
