//! The summary file: a comment line naming the sweep, a CSV header, one row per variant ×
//! input. Writing, reading, merging shards, and `--find-min`.
//!
//! ```text
//! # vmp sweep: sweep=t1r2_torque.sweep.toml fingerprint=3f0c… variants=13 inputs=2 shard=0/4
//! variant,actuators.torque_peak,input,status,ticks,track_rms1,…
//! ```
//!
//! The comment line carries what `merge` needs to check that shards belong together and that
//! none is missing: the sweep's fingerprint (a hash of the sweep file, the base config with its
//! defaults and the inputs), the number of variants and inputs, and the shard (absent for a
//! whole sweep or a merged one).

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

/// The summary's first line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Comment {
    pub sweep: String,
    pub fingerprint: String,
    pub variants: usize,
    pub inputs: usize,
    pub shard: Option<(usize, usize)>,
}

impl fmt::Display for Comment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "# vmp sweep: sweep={} fingerprint={} variants={} inputs={}",
            self.sweep.replace(char::is_whitespace, "_"),
            self.fingerprint,
            self.variants,
            self.inputs
        )?;
        if let Some((i, n)) = self.shard {
            write!(f, " shard={i}/{n}")?;
        }
        Ok(())
    }
}

/// A summary table.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub comment: Comment,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// Why a summary could not be read or merged.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("{path}: cannot read")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Format { path: String, message: String },
    #[error("{a} and {b} come from different sweeps: {what}")]
    Mismatch { a: String, b: String, what: String },
    #[error("{0}")]
    Rows(String),
    #[error("--find-min/--where: {0}")]
    Query(String),
}

/// Why a shard spec is not `I/N` with 0 ≤ I < N.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error("expected I/N, got `{0}`")]
    Form(String),
    #[error("`{0}` is not a shard index")]
    Index(String),
    #[error("`{0}` is not a shard count")]
    Count(String),
    #[error("expected 0 ≤ I < N, got {0}/{1}")]
    Range(usize, usize),
}

/// Parse a shard spec `I/N`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), ShardError> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| ShardError::Form(s.to_string()))?;
    let i: usize = i
        .trim()
        .parse()
        .map_err(|_| ShardError::Index(i.to_string()))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| ShardError::Count(n.to_string()))?;
    if n == 0 || i >= n {
        return Err(ShardError::Range(i, n));
    }
    Ok((i, n))
}

fn parse_comment(line: &str, path: &str) -> Result<Comment, TableError> {
    let bad = |m: &str| TableError::Format {
        path: path.to_string(),
        message: format!(
            "line 1: {m} (expected `# vmp sweep: sweep=… fingerprint=… variants=… inputs=…`)"
        ),
    };
    let rest = line
        .strip_prefix("# vmp sweep:")
        .ok_or_else(|| bad("not a vmp sweep summary"))?;
    let mut kv = HashMap::new();
    for part in rest.split_whitespace() {
        let (k, v) = part
            .split_once('=')
            .ok_or_else(|| bad(&format!("`{part}`")))?;
        kv.insert(k, v);
    }
    let get = |k: &str| kv.get(k).copied().ok_or_else(|| bad(&format!("no `{k}`")));
    let num = |k: &str| -> Result<usize, TableError> {
        get(k)?
            .parse()
            .map_err(|_| bad(&format!("`{k}` is not a count")))
    };
    Ok(Comment {
        sweep: get("sweep")?.to_string(),
        fingerprint: get("fingerprint")?.to_string(),
        variants: num("variants")?,
        inputs: num("inputs")?,
        shard: match kv.get("shard") {
            None => None,
            Some(s) => Some(parse_shard(s).map_err(|m| bad(&m.to_string()))?),
        },
    })
}

impl Table {
    /// The CSV text.
    pub fn to_csv(&self) -> Result<String, TableError> {
        let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
        let werr = |e: csv::Error| TableError::Rows(format!("cannot format the summary: {e}"));
        w.write_record(&self.header).map_err(werr)?;
        for r in &self.rows {
            w.write_record(r).map_err(werr)?;
        }
        let bytes = w
            .into_inner()
            .map_err(|e| TableError::Rows(format!("cannot format the summary: {e}")))?;
        let body = String::from_utf8_lossy(&bytes);
        Ok(format!("{}\n{body}", self.comment))
    }

    /// Write the CSV file.
    pub fn write(&self, path: &Path) -> Result<(), TableError> {
        let text = self.to_csv()?;
        std::fs::write(path, text).map_err(|source| TableError::Write {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Read a summary file.
    pub fn read(path: &Path) -> Result<Table, TableError> {
        let text = std::fs::read_to_string(path).map_err(|source| TableError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Table::parse(&text, &path.display().to_string())
    }

    /// Parse summary text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Table, TableError> {
        let (first, rest) = text.split_once('\n').unwrap_or((text, ""));
        let comment = parse_comment(first.trim_end(), origin)?;
        let mut r = csv::ReaderBuilder::new()
            .has_headers(true)
            .from_reader(rest.as_bytes());
        let fmt = |m: String| TableError::Format {
            path: origin.to_string(),
            message: m,
        };
        let header: Vec<String> = r
            .headers()
            .map_err(|e| fmt(format!("line 2: {e}")))?
            .iter()
            .map(String::from)
            .collect();
        if header.first().map(String::as_str) != Some("variant") {
            return Err(fmt(
                "line 2: the header does not start with `variant`".into()
            ));
        }
        let mut rows = Vec::new();
        for (k, rec) in r.records().enumerate() {
            let rec = rec.map_err(|e| fmt(format!("line {}: {e}", k + 3)))?;
            let row: Vec<String> = rec.iter().map(String::from).collect();
            if row[0].parse::<usize>().is_err() {
                return Err(fmt(format!(
                    "line {}: `{}` is not a variant index",
                    k + 3,
                    row[0]
                )));
            }
            rows.push(row);
        }
        Ok(Table {
            comment,
            header,
            rows,
        })
    }

    /// The index of a column.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// A Markdown table of the main columns (for a terminal or a README).
    pub fn markdown(&self, params: usize) -> String {
        let mut cols: Vec<(usize, String, f64, usize)> = Vec::new(); // (index, title, scale, decimals)
        cols.push((0, "variant".into(), 1.0, 0));
        for k in 0..params {
            cols.push((1 + k, self.header[1 + k].clone(), 1.0, usize::MAX));
        }
        let mut add = |name: &str, title: &str, scale: f64, dec: usize| {
            if let Some(i) = self.column(name) {
                cols.push((i, title.to_string(), scale, dec));
            }
        };
        add("input", "input", 1.0, usize::MAX);
        add("status", "status", 1.0, usize::MAX);
        add("saturated_pct", "saturated %", 1.0, 3);
        add("speed_limited_pct", "speed-limited %", 1.0, 3);
        add("tau_peak", "peak τ N·m", 1.0, 1);
        add("tau_rms", "RMS τ N·m", 1.0, 1);
        add("track_rms", "track RMS mrad", 1e3, 2);
        add("track_max", "track max mrad", 1e3, 2);
        add("pose_pos_max", "pose max mm", 1e3, 2);
        add(
            "pose_ang_max",
            "angle max °",
            180.0 / std::f64::consts::PI,
            3,
        );
        add("omega_peak", "peak ω rad/s", 1.0, 2);
        add("endstop_hits", "end-stop hits", 1.0, 0);
        add("lin_acc_peak", "peak acc m/s²", 1.0, 1);
        add("cue_workspace_pct", "workspace %", 1.0, 1);
        add("cue_unreachable_ticks", "out of reach ticks", 1.0, 0);
        add("cue_machine_limited_ticks", "limited ticks", 1.0, 0);
        add("cue_false_pct", "false cue %", 1.0, 2);
        add("cue_missing_pct", "missing cue %", 1.0, 2);
        add("wall_s", "wall s", 1.0, 2);
        let mut s = String::new();
        s.push('|');
        for (_, t, _, _) in &cols {
            s.push_str(&format!(" {t} |"));
        }
        s.push_str("\n|");
        for (_, _, _, d) in &cols {
            s.push_str(if *d == usize::MAX { "---|" } else { "---:|" });
        }
        s.push('\n');
        for r in &self.rows {
            s.push('|');
            for (i, _, scale, dec) in &cols {
                let cell = r.get(*i).map(String::as_str).unwrap_or("");
                let shown = match cell.parse::<f64>() {
                    Ok(x) if *dec != usize::MAX => format!("{:.*}", *dec, x * scale),
                    _ => cell.replace('|', "\\|"),
                };
                s.push_str(&format!(" {shown} |"));
            }
            s.push('\n');
        }
        s
    }
}

/// How `merge` treats missing or repeated rows.
#[derive(Debug, Clone, Copy, Default)]
pub struct MergeOptions {
    /// Accept missing (variant, input) rows.
    pub allow_gaps: bool,
    /// Accept repeated (variant, input) rows; the first one (in argument order) is kept.
    pub allow_duplicates: bool,
}

fn ranges(xs: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < xs.len() {
        let mut j = i;
        while j + 1 < xs.len() && xs[j + 1] == xs[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            xs[i].to_string()
        } else {
            format!("{}–{}", xs[i], xs[j])
        });
        i = j + 1;
    }
    out.join(", ")
}

/// Join shard summaries (or any summaries of one sweep) into one, rows by variant index then
/// input order. Returns the table and the number of duplicate rows dropped.
pub fn merge(tables: &[(String, Table)], opts: MergeOptions) -> Result<(Table, usize), TableError> {
    let Some((first_name, first)) = tables.first() else {
        return Err(TableError::Rows("nothing to merge".into()));
    };
    check_one_sweep(tables)?;
    let input_col = first
        .column("input")
        .ok_or_else(|| TableError::Rows(format!("{first_name}: no `input` column")))?;
    // Input order: as the rows of each variant list them.
    let mut order: Vec<String> = Vec::new();
    for (_, t) in tables {
        for r in &t.rows {
            if !order.contains(&r[input_col]) {
                order.push(r[input_col].clone());
            }
        }
    }
    let expected_inputs = first.comment.inputs;
    let (rows, dup) = keyed_rows(tables, input_col, &order)?;
    if order.len() > expected_inputs {
        return Err(TableError::Rows(format!(
            "{} distinct inputs where the sweep has {expected_inputs}",
            order.len()
        )));
    }
    if !dup.is_empty() && !opts.allow_duplicates {
        let shown: Vec<_> = dup.iter().take(10).cloned().collect();
        return Err(TableError::Rows(format!(
            "{} duplicate rows (the same shard twice?): {}{} — --allow-duplicates keeps the first",
            dup.len(),
            shown.join("; "),
            if dup.len() > 10 { "; …" } else { "" }
        )));
    }
    let missing: Vec<usize> = (0..first.comment.variants)
        .filter(|&v| {
            let have = (0..expected_inputs)
                .filter(|j| rows.contains_key(&(v, *j)))
                .count();
            have < expected_inputs
        })
        .collect();
    if !missing.is_empty() && !opts.allow_gaps {
        return Err(TableError::Rows(format!(
            "{} of {} variants missing (or incomplete): {} — a shard not run or not given? --allow-gaps merges anyway",
            missing.len(),
            first.comment.variants,
            ranges(&missing)
        )));
    }
    let mut comment = first.comment.clone();
    comment.shard = None;
    Ok((
        Table {
            comment,
            header: first.header.clone(),
            rows: rows.into_values().collect(),
        },
        dup.len(),
    ))
}

/// Every table is a summary of the first one's sweep: the same header, fingerprint and counts.
fn check_one_sweep(tables: &[(String, Table)]) -> Result<(), TableError> {
    let Some((first_name, first)) = tables.first() else {
        return Ok(());
    };
    for (name, t) in &tables[1..] {
        let mismatch = |what: String| TableError::Mismatch {
            a: first_name.clone(),
            b: name.clone(),
            what,
        };
        if t.header != first.header {
            return Err(mismatch(
                "the headers differ (different parameters, platform or --no-timing)".into(),
            ));
        }
        let c = (&t.comment, &first.comment);
        if c.0.fingerprint != c.1.fingerprint || c.0.sweep != c.1.sweep {
            return Err(mismatch(format!(
                "sweep {} fingerprint {} vs sweep {} fingerprint {}",
                c.1.sweep, c.1.fingerprint, c.0.sweep, c.0.fingerprint
            )));
        }
        if c.0.variants != c.1.variants || c.0.inputs != c.1.inputs {
            return Err(mismatch("the variant or input counts differ".into()));
        }
    }
    Ok(())
}

/// Rows by (variant, input index), and the duplicates (`variant v × input`).
type KeyedRows = (BTreeMap<(usize, usize), Vec<String>>, Vec<String>);

/// Every table's rows by (variant, index of its input in `order`), the first of each kept.
fn keyed_rows(
    tables: &[(String, Table)],
    input_col: usize,
    order: &[String],
) -> Result<KeyedRows, TableError> {
    let variants = tables.first().map_or(0, |(_, t)| t.comment.variants);
    let mut rows: BTreeMap<(usize, usize), Vec<String>> = BTreeMap::new();
    let mut dup = Vec::new();
    for (name, t) in tables {
        for r in &t.rows {
            let v: usize = r[0].parse().map_err(|_| {
                TableError::Rows(format!("{name}: `{}` is not a variant index", r[0]))
            })?;
            if v >= variants {
                return Err(TableError::Rows(format!(
                    "{name}: variant {v} is outside the sweep's {variants} variants"
                )));
            }
            let j = order.iter().position(|o| *o == r[input_col]).unwrap_or(0);
            match rows.entry((v, j)) {
                std::collections::btree_map::Entry::Occupied(_) => {
                    dup.push(format!("variant {v} × {}", r[input_col]))
                }
                std::collections::btree_map::Entry::Vacant(e) => {
                    e.insert(r.clone());
                }
            }
        }
    }
    Ok((rows, dup))
}

/// A condition `column op number`.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    pub column: String,
    pub op: String,
    pub value: f64,
}

impl Condition {
    fn holds(&self, x: f64) -> bool {
        match self.op.as_str() {
            "<" => x < self.value,
            "<=" => x <= self.value,
            ">" => x > self.value,
            ">=" => x >= self.value,
            "==" => x == self.value,
            "!=" => x != self.value,
            _ => false,
        }
    }
}

impl fmt::Display for Condition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {} {}", self.column, self.op, self.value)
    }
}

/// Why a `--where` condition is not `column OP number`.
#[derive(Debug, thiserror::Error)]
pub enum ConditionError {
    #[error("`{0}`: expected `column OP number` with OP one of < <= > >= == !=")]
    NoOperator(String),
    #[error("`{part}`: `{value}` is not a number")]
    NotANumber { part: String, value: String },
    #[error("`{0}`: no column")]
    NoColumn(String),
}

/// Parse `col < 1`, `col <= 1 && other > 2` (`and` also joins).
pub fn parse_where(s: &str) -> Result<Vec<Condition>, ConditionError> {
    let mut out = Vec::new();
    for part in s.replace(" and ", "&&").split("&&") {
        let part = part.trim();
        let op = ["<=", ">=", "==", "!=", "<", ">"]
            .into_iter()
            .find(|op| part.contains(op))
            .ok_or_else(|| ConditionError::NoOperator(part.to_string()))?;
        let (c, v) = part.split_once(op).unwrap_or((part, ""));
        let value: f64 = v.trim().parse().map_err(|_| ConditionError::NotANumber {
            part: part.to_string(),
            value: v.trim().to_string(),
        })?;
        let column = c.trim().to_string();
        if column.is_empty() {
            return Err(ConditionError::NoColumn(part.to_string()));
        }
        out.push(Condition {
            column,
            op: op.to_string(),
            value,
        });
    }
    Ok(out)
}

/// Check a `--find-min PARAM --where CONDS` query against the columns a summary will have,
/// so that a typo is found before a sweep runs, not after.
pub fn check_query(columns: &[String], param: &str, conds: &[Condition]) -> Result<(), TableError> {
    for name in std::iter::once(param).chain(conds.iter().map(|c| c.column.as_str())) {
        if !columns.iter().any(|c| c == name) {
            return Err(not_a_column(name, columns));
        }
    }
    Ok(())
}

/// `name` is not among `columns`: the error lists the columns it could have been.
fn not_a_column(name: &str, columns: &[String]) -> TableError {
    TableError::Query(format!(
        "`{name}` is not a column of the summary; its columns are: {}",
        columns.join(", ")
    ))
}

/// The answer of `--find-min`.
#[derive(Debug, Clone, PartialEq)]
pub struct FindMin {
    /// The smallest qualifying value and its variant, if any variant qualifies.
    pub best: Option<(f64, usize)>,
    /// Variants whose value is larger than the best but that do not qualify.
    pub larger_failing: Vec<(usize, f64)>,
    pub qualifying: usize,
    pub variants: usize,
}

/// Among the variants whose every row (every input) has status `ok` and meets every
/// condition, the one with the smallest value of `param`.
pub fn find_min(t: &Table, param: &str, conds: &[Condition]) -> Result<FindMin, TableError> {
    let q = |m: String| TableError::Query(m);
    let column = |name: &str| t.column(name).ok_or_else(|| not_a_column(name, &t.header));
    let pc = column(param)?;
    let status = t
        .column("status")
        .ok_or_else(|| q("no `status` column".into()))?;
    let mut cols = Vec::new();
    for c in conds {
        cols.push((column(&c.column)?, c));
    }
    let mut per: BTreeMap<usize, (f64, bool)> = BTreeMap::new();
    for r in &t.rows {
        let v: usize = r[0]
            .parse()
            .map_err(|_| q(format!("bad variant `{}`", r[0])))?;
        let x: f64 = r[pc].parse().map_err(|_| {
            q(format!(
                "variant {v}: `{param}` = `{}` is not a number",
                r[pc]
            ))
        })?;
        let ok = r[status] == "ok"
            && cols
                .iter()
                .all(|(i, c)| r[*i].parse::<f64>().map(|y| c.holds(y)).unwrap_or(false));
        let e = per.entry(v).or_insert((x, true));
        e.1 &= ok;
    }
    let best = per
        .iter()
        .filter(|(_, (_, ok))| *ok)
        .map(|(v, (x, _))| (*x, *v))
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let larger_failing = match best {
        Some((bx, _)) => per
            .iter()
            .filter(|(_, (x, ok))| !*ok && *x > bx)
            .map(|(v, (x, _))| (*v, *x))
            .collect(),
        None => Vec::new(),
    };
    Ok(FindMin {
        best,
        larger_failing,
        qualifying: per.values().filter(|(_, ok)| *ok).count(),
        variants: per.len(),
    })
}
