//! Parameter paths in a platform tree (`plate.mass`, `plate.inertia[2]`,
//! `actuators.viscous_friction`): parsed into steps, read, set and removed, with what is
//! missing named when a path does not lead to a value.

use std::fmt;

/// One step of a path: a key, then any number of `[i]`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Seg {
    Key(String),
    Index(usize),
}

impl fmt::Display for Seg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Seg::Key(k) => write!(f, "{k}"),
            Seg::Index(i) => write!(f, "[{i}]"),
        }
    }
}

/// Why a parameter path does not name a value of a platform tree.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    #[error("the path is empty")]
    Empty,
    #[error("`{0}` is not a key (expected letters, digits, `_`, `-`)")]
    NotAKey(String),
    #[error("`{0}`: unclosed `[`")]
    Unclosed(String),
    #[error("`{part}`: `{index}` is not an index")]
    NotAnIndex { part: String, index: String },
    #[error("`{part}`: unexpected `{rest}`")]
    Unexpected { part: String, rest: String },
    #[error("{here} is {what}; it has no `{seg}`")]
    Missing {
        here: String,
        what: String,
        seg: String,
    },
    #[error("only a key can be removed, not an array element")]
    RemoveElement,
    #[error("only a key of a table can be removed")]
    RemoveNotInTable,
    #[error("vanished")]
    Vanished,
}

pub(crate) fn segments(path: &str) -> Result<Vec<Seg>, PathError> {
    let mut out = Vec::new();
    if path.is_empty() {
        return Err(PathError::Empty);
    }
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty()
            || !key
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(PathError::NotAKey(part.to_string()));
        }
        out.push(Seg::Key(key.to_string()));
        while !rest.is_empty() {
            let Some(end) = rest.find(']') else {
                return Err(PathError::Unclosed(part.to_string()));
            };
            let idx: usize = rest[1..end].parse().map_err(|_| PathError::NotAnIndex {
                part: part.to_string(),
                index: rest[1..end].to_string(),
            })?;
            out.push(Seg::Index(idx));
            rest = &rest[end + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(PathError::Unexpected {
                    part: part.to_string(),
                    rest: rest.to_string(),
                });
            }
        }
    }
    Ok(out)
}

fn describe(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(t) => {
            let keys: Vec<&str> = t.keys().map(String::as_str).collect();
            format!("a table with {}", keys.join(", "))
        }
        toml::Value::Array(a) => format!("an array of {}", a.len()),
        other => format!("the value {other}"),
    }
}

fn step<'a>(cur: &'a toml::Value, seg: &Seg, at: &str) -> Result<&'a toml::Value, PathError> {
    let found = match (cur, seg) {
        (toml::Value::Table(t), Seg::Key(k)) => t.get(k),
        (toml::Value::Array(a), Seg::Index(i)) => a.get(*i),
        _ => None,
    };
    found.ok_or_else(|| PathError::Missing {
        here: if at.is_empty() {
            "the config".to_string()
        } else {
            format!("`{at}`")
        },
        what: describe(cur),
        seg: seg.to_string(),
    })
}

/// The path of the first `upto` segments.
pub(crate) fn walk(segs: &[Seg], upto: usize) -> String {
    let mut s = String::new();
    for (i, seg) in segs[..upto].iter().enumerate() {
        if matches!(seg, Seg::Key(_)) && i > 0 {
            s.push('.');
        }
        s.push_str(&seg.to_string());
    }
    s
}

/// The value at a path.
pub fn get<'a>(tree: &'a toml::Value, path: &str) -> Result<&'a toml::Value, PathError> {
    let segs = segments(path)?;
    let mut cur = tree;
    for (i, seg) in segs.iter().enumerate() {
        cur = step(cur, seg, &walk(&segs, i))?;
    }
    Ok(cur)
}

fn get_mut<'a>(tree: &'a mut toml::Value, segs: &[Seg]) -> Result<&'a mut toml::Value, PathError> {
    let mut cur = tree;
    for (i, seg) in segs.iter().enumerate() {
        step(cur, seg, &walk(segs, i))?;
        cur = match (cur, seg) {
            (toml::Value::Table(t), Seg::Key(k)) => t.get_mut(k).ok_or(PathError::Vanished)?,
            (toml::Value::Array(a), Seg::Index(i)) => a.get_mut(*i).ok_or(PathError::Vanished)?,
            _ => return Err(PathError::Vanished),
        };
    }
    Ok(cur)
}

/// Set the value at an existing path.
pub fn set(tree: &mut toml::Value, path: &str, value: toml::Value) -> Result<(), PathError> {
    let segs = segments(path)?;
    *get_mut(tree, &segs)? = value;
    Ok(())
}

/// Remove the key at an existing path (a table entry, not an array element).
pub fn remove(tree: &mut toml::Value, path: &str) -> Result<(), PathError> {
    let segs = segments(path)?;
    let Some((Seg::Key(last), parent)) = segs.split_last() else {
        return Err(PathError::RemoveElement);
    };
    get(tree, path)?;
    match get_mut(tree, parent)? {
        toml::Value::Table(t) => {
            t.remove(last);
            Ok(())
        }
        _ => Err(PathError::RemoveNotInTable),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_get_set_remove() {
        let mut t: toml::Value = toml::from_str("a = { b = [1, [2, 3]], c = 4 }\n").unwrap();
        assert_eq!(get(&t, "a.b[1][0]").unwrap(), &toml::Value::Integer(2));
        set(&mut t, "a.b[1][1]", toml::Value::Integer(9)).unwrap();
        assert_eq!(get(&t, "a.b[1][1]").unwrap(), &toml::Value::Integer(9));
        assert!(get(&t, "a.x")
            .unwrap_err()
            .to_string()
            .contains("has no `x`"));
        assert!(get(&t, "a.b[5]").is_err());
        assert!(segments("a..b").is_err());
        assert!(segments("a[x]").is_err());
        remove(&mut t, "a.c").unwrap();
        assert!(get(&t, "a.c").is_err());
        assert!(remove(&mut t, "a.b[0]").is_err());
    }
}
