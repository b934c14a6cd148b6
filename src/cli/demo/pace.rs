//! How the demo follows a run: polling on the wall clock, or, in lockstep, one runtime cycle
//! at a time through the tick block's gate, so it reads every cycle's outputs and its commands
//! take effect at the same cycle in every run.

use std::path::Path;
use std::process::Child;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use filmcd::lockstep::Lockstep;

/// The longest the demo waits for a plant that is still running to create its tick block.
const PLANT_START_LIMIT: Duration = Duration::from_secs(180);

pub enum Pace {
    Wall {
        started: Instant,
        scale: f64,
    },
    Lockstep {
        link: Arc<Lockstep>,
        /// The runtime may run cycles due up to here; they are done when `advance` returns.
        gate_ns: u64,
        scale: f64,
    },
}

impl Pace {
    pub fn wall(scale: f64) -> Self {
        Self::Wall {
            started: Instant::now(),
            scale,
        }
    }

    /// Attaches to the plant's tick block and holds the runtime before its first cycle (call
    /// before the runtime starts). Waits while the plant process runs, up to
    /// [`PLANT_START_LIMIT`]: it builds its line model (and the truth log's response) first.
    pub fn lockstep(path: &Path, scale: f64, plant: &mut Child) -> anyhow::Result<Self> {
        let link = Lockstep::attach_while(path, PLANT_START_LIMIT, || {
            matches!(plant.try_wait(), Ok(None))
        })?;
        link.block().set_gate_ns(0);
        Ok(Self::Lockstep {
            link,
            gate_ns: 0,
            scale,
        })
    }

    /// Lets the run go on: 20 ms of wall time, or the runtime's next cycle. False once the
    /// plant has ended.
    pub fn advance(&mut self, plant: &mut Child) -> anyhow::Result<bool> {
        match self {
            Self::Wall { .. } => {
                std::thread::sleep(Duration::from_millis(20));
                Ok(!matches!(plant.try_wait(), Ok(Some(_))))
            }
            Self::Lockstep { link, gate_ns, .. } => {
                let b = link.block();
                let gate = b.runtime().0;
                *gate_ns = gate;
                b.set_gate_ns(gate);
                link.wake();
                // Progress first: the cycle the runtime finished counts even if the plant has
                // ended since, so the last cycle read is the same in every run.
                link.wait("the runtime's next cycle", || {
                    if b.runtime().0 > gate {
                        return Some(true);
                    }
                    (b.plant_state().is_over() || b.runtime_state().is_over()).then_some(false)
                })
                .map_err(|e| anyhow!("lockstep block {}: {e}", link.path().display()))
            }
        }
    }

    /// Process seconds of the plant so far.
    pub fn now_s(&self) -> f64 {
        match self {
            Self::Wall { started, scale } => started.elapsed().as_secs_f64() * *scale,
            Self::Lockstep { gate_ns, scale, .. } => *gate_ns as f64 * 1e-9 * *scale,
        }
    }
}
