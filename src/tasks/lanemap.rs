//! The lane-map task: feeds each cycle's gauge samples to the zigzag-to-lane mapper and
//! publishes the latest mapped profile every cycle (`profiles` tells when a new one arrived).

use filmcd_core::lanemap::{LaneMapConfig, LaneMapper, PushOutcome};
use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};

use crate::alarm;
use crate::ids::TaskId;
use crate::ipc::{Pub, Sub};
use crate::scheduler::{CycleContext, Task};
use crate::shm::{GaugeBatch, LaneProfile, ShmGaugeSample, Stamp};

pub struct LaneMapTask {
    mapper: LaneMapper,
    input: Sub<GaugeBatch>,
    out: Pub<LaneProfile>,
    batch: Box<GaugeBatch>,
    msg: Box<LaneProfile>,
    /// Alarm bits forwarded from the ingest task (gauge-stale).
    upstream_alarms: u64,
    /// Cycles in a row without a batch from the ingest task.
    starved: u32,
}

/// Cycles without input before `lane-map-input-lost`: an ingest task in another process may
/// miss a cycle now and then without it meaning anything.
const STARVED_CYCLES: u32 = 10;

impl LaneMapTask {
    pub fn new(cfg: &LaneMapConfig, input: Sub<GaugeBatch>, out: Pub<LaneProfile>) -> Self {
        let mut msg = Box::<LaneProfile>::default();
        msg.lanes = cfg.lanes as u32;
        msg.zones = cfg.zones as u32;
        Self {
            mapper: LaneMapper::new(cfg),
            input,
            out,
            batch: Box::default(),
            msg,
            upstream_alarms: 0,
            starved: 0,
        }
    }

    /// `utc`: of the cycle that completed the traverse.
    fn copy_profile(&mut self, utc: u64) {
        let p = self.mapper.profile();
        let m = &mut *self.msg;
        m.traverse = p.traverse as u64;
        m.profiles += 1;
        m.completed_utc_ns = utc;
        m.valid = p.is_valid() as u8;
        m.direction = (p.direction == Direction::Reverse) as u8;
        m.left_edge_mm = p.left_edge_mm;
        m.right_edge_mm = p.right_edge_mm;
        let (lanes, zones) = (m.lanes as usize, m.zones as usize);
        m.lane_pct[..lanes].copy_from_slice(&p.lane_pct);
        for (d, &v) in m.lane_valid[..lanes].iter_mut().zip(&p.lane_valid) {
            *d = v as u8;
        }
        m.zone_pct[..zones].copy_from_slice(&p.zone_pct);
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
        let mut got = 0;
        while self.input.latest_one(&mut self.batch).unwrap_or(false) {
            got += 1;
            self.upstream_alarms = self.batch.stamp.alarms;
            for i in 0..self.batch.count as usize {
                let s = from_shm(&self.batch.samples[i]);
                if self.mapper.push(&s) == PushOutcome::Completed {
                    self.copy_profile(cx.utc);
                }
            }
        }
        let mut alarms = self.upstream_alarms;
        self.starved = if got == 0 {
            self.starved.saturating_add(1)
        } else {
            0
        };
        if self.starved > STARVED_CYCLES {
            alarms |= alarm::LANE_MAP_INPUT_LOST.bit;
        }
        if self.msg.profiles > 0 && self.msg.valid == 0 {
            alarms |= alarm::PROFILE_INVALID.bit;
        }
        self.msg.stamp = Stamp {
            cycle: cx.cycle,
            alarms,
        };
        let _ = self.out.publish(&self.msg);
    }
}
