//! The recorded experiment as CSV text: `#` comment lines documenting units and settings, one
//! header row naming the columns, then one row per traverse.
//!
//! Columns: an optional `traverse` (the gauge's traverse id), `u<zone>` for every input (zone
//! setpoint, %) and `y<index>` for every output (profile, % deviation from the scan mean, thesis
//! Eq. 4.3). Row k holds y of traverse k and the u applied after it arrived, so y(k) depends on
//! u(k − 1), u(k − 2), …: a strictly proper record (D = 0 as in thesis Eq. B.1).

use nalgebra::DMatrix;
use thiserror::Error;

use super::data::{DataError, IoData};

/// Why a CSV record was refused; `line` is 1-based, as an editor shows it.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RecordError {
    #[error("no header row (expected a line naming the columns: traverse,u0,…,y0,…)")]
    NoHeader,
    #[error("line {line}: column {column:?} is neither `traverse`, `u<zone>` nor `y<index>`")]
    UnknownColumn { line: usize, column: String },
    #[error("line {line}: column {column:?} appears twice")]
    DuplicateColumn { line: usize, column: String },
    #[error("the header names no {0} columns")]
    NoColumns(&'static str),
    #[error("line {line}: has {got} fields, the header has {expected}")]
    FieldCount {
        line: usize,
        expected: usize,
        got: usize,
    },
    #[error("line {line}, column {column:?}: {text:?} is not a number")]
    NotANumber {
        line: usize,
        column: String,
        text: String,
    },
    #[error("line {line}, column {column:?}: {value} is not a finite number")]
    NonFinite {
        line: usize,
        column: String,
        value: f64,
    },
    #[error("the record has no data rows")]
    NoRows,
    #[error(transparent)]
    Data(#[from] DataError),
}

/// A parsed record: the data, the channel numbers named in the header and the comment lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub data: IoData,
    /// Zone of each input row (from `u<zone>`).
    pub input_ids: Vec<usize>,
    /// Index of each output row (from `y<index>`).
    pub output_ids: Vec<usize>,
    /// The `#` lines without the `#`, for provenance.
    pub comments: Vec<String>,
}

enum Column {
    Traverse,
    Input,
    Output,
}

fn classify(name: &str, line: usize) -> Result<(Column, usize), RecordError> {
    let unknown = || RecordError::UnknownColumn {
        line,
        column: name.to_string(),
    };
    if name == "traverse" {
        return Ok((Column::Traverse, 0));
    }
    let (kind, digits) = match name.split_at_checked(1) {
        Some(("u", d)) => (Column::Input, d),
        Some(("y", d)) => (Column::Output, d),
        _ => return Err(unknown()),
    };
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(unknown());
    }
    Ok((kind, digits.parse().map_err(|_| unknown())?))
}

/// Parses a record. Never panics on any input.
pub fn parse(text: &str) -> Result<Record, RecordError> {
    let mut comments = Vec::new();
    let mut header: Option<(usize, Vec<String>)> = None;
    let mut rows: Vec<(usize, Vec<f64>)> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let t = raw.trim();
        if let Some(c) = t.strip_prefix('#') {
            comments.push(c.trim().to_string());
            continue;
        }
        if t.is_empty() {
            continue;
        }
        let fields: Vec<&str> = t.split(',').map(str::trim).collect();
        let Some((_, names)) = &header else {
            header = Some((line, fields.iter().map(|s| s.to_string()).collect()));
            continue;
        };
        if fields.len() != names.len() {
            return Err(RecordError::FieldCount {
                line,
                expected: names.len(),
                got: fields.len(),
            });
        }
        let mut values = Vec::with_capacity(fields.len());
        for (f, name) in fields.iter().zip(names) {
            let v: f64 = f.parse().map_err(|_| RecordError::NotANumber {
                line,
                column: name.clone(),
                text: f.to_string(),
            })?;
            if !v.is_finite() {
                return Err(RecordError::NonFinite {
                    line,
                    column: name.clone(),
                    value: v,
                });
            }
            values.push(v);
        }
        rows.push((line, values));
    }
    let (hline, names) = header.ok_or(RecordError::NoHeader)?;
    let (mut ucols, mut ycols) = (Vec::new(), Vec::new());
    let (mut input_ids, mut output_ids) = (Vec::new(), Vec::new());
    let mut seen = std::collections::HashSet::new();
    for (c, name) in names.iter().enumerate() {
        if !seen.insert(name.as_str()) {
            return Err(RecordError::DuplicateColumn {
                line: hline,
                column: name.clone(),
            });
        }
        match classify(name, hline)? {
            (Column::Traverse, _) => {}
            (Column::Input, id) => {
                ucols.push(c);
                input_ids.push(id);
            }
            (Column::Output, id) => {
                ycols.push(c);
                output_ids.push(id);
            }
        }
    }
    if ucols.is_empty() {
        return Err(RecordError::NoColumns("input (u<zone>)"));
    }
    if ycols.is_empty() {
        return Err(RecordError::NoColumns("output (y<index>)"));
    }
    if rows.is_empty() {
        return Err(RecordError::NoRows);
    }
    let n = rows.len();
    let u = DMatrix::from_fn(ucols.len(), n, |r, k| rows[k].1[ucols[r]]);
    let y = DMatrix::from_fn(ycols.len(), n, |r, k| rows[k].1[ycols[r]]);
    Ok(Record {
        data: IoData::new(u, y)?,
        input_ids,
        output_ids,
        comments,
    })
}

/// The header row for inputs `u<zone>` and outputs `y<index>`, with a leading `traverse`.
pub fn header(input_ids: &[usize], output_ids: &[usize]) -> String {
    let mut h = String::from("traverse");
    for z in input_ids {
        h.push_str(&format!(",u{z}"));
    }
    for j in output_ids {
        h.push_str(&format!(",y{j}"));
    }
    h
}

/// One data row. Values are written with `{}` (shortest exact round trip of an f64).
pub fn row(traverse: u64, u: &[f64], y: &[f64]) -> String {
    let mut r = traverse.to_string();
    for v in u.iter().chain(y) {
        r.push_str(&format!(",{v}"));
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_rows_and_comments() {
        let mut text = String::from("# units: %\n");
        text.push_str(&header(&[3, 4], &[1]));
        text.push('\n');
        text.push_str(&row(10, &[50.0, 55.5], &[0.125]));
        text.push('\n');
        text.push_str(&row(11, &[45.0, 55.5], &[-0.1]));
        let r = parse(&text).unwrap();
        assert_eq!(r.input_ids, vec![3, 4]);
        assert_eq!(r.output_ids, vec![1]);
        assert_eq!(r.comments, vec!["units: %".to_string()]);
        assert_eq!(r.data.u()[(1, 0)], 55.5);
        assert_eq!(r.data.u()[(0, 1)], 45.0);
        assert_eq!(r.data.y()[(0, 1)], -0.1);
    }

    #[test]
    fn bad_records_are_refused_with_their_line() {
        let h = "traverse,u0,y0\n";
        assert_eq!(parse("# only a comment\n"), Err(RecordError::NoHeader));
        assert_eq!(parse(h), Err(RecordError::NoRows));
        assert!(matches!(
            parse(&format!("{h}1,2\n")),
            Err(RecordError::FieldCount {
                line: 2,
                expected: 3,
                got: 2
            })
        ));
        assert!(matches!(
            parse(&format!("{h}1,abc,3\n")),
            Err(RecordError::NotANumber { line: 2, .. })
        ));
        assert!(matches!(
            parse(&format!("{h}1,2,3\n2,NaN,3\n")),
            Err(RecordError::NonFinite { line: 3, .. })
        ));
        assert!(matches!(
            parse(&format!("{h}1,2,inf\n")),
            Err(RecordError::NonFinite { line: 2, .. })
        ));
        assert!(matches!(
            parse("traverse,u0,z0\n1,2,3\n"),
            Err(RecordError::UnknownColumn { line: 1, .. })
        ));
        assert!(matches!(
            parse("traverse,u0,u0,y1\n1,2,3,4\n"),
            Err(RecordError::DuplicateColumn { .. })
        ));
        assert!(matches!(
            parse("traverse,y0\n1,2\n"),
            Err(RecordError::NoColumns(_))
        ));
        assert!(matches!(
            parse("u,y0\n1,2\n"),
            Err(RecordError::UnknownColumn { .. })
        ));
    }
}
