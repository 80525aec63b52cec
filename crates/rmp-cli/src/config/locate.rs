//! Where in a TOML text a byte offset or a dotted field path is: line, column and the dotted
//! key, so that a bad config is reported as `robot.toml:12:1: field `executor.period_s`: …`.
//!
//! Line based: it understands `[table]` / `[[array]]` headers and `key = value` lines, which is
//! every config `rmp config print-default` writes and nearly every one a person writes.

/// A position in a config text, 1-based.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// Line, 1-based.
    pub line: usize,
    /// Column, 1-based (characters).
    pub column: usize,
    /// Dotted key at that place (`executor.period_s`), if the line is a key line or a header.
    pub field: Option<String>,
}

fn header_name(line: &str) -> Option<String> {
    let t = line.trim();
    let inner = t
        .strip_prefix("[[")
        .and_then(|r| r.split("]]").next())
        .or_else(|| t.strip_prefix('[').and_then(|r| r.split(']').next()))?;
    Some(normalise_key(inner))
}

fn normalise_key(k: &str) -> String {
    k.split('.')
        .map(|p| p.trim().trim_matches('"').trim_matches('\''))
        .collect::<Vec<_>>()
        .join(".")
}

fn key_of(line: &str) -> Option<String> {
    let t = line.trim_start();
    if t.starts_with('#') || t.starts_with('[') {
        return None;
    }
    let (k, _) = t.split_once('=')?;
    let k = k.trim();
    (!k.is_empty()).then(|| normalise_key(k))
}

/// The location of byte `offset` in `text`.
pub fn at_offset(text: &str, offset: usize) -> Location {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line_idx = before.matches('\n').count();
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = text[line_start..offset].chars().count() + 1;
    let lines: Vec<&str> = text.split('\n').collect();
    let this = lines.get(line_idx).copied().unwrap_or("");
    let mut table = None;
    for l in lines[..line_idx.min(lines.len())].iter().rev() {
        if let Some(h) = header_name(l) {
            table = Some(h);
            break;
        }
    }
    let field = if let Some(h) = header_name(this) {
        Some(h)
    } else {
        key_of(this).map(|k| match &table {
            Some(t) => format!("{t}.{k}"),
            None => k,
        })
    };
    Location {
        line: line_idx + 1,
        column,
        field,
    }
}

/// The line where dotted `path` is set (`a.b.c` = key `c` under `[a.b]`, or `b.c` under
/// `[a]`, …), or where its closest enclosing table starts; `None` if nothing of it appears.
pub fn find_field(text: &str, path: &str) -> Option<Location> {
    let mut table = String::new();
    let mut best: Option<(usize, usize)> = None; // (matched depth, line index)
    let want: Vec<&str> = path.split('.').collect();
    for (i, l) in text.split('\n').enumerate() {
        if let Some(h) = header_name(l) {
            table = h;
            let depth = common_prefix(&table, &want);
            if depth == table.split('.').count() && best.is_none_or(|(d, _)| depth > d) {
                best = Some((depth, i));
            }
            continue;
        }
        if let Some(k) = key_of(l) {
            let full = if table.is_empty() {
                k
            } else {
                format!("{table}.{k}")
            };
            if full == path {
                let col = l.len() - l.trim_start().len() + 1;
                return Some(Location {
                    line: i + 1,
                    column: col,
                    field: Some(full),
                });
            }
        }
    }
    best.map(|(_, i)| Location {
        line: i + 1,
        column: 1,
        field: Some(path.to_string()),
    })
}

fn common_prefix(table: &str, want: &[&str]) -> usize {
    table
        .split('.')
        .zip(want.iter())
        .take_while(|(a, b)| a == *b)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# top\nname = \"x\"\n\n[executor]\nperiod_s = 0.01\n\n[controller.oriolo-tracker]\nkp = 1.0\n";

    #[test]
    fn offsets_map_to_line_column_and_dotted_key() {
        let off = TEXT.find("0.01").unwrap();
        let l = at_offset(TEXT, off);
        assert_eq!(l.line, 5);
        assert_eq!(l.column, 12);
        assert_eq!(l.field.as_deref(), Some("executor.period_s"));
        let off = TEXT.find("kp").unwrap();
        assert_eq!(
            at_offset(TEXT, off).field.as_deref(),
            Some("controller.oriolo-tracker.kp")
        );
        assert_eq!(
            at_offset(TEXT, TEXT.find("name").unwrap()).field.as_deref(),
            Some("name")
        );
        assert_eq!(at_offset(TEXT, 0).field, None);
    }

    #[test]
    fn dotted_paths_are_found() {
        let l = find_field(TEXT, "executor.period_s").unwrap();
        assert_eq!((l.line, l.column), (5, 1));
        let l = find_field(TEXT, "controller.oriolo-tracker.kp").unwrap();
        assert_eq!(l.line, 8);
        // absent key: the enclosing table
        let l = find_field(TEXT, "executor.spin_us").unwrap();
        assert_eq!(l.line, 4);
        assert!(find_field(TEXT, "nowhere.x").is_none());
    }
}
