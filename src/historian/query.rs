//! History queries, bounded and paged: a time window, one kind of row, optionally one zone.
//! Answers are tables (`columns` and `rows`), oldest first, at most a page at a time; `next` is
//! the cursor of the following page. Each query opens its own read-only connection, so a reader
//! never waits for or holds up the writer (WAL).

use std::path::PathBuf;

use rusqlite::{Connection, Row as SqlRow};
use serde_json::{Value, json};

use super::{HistorianError, blob, schema};
use filmcd_core::zone::{ZoneMode, ZoneState};

/// Profile rows carry every lane: their pages are shorter.
pub const PROFILE_PAGE_MAX: usize = 50;
/// Setpoint rows carry every zone four times over.
pub const SETPOINTS_PAGE_MAX: usize = 100;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum What {
    Profile,
    Stats,
    Setpoints,
    Alarms,
    Audit,
}

impl What {
    pub fn parse(s: &str) -> Option<What> {
        Some(match s {
            "profile" => What::Profile,
            "stats" => What::Stats,
            "setpoints" => What::Setpoints,
            "alarms" => What::Alarms,
            "audit" => What::Audit,
            _ => return None,
        })
    }

    fn page_max(self, page_rows: usize) -> usize {
        match self {
            What::Profile => page_rows.min(PROFILE_PAGE_MAX),
            What::Setpoints => page_rows.min(SETPOINTS_PAGE_MAX),
            _ => page_rows,
        }
    }
}

/// Where a page starts: after the row with this time and id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cursor {
    pub utc_ns: i64,
    pub id: i64,
}

impl Cursor {
    pub fn parse(s: &str) -> Option<Cursor> {
        let (a, b) = s.split_once(':')?;
        Some(Cursor {
            utc_ns: a.parse().ok()?,
            id: b.parse().ok()?,
        })
    }

    pub fn text(&self) -> String {
        format!("{}:{}", self.utc_ns, self.id)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    pub from_utc_ns: u64,
    pub to_utc_ns: u64,
    pub what: What,
    /// 1-based.
    pub zone: Option<u32>,
    pub after: Option<Cursor>,
    /// Rows wanted; capped at the page size.
    pub limit: Option<usize>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Page {
    pub columns: Vec<&'static str>,
    pub rows: Vec<Vec<Value>>,
    pub next: Option<Cursor>,
}

impl Page {
    pub fn to_json(&self) -> Value {
        json!({
            "columns": self.columns,
            "rows": self.rows,
            "next": self.next.map(|c| c.text()),
        })
    }
}

/// The read side of one line's database.
#[derive(Debug, Clone)]
pub struct Reader {
    path: PathBuf,
    page_rows: usize,
}

impl Reader {
    pub fn new(path: PathBuf, page_rows: usize) -> Self {
        Self { path, page_rows }
    }

    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    pub fn query(&self, q: &Query) -> Result<Page, HistorianError> {
        let c = schema::open_reader(&self.path)?;
        run(&c, q, self.page_rows).map_err(|e| HistorianError::db(&self.path, e))
    }
}

const STATS: &[&str] = &[
    "mean_um",
    "raw_2sigma_pct",
    "filtered_2sigma_pct",
    "range_pct",
    "block_traverses",
    "total_2sigma_pct",
    "md_2sigma_pct",
    "cd_2sigma_pct",
    "residual_2sigma_pct",
];

/// Runs one query on an open connection.
pub fn run(c: &Connection, q: &Query, page_rows: usize) -> rusqlite::Result<Page> {
    let max = q.what.page_max(page_rows);
    let limit = q.limit.unwrap_or(max).clamp(1, max);
    let (table, select, mut columns): (&str, String, Vec<&'static str>) = match q.what {
        What::Stats => (
            "traverse",
            format!(
                "run_id, seq, traverse_id, direction, valid, {}, controller, controller_held, \
                 writer_holding, alarm_bits",
                STATS.join(", ")
            ),
            [
                &["run_id", "seq", "traverse_id", "direction", "valid"][..],
                STATS,
                &["controller", "held", "holding", "alarms"],
            ]
            .concat(),
        ),
        What::Profile => (
            "traverse",
            "run_id, seq, traverse_id, direction, valid, left_edge_mm, right_edge_mm, lane_pct, \
             lane_valid, zone_pct"
                .into(),
            if q.zone.is_some() {
                vec![
                    "run_id",
                    "seq",
                    "traverse_id",
                    "direction",
                    "valid",
                    "zone",
                    "zone_pct",
                ]
            } else {
                vec![
                    "run_id",
                    "seq",
                    "traverse_id",
                    "direction",
                    "valid",
                    "left_edge_mm",
                    "right_edge_mm",
                    "lane_pct",
                    "lane_valid",
                    "zone_pct",
                ]
            },
        ),
        What::Setpoints => (
            "traverse",
            "run_id, seq, controller, target_pct, sent_pct, applied_pct, manual_pct, zone_mode, \
             zone_state"
                .into(),
            [
                &["run_id", "seq", "controller"][..],
                if q.zone.is_some() { &["zone"][..] } else { &[] },
                &[
                    "target_pct",
                    "sent_pct",
                    "applied_pct",
                    "manual_pct",
                    "mode",
                    "state",
                ],
            ]
            .concat(),
        ),
        What::Alarms => (
            "alarm",
            "cycle, name, priority, zone, from_state, to_state, cause, peer_uid".into(),
            vec![
                "cycle", "alarm", "priority", "zone", "from", "to", "cause", "peer_uid",
            ],
        ),
        What::Audit => (
            "audit",
            "who, role, change, what, old, new, outcome".into(),
            vec!["who", "role", "change", "what", "old", "new", "outcome"],
        ),
    };
    columns.insert(0, "utc");
    columns.insert(1, "utc_ns");
    let zone_filter = match (q.what, q.zone) {
        (What::Alarms, Some(_)) => " AND zone = :zone",
        _ => "",
    };
    let after = q.after.unwrap_or(Cursor {
        utc_ns: i64::MIN,
        id: i64::MIN,
    });
    let sql = format!(
        "SELECT id, utc_ns, {select} FROM {table}
         WHERE utc_ns >= :from AND utc_ns <= :to{zone_filter}
           AND (utc_ns > :after_t OR (utc_ns = :after_t AND id > :after_id))
         ORDER BY utc_ns, id LIMIT :limit"
    );
    let mut st = c.prepare(&sql)?;
    let from = q.from_utc_ns.min(i64::MAX as u64) as i64;
    let to = q.to_utc_ns.min(i64::MAX as u64) as i64;
    let zone = q.zone.map_or(0, |z| z as i64);
    let lim = limit as i64 + 1;
    let mut named: Vec<(&str, &dyn rusqlite::ToSql)> = vec![
        (":from", &from),
        (":to", &to),
        (":after_t", &after.utc_ns),
        (":after_id", &after.id),
        (":limit", &lim),
    ];
    if !zone_filter.is_empty() {
        named.push((":zone", &zone));
    }
    let mut rows = Vec::new();
    let mut last = None;
    let mut more = false;
    let mut it = st.query(named.as_slice())?;
    while let Some(r) = it.next()? {
        if rows.len() == limit {
            more = true;
            break;
        }
        let id: i64 = r.get(0)?;
        let t: i64 = r.get(1)?;
        last = Some(Cursor { utc_ns: t, id });
        let mut v = vec![json!(super::time::rfc3339(t.max(0) as u64)), json!(t)];
        v.extend(values(q, r)?);
        rows.push(v);
    }
    Ok(Page {
        columns,
        rows,
        next: if more { last } else { None },
    })
}

/// The columns after `id, utc_ns` as JSON values, arrays decoded.
fn values(q: &Query, r: &SqlRow) -> rusqlite::Result<Vec<Value>> {
    let z = q.zone.map(|z| z as usize - 1);
    let f64s = |i: usize| -> rusqlite::Result<Value> {
        let b: Option<Vec<u8>> = r.get(i)?;
        let v = b.and_then(|b| blob::read_f64(&b));
        Ok(match (v, z) {
            (None, _) => Value::Null,
            (Some(v), Some(z)) => v.get(z).map_or(Value::Null, |x| json!(x)),
            (Some(v), None) => json!(v),
        })
    };
    let codes = |i: usize, name: fn(u8) -> &'static str| -> rusqlite::Result<Value> {
        let b: Option<Vec<u8>> = r.get(i)?;
        Ok(match (b, z) {
            (None, _) => Value::Null,
            (Some(b), Some(z)) => b.get(z).map_or(Value::Null, |c| json!(name(*c))),
            (Some(b), None) => json!(b.iter().map(|c| name(*c)).collect::<Vec<_>>()),
        })
    };
    let col = |i: usize| -> rusqlite::Result<Value> {
        Ok(match r.get_ref(i)? {
            rusqlite::types::ValueRef::Null => Value::Null,
            rusqlite::types::ValueRef::Integer(n) => json!(n),
            rusqlite::types::ValueRef::Real(x) => json!(x),
            rusqlite::types::ValueRef::Text(t) => json!(String::from_utf8_lossy(t)),
            rusqlite::types::ValueRef::Blob(_) => Value::Null,
        })
    };
    Ok(match q.what {
        What::Stats => {
            let mut v: Vec<Value> = (2..2 + 5 + STATS.len() + 1)
                .map(col)
                .collect::<Result<_, _>>()?;
            let held: Option<bool> = r.get(2 + 5 + STATS.len() + 1)?;
            let holding: Option<bool> = r.get(2 + 5 + STATS.len() + 2)?;
            let bits: i64 = r.get(2 + 5 + STATS.len() + 3)?;
            v.push(json!(held));
            v.push(json!(holding));
            v.push(json!(crate::alarm::names(bits as u64).collect::<Vec<_>>()));
            v
        }
        What::Profile => {
            let mut v: Vec<Value> = (2..7).map(col).collect::<Result<_, _>>()?;
            if let Some(z) = z {
                v.push(json!(z + 1));
                v.push(f64s(11)?);
            } else {
                v.push(col(7)?);
                v.push(col(8)?);
                let lanes: Vec<u8> = r.get(9)?;
                v.push(json!(blob::read_f32(&lanes)));
                let valid: Vec<u8> = r.get(10)?;
                v.push(json!(valid));
                v.push(f64s(11)?);
            }
            v
        }
        What::Setpoints => {
            let mut v: Vec<Value> = (2..5).map(col).collect::<Result<_, _>>()?;
            if let Some(z) = z {
                v.push(json!(z + 1));
            }
            for i in 5..9 {
                v.push(f64s(i)?);
            }
            v.push(codes(9, mode_name)?);
            v.push(codes(10, state_name)?);
            v
        }
        What::Alarms => (2..10).map(col).collect::<Result<_, _>>()?,
        What::Audit => (2..9).map(col).collect::<Result<_, _>>()?,
    })
}

fn mode_name(c: u8) -> &'static str {
    match ZoneMode::from_code(c) {
        Some(ZoneMode::Manual) => "manual",
        Some(ZoneMode::Auto) => "auto",
        None => "unknown",
    }
}

fn state_name(c: u8) -> &'static str {
    ZoneState::from_code(c).map_or("none", |s| s.name())
}
