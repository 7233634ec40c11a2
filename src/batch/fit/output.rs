//! The fitted platform file: the original text with the fitted values put in place (every
//! other byte kept: comments, layout, the `[server]` table), and a comment at the top saying
//! where they came from.
//!
//! A value the original does not write (a default) is added under its table. The new text is
//! read back as a platform and must give exactly the fitted tree, or nothing is written.

use toml_edit::{DocumentMut, Item, Value};

use crate::batch::sweep::path::{self as paths, Seg};
use crate::config;

/// Why the fitted file could not be made.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{origin}: cannot be edited: {message}")]
    Edit { origin: String, message: String },
    #[error("the fitted file does not read back as the fitted platform: {0}")]
    ReadBack(String),
}

/// Why a fitted value cannot be put in the file's text.
#[derive(Debug, thiserror::Error)]
enum PlaceError {
    #[error(transparent)]
    Path(#[from] paths::PathError),
    #[error("the path vanished")]
    Vanished,
    #[error("is not a value")]
    NotAValue,
    #[error("an array element the file does not write")]
    MissingElement,
    #[error("cannot write `{text}`: {message}")]
    Unwritable { text: String, message: String },
    #[error("`{0}` is not a table")]
    NotATable(String),
}

/// The text of `original` (read from `origin`) with each `(path, value)` set, `comment` (one
/// or more lines, without `#`) at the top. `fitted` is the fitted platform's tree, the
/// read-back check.
pub fn fitted_text(
    original: &str,
    origin: &str,
    values: &[(String, f64)],
    fitted: &toml::Value,
    comment: &str,
) -> Result<String, OutputError> {
    let edit = |message: String| OutputError::Edit {
        origin: origin.to_string(),
        message,
    };
    let mut doc: DocumentMut = original.parse().map_err(|e| edit(format!("{e}")))?;
    for (path, v) in values {
        set_value(doc.as_item_mut(), path, *v, fitted)
            .map_err(|m| edit(format!("`{path}`: {m}")))?;
    }
    let mut text = String::new();
    for line in comment.lines() {
        if line.is_empty() {
            text.push_str("#\n");
        } else {
            text.push_str("# ");
            text.push_str(line);
            text.push('\n');
        }
    }
    text.push_str("#\n");
    text.push_str(&doc.to_string());
    let back = config::parse(&text, origin).map_err(|e| OutputError::ReadBack(e.to_string()))?;
    let tree = back
        .file
        .to_value()
        .map_err(|e| OutputError::ReadBack(e.to_string()))?;
    if tree != *fitted {
        return Err(OutputError::ReadBack(
            "a value other than the fitted ones differs".into(),
        ));
    }
    Ok(text)
}

/// Set the number at `path`, keeping its decoration (the comment after it); where the file
/// does not write the path, insert the fitted tree's value at the first missing step.
fn set_value(root: &mut Item, path: &str, v: f64, fitted: &toml::Value) -> Result<(), PlaceError> {
    let segs = paths::segments(path)?;
    let mut item = root;
    for (k, seg) in segs.iter().enumerate() {
        let present = match seg {
            Seg::Key(key) => item.get(key.as_str()).is_some_and(|i| !i.is_none()),
            Seg::Index(i) => item.get(*i).is_some(),
        };
        if !present {
            return insert_missing(item, &segs, k, fitted);
        }
        let next = match seg {
            Seg::Key(key) => item.get_mut(key.as_str()),
            Seg::Index(i) => item.get_mut(*i),
        };
        item = next.ok_or(PlaceError::Vanished)?;
    }
    let Item::Value(old) = item else {
        return Err(PlaceError::NotAValue);
    };
    let decor = old.decor().clone();
    let mut new = Value::from(v);
    *new.decor_mut() = decor;
    *old = new;
    Ok(())
}

/// `item` lacks `segs[k]`: put the fitted value of `segs[..=k]` there.
fn insert_missing(
    item: &mut Item,
    segs: &[Seg],
    k: usize,
    fitted: &toml::Value,
) -> Result<(), PlaceError> {
    let Seg::Key(key) = &segs[k] else {
        return Err(PlaceError::MissingElement);
    };
    let prefix = paths::walk(segs, k + 1);
    let value = paths::get(fitted, &prefix)?;
    let text = value.to_string();
    let parsed: Value = text
        .parse()
        .map_err(|e: toml_edit::TomlError| PlaceError::Unwritable {
            text: text.clone(),
            message: e.to_string(),
        })?;
    match item {
        Item::Table(t) => {
            t.insert(key, Item::Value(parsed));
            Ok(())
        }
        Item::Value(Value::InlineTable(t)) => {
            t.insert(key.as_str(), parsed);
            Ok(())
        }
        _ => Err(PlaceError::NotATable(paths::walk(segs, k))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = config::builtin::T1R2;

    fn fitted_tree(changes: &[(&str, f64)]) -> toml::Value {
        let mut t = config::parse(FILE, "t1r2.toml")
            .unwrap()
            .file
            .to_value()
            .unwrap();
        for (p, v) in changes {
            paths::set(&mut t, p, toml::Value::Float(*v)).unwrap();
        }
        t
    }

    #[test]
    fn only_the_fitted_values_change_and_their_comments_stay() {
        let changes = [("plate.mass", 171.5), ("plate.inertia[1]", 15.25)];
        let values: Vec<(String, f64)> = changes.iter().map(|(p, v)| (p.to_string(), *v)).collect();
        let text = fitted_text(
            FILE,
            "t1r2.toml",
            &values,
            &fitted_tree(&changes),
            "fitted\nby a test",
        )
        .unwrap();
        assert!(text.starts_with("# fitted\n# by a test\n#\n"), "{text}");
        let body = &text["# fitted\n# by a test\n#\n".len()..];
        let (old, new): (Vec<&str>, Vec<&str>) = (FILE.lines().collect(), body.lines().collect());
        assert_eq!(old.len(), new.len());
        let differ: Vec<(&str, &str)> = old
            .iter()
            .zip(&new)
            .filter(|(a, b)| a != b)
            .map(|(a, b)| (*a, *b))
            .collect();
        assert_eq!(
            differ,
            [
                ("mass = 150.0", "mass = 171.5"),
                (
                    "inertia = [12.0, 14.0, 10.0]",
                    "inertia = [12.0, 15.25, 10.0]"
                ),
            ]
        );
    }

    #[test]
    fn a_default_the_file_does_not_write_is_added_under_its_table() {
        let changes = [
            ("simulation.rod_stiffness", 2.5e9),
            ("crank.com_fraction", 0.45),
        ];
        let original = FILE.replace("com_fraction = 0.5\n", "");
        let values: Vec<(String, f64)> = changes.iter().map(|(p, v)| (p.to_string(), *v)).collect();
        let text =
            fitted_text(&original, "t1r2.toml", &values, &fitted_tree(&changes), "x").unwrap();
        assert!(text.contains("rod_stiffness = 2500000000.0"), "{text}");
        assert!(text.contains("com_fraction = 0.45"), "{text}");
    }
}
