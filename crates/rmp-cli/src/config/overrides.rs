//! `KEY=VALUE` settings applied to a configuration's TOML before it is read: `rmp run --set
//! sim.robot.pendulum.mass_kg=62.5` and every case of `rmp sweep` (whose report prints each
//! case as such an `rmp run` command line, so the two go through this one function).
//!
//! A key is a dotted path into the file's tables (`sim.sensor_delay_cycles`); the value is a
//! TOML value (`62.5`, `2`, `true`, `"tractor"`, `[0, 0, 0, 0.05]`); a value that is not valid
//! TOML is taken as a string (`run.mode=tractor`). The first key under `sim.robot` (or
//! `sim.platform`) in a file without that table starts it from the file's `[robot]` (or
//! `[platform]`): `[sim.robot]` replaces `[robot]` in the simulator, so a partial one would
//! otherwise fall back to the built-in robot, not to the file's.

/// One `KEY=VALUE`, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// The dotted path, split.
    pub path: Vec<String>,
    /// The value.
    pub value: toml::Value,
}

/// Parses `KEY=VALUE` (see the module docs).
pub fn parse_setting(s: &str) -> Result<Setting, String> {
    let (key, raw) = s.split_once('=').ok_or_else(|| {
        format!("'{s}': expected KEY=VALUE (e.g. sim.robot.pendulum.mass_kg=62.5)")
    })?;
    let path: Vec<String> = key
        .trim()
        .split('.')
        .map(|p| p.trim().to_string())
        .collect();
    if path.iter().any(String::is_empty) {
        return Err(format!("'{s}': the key '{key}' has an empty part"));
    }
    let raw = raw.trim();
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    Ok(Setting { path, value })
}

/// `text` (a configuration file's TOML, possibly empty) with `settings` applied, as TOML text.
pub fn apply(text: &str, settings: &[Setting]) -> Result<String, String> {
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| e.message().to_string())?;
    for s in settings {
        seed_sim_table(&mut doc, &s.path);
        set(&mut doc, &s.path, s.value.clone())?;
    }
    toml::to_string(&doc).map_err(|e| e.to_string())
}

/// Starts `[sim.robot]` from `[robot]` (and `[sim.platform]` from `[platform]`) when `path`
/// is the first key under it (module docs).
fn seed_sim_table(doc: &mut toml::Table, path: &[String]) {
    let [sim, table, ..] = path else { return };
    if sim != "sim" || !(table == "robot" || table == "platform") {
        return;
    }
    let Some(shared) = doc.get(table.as_str()).cloned() else {
        return;
    };
    let sim_t = doc
        .entry("sim")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let Some(t) = sim_t.as_table_mut() {
        t.entry(table.clone()).or_insert(shared);
    }
}

/// Sets `path` in `doc` to `value`, creating the tables on the way.
fn set(doc: &mut toml::Table, path: &[String], value: toml::Value) -> Result<(), String> {
    let Some((last, parents)) = path.split_last() else {
        return Err("empty key".into());
    };
    let mut t = doc;
    for (i, p) in parents.iter().enumerate() {
        let next = t
            .entry(p.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = next.as_table_mut().ok_or_else(|| {
            format!(
                "'{}' is a value, not a table (in '{}')",
                parents[..=i].join("."),
                path.join(".")
            )
        })?;
    }
    t.insert(last.clone(), value);
    Ok(())
}

/// The value at `path` in `doc`, if any.
pub fn get<'a>(doc: &'a toml::Table, path: &[String]) -> Option<&'a toml::Value> {
    let (last, parents) = path.split_last()?;
    let mut t = doc;
    for p in parents {
        t = t.get(p)?.as_table()?;
    }
    t.get(last)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: &str) -> Setting {
        parse_setting(x).expect(x)
    }

    #[test]
    fn values_are_toml_or_strings() {
        assert_eq!(s("a.b=62.5").value, toml::Value::Float(62.5));
        assert_eq!(s("a=2").value, toml::Value::Integer(2));
        assert_eq!(
            s("run.mode=tractor").value,
            toml::Value::String("tractor".into())
        );
        assert_eq!(s("a=\"x y\"").value, toml::Value::String("x y".into()));
        assert_eq!(s("a.b.c=1").path, ["a", "b", "c"]);
        assert!(parse_setting("a.b").is_err());
        assert!(parse_setting("a..b=1").is_err());
    }

    #[test]
    fn a_float_round_trips_exactly() {
        let v = 45.599_999_999_999_994_f64;
        let text = apply("", &[s(&format!("sim.robot.pendulum.mass_kg={v:?}"))]).unwrap();
        let doc: toml::Table = toml::from_str(&text).unwrap();
        let p: Vec<String> = ["sim", "robot", "pendulum", "mass_kg"]
            .map(String::from)
            .into();
        assert_eq!(get(&doc, &p).and_then(toml::Value::as_float), Some(v));
    }

    #[test]
    fn sim_robot_starts_from_the_files_robot() {
        let text = "[robot.pendulum]\nmass_kg = 70.0\ncom_distance_m = 0.5\n";
        let out = apply(text, &[s("sim.robot.pendulum.mass_kg=60.0")]).unwrap();
        let doc: toml::Table = toml::from_str(&out).unwrap();
        let p = |x: &str| x.split('.').map(String::from).collect::<Vec<_>>();
        assert_eq!(
            get(&doc, &p("sim.robot.pendulum.com_distance_m")).and_then(toml::Value::as_float),
            Some(0.5)
        );
        assert_eq!(
            get(&doc, &p("sim.robot.pendulum.mass_kg")).and_then(toml::Value::as_float),
            Some(60.0)
        );
        assert_eq!(
            get(&doc, &p("robot.pendulum.mass_kg")).and_then(toml::Value::as_float),
            Some(70.0)
        );
    }

    #[test]
    fn a_value_is_not_a_table() {
        let e = apply("[run]\nmode = \"balance\"\n", &[s("run.mode.x=1")]).unwrap_err();
        assert!(e.contains("'run.mode' is a value"), "{e}");
    }
}
