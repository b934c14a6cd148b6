//! `filmcd export`: the traverses of a time window as one Parquet file (Snappy), one row per
//! traverse, the profiles and per-zone arrays as fixed-size lists (docs/historian.md "Export").
//! Rows are read and written a row group at a time, so memory stays bounded by the group.

use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{
    BooleanBuilder, Float64Builder, Int64Builder, StringBuilder, TimestampNanosecondBuilder,
    UInt8Builder,
};
use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, RecordBatch, UInt8Array,
};
use arrow_schema::{DataType, Field, Schema, TimeUnit};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::{HistorianError, blob, schema};

/// Traverses per row group.
const GROUP_ROWS: usize = 1024;

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    pub rows: u64,
    pub lanes: usize,
    pub zones: usize,
}

fn err(e: impl std::fmt::Display) -> HistorianError {
    HistorianError::Export(e.to_string())
}

const SCALARS: &[&str] = &[
    "left_edge_mm",
    "right_edge_mm",
    "mean_um",
    "raw_2sigma_pct",
    "filtered_2sigma_pct",
    "range_pct",
    "total_2sigma_pct",
    "md_2sigma_pct",
    "cd_2sigma_pct",
    "residual_2sigma_pct",
];
const ZONE_ARRAYS: &[&str] = &[
    "zone_pct",
    "target_pct",
    "sent_pct",
    "applied_pct",
    "manual_pct",
];

fn list(item: DataType, n: usize, nullable: bool) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", item, nullable)), n as i32)
}

fn schema_for(lanes: usize, zones: usize) -> Schema {
    let mut f = vec![
        Field::new(
            "utc",
            DataType::Timestamp(TimeUnit::Nanosecond, Some("UTC".into())),
            false,
        ),
        Field::new("run_id", DataType::Int64, false),
        Field::new("seq", DataType::Int64, false),
        Field::new("traverse_id", DataType::Int64, false),
        Field::new("direction", DataType::UInt8, false),
        Field::new("valid", DataType::Boolean, false),
    ];
    f.extend(
        SCALARS
            .iter()
            .map(|n| Field::new(*n, DataType::Float64, false)),
    );
    f.push(Field::new("controller", DataType::Utf8, true));
    f.push(Field::new(
        "lane_pct",
        list(DataType::Float32, lanes, false),
        false,
    ));
    f.push(Field::new(
        "lane_valid",
        list(DataType::UInt8, lanes, false),
        false,
    ));
    for (i, n) in ZONE_ARRAYS.iter().enumerate() {
        // The zone profile is always there; the controller's and writer's arrays only once
        // they have started.
        f.push(Field::new(*n, list(DataType::Float64, zones, false), i > 0));
    }
    f.push(Field::new(
        "zone_mode",
        list(DataType::UInt8, zones, false),
        true,
    ));
    Schema::new(f)
}

/// Exports the traverses with `from ≤ utc ≤ to` from `db` into `out`. Every traverse of the
/// window must have the same lane and zone counts (one line configuration); a window across a
/// reconfiguration is refused with the times to split it at.
pub fn export(db: &Path, from_ns: u64, to_ns: u64, out: &Path) -> Result<Exported, HistorianError> {
    let c = schema::open_reader(db)?;
    let (from, to) = (
        from_ns.min(i64::MAX as u64) as i64,
        to_ns.min(i64::MAX as u64) as i64,
    );
    let shapes: Vec<(i64, i64, i64, i64)> = c
        .prepare(
            "SELECT lanes, zones, min(utc_ns), max(utc_ns) FROM traverse
             WHERE utc_ns >= ?1 AND utc_ns <= ?2 GROUP BY lanes, zones",
        )
        .and_then(|mut s| {
            s.query_map([from, to], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))
            })?
            .collect()
        })
        .map_err(|e| HistorianError::db(db, e))?;
    if shapes.len() > 1 {
        let list: Vec<String> = shapes
            .iter()
            .map(|(l, z, a, b)| {
                format!(
                    "{l} lanes × {z} zones from {} to {}",
                    super::time::rfc3339(*a as u64),
                    super::time::rfc3339(*b as u64)
                )
            })
            .collect();
        return Err(err(format!(
            "the window holds traverses of more than one line shape ({}); export each with --from/--to",
            list.join("; ")
        )));
    }
    let (lanes, zones) = shapes
        .first()
        .map_or((0, 0), |s| (s.0 as usize, s.1 as usize));
    let schema = Arc::new(schema_for(lanes, zones));
    let file = std::fs::File::create(out).map_err(|e| err(format!("{}: {e}", out.display())))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_max_row_group_row_count(Some(GROUP_ROWS))
        .build();
    let mut w = ArrowWriter::try_new(file, schema.clone(), Some(props)).map_err(err)?;
    let mut st = c
        .prepare(
            "SELECT utc_ns, run_id, seq, traverse_id, direction, valid, left_edge_mm, right_edge_mm,
                mean_um, raw_2sigma_pct, filtered_2sigma_pct, range_pct, total_2sigma_pct,
                md_2sigma_pct, cd_2sigma_pct, residual_2sigma_pct, controller, lane_pct,
                lane_valid, zone_pct, target_pct, sent_pct, applied_pct, manual_pct, zone_mode
             FROM traverse WHERE utc_ns >= ?1 AND utc_ns <= ?2 ORDER BY utc_ns, id",
        )
        .map_err(|e| HistorianError::db(db, e))?;
    let mut rows = st
        .query([from, to])
        .map_err(|e| HistorianError::db(db, e))?;
    let mut group = Group::new(lanes, zones);
    let mut total = 0u64;
    while let Some(r) = rows.next().map_err(|e| HistorianError::db(db, e))? {
        group.push(r).map_err(|e| HistorianError::db(db, e))?;
        total += 1;
        if group.len == GROUP_ROWS {
            w.write(&group.finish(&schema)?).map_err(err)?;
        }
    }
    if group.len > 0 || total == 0 {
        w.write(&group.finish(&schema)?).map_err(err)?;
    }
    w.close().map_err(err)?;
    Ok(Exported {
        rows: total,
        lanes,
        zones,
    })
}

/// One row group being built.
struct Group {
    lanes: usize,
    zones: usize,
    len: usize,
    utc: TimestampNanosecondBuilder,
    ints: [Int64Builder; 3],
    direction: UInt8Builder,
    valid: BooleanBuilder,
    scalars: Vec<Float64Builder>,
    controller: StringBuilder,
    lane_pct: Vec<f32>,
    lane_valid: Vec<u8>,
    zone_arrays: Vec<(Vec<f64>, Vec<bool>)>,
    zone_mode: (Vec<u8>, Vec<bool>),
}

impl Group {
    fn new(lanes: usize, zones: usize) -> Self {
        Self {
            lanes,
            zones,
            len: 0,
            utc: TimestampNanosecondBuilder::new().with_timezone("UTC"),
            ints: [
                Int64Builder::new(),
                Int64Builder::new(),
                Int64Builder::new(),
            ],
            direction: UInt8Builder::new(),
            valid: BooleanBuilder::new(),
            scalars: SCALARS.iter().map(|_| Float64Builder::new()).collect(),
            controller: StringBuilder::new(),
            lane_pct: Vec::new(),
            lane_valid: Vec::new(),
            zone_arrays: ZONE_ARRAYS
                .iter()
                .map(|_| (Vec::new(), Vec::new()))
                .collect(),
            zone_mode: (Vec::new(), Vec::new()),
        }
    }

    fn push(&mut self, r: &rusqlite::Row) -> rusqlite::Result<()> {
        self.utc.append_value(r.get(0)?);
        for (i, b) in self.ints.iter_mut().enumerate() {
            b.append_value(r.get(1 + i)?);
        }
        self.direction.append_value(r.get(4)?);
        self.valid.append_value(r.get(5)?);
        for (i, b) in self.scalars.iter_mut().enumerate() {
            b.append_value(r.get(6 + i)?);
        }
        self.controller
            .append_option(r.get::<_, Option<String>>(16)?);
        let lanes: Vec<u8> = r.get(17)?;
        let mut lp = blob::read_f32(&lanes).unwrap_or_default();
        lp.resize(self.lanes, f32::NAN);
        self.lane_pct.extend(lp);
        let mut lv: Vec<u8> = r.get(18)?;
        lv.resize(self.lanes, 0);
        self.lane_valid.extend(lv);
        let zones = self.zones;
        for (i, (vals, present)) in self.zone_arrays.iter_mut().enumerate() {
            let b: Option<Vec<u8>> = r.get(19 + i)?;
            let v = b
                .and_then(|b| blob::read_f64(&b))
                .filter(|v| v.len() == zones);
            present.push(v.is_some());
            vals.extend(v.unwrap_or_else(|| vec![0.0; zones]));
        }
        let m: Option<Vec<u8>> = r.get(24)?;
        let m = m.filter(|m| m.len() == zones);
        self.zone_mode.1.push(m.is_some());
        self.zone_mode.0.extend(m.unwrap_or_else(|| vec![0; zones]));
        self.len += 1;
        Ok(())
    }

    fn finish(&mut self, schema: &Arc<Schema>) -> Result<RecordBatch, HistorianError> {
        let fixed = |item: DataType, n: usize, values: ArrayRef, present: Option<Vec<bool>>| {
            let nulls = present
                .filter(|p| p.iter().any(|x| !x))
                .map(arrow_buffer::NullBuffer::from);
            FixedSizeListArray::try_new(
                Arc::new(Field::new("item", item, false)),
                n as i32,
                values,
                nulls,
            )
            .map(|a| Arc::new(a) as ArrayRef)
            .map_err(err)
        };
        let mut cols: Vec<ArrayRef> = vec![
            Arc::new(self.utc.finish()),
            Arc::new(self.ints[0].finish()),
            Arc::new(self.ints[1].finish()),
            Arc::new(self.ints[2].finish()),
            Arc::new(self.direction.finish()),
            Arc::new(self.valid.finish()),
        ];
        for b in &mut self.scalars {
            cols.push(Arc::new(b.finish()));
        }
        cols.push(Arc::new(self.controller.finish()));
        let lp = std::mem::take(&mut self.lane_pct);
        cols.push(fixed(
            DataType::Float32,
            self.lanes,
            Arc::new(Float32Array::from(lp)),
            None,
        )?);
        let lv = std::mem::take(&mut self.lane_valid);
        cols.push(fixed(
            DataType::UInt8,
            self.lanes,
            Arc::new(UInt8Array::from(lv)),
            None,
        )?);
        for (vals, present) in &mut self.zone_arrays {
            let v = Arc::new(Float64Array::from(std::mem::take(vals)));
            cols.push(fixed(
                DataType::Float64,
                self.zones,
                v,
                Some(std::mem::take(present)),
            )?);
        }
        let m = Arc::new(UInt8Array::from(std::mem::take(&mut self.zone_mode.0)));
        cols.push(fixed(
            DataType::UInt8,
            self.zones,
            m,
            Some(std::mem::take(&mut self.zone_mode.1)),
        )?);
        self.len = 0;
        RecordBatch::try_new(schema.clone(), cols).map_err(err)
    }
}
