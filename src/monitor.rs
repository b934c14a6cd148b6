//! The monitor: a non-cycle thread with its own iceoryx2 node that watches the tasks' outputs,
//! logs alarm transitions and, on request, the timing statistics. It only reads, so it never
//! changes what the cycle does.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::alarm;
use crate::ipc::Ipc;
use crate::shm::{GaugeBatch, LaneProfile, Setpoints, Stats, WriterStatus, topic};

/// Alarm bits of all tasks, as last seen.
#[derive(Debug, Default, Clone, Copy)]
pub struct AlarmView {
    pub bits: [u64; 5],
}

impl AlarmView {
    pub fn all(&self) -> u64 {
        self.bits.iter().fold(0, |a, b| a | b)
    }
}

pub fn spawn(
    line_id: String,
    stats_every: Option<Duration>,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let run = || -> Result<(), crate::ipc::IpcError> {
            let ipc = Ipc::open(&line_id, "monitor")?;
            let g = ipc.subscriber::<GaugeBatch>(topic::GAUGE_BATCH)?;
            let l = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE)?;
            let s = ipc.subscriber::<Setpoints>(topic::SETPOINTS)?;
            let w = ipc.subscriber::<WriterStatus>(topic::WRITER_STATUS)?;
            let st = ipc.subscriber::<Stats>(topic::STATS)?;
            let (mut gb, mut lp, mut sp, mut ws, mut stats) = (
                Box::<GaugeBatch>::default(),
                Box::<LaneProfile>::default(),
                Box::<Setpoints>::default(),
                Box::<WriterStatus>::default(),
                Box::<Stats>::default(),
            );
            let mut view = AlarmView::default();
            let mut last = 0u64;
            let mut last_traverse = 0u64;
            let mut next_stats = Instant::now() + stats_every.unwrap_or(Duration::MAX / 4);
            while !stop.load(Ordering::Relaxed) {
                if g.latest(&mut gb)? > 0 {
                    view.bits[0] = gb.stamp.alarms;
                }
                if l.latest(&mut lp)? > 0 {
                    view.bits[1] = lp.stamp.alarms;
                    if lp.profiles > last_traverse {
                        last_traverse = lp.profiles;
                        tracing::info!(
                            traverse = lp.traverse,
                            valid = lp.valid,
                            raw_2sigma_pct = lp.stats.raw_2sigma_pct,
                            filtered_2sigma_pct = lp.stats.filtered_2sigma_pct,
                            md_2sigma_pct = lp.stats.md_2sigma_pct,
                            cd_2sigma_pct = lp.stats.cd_2sigma_pct,
                            "traverse"
                        );
                    }
                }
                if s.latest(&mut sp)? > 0 {
                    view.bits[2] = sp.stamp.alarms;
                }
                if w.latest(&mut ws)? > 0 {
                    view.bits[3] = ws.stamp.alarms;
                }
                if st.latest(&mut stats)? > 0 {
                    view.bits[4] = stats.stamp.alarms;
                }
                let now = view.all();
                for a in alarm::ALL {
                    if now & a.bit != 0 && last & a.bit == 0 {
                        tracing::warn!(alarm = a.name, "alarm raised");
                    } else if now & a.bit == 0 && last & a.bit != 0 {
                        tracing::info!(alarm = a.name, "alarm cleared");
                    }
                }
                last = now;
                if Instant::now() >= next_stats {
                    next_stats += stats_every.unwrap_or(Duration::MAX / 4);
                    log_stats(&stats);
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            Ok(())
        };
        if let Err(e) = run() {
            tracing::error!(error = %e, "monitor stopped");
        }
    })
}

fn log_stats(s: &Stats) {
    let c = &s.cycle_start_latency;
    tracing::info!(
        cycles = s.cycles,
        overruns = s.overruns,
        consecutive_overruns = s.consecutive_overruns,
        latency_min_us = c.min_us,
        latency_mean_us = c.mean_us,
        latency_p99_us = c.p99_us,
        latency_max_us = c.max_us,
        "cycle timing"
    );
    for id in crate::ids::TaskId::ALL {
        let t = &s.tasks[id.index()];
        tracing::info!(
            task = id.name(),
            runs = t.runs,
            budget_overruns = t.budget_overruns,
            start_p99_us = t.start_latency.p99_us,
            exec_mean_us = t.execution.mean_us,
            exec_p99_us = t.execution.p99_us,
            exec_max_us = t.execution.max_us,
            "task timing"
        );
    }
}
