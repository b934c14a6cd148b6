//! The lane-map task: feeds each cycle's gauge samples to the zigzag-to-lane mapper and
//! publishes the latest mapped profile every cycle (`profiles` tells when a new one arrived).
//! It raises `gauge-traverse-reset` while the mapper follows a restarted or jumped traverse
//! counter, and `no-new-traverse` when samples keep coming but no traverse completes.

use filmcd_core::lanemap::{LaneMapConfig, LaneMapper, PushOutcome, TraverseGuard};
use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};

use crate::alarm;
use crate::ids::TaskId;
use crate::ipc::{Pub, Sub};
use crate::scheduler::{CycleContext, Task};
use crate::shm::{GaugeBatch, LaneProfile, ShmGaugeSample, ShmProfileStats, Stamp};

pub struct LaneMapTask {
    mapper: LaneMapper,
    input: Sub<GaugeBatch>,
    out: Pub<LaneProfile>,
    /// Raises `publish-failed` while this task's publishes keep failing.
    publish_watch: crate::ipc::PublishWatch,
    lanes: u32,
    zones: u32,
    /// The published profile's fields besides its arrays, which are written from the mapper's
    /// profile straight into each cycle's loaned chunk.
    head: ProfileHead,
    /// Alarm bits forwarded from the ingest task (gauge-stale).
    upstream_alarms: u64,
    /// Cycles in a row without a batch from the ingest task.
    starved: u32,
    progress: TraverseProgress,
}

/// What the last completed traverse put in the published profile, apart from the lane and zone
/// arrays (the mapper's profile holds those until the next completion).
#[derive(Debug, Clone, Copy, Default)]
struct ProfileHead {
    traverse: u64,
    profiles: u64,
    completed_utc_ns: u64,
    valid: u8,
    direction: u8,
    left_edge_mm: f64,
    right_edge_mm: f64,
    stats: ShmProfileStats,
}

/// What the lane-map task is told besides the mapper's own configuration.
#[derive(Debug, Clone, Copy)]
pub struct LaneMapSettings {
    pub guard: TraverseGuard,
    /// Cycles with samples but no completed traverse before `no-new-traverse`.
    pub no_traverse_after: u64,
}

/// Cycles without input before `lane-map-input-lost`: an ingest task in another process may
/// miss a cycle now and then without it meaning anything.
const STARVED_CYCLES: u32 = 10;

/// `no-new-traverse`: no traverse completed within `after` cycles of the first sample taken
/// since the last completion. Counted in cycles, so a replay raises it alike; it waits for
/// samples, so a gauge that sends nothing is `gauge-stale` alone.
#[derive(Debug, Clone, Copy)]
pub struct TraverseProgress {
    after: u64,
    /// Cycle of the first sample since the last completed traverse.
    first_sample: Option<u64>,
}

impl TraverseProgress {
    pub fn new(after: u64) -> Self {
        Self {
            after,
            first_sample: None,
        }
    }

    /// This cycle's samples and completions; true while the alarm stands.
    pub fn on_cycle(&mut self, cycle: u64, samples: u32, completed: bool) -> bool {
        if completed {
            self.first_sample = None;
        } else if samples > 0 {
            self.first_sample.get_or_insert(cycle);
        }
        self.first_sample
            .is_some_and(|c| cycle.saturating_sub(c) > self.after)
    }
}

impl LaneMapTask {
    pub fn new(
        cfg: &LaneMapConfig,
        settings: LaneMapSettings,
        input: Sub<GaugeBatch>,
        out: Pub<LaneProfile>,
    ) -> Self {
        Self {
            mapper: LaneMapper::with_guard(cfg, settings.guard),
            input,
            out,
            publish_watch: Default::default(),
            lanes: cfg.lanes as u32,
            zones: cfg.zones as u32,
            head: ProfileHead::default(),
            upstream_alarms: 0,
            starved: 0,
            progress: TraverseProgress::new(settings.no_traverse_after),
        }
    }

    /// A traverse completed; `utc`: of the cycle that completed it.
    fn on_completed(&mut self, utc: u64) {
        let p = self.mapper.profile();
        let m = &mut self.head;
        m.traverse = p.traverse as u64;
        m.profiles += 1;
        m.completed_utc_ns = utc;
        m.valid = p.is_valid() as u8;
        m.direction = (p.direction == Direction::Reverse) as u8;
        m.left_edge_mm = p.left_edge_mm;
        m.right_edge_mm = p.right_edge_mm;
        let s = &p.stats;
        m.stats.mean_um = s.mean_um;
        m.stats.raw_2sigma_pct = s.raw_2sigma_pct;
        m.stats.filtered_2sigma_pct = s.filtered_2sigma_pct;
        m.stats.range_pct = s.filtered_range_pct;
        if let Some(part) = &p.partition {
            m.stats.block_traverses = part.traverses as u64;
            m.stats.total_2sigma_pct = part.total_2sigma_pct;
            m.stats.md_2sigma_pct = part.md_2sigma_pct;
            m.stats.cd_2sigma_pct = part.cd_2sigma_pct;
            m.stats.residual_2sigma_pct = part.residual_2sigma_pct;
        }
    }

    /// The profile into a zeroed chunk. The mapper's profile changes only when a traverse
    /// completes, so its arrays are those of the last completed traverse; before the first
    /// they stay zero.
    fn write_profile(&self, m: &mut LaneProfile, stamp: Stamp) {
        let h = &self.head;
        m.stamp = stamp;
        m.traverse = h.traverse;
        m.profiles = h.profiles;
        m.completed_utc_ns = h.completed_utc_ns;
        m.lanes = self.lanes;
        m.zones = self.zones;
        m.valid = h.valid;
        m.direction = h.direction;
        m.left_edge_mm = h.left_edge_mm;
        m.right_edge_mm = h.right_edge_mm;
        m.stats = h.stats;
        if h.profiles == 0 {
            return;
        }
        let p = self.mapper.profile();
        let (lanes, zones) = (self.lanes as usize, self.zones as usize);
        m.lane_pct[..lanes].copy_from_slice(&p.lane_pct);
        for (d, &v) in m.lane_valid[..lanes].iter_mut().zip(&p.lane_valid) {
            *d = v as u8;
        }
        m.zone_pct[..zones].copy_from_slice(&p.zone_pct);
    }
}

fn from_shm(s: &ShmGaugeSample) -> GaugeSample {
    GaugeSample {
        traverse: s.traverse,
        direction: if s.direction != 0 {
            Direction::Reverse
        } else {
            Direction::Forward
        },
        seq: s.seq,
        cd_mm: s.cd_mm,
        timestamp_us: s.t_us,
        value_um: s.value_um,
        flags: SampleFlags::from_bits(s.flags as u8).unwrap_or(SampleFlags::GAUGE_FAULT),
    }
}

impl Task for LaneMapTask {
    fn id(&self) -> TaskId {
        TaskId::LaneMap
    }

    fn run(&mut self, cx: &CycleContext) {
        let (mut got, mut samples, mut completed) = (0, 0, false);
        // Each batch is read where it lies in shared memory.
        while let Ok(Some(batch)) = self.input.next() {
            got += 1;
            self.upstream_alarms = batch.stamp.alarms;
            samples += batch.count;
            for s in batch.samples.iter().take(batch.count as usize) {
                if self.mapper.push(&from_shm(s)) == PushOutcome::Completed {
                    self.on_completed(cx.utc);
                    completed = true;
                }
            }
        }
        let mut alarms = self.upstream_alarms;
        if self.mapper.traverse_reset_active() {
            alarms |= alarm::GAUGE_TRAVERSE_RESET.bit;
        }
        // A gauge gone silent is gauge-stale's alone.
        let stale = self.upstream_alarms & alarm::GAUGE_STALE.bit != 0;
        if self.progress.on_cycle(cx.cycle, samples, completed) && !stale {
            alarms |= alarm::NO_NEW_TRAVERSE.bit;
        }
        self.starved = if got == 0 {
            self.starved.saturating_add(1)
        } else {
            0
        };
        if self.starved > STARVED_CYCLES {
            alarms |= alarm::LANE_MAP_INPUT_LOST.bit;
        }
        if self.head.profiles > 0 && self.head.valid == 0 {
            alarms |= alarm::PROFILE_INVALID.bit;
        }
        let failures = self.out.failures();
        if self.publish_watch.failing(cx.cycle, failures) {
            alarms |= alarm::PUBLISH_FAILED.bit;
        }
        let stamp = Stamp {
            cycle: cx.cycle,
            alarms,
            publish_errors: failures,
        };
        // A failed loan or send is counted by the publisher; the profile is republished every
        // cycle, so the next one carries it and the count.
        if let Ok(mut m) = self.out.loan() {
            self.write_profile(&mut m, stamp);
            let _ = m.send();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::TraverseProgress;

    #[test]
    fn no_new_traverse_needs_samples_without_a_completion_past_the_timeout() {
        let mut p = TraverseProgress::new(10);
        assert!(!p.on_cycle(0, 0, false), "nothing yet");
        assert!(!p.on_cycle(5, 30, false));
        assert!(
            !p.on_cycle(15, 30, false),
            "10 cycles since the first sample"
        );
        assert!(p.on_cycle(16, 30, false));
        assert!(p.on_cycle(17, 0, false), "stands between batches");
        assert!(!p.on_cycle(18, 30, true), "a completed traverse clears it");
        assert!(
            !p.on_cycle(40, 0, false),
            "no samples since: gauge-stale's case"
        );
        assert!(
            !p.on_cycle(41, 5, false),
            "the timer starts at the first sample"
        );
        assert!(p.on_cycle(52, 5, false));
    }
}
