//! A recording: a time column `t` (s) and named channels, read from CSV.
//!
//! The format is the one `vmp run` and `vmp serve --record` write and a real platform's logger can
//! be made to write: a header line whose first field is `t`, then one row per sample, comma
//! separated, every cell a finite number, `t` strictly increasing. Lines starting with `#` are
//! comments; blanks around a cell are ignored; a UTF-8 byte-order mark is tolerated.

use std::io::Read;
use std::path::Path;

/// Why a recording could not be read. Every variant names the file (as given), and where a
/// position makes sense the 1-based line of the file and the 1-based column with its name.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{file}: cannot read")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: empty, expected a header line whose first column is `t`")]
    Empty { file: String },
    #[error("{file}:{line}: first column is `{found}`, expected `t` (time in s)")]
    NoTimeColumn {
        file: String,
        line: u64,
        found: String,
    },
    #[error("{file}:{line}: column {column} has no name")]
    UnnamedColumn {
        file: String,
        line: u64,
        column: usize,
    },
    #[error("{file}:{line}: column `{name}` appears twice (columns {first} and {second})")]
    DuplicateColumn {
        file: String,
        line: u64,
        name: String,
        first: usize,
        second: usize,
    },
    #[error("{file}:{line}: {found} fields, but the header has {expected}")]
    FieldCount {
        file: String,
        line: u64,
        expected: usize,
        found: usize,
    },
    #[error(
        "{file}:{line}: column `{name}`: {} is not a finite number",
        crate::error::cell(value)
    )]
    NotANumber {
        file: String,
        line: u64,
        column: usize,
        name: String,
        value: String,
    },
    #[error("{file}:{line}: column `{name}`: an empty cell is not a finite number")]
    EmptyCell {
        file: String,
        line: u64,
        column: usize,
        name: String,
    },
    #[error(
        "{file}:{line}: column `{name}`: {} is not a finite number",
        crate::error::cell(value)
    )]
    NotFinite {
        file: String,
        line: u64,
        column: usize,
        name: String,
        value: String,
    },
    #[error(
        "{file}:{line}: column `t`: t = {t} s does not increase \
         (the row before has t = {previous} s)"
    )]
    TimeNotIncreasing {
        file: String,
        line: u64,
        t: f64,
        previous: f64,
    },
    #[error("{file}:{line}: {message}")]
    Malformed {
        file: String,
        line: u64,
        message: String,
    },
    #[error("{file}: a header but no data rows")]
    NoRows { file: String },
    #[error("{file}: {message}")]
    Inconsistent { file: String, message: String },
}

impl RecordingError {
    /// The 1-based line of the file the error is about, where there is one.
    pub fn line(&self) -> Option<u64> {
        match self {
            Self::NoTimeColumn { line, .. }
            | Self::UnnamedColumn { line, .. }
            | Self::DuplicateColumn { line, .. }
            | Self::FieldCount { line, .. }
            | Self::NotANumber { line, .. }
            | Self::EmptyCell { line, .. }
            | Self::NotFinite { line, .. }
            | Self::TimeNotIncreasing { line, .. }
            | Self::Malformed { line, .. } => Some(*line),
            Self::Io { .. }
            | Self::Empty { .. }
            | Self::NoRows { .. }
            | Self::Inconsistent { .. } => None,
        }
    }
}

/// A recording held in memory: `t` in s, strictly increasing, and one column per channel name,
/// each as long as `t`. `names` does not contain `t`.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub names: Vec<String>,
    pub t: Vec<f64>,
    pub columns: Vec<Vec<f64>>,
}

impl Recording {
    /// A recording built in memory (by `vmp run`, a sweep, a test), checked like a file would be:
    /// names unique and not `t`, columns as long as `t`, all values finite, `t` increasing.
    pub fn new(
        names: Vec<String>,
        t: Vec<f64>,
        columns: Vec<Vec<f64>>,
    ) -> Result<Self, RecordingError> {
        let r = Self { names, t, columns };
        r.validate("(in memory)")?;
        Ok(r)
    }

    /// Reads a CSV file; errors name `path` as given.
    pub fn read_csv(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let f = std::fs::File::open(path).map_err(|source| RecordingError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_reader(std::io::BufReader::new(f), &file)
    }

    /// Reads CSV from any reader; `source` is the name errors use for it.
    pub fn from_reader<R: Read>(reader: R, source: &str) -> Result<Self, RecordingError> {
        let mut rows = Rows::new(reader, source)?;
        let mut t: Vec<f64> = Vec::new();
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); rows.header().len() - 1];
        while let Some((_, row)) = rows.next_row()? {
            t.push(row[0]);
            for (c, v) in columns.iter_mut().zip(&row[1..]) {
                c.push(*v);
            }
        }
        if t.is_empty() {
            return Err(RecordingError::NoRows {
                file: source.to_string(),
            });
        }
        let mut header = rows.header;
        header.remove(0);
        Ok(Self {
            names: header,
            t,
            columns,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The samples of channel `name`, if there is one.
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        let i = self.names.iter().position(|n| n == name)?;
        self.columns.get(i).map(Vec::as_slice)
    }

    /// Checks the invariants a file read would have established (the fields are public, so a
    /// recording built by hand may break them). `source` names it in the error.
    pub fn validate(&self, source: &str) -> Result<(), RecordingError> {
        let bad = |message: String| RecordingError::Inconsistent {
            file: source.to_string(),
            message,
        };
        if self.t.is_empty() {
            return Err(RecordingError::NoRows {
                file: source.to_string(),
            });
        }
        if self.names.len() != self.columns.len() {
            return Err(bad(format!(
                "{} names but {} columns",
                self.names.len(),
                self.columns.len()
            )));
        }
        for (i, name) in self.names.iter().enumerate() {
            if name.is_empty() || name == "t" {
                return Err(bad(format!("channel {} is named `{name}`", i + 1)));
            }
            if self.names[..i].contains(name) {
                return Err(bad(format!("channel `{name}` appears twice")));
            }
        }
        if let Some(k) = self.t.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("t is not finite at row {}", k + 1)));
        }
        for (k, w) in self.t.windows(2).enumerate() {
            if w[1] <= w[0] {
                return Err(bad(format!(
                    "t does not increase at row {} ({} after {})",
                    k + 2,
                    w[1],
                    w[0]
                )));
            }
        }
        for (name, col) in self.names.iter().zip(&self.columns) {
            if col.len() != self.t.len() {
                return Err(bad(format!(
                    "channel `{name}` has {} samples, t has {}",
                    col.len(),
                    self.t.len()
                )));
            }
            if let Some(k) = col.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "channel `{name}` is not finite at row {}",
                    k + 1
                )));
            }
        }
        Ok(())
    }
}

/// A recording read row by row, for a reader that keeps only part of it (`vmp view` thins a
/// long file as it reads): the header is checked when it is opened, each row as it comes, with
/// the same errors as [`Recording::from_reader`].
pub struct Rows<R: Read> {
    rdr: csv::Reader<R>,
    record: csv::StringRecord,
    /// The column names, `t` first.
    header: Vec<String>,
    source: String,
    /// The last row read, `t` first.
    row: Vec<f64>,
    previous: Option<f64>,
}

impl<R: Read> Rows<R> {
    /// Read and check the header; `source` is the name errors use for the reader.
    pub fn new(reader: R, source: &str) -> Result<Self, RecordingError> {
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(reader);
        let mut record = csv::StringRecord::new();
        if !rdr
            .read_record(&mut record)
            .map_err(|e| csv_error(source, e))?
        {
            return Err(RecordingError::Empty {
                file: source.to_string(),
            });
        }
        let header = header_of(&record, source)?;
        Ok(Self {
            rdr,
            record,
            header,
            source: source.to_string(),
            row: Vec::new(),
            previous: None,
        })
    }

    /// The column names, `t` first.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// The next row: its 1-based line in the file and its values in the header's order (`t`
    /// first, increasing; every value finite), or `None` at the end of the file.
    pub fn next_row(&mut self) -> Result<Option<(u64, &[f64])>, RecordingError> {
        let more = self
            .rdr
            .read_record(&mut self.record)
            .map_err(|e| csv_error(&self.source, e))?;
        if !more {
            return Ok(None);
        }
        parse_row(
            &self.record,
            &self.header,
            &self.source,
            self.previous,
            &mut self.row,
        )?;
        self.previous = self.row.first().copied();
        Ok(Some((line_of(&self.record), &self.row)))
    }
}

/// A cell as a finite number; `Err(true)` when it is not a number at all, `Err(false)` when it
/// is a non-finite one (`NaN`, `inf`).
fn parse_cell(cell: &str) -> Result<f64, bool> {
    match cell.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(false),
        Err(_) => Err(true),
    }
}

fn line_of(record: &csv::StringRecord) -> u64 {
    record.position().map_or(0, csv::Position::line)
}

/// The header row: `t` first, then named, distinct columns (a byte-order mark the CSV reader
/// left in place is dropped).
fn header_of(record: &csv::StringRecord, source: &str) -> Result<Vec<String>, RecordingError> {
    let file = || source.to_string();
    let header_line = line_of(record);
    let mut header: Vec<String> = record.iter().map(str::to_string).collect();
    if let Some(first) = header.first_mut() {
        if let Some(rest) = first.strip_prefix('\u{feff}') {
            *first = rest.to_string();
        }
    }
    match header.first() {
        Some(first) if first == "t" => {}
        other => {
            return Err(RecordingError::NoTimeColumn {
                file: file(),
                line: header_line,
                found: other.cloned().unwrap_or_default(),
            })
        }
    }
    for (i, name) in header.iter().enumerate() {
        if name.is_empty() {
            return Err(RecordingError::UnnamedColumn {
                file: file(),
                line: header_line,
                column: i + 1,
            });
        }
        if let Some(j) = header[..i].iter().position(|n| n == name) {
            return Err(RecordingError::DuplicateColumn {
                file: file(),
                line: header_line,
                name: name.clone(),
                first: j + 1,
                second: i + 1,
            });
        }
    }
    Ok(header)
}

/// One data row into `out` (`t` first, after `previous`).
fn parse_row(
    record: &csv::StringRecord,
    header: &[String],
    source: &str,
    previous: Option<f64>,
    out: &mut Vec<f64>,
) -> Result<(), RecordingError> {
    out.clear();
    let file = || source.to_string();
    let line = line_of(record);
    if record.len() != header.len() {
        return Err(RecordingError::FieldCount {
            file: file(),
            line,
            expected: header.len(),
            found: record.len(),
        });
    }
    for (i, cell) in record.iter().enumerate() {
        let value = parse_cell(cell).map_err(|finite| {
            let (file, column, name, value) = (file(), i + 1, header[i].clone(), cell.to_string());
            if value.is_empty() {
                RecordingError::EmptyCell {
                    file,
                    line,
                    column,
                    name,
                }
            } else if finite {
                RecordingError::NotANumber {
                    file,
                    line,
                    column,
                    name,
                    value,
                }
            } else {
                RecordingError::NotFinite {
                    file,
                    line,
                    column,
                    name,
                    value,
                }
            }
        })?;
        match previous {
            Some(previous) if i == 0 && value <= previous => {
                return Err(RecordingError::TimeNotIncreasing {
                    file: file(),
                    line,
                    t: value,
                    previous,
                });
            }
            _ => out.push(value),
        }
    }
    Ok(())
}

fn csv_error(source: &str, e: csv::Error) -> RecordingError {
    let line = e.position().map_or(0, csv::Position::line);
    match e.into_kind() {
        csv::ErrorKind::Io(err) => RecordingError::Io {
            file: source.to_string(),
            source: err,
        },
        csv::ErrorKind::Utf8 { err, .. } => RecordingError::Malformed {
            file: source.to_string(),
            line,
            message: format!("not UTF-8 text (field {})", err.field() + 1),
        },
        other => RecordingError::Malformed {
            file: source.to_string(),
            line,
            message: format!("{other:?}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Recording, RecordingError> {
        Recording::from_reader(text.as_bytes(), "x.csv")
    }

    #[test]
    fn reads_header_comments_and_blanks() {
        let r = read("# logged by hand\nt, a ,b\n0, 1, 2\n\n0.5,3,4e0\n").unwrap();
        assert_eq!(r.names, ["a", "b"]);
        assert_eq!(r.t, [0.0, 0.5]);
        assert_eq!(r.columns, [vec![1.0, 3.0], vec![2.0, 4.0]]);
        assert_eq!(r.channel("b"), Some(&[2.0, 4.0][..]));
    }

    #[test]
    fn windows_line_ends_are_fine() {
        let r = read("t,a\r\n0,1\r\n0.5,2\r\n").unwrap();
        assert_eq!(
            (r.t.as_slice(), r.columns[0].as_slice()),
            (&[0.0, 0.5][..], &[1.0, 2.0][..])
        );
    }

    #[test]
    fn byte_order_mark_is_tolerated() {
        let r = read("\u{feff}t,a\n0,1\n").unwrap();
        assert_eq!(r.names, ["a"]);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = read("t,a,b\n0,1,2\n0.1,1,x\n").unwrap_err();
        assert!(
            matches!(
                e,
                RecordingError::NotANumber {
                    line: 3,
                    column: 3,
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            "x.csv:3: column `b`: `x` is not a finite number"
        );
        let e = read("t,a\n0,1\n0.1,NaN\n").unwrap_err();
        assert!(
            matches!(
                e,
                RecordingError::NotFinite {
                    line: 3,
                    column: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = read("t,a\n0,1\n0.1,\n").unwrap_err();
        assert!(
            matches!(
                e,
                RecordingError::EmptyCell {
                    line: 3,
                    column: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = read("t,a\n0,1\n0,2\n").unwrap_err();
        assert!(
            matches!(e, RecordingError::TimeNotIncreasing { line: 3, .. }),
            "{e}"
        );
        let e = read("t,a\n0,1\n1,2,3\n").unwrap_err();
        assert!(
            matches!(
                e,
                RecordingError::FieldCount {
                    line: 3,
                    expected: 2,
                    found: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e = read("time,a\n0,1\n").unwrap_err();
        assert!(
            matches!(e, RecordingError::NoTimeColumn { line: 1, .. }),
            "{e}"
        );
        let e = read("t,a,a\n0,1,1\n").unwrap_err();
        assert!(
            matches!(
                e,
                RecordingError::DuplicateColumn {
                    first: 2,
                    second: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e = read("t,,a\n0,1,1\n").unwrap_err();
        assert!(
            matches!(e, RecordingError::UnnamedColumn { column: 2, .. }),
            "{e}"
        );
        assert!(matches!(
            read("").unwrap_err(),
            RecordingError::Empty { .. }
        ));
        assert!(matches!(
            read("t,a\n").unwrap_err(),
            RecordingError::NoRows { .. }
        ));
        let e = Recording::from_reader(&b"t,a\n0,\xff\n"[..], "x.csv").unwrap_err();
        assert_eq!(e.line(), Some(2), "{e}");
    }

    #[test]
    fn in_memory_recordings_are_checked() {
        assert!(Recording::new(vec!["a".into()], vec![0.0, 1.0], vec![vec![1.0, 2.0]]).is_ok());
        for (names, t, cols) in [
            (vec!["a"], vec![0.0, 1.0], vec![vec![1.0]]),
            (vec!["a"], vec![1.0, 0.0], vec![vec![1.0, 2.0]]),
            (vec!["a"], vec![0.0, 1.0], vec![vec![1.0, f64::NAN]]),
            (vec!["t"], vec![0.0, 1.0], vec![vec![1.0, 2.0]]),
            (vec!["a", "a"], vec![0.0], vec![vec![1.0], vec![1.0]]),
            (vec!["a"], vec![], vec![vec![]]),
            (vec!["a"], vec![0.0], vec![]),
        ] {
            let names = names.into_iter().map(String::from).collect();
            assert!(Recording::new(names, t, cols).is_err());
        }
    }
}
