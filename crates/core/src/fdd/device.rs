//! Device diagnostics beside the model-based ones: what each heater reports against what it
//! was sent. Two per-zone conditions, each standing only after it has held for a configured
//! number of cycles (a heater's rate limit and its output's lag make every step a short
//! mismatch):
//! - **readback**: the applied setpoint off the sent one, or the output off the applied
//!   setpoint, by more than a deadband — or the heater's own "does not follow" status bit;
//! - **saturated**: the output within a band of 0 % or 100 %, where the bolt has no authority
//!   left in one direction.
//!
//! Counts cycles only (no clock), allocates only in [`DeviceMonitor::new`].

/// Bit of [`DeviceMonitor::flags`]: the heater does not follow what it was sent.
pub const READBACK: u8 = 0x01;
/// Bit of [`DeviceMonitor::flags`]: the heater's output sits at 0 % or 100 %.
pub const SATURATED: u8 = 0x02;

/// Validated settings (`[writer]` keys `readback_deadband_pct`, `readback_alarm_ms`,
/// `saturation_band_pct`, `saturated_alarm_ms`, converted to cycles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceLimits {
    pub deadband_pct: f64,
    pub readback_after_cycles: u64,
    pub saturation_band_pct: f64,
    pub saturated_after_cycles: u64,
}

/// What the writer knows of one zone's heater this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeaterReading {
    /// The setpoint last sent, %.
    pub sent_pct: f64,
    /// The heater's applied setpoint and output as last reported; `None` before the first
    /// status.
    pub applied_pct: Option<f64>,
    pub output_pct: Option<f64>,
    /// The status frame's "does not follow its setpoint" bit.
    pub stuck_bit: bool,
    /// The node answers and has no standing emergency: only then is its report current (an
    /// unavailable zone has its own alarm, and its last report is stale).
    pub trusted: bool,
}

/// Per-zone debouncing of the two conditions.
#[derive(Debug, Clone)]
pub struct DeviceMonitor {
    limits: DeviceLimits,
    readback_since: Vec<Option<u64>>,
    saturated_since: Vec<Option<u64>>,
    flags: Vec<u8>,
}

impl DeviceMonitor {
    pub fn new(zones: usize, limits: DeviceLimits) -> Self {
        Self {
            limits,
            readback_since: vec![None; zones],
            saturated_since: vec![None; zones],
            flags: vec![0; zones],
        }
    }

    pub fn limits(&self) -> &DeviceLimits {
        &self.limits
    }

    /// Steps zone `z` at `cycle`; returns its flags ([`READBACK`], [`SATURATED`]). Zones past
    /// the monitor's size return 0.
    pub fn step(&mut self, cycle: u64, z: usize, r: &HeaterReading) -> u8 {
        let (Some(rb), Some(sat), Some(flags)) = (
            self.readback_since.get_mut(z),
            self.saturated_since.get_mut(z),
            self.flags.get_mut(z),
        ) else {
            return 0;
        };
        let l = &self.limits;
        let (off, at_limit) = match (r.trusted, r.applied_pct, r.output_pct) {
            (true, Some(applied), Some(output)) => {
                // NaN compares false everywhere: a NaN report counts as off, never as fine.
                let within = |a: f64, b: f64| (a - b).abs() <= l.deadband_pct;
                let off = r.stuck_bit || !within(applied, r.sent_pct) || !within(output, applied);
                let band = l.saturation_band_pct;
                (off, output <= band || output >= 100.0 - band)
            }
            _ => (false, false),
        };
        let readback = debounce(rb, off, cycle, l.readback_after_cycles);
        let saturated = debounce(sat, at_limit, cycle, l.saturated_after_cycles);
        *flags = if readback { READBACK } else { 0 } | if saturated { SATURATED } else { 0 };
        *flags
    }

    /// Zone `z`'s flags as of its last step.
    pub fn flags(&self, z: usize) -> u8 {
        self.flags.get(z).copied().unwrap_or(0)
    }
}

/// True once `cond` has held from `*since` for at least `after` cycles; resets when it lapses.
fn debounce(since: &mut Option<u64>, cond: bool, cycle: u64, after: u64) -> bool {
    if !cond {
        *since = None;
        return false;
    }
    let start = *since.get_or_insert(cycle);
    cycle.saturating_sub(start) >= after
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: DeviceLimits = DeviceLimits {
        deadband_pct: 2.0,
        readback_after_cycles: 10,
        saturation_band_pct: 0.5,
        saturated_after_cycles: 20,
    };

    fn reading(sent: f64, applied: f64, output: f64) -> HeaterReading {
        HeaterReading {
            sent_pct: sent,
            applied_pct: Some(applied),
            output_pct: Some(output),
            stuck_bit: false,
            trusted: true,
        }
    }

    fn run(m: &mut DeviceMonitor, from: u64, cycles: u64, r: HeaterReading) -> u8 {
        (from..from + cycles).fold(0, |_, c| m.step(c, 0, &r))
    }

    #[test]
    fn a_heater_that_follows_raises_nothing() {
        let mut m = DeviceMonitor::new(1, LIMITS);
        assert_eq!(run(&mut m, 0, 100, reading(50.0, 49.0, 50.5)), 0);
    }

    #[test]
    fn applied_off_the_sent_setpoint_flags_readback_only_after_the_configured_cycles() {
        let mut m = DeviceMonitor::new(1, LIMITS);
        let stuck = reading(60.0, 50.0, 50.0);
        assert_eq!(run(&mut m, 0, 10, stuck), 0, "within the debounce time");
        assert_eq!(m.step(10, 0, &stuck), READBACK);
        // A short return within the deadband restarts the count.
        assert_eq!(m.step(11, 0, &reading(50.0, 50.0, 50.0)), 0);
        assert_eq!(run(&mut m, 12, 10, stuck), 0);
    }

    #[test]
    fn an_output_that_does_not_follow_its_applied_setpoint_flags_readback() {
        let mut m = DeviceMonitor::new(1, LIMITS);
        assert_eq!(run(&mut m, 0, 11, reading(60.0, 60.0, 40.0)), READBACK);
    }

    #[test]
    fn the_heaters_own_stuck_bit_flags_readback() {
        let mut m = DeviceMonitor::new(1, LIMITS);
        let r = HeaterReading {
            stuck_bit: true,
            ..reading(50.0, 50.0, 50.0)
        };
        assert_eq!(run(&mut m, 0, 11, r), READBACK);
    }

    #[test]
    fn an_output_at_either_end_flags_saturated_after_its_own_time() {
        for output in [100.0, 99.7, 0.0, 0.3] {
            let mut m = DeviceMonitor::new(1, LIMITS);
            let r = reading(output, output, output);
            assert_eq!(run(&mut m, 0, 20, r), 0, "output {output}");
            assert_eq!(m.step(20, 0, &r), SATURATED, "output {output}");
        }
        let mut m = DeviceMonitor::new(1, LIMITS);
        assert_eq!(run(&mut m, 0, 100, reading(99.0, 99.0, 99.0)), 0);
    }

    #[test]
    fn an_untrusted_or_silent_heater_is_not_judged_and_its_counts_restart() {
        let mut m = DeviceMonitor::new(1, LIMITS);
        let bad = reading(60.0, 50.0, 100.0);
        assert_eq!(run(&mut m, 0, 5, bad), 0);
        let stale = HeaterReading {
            trusted: false,
            ..bad
        };
        assert_eq!(run(&mut m, 5, 50, stale), 0);
        let none = HeaterReading {
            applied_pct: None,
            output_pct: None,
            ..bad
        };
        assert_eq!(run(&mut m, 55, 50, none), 0);
        assert_eq!(run(&mut m, 105, 10, bad), 0, "counting afresh");
        assert_eq!(m.step(115, 0, &bad), READBACK);
    }

    #[test]
    fn nan_in_a_report_counts_as_off() {
        let mut m = DeviceMonitor::new(1, LIMITS);
        assert_eq!(run(&mut m, 0, 11, reading(50.0, f64::NAN, 50.0)), READBACK);
        let mut m = DeviceMonitor::new(1, LIMITS);
        assert_eq!(run(&mut m, 0, 11, reading(f64::NAN, 50.0, 50.0)), READBACK);
    }

    #[test]
    fn zones_past_the_monitor_return_nothing() {
        let mut m = DeviceMonitor::new(2, LIMITS);
        assert_eq!(m.step(0, 5, &reading(60.0, 0.0, 0.0)), 0);
        assert_eq!(m.flags(5), 0);
    }
}
