//! `src/config/field_docs.rs` is the doc comment of every field of the workspace's
//! configuration structs (what `rmp config print-default` prints as comments), generated from
//! the workspace's sources by this test and committed, so the published crate builds on its
//! own. The test fails when the committed file is stale;
//! `RMP_FIELD_DOCS_WRITE=1 cargo test -p rmp-cli --test field_docs` rewrites it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

type FieldDoc = (String, String, String, String, bool);

/// One documented type: (struct or enum, first doc paragraph).
type TypeDoc = (String, String);

fn doc_text(attrs: &[syn::Attribute]) -> String {
    let mut lines = Vec::new();
    for a in attrs {
        if !a.path().is_ident("doc") {
            continue;
        }
        if let syn::Meta::NameValue(nv) = &a.meta
            && let syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Str(s),
                ..
            }) = &nv.value
        {
            lines.push(s.value());
        }
    }
    let mut out = Vec::new();
    for l in lines {
        let l = l.trim();
        if l.is_empty() {
            if out.is_empty() {
                continue;
            }
            break;
        }
        out.push(l.to_string());
    }
    // Intra-doc links print as code; markdown escapes (`\[robot\]`, `\<name>`) as the text.
    out.join(" ")
        .replace("[`", "`")
        .replace("`]", "`")
        .replace("\\[", "[")
        .replace("\\]", "]")
        .replace("\\<", "<")
}

/// `#[serde(...)]` facts of a field: (skipped, flattened, renamed to).
fn serde_facts(attrs: &[syn::Attribute]) -> (bool, bool, Option<String>) {
    let (mut skip, mut flatten, mut rename) = (false, false, None);
    for a in attrs.iter().filter(|a| a.path().is_ident("serde")) {
        let _ = a.parse_nested_meta(|m| {
            if m.path.is_ident("skip") || m.path.is_ident("skip_serializing") {
                skip = true;
            } else if m.path.is_ident("flatten") {
                flatten = true;
            } else if m.path.is_ident("rename") {
                let v: syn::LitStr = m.value()?.parse()?;
                rename = Some(v.value());
            } else if let Ok(v) = m.value() {
                // Any other `key = value`: consume the value.
                let _: syn::Expr = v.parse()?;
            }
            Ok(())
        });
    }
    (skip, flatten, rename)
}

/// The name of a field's type, through `Option`, `Vec` and `Box`.
fn type_name(ty: &syn::Type) -> String {
    if let syn::Type::Path(p) = ty
        && let Some(seg) = p.path.segments.last()
    {
        let id = seg.ident.to_string();
        if matches!(id.as_str(), "Option" | "Vec" | "Box")
            && let syn::PathArguments::AngleBracketed(args) = &seg.arguments
            && let Some(syn::GenericArgument::Type(inner)) = args.args.first()
        {
            return type_name(inner);
        }
        return id;
    }
    String::new()
}

fn fields_of(owner: &str, fields: &syn::FieldsNamed, out: &mut Vec<FieldDoc>) {
    for f in &fields.named {
        let Some(ident) = &f.ident else { continue };
        let (skip, flatten, rename) = serde_facts(&f.attrs);
        if skip {
            continue;
        }
        let name = rename.unwrap_or_else(|| ident.to_string().trim_start_matches("r#").to_string());
        out.push((
            owner.to_string(),
            name,
            doc_text(&f.attrs),
            type_name(&f.ty),
            flatten,
        ));
    }
}

/// `#[serde(tag = "...", rename_all = "...")]` of an enum.
fn enum_tag(attrs: &[syn::Attribute]) -> Option<(String, String)> {
    let (mut tag, mut rename_all) = (None, String::new());
    for a in attrs.iter().filter(|a| a.path().is_ident("serde")) {
        let _ = a.parse_nested_meta(|m| {
            if m.path.is_ident("tag") {
                let v: syn::LitStr = m.value()?.parse()?;
                tag = Some(v.value());
            } else if m.path.is_ident("rename_all") {
                let v: syn::LitStr = m.value()?.parse()?;
                rename_all = v.value();
            } else if let Ok(v) = m.value() {
                let _: syn::Expr = v.parse()?;
            }
            Ok(())
        });
    }
    tag.map(|t| (t, rename_all))
}

/// A variant's serialized name under `rename_all` (PascalCase → kebab or snake case).
fn rename_variant(ident: &str, rename_all: &str) -> String {
    let sep = match rename_all {
        "kebab-case" => '-',
        "snake_case" => '_',
        "lowercase" => {
            return ident.to_lowercase();
        }
        _ => return ident.to_string(),
    };
    let mut out = String::new();
    for (i, c) in ident.chars().enumerate() {
        if c.is_uppercase() {
            if i > 0 {
                out.push(sep);
            }
            out.extend(c.to_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

fn is_cfg_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg")
            && a.parse_args::<syn::Ident>()
                .map(|i| i == "test")
                .unwrap_or(false)
    })
}

/// Whether a type derives `Deserialize`: only those can be read from the config file (the
/// rest would make the table ~20 times larger).
fn deserializable(attrs: &[syn::Attribute]) -> bool {
    use quote::ToTokens as _;
    attrs
        .iter()
        .filter(|a| a.path().is_ident("derive") || a.path().is_ident("cfg_attr"))
        .any(|a| a.meta.to_token_stream().to_string().contains("Deserialize"))
}

fn collect(items: &[syn::Item], out: &mut Vec<FieldDoc>, types: &mut Vec<TypeDoc>) {
    for item in items {
        match item {
            syn::Item::Struct(s) if !deserializable(&s.attrs) => {}
            syn::Item::Enum(e) if !deserializable(&e.attrs) => {}
            syn::Item::Struct(s) => {
                types.push((s.ident.to_string(), doc_text(&s.attrs)));
                if let syn::Fields::Named(f) = &s.fields {
                    fields_of(&s.ident.to_string(), f, out);
                }
            }
            syn::Item::Enum(e) => {
                types.push((e.ident.to_string(), doc_text(&e.attrs)));
                if let Some((tag, rename_all)) = enum_tag(&e.attrs) {
                    // The tag field of an internally tagged enum: which variant, by name.
                    let names: Vec<String> = e
                        .variants
                        .iter()
                        .map(|v| {
                            format!("\"{}\"", rename_variant(&v.ident.to_string(), &rename_all))
                        })
                        .collect();
                    let doc = doc_text(&e.attrs);
                    let doc = format!(
                        "{}. One of: {}.",
                        doc.trim_end_matches('.'),
                        names.join(", ")
                    );
                    out.push((e.ident.to_string(), tag, doc, String::new(), false));
                }
                for v in &e.variants {
                    if let syn::Fields::Named(f) = &v.fields {
                        fields_of(&e.ident.to_string(), f, out);
                    }
                }
            }
            syn::Item::Mod(m) if !is_cfg_test(&m.attrs) => {
                if let Some((_, items)) = &m.content {
                    collect(items, out, types);
                }
            }
            _ => {}
        }
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The generated file's text: this crate's structs first, then the libraries' (a name defined
/// twice resolves to the first).
fn generate() -> String {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let crates_dir = manifest.parent().map(Path::to_path_buf).expect("crates/");
    let mut docs = Vec::new();
    let mut types = Vec::new();
    for krate in [
        "rmp-cli",
        "rmp-runtime",
        "rmp-log",
        "rmp-live",
        "rmp-ros2",
        "rmp-control",
        "rmp-model",
        "rmp-sim",
        "rmp-can",
    ] {
        let src = crates_dir.join(krate).join("src");
        assert!(src.is_dir(), "{} is not a directory", src.display());
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        for f in files {
            if f.ends_with("config/field_docs.rs") {
                continue;
            }
            let text =
                std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            let file = syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            collect(&file.items, &mut docs, &mut types);
        }
    }
    let mut code = String::from(
        "//! Generated by `crates/rmp-cli/tests/field_docs.rs` from the workspace's doc comments:\n\
         //! do not edit (`RMP_FIELD_DOCS_WRITE=1 cargo test -p rmp-cli --test field_docs`).\n\n\
         /// (struct or enum, field, doc, field type, flattened).\n\
         pub(crate) const FIELD_DOCS: &[(&str, &str, &str, &str, bool)] = &[\n",
    );
    for (owner, field, doc, ty, flatten) in &docs {
        let _ = writeln!(
            code,
            "    ({owner:?}, {field:?}, {doc:?}, {ty:?}, {flatten}),"
        );
    }
    code.push_str(
        "];\n\n/// (struct or enum, doc).\n\
         pub(crate) const TYPE_DOCS: &[(&str, &str)] = &[\n",
    );
    for (ty, doc) in &types {
        let _ = writeln!(code, "    ({ty:?}, {doc:?}),");
    }
    code.push_str("];\n");
    code
}

#[test]
fn the_committed_field_docs_are_the_sources_doc_comments() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src/config/field_docs.rs");
    let want = generate();
    if std::env::var_os("RMP_FIELD_DOCS_WRITE").is_some() {
        std::fs::write(&path, &want).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is stale (a config struct's doc comment changed): regenerate it with \
         RMP_FIELD_DOCS_WRITE=1 cargo test -p rmp-cli --test field_docs",
        path.display()
    );
}
