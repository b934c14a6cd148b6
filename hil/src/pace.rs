//! How far the plant's loop is behind wall time: at `time.scale` × wall time each tick is due at
//! `start + k · tick`; a plant that cannot step that fast (an overloaded host, a time scale too
//! high for the line model) falls behind, and its process time then runs slower than the
//! runtime's. The plant logs it and writes it to its status file (`--status-file`), which the
//! demo's summary reports.

use std::path::PathBuf;
use std::time::Duration;

pub use filmcd_core::truth::PlantTiming;

/// Lag past which the plant counts a tick as late and warns: scheduling noise on a busy host
/// stays below it.
pub const LATE: Duration = Duration::from_millis(50);
/// Fewest wall seconds between two warnings, so a plant that stays behind does not flood its log.
const WARN_EVERY: Duration = Duration::from_secs(10);

/// Tracks the lag tick by tick and keeps the status file current.
pub struct Pace {
    pub timing: PlantTiming,
    status_file: Option<PathBuf>,
    last_warn: Option<Duration>,
    last_write: Option<Duration>,
}

impl Pace {
    pub fn new(status_file: Option<PathBuf>) -> Self {
        Self {
            timing: PlantTiming::default(),
            status_file,
            last_warn: None,
            last_write: None,
        }
    }

    /// One tick: `lag` is how far past its due time it ends, `elapsed` the wall time since start.
    pub fn on_tick(&mut self, lag: Duration, elapsed: Duration, process_s: f64) {
        let t = &mut self.timing;
        t.ticks += 1;
        t.process_s = process_s;
        t.lag_ms = lag.as_secs_f64() * 1e3;
        t.max_lag_ms = t.max_lag_ms.max(t.lag_ms);
        if lag > LATE {
            t.late_ticks += 1;
            if self
                .last_warn
                .is_none_or(|w| elapsed.saturating_sub(w) >= WARN_EVERY)
            {
                self.last_warn = Some(elapsed);
                tracing::warn!(
                    lag_ms = t.lag_ms,
                    late_ticks = t.late_ticks,
                    ticks = t.ticks,
                    "plant behind wall time: it cannot step at this time scale on this host"
                );
            }
        }
        if self
            .last_write
            .is_none_or(|w| elapsed.saturating_sub(w) >= Duration::from_secs(1))
        {
            self.last_write = Some(elapsed);
            self.write();
        }
    }

    /// Writes the status file (atomically: a reader never sees half of it).
    pub fn write(&self) {
        let Some(path) = &self.status_file else {
            return;
        };
        let tmp = path.with_extension("tmp");
        let text = match serde_json::to_string(&self.timing) {
            Ok(t) => t,
            Err(_) => return,
        };
        if std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, path))
            .is_err()
        {
            tracing::warn!(path = %path.display(), "cannot write the plant's status file");
        }
    }

    /// At the end of the run: the status file's last state and a summary in the log.
    pub fn finish(&self) {
        self.write();
        let t = &self.timing;
        if t.fell_behind() {
            tracing::warn!(
                late_ticks = t.late_ticks,
                ticks = t.ticks,
                max_lag_ms = t.max_lag_ms,
                "plant fell behind wall time during the run"
            );
        } else {
            tracing::info!(
                ticks = t.ticks,
                max_lag_ms = t.max_lag_ms,
                "plant kept wall time"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lags_beyond_the_threshold_count_as_late_and_the_maximum_is_kept() {
        let mut p = Pace::new(None);
        p.on_tick(Duration::from_millis(1), Duration::from_millis(2), 0.1);
        assert!(!p.timing.fell_behind());
        p.on_tick(Duration::from_millis(120), Duration::from_millis(200), 0.2);
        p.on_tick(Duration::from_millis(30), Duration::from_millis(300), 0.3);
        assert_eq!(p.timing.late_ticks, 1);
        assert_eq!(p.timing.ticks, 3);
        assert!((p.timing.max_lag_ms - 120.0).abs() < 1e-9);
        assert!((p.timing.lag_ms - 30.0).abs() < 1e-9);
        assert!(p.timing.fell_behind());
    }

    #[test]
    fn the_status_file_holds_the_timing() {
        let dir = std::env::temp_dir().join(format!("filmcd-pace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("plant-status.json");
        let mut p = Pace::new(Some(path.clone()));
        p.on_tick(Duration::from_millis(80), Duration::ZERO, 1.5);
        p.finish();
        let back: PlantTiming =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(back, p.timing);
    }
}
