//! Zigzag-to-lane mapping: decoded gauge samples → one CD profile per traverse (thesis §2.8, §4.2.1).
//!
//! [`LaneMapper`] buffers the samples of the open traverse in any order, completes it when a newer
//! traverse starts or an end-of-traverse sample arrives, and then: sorts and de-duplicates by
//! sequence, finds the sheet edges, trims them, removes spikes, bins into M lanes, fills short
//! holes, separates MD from CD (`separate`), filters, maps lanes to zones and updates statistics.
//! Everything is allocated in [`LaneMapper::new`]; pushing samples never allocates. A traverse
//! counter that restarts or jumps is followed after a few consistent traverses (`sequence`).

mod bin;
pub mod config;
mod md;
mod separate;
mod sequence;
pub mod stats;
mod zones;

pub use config::{
    EdgeDetection, EdgeTrim, LaneMapConfig, LaneMapConfigError, LaneMapConfigRaw, ZoneMap,
};
pub use sequence::TraverseGuard;
pub use stats::VariancePartition;
pub use zones::zone_centres;

use crate::wire::gauge::{Direction, GaugeSample, SampleFlags};
use bin::{BinFailure, Binner};
use separate::{SeparationTuning, Separator};
use sequence::Candidate;
use stats::RollingBlock;

/// Why a completed traverse is not usable for control.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TraverseStatus {
    Valid,
    /// Fewer than two on-sheet samples.
    NoSheet,
    /// Edge trim left no width.
    TooNarrow,
    /// More than `invalid_fraction_max` of the lanes had no data after hole filling.
    TooManyInvalidLanes,
}

/// Statistics of one traverse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TraverseStats {
    /// Full-scan mean h̄ of Eq. 4.3, µm.
    pub mean_um: f64,
    /// 2σ of this traverse's CD profile (MD removed, unfiltered), %.
    pub raw_2sigma_pct: f64,
    /// 2σ of the filtered CD profile, %.
    pub filtered_2sigma_pct: f64,
    /// max − min of the filtered CD profile, %.
    pub filtered_range_pct: f64,
    /// MD slope removed from this traverse, % per second.
    pub md_slope_pct_s: f64,
    /// 2σ of the MD level divided out beyond the slope (`md_filter_s`), %.
    pub md_level_2sigma_pct: f64,
    pub valid_lanes: usize,
    pub samples_used: usize,
    pub duplicates_removed: usize,
    pub spikes_removed: usize,
    pub holes_filled: usize,
}

/// The mapper's output for the last completed traverse.
#[derive(Debug, Clone, PartialEq)]
pub struct MappedProfile {
    pub traverse: u32,
    pub direction: Direction,
    pub status: TraverseStatus,
    /// Filtered lane profile, % deviation from the mean (Eq. 4.3), length M. On an invalid
    /// traverse this is the previous filtered profile, unchanged.
    pub lane_pct: Vec<f64>,
    /// This traverse's lane profile before the exponential filter, %.
    pub lane_raw_pct: Vec<f64>,
    /// Lane had data in this traverse (measured or hole-filled).
    pub lane_valid: Vec<bool>,
    /// Filtered zone profile, %, length N.
    pub zone_pct: Vec<f64>,
    pub zone_valid: Vec<bool>,
    /// Detected sheet edges in gauge coordinates, mm (NaN when none were found).
    pub left_edge_mm: f64,
    pub right_edge_mm: f64,
    pub stats: TraverseStats,
    /// Rolling MD/CD/residual partition over the last `stats_block` valid traverses.
    pub partition: Option<VariancePartition>,
}

impl MappedProfile {
    /// Whether the controller may act on this profile.
    pub fn is_valid(&self) -> bool {
        self.status == TraverseStatus::Valid
    }
}

/// Running counts of what the mapper accepted and dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MapperCounters {
    pub samples_buffered: u64,
    /// Samples beyond `max_samples_per_traverse`.
    pub samples_overflowed: u64,
    /// Samples with a repeated sequence number within a traverse.
    pub samples_duplicate: u64,
    /// Samples of a traverse not newer than the last completed one.
    pub samples_stale: u64,
    /// Distinct stale traverse ids seen (duplicate or out-of-order traverses dropped).
    pub traverses_stale: u64,
    pub traverses_completed: u64,
    pub traverses_invalid: u64,
    /// Traverse ids skipped entirely (no sample ever arrived).
    pub traverses_missed: u64,
    /// Samples of a traverse more than `jump_max` ahead of the open (or last) one.
    pub samples_jumped: u64,
    /// Times the mapper adopted a new traverse sequence (a gauge restart or jump).
    pub traverse_resyncs: u64,
    /// Samples of an open traverse of the old sequence, dropped when a new one was adopted.
    pub samples_discarded: u64,
}

/// What [`LaneMapper::push`] did with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushOutcome {
    /// Held for the open traverse.
    Buffered,
    /// A traverse completed; read it with [`LaneMapper::profile`].
    Completed,
    /// Dropped: belongs to a traverse not newer than the last completed one, or too far ahead.
    Stale,
    /// Dropped: the traverse buffer is full.
    Overflow,
}

/// Maps gauge samples to lane and zone profiles; see the module docs.
#[derive(Debug, Clone)]
pub struct LaneMapper {
    cfg: LaneMapConfig,
    buf: Vec<GaugeSample>,
    open: Option<u32>,
    last_completed: Option<u32>,
    last_stale: Option<u32>,
    guard: TraverseGuard,
    candidate: Candidate,
    /// A restart or jump of the traverse counter is suspected or was just followed: true from
    /// the suspicion until a traverse completes in the adopted (or the old) sequence.
    reset_active: bool,
    binner: Binner,
    sep: Separator,
    zones: zones::ZoneWeights,
    block: RollingBlock,
    profile: MappedProfile,
    counters: MapperCounters,
}

impl LaneMapper {
    /// Allocates every buffer for `cfg`; follows the traverse counter with the default guard.
    pub fn new(cfg: &LaneMapConfig) -> Self {
        Self::with_guard(cfg, TraverseGuard::default())
    }

    /// As [`LaneMapper::new`], following the traverse counter with `guard` (its fields are
    /// clamped to at least 1).
    pub fn with_guard(cfg: &LaneMapConfig, guard: TraverseGuard) -> Self {
        let (m, n) = (cfg.lanes, cfg.zones);
        Self {
            buf: Vec::with_capacity(cfg.max_samples_per_traverse),
            open: None,
            last_completed: None,
            last_stale: None,
            guard: TraverseGuard {
                resync_traverses: guard.resync_traverses.max(1),
                jump_max: guard.jump_max.max(1),
            },
            candidate: Candidate::default(),
            reset_active: false,
            binner: Binner::new(cfg),
            sep: Separator::new(m),
            zones: zones::ZoneWeights::new(&cfg.zone_map, m, n),
            block: RollingBlock::new(m, cfg.stats_block),
            profile: MappedProfile {
                traverse: 0,
                direction: Direction::Forward,
                status: TraverseStatus::NoSheet,
                lane_pct: vec![0.0; m],
                lane_raw_pct: vec![0.0; m],
                lane_valid: vec![false; m],
                zone_pct: vec![0.0; n],
                zone_valid: vec![false; n],
                left_edge_mm: f64::NAN,
                right_edge_mm: f64::NAN,
                stats: TraverseStats::default(),
                partition: None,
            },
            counters: MapperCounters::default(),
            cfg: cfg.clone(),
        }
    }

    /// The last completed traverse (meaningless until the first [`PushOutcome::Completed`]).
    pub fn profile(&self) -> &MappedProfile {
        &self.profile
    }

    pub fn counters(&self) -> &MapperCounters {
        &self.counters
    }

    pub fn config(&self) -> &LaneMapConfig {
        &self.cfg
    }

    /// Whether the traverse counter restarted or jumped and the mapper is following it: from
    /// the suspicion (dropped samples spanning consecutive traverses) until a traverse
    /// completes after the new sequence was adopted. The `gauge-traverse-reset` condition.
    pub fn traverse_reset_active(&self) -> bool {
        self.reset_active
    }

    /// Offers one decoded sample.
    pub fn push(&mut self, s: &GaugeSample) -> PushOutcome {
        if self.last_completed.is_some_and(|last| s.traverse <= last) {
            self.counters.samples_stale += 1;
            if self.last_stale != Some(s.traverse) {
                self.last_stale = Some(s.traverse);
                self.counters.traverses_stale += 1;
            }
            return self.out_of_sequence(s.traverse);
        }
        let reference = self.open.or(self.last_completed);
        if reference.is_some_and(|r| s.traverse.saturating_sub(r) > self.guard.jump_max) {
            self.counters.samples_jumped += 1;
            return self.out_of_sequence(s.traverse);
        }
        let mut outcome = PushOutcome::Buffered;
        match self.open {
            Some(open) if s.traverse > open => {
                self.complete();
                outcome = PushOutcome::Completed;
                self.open = Some(s.traverse);
                self.candidate.clear();
            }
            // An older traverse than the open one, but newer than the last completed: it lost
            // the race; dropping it keeps the open traverse intact.
            Some(open) if s.traverse < open => {
                self.counters.samples_stale += 1;
                return self.out_of_sequence(s.traverse);
            }
            Some(_) => {}
            None => {
                self.open = Some(s.traverse);
                self.candidate.clear();
            }
        }
        if self.buf.len() < self.cfg.max_samples_per_traverse {
            self.buf.push(*s);
            self.counters.samples_buffered += 1;
        } else {
            self.counters.samples_overflowed += 1;
            if outcome == PushOutcome::Buffered {
                outcome = PushOutcome::Overflow;
            }
        }
        if s.flags.contains(SampleFlags::END_OF_TRAVERSE) {
            self.complete();
            outcome = PushOutcome::Completed;
        }
        outcome
    }

    /// A dropped sample: offered to the candidate sequence, which is adopted once consistent.
    fn out_of_sequence(&mut self, traverse: u32) -> PushOutcome {
        if self.candidate.offer(traverse, &self.guard) {
            self.resynchronise();
        } else if self.candidate.suspected() {
            self.reset_active = true;
        }
        PushOutcome::Stale
    }

    /// Adopts the candidate sequence. Its newest traverse counts as completed: its first
    /// samples were dropped, and a partial traverse would map the sheet onto the wrong lanes.
    /// The open traverse of the old sequence is dropped with its samples.
    fn resynchronise(&mut self) {
        self.counters.samples_discarded += self.buf.len() as u64;
        self.buf.clear();
        self.open = None;
        self.last_completed = self.candidate.newest();
        self.last_stale = None;
        self.candidate.clear();
        self.sep.break_sequence();
        self.counters.traverse_resyncs += 1;
        self.reset_active = true;
    }

    /// Completes the open traverse now (e.g. on a receive timeout). Returns whether one was open.
    pub fn flush(&mut self) -> bool {
        let was_open = self.open.is_some();
        if was_open {
            self.complete();
        }
        was_open
    }

    fn complete(&mut self) {
        let Some(traverse) = self.open.take() else {
            return;
        };
        if let Some(last) = self.last_completed {
            self.counters.traverses_missed +=
                u64::from(traverse.saturating_sub(last).saturating_sub(1));
        }
        self.last_completed = Some(traverse);
        self.counters.traverses_completed += 1;
        self.reset_active = false;
        // Total order on every field: the result does not depend on arrival order.
        self.buf.sort_unstable_by(|a, b| {
            (
                a.seq,
                a.timestamp_us,
                a.cd_mm.to_bits(),
                a.value_um.to_bits(),
                a.flags,
                a.direction,
            )
                .cmp(&(
                    b.seq,
                    b.timestamp_us,
                    b.cd_mm.to_bits(),
                    b.value_um.to_bits(),
                    b.flags,
                    b.direction,
                ))
        });
        let before = self.buf.len();
        self.buf.dedup_by_key(|s| s.seq);
        let duplicates = before - self.buf.len();
        self.counters.samples_duplicate += duplicates as u64;
        let direction = self.buf.first().map_or(Direction::Forward, |s| s.direction);
        let status = self.map_traverse(traverse, direction, duplicates);
        self.buf.clear();
        if status != TraverseStatus::Valid {
            self.counters.traverses_invalid += 1;
            self.sep.break_sequence();
        }
    }

    fn map_traverse(
        &mut self,
        traverse: u32,
        direction: Direction,
        duplicates: usize,
    ) -> TraverseStatus {
        let p = &mut self.profile;
        p.traverse = traverse;
        p.direction = direction;
        p.stats = TraverseStats {
            duplicates_removed: duplicates,
            ..TraverseStats::default()
        };
        let binned = match self.binner.bin(&self.cfg, &self.buf) {
            Ok(b) => b,
            Err(fail) => {
                p.status = match fail {
                    BinFailure::NoSheet => TraverseStatus::NoSheet,
                    BinFailure::TooNarrow => TraverseStatus::TooNarrow,
                };
                p.left_edge_mm = f64::NAN;
                p.right_edge_mm = f64::NAN;
                p.lane_valid.fill(false);
                return p.status;
            }
        };
        p.left_edge_mm = binned.left_edge_mm;
        p.right_edge_mm = binned.right_edge_mm;
        p.lane_valid.copy_from_slice(&self.binner.lane_ok);
        let valid_lanes = self.binner.lane_ok.iter().filter(|&&b| b).count();
        p.stats.valid_lanes = valid_lanes;
        p.stats.samples_used = binned.samples_used;
        p.stats.spikes_removed = binned.spikes_removed;
        p.stats.holes_filled = binned.holes_filled;
        let invalid_fraction = 1.0 - valid_lanes as f64 / self.cfg.lanes as f64;
        if invalid_fraction > self.cfg.invalid_fraction_max {
            p.status = TraverseStatus::TooManyInvalidLanes;
            return p.status;
        }
        let b = &self.binner;
        let Some(sep) = self.sep.update(
            traverse,
            direction,
            &b.lane_um,
            &b.lane_t,
            &b.lane_ok,
            &SeparationTuning {
                filter_alpha: self.cfg.filter_alpha,
                tilt_alpha: self.cfg.tilt_alpha,
                md_filter_s: self.cfg.md_filter_s,
                md_persist_alpha: self.cfg.md_persist_alpha,
            },
        ) else {
            p.status = TraverseStatus::NoSheet;
            return p.status;
        };
        p.status = TraverseStatus::Valid;
        p.lane_raw_pct.copy_from_slice(&self.sep.raw_pct);
        p.lane_pct.copy_from_slice(&self.sep.filtered_pct);
        self.zones.apply(
            &p.lane_pct,
            &p.lane_valid,
            &mut p.zone_pct,
            &mut p.zone_valid,
        );
        let (raw2s, _) = stats::two_sigma_and_range(&p.lane_raw_pct, &p.lane_valid);
        let (filt2s, range) = stats::two_sigma_and_range(&p.lane_pct, &p.lane_valid);
        p.stats.mean_um = sep.mean_um;
        p.stats.md_slope_pct_s = sep.md_slope_pct_s;
        p.stats.md_level_2sigma_pct = sep.md_level_2sigma_pct;
        p.stats.raw_2sigma_pct = raw2s;
        p.stats.filtered_2sigma_pct = filt2s;
        p.stats.filtered_range_pct = range;
        self.block.push(&b.lane_um, &b.lane_ok);
        p.partition = self.block.partition();
        p.status
    }
}
