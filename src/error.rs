//! What every room's errors share.

/// `e` and its causes, `: `-joined (what the command line prints after `error: `).
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

/// A refused cell as an error message shows it: `` `NaN` `` in backticks, or "an empty cell"
/// (rather than two backticks around nothing).
pub fn cell(value: &str) -> String {
    if value.is_empty() {
        "an empty cell".to_string()
    } else {
        format!("`{value}`")
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_empty_cell_is_named_in_words() {
        assert_eq!(super::cell(""), "an empty cell");
        assert_eq!(super::cell("NaN"), "`NaN`");
    }

    #[test]
    fn the_chain_joins_each_cause_once() {
        #[derive(Debug, thiserror::Error)]
        #[error("f.csv: cannot read")]
        struct Outer(#[source] std::io::Error);
        let e = Outer(std::io::Error::new(std::io::ErrorKind::NotFound, "gone"));
        assert_eq!(super::chain(&e), "f.csv: cannot read: gone");
    }
}
