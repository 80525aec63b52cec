//! `rmp config print-default`: the default [`Config`] as TOML, every table and field with a
//! comment saying what it is, in which unit, and where the default comes from.
//!
//! Every comment is the first paragraph of a Rust doc comment, extracted from the workspace's
//! sources into `field_docs.rs` (generated and held fresh by `tests/field_docs.rs`): a field's, else its type's (a table's comment is the doc of the field
//! that holds it, else of its struct; a controller's, of its config struct). The path is
//! resolved to a field by walking the types from [`Config`] down. There is no second text to
//! drift from the code: a test refuses any printed comment that is not a doc comment.

use toml_edit::{DocumentMut, Item, Table};

use super::Config;

// Generated text, compared byte for byte with what the generator writes: not reformatted.
#[rustfmt::skip]
#[path = "field_docs.rs"]
mod generated;

/// The doc and type of `field` of the struct or enum `owner` (fields of `#[serde(flatten)]`
/// members count as the owner's).
fn field_doc(owner: &str, field: &str) -> Option<(&'static str, &'static str)> {
    fn find(owner: &str, field: &str, depth: usize) -> Option<(&'static str, &'static str)> {
        let rows = generated::FIELD_DOCS.iter().filter(|r| r.0 == owner);
        if let Some(r) = rows.clone().find(|r| r.1 == field) {
            return Some((r.2, r.3));
        }
        if depth == 0 {
            return None;
        }
        rows.filter(|r| r.4)
            .find_map(|r| find(r.3, field, depth - 1))
    }
    find(owner, field, 4)
}

/// The config struct of a registered controller (`oriolo-regulator` → `OrioloRegulatorConfig`).
fn controller_config_type(name: &str) -> String {
    rmp_control::registry::find(name)
        .and_then(|r| r.config_type().rsplit("::").next())
        .unwrap_or_default()
        .to_string()
}

/// The doc of the struct or enum `ty`.
fn type_doc(ty: &str) -> Option<&'static str> {
    generated::TYPE_DOCS
        .iter()
        .find(|r| r.0 == ty)
        .map(|r| r.1)
        .filter(|d| !d.is_empty())
}

/// Columns of a comment line's text (after `# `).
const COMMENT_WIDTH: usize = 96;

/// `text` as `# ` lines, wrapped at spaces to [`COMMENT_WIDTH`] columns.
fn comment_block(text: &str) -> String {
    let mut s = String::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > COMMENT_WIDTH {
            s.push_str(&format!("# {line}\n"));
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        s.push_str(&format!("# {line}\n"));
    }
    s
}

/// Comments every field and table of `table` (at dotted `prefix`, of Rust type `owner`).
fn decorate(table: &mut Table, prefix: &str, owner: &str) {
    let keys: Vec<String> = table.iter().map(|(k, _)| k.to_string()).collect();
    for k in keys {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let (rust_doc, child_type) = if prefix == "controller" {
            let t = controller_config_type(&k);
            (type_doc(&t), t)
        } else {
            match field_doc(owner, &k) {
                Some((d, t)) => (
                    (!d.is_empty()).then_some(d).or_else(|| type_doc(t)),
                    t.to_string(),
                ),
                None => (None, String::new()),
            }
        };
        let text = rust_doc;
        let Some((mut key, item)) = table.get_key_value_mut(&k) else {
            continue;
        };
        match item {
            Item::Table(t) => {
                let block = text.map(comment_block).unwrap_or_default();
                t.decor_mut().set_prefix(format!("\n{block}"));
                decorate(t, &path, &child_type);
            }
            Item::Value(_) => {
                if let Some(d) = text {
                    key.leaf_decor_mut().set_prefix(comment_block(d));
                }
            }
            _ => {}
        }
    }
}

/// Turns every inline table into a standard `[table]` (arrays stay inline).
fn expand(table: &mut Table) {
    let keys: Vec<String> = table.iter().map(|(k, _)| k.to_string()).collect();
    for k in keys {
        let Some(item) = table.get_mut(&k) else {
            continue;
        };
        if matches!(item, Item::Value(toml_edit::Value::InlineTable(_))) {
            let taken = std::mem::take(item);
            if let Item::Value(toml_edit::Value::InlineTable(it)) = taken {
                *item = Item::Table(it.into_table());
            }
        }
        if let Item::Table(t) = item {
            expand(t);
        }
    }
}

/// The default controller settings of `name`, as a TOML table.
pub fn default_controller_table(name: &str) -> Option<toml::Table> {
    super::controllers::default_table(name)
}

/// The complete default configuration, commented.
pub fn print_default() -> String {
    let mut cfg = Config::default();
    for name in rmp_control::factory::CONTROLLER_NAMES {
        if let Some(t) = default_controller_table(name) {
            cfg.controller.insert((*name).to_string(), t);
        }
    }
    let mut doc: DocumentMut = match toml_edit::ser::to_document(&cfg) {
        Ok(d) => d,
        Err(e) => return format!("# cannot render the default configuration: {e}\n"),
    };
    expand(doc.as_table_mut());
    if let Some(sim) = doc.get_mut("sim").and_then(Item::as_table_mut) {
        sim.remove("robot");
        sim.remove("platform");
        sim.remove("initial");
    }
    decorate(doc.as_table_mut(), "", "Config");
    if let Some(ctrl) = doc.get_mut("controller").and_then(Item::as_table_mut) {
        // The `[controller]` table is implicit: its doc goes above the first controller's.
        ctrl.set_implicit(true);
        let head =
            field_doc("Config", "controller").map_or(String::new(), |(d, _)| comment_block(d));
        if let Some((_, Item::Table(t))) = ctrl.iter_mut().next() {
            let own = t
                .decor()
                .prefix()
                .and_then(|p| p.as_str())
                .unwrap_or("")
                .to_string();
            t.decor_mut().set_prefix(format!("\n{head}{own}"));
        }
    }
    let mut out = String::from(
        "# rmp configuration: every setting with its default.\n\
         # Use with `rmp run --config FILE`; any table or field may be left out.\n",
    );
    out.push_str(&doc.to_string());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_round_trips_through_its_printed_form() {
        let text = print_default();
        let cfg = Config::from_toml_str(&text, None).unwrap_or_else(|e| panic!("{e}\n{text}"));
        let mut want = Config::default();
        for name in rmp_control::factory::CONTROLLER_NAMES {
            if let Some(t) = default_controller_table(name) {
                want.controller.insert((*name).to_string(), t);
            }
        }
        assert_eq!(cfg.run, want.run);
        assert_eq!(cfg.executor, want.executor);
        assert_eq!(cfg.supervisor, want.supervisor);
        assert_eq!(cfg.robot, want.robot);
        assert_eq!(cfg.sim_config(), want.sim_config());
    }

    #[test]
    fn the_printed_default_lists_every_platform_sign() {
        // `[platform.signs]` is not printed (no override by default): its comment names every
        // field, and a table of all twelve, as `rmp bringup` writes it, is accepted.
        let text = print_default();
        let above = &text[..text.find("\n[platform]\n").expect("a [platform] table")];
        let line = comment_blocks(above)
            .pop()
            .expect("the comment of [platform]");
        assert!(line.contains("[platform.signs]"), "{line}");
        let mut table = String::from("[platform.signs]\n");
        for (name, sign) in rmp_can::WireSigns::default().fields() {
            let listed = line
                .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .any(|w| w == name);
            assert!(listed, "{name} missing from {line}");
            table.push_str(&format!("{name} = \"{}\"\n", sign.flipped().name()));
        }
        let cfg = Config::from_toml_str(&table, None).unwrap_or_else(|e| panic!("{e}"));
        let signs = cfg.platform().expect("platform").signs;
        for ((name, got), (_, default)) in signs
            .fields()
            .iter()
            .zip(rmp_can::WireSigns::default().fields())
        {
            assert_eq!(*got, default.flipped(), "{name}");
        }
    }

    /// The comment blocks of `text` (runs of `# ` lines, joined by spaces) after the file's own
    /// two-line header.
    fn comment_blocks(text: &str) -> Vec<String> {
        let mut blocks = Vec::new();
        let mut cur: Option<String> = None;
        for l in text.lines().skip(2) {
            match (l.trim().strip_prefix("# "), cur.as_mut()) {
                (Some(t), Some(c)) => {
                    c.push(' ');
                    c.push_str(t);
                }
                (Some(t), None) => cur = Some(t.to_string()),
                (None, _) => blocks.extend(cur.take()),
            }
        }
        blocks.extend(cur);
        blocks
    }

    #[test]
    fn every_printed_comment_is_a_doc_comment() {
        // Each comment of the printed default is, word for word, the first paragraph of the
        // Rust doc of a field or a type (build.rs): no second description to drift apart.
        let text = print_default();
        let docs: std::collections::HashSet<&str> = generated::FIELD_DOCS
            .iter()
            .map(|r| r.2)
            .chain(generated::TYPE_DOCS.iter().map(|r| r.1))
            .collect();
        let blocks = comment_blocks(&text);
        let strays: Vec<&String> = blocks
            .iter()
            .filter(|b| !docs.contains(b.as_str()))
            .collect();
        assert!(
            strays.is_empty(),
            "{} comments without a doc comment:\n{strays:#?}",
            strays.len()
        );
        assert!(blocks.len() > 300, "{} comments", blocks.len());
        assert!(text.contains("# Control period, s (the RMP sends a status set every 10 ms)."));
        assert!(text.contains("[controller.oriolo-tracker]"));
    }

    #[test]
    fn every_printed_setting_has_a_comment() {
        // Every `key = value` line and every `[table]` header of the printed default is
        // directly preceded by a comment line (its doc), whichever crate the field lives in.
        let text = print_default();
        let lines: Vec<&str> = text.lines().collect();
        let mut missing = Vec::new();
        let mut table = String::new();
        for (i, l) in lines.iter().enumerate() {
            let l = l.trim();
            if l.starts_with('[') {
                table = l.to_string();
            }
            let is_setting = l.starts_with('[') || (!l.starts_with('#') && l.contains(" = "));
            // Array values spanning lines continue the previous key.
            let continuation = !l.starts_with('[')
                && lines[..i].last().is_some_and(|p| {
                    let p = p.trim_end();
                    p.ends_with('[') || p.ends_with(',')
                });
            if is_setting && !continuation {
                let above = if i > 0 { lines[i - 1].trim() } else { "" };
                if !above.starts_with('#') {
                    missing.push(format!("{table} {l}"));
                }
            }
        }
        assert!(
            missing.is_empty(),
            "{} uncommented:\n{}",
            missing.len(),
            missing.join("\n")
        );
        // Library docs arrive: a controller field, a robot field, a simulator field.
        assert!(text.contains("# Prediction horizon N (steps)."), "{text}");
        assert!(text.contains("# Command hold time of the watchdog, s (thesis 5.3.3: 0.4)."));
    }
}
