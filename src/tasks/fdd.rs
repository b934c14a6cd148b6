//! The fault monitor's traverse rule, one for the runtime (on the controller worker) and for
//! `filmcd fdd` offline: the parity window holds consecutive traverses only, so a traverse that
//! was not taken (invalid, skipped, refused) starts the window afresh, and residuals are ready
//! again s + 1 traverses later. Allocation-free after construction.

use filmcd_core::fdd::{FddDesign, FddMonitor, Residuals, Target};

pub struct TraverseMonitor {
    monitor: FddMonitor,
    last_profiles: Option<u64>,
}

impl TraverseMonitor {
    pub fn new(design: &FddDesign) -> Self {
        Self {
            monitor: FddMonitor::new(design),
            last_profiles: None,
        }
    }

    /// Takes the traverse numbered `profiles` (the lane map's count): residuals when it could
    /// be evaluated, `None` when its values were refused (the window restarts).
    pub fn take(
        &mut self,
        profiles: u64,
        lane_pct: &[f64],
        applied_pct: &[f64],
    ) -> Option<&Residuals> {
        if self.last_profiles.is_none_or(|p| p + 1 != profiles) {
            self.monitor.reset();
        }
        self.last_profiles = Some(profiles);
        match self.monitor.step(lane_pct, applied_pct) {
            Ok(r) => Some(r),
            Err(_) => {
                self.last_profiles = None;
                None
            }
        }
    }
}

/// The fault a set of residuals names (§6.4): `Some(None)` the gauge, `Some(Some(zone))` a bolt.
pub fn diagnosis(r: &Residuals) -> Option<Option<usize>> {
    match r.isolated? {
        Target::Gauge => Some(None),
        Target::Bolt(z) => Some(Some(z)),
    }
}
