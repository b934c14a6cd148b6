//! The fault monitor's traverse rule, one for the runtime (on the controller worker) and for
//! `filmcd fdd` offline.
//!
//! - **Differences**: the monitor takes Δy(k) = y(k) − y(k−1) and Δu(k) = u(k) − u(k−1), not
//!   y and u. The model (Eq. 5.1) has no term for the line's CD disturbance, which is nearly
//!   constant from traverse to traverse: in y it gives every residual an offset that depends on
//!   the disturbance (and so on the line's state), in Δy it cancels. The model is linear, so
//!   the same generators apply to the differences: the residual becomes r(k) − r(k−1).
//! - **Window**: the parity window holds consecutive traverses only, so a traverse that was not
//!   taken (invalid, skipped, refused) starts it afresh; residuals are ready again s + 2
//!   traverses later (one more for the first difference).
//!
//! Allocation-free after construction.

use filmcd_core::fdd::{FddDesign, FddMonitor, Residuals};

pub struct TraverseMonitor {
    monitor: FddMonitor,
    last_profiles: Option<u64>,
    /// The previous traverse's profile and setpoints (valid when `have_previous`).
    y_prev: Vec<f64>,
    u_prev: Vec<f64>,
    have_previous: bool,
    /// Δy + y₀ and Δu + u₀: the monitor takes its offsets off again.
    dy: Vec<f64>,
    du: Vec<f64>,
    y0: Vec<f64>,
    u0: Vec<f64>,
}

impl TraverseMonitor {
    pub fn new(design: &FddDesign) -> Self {
        let (lanes, zones) = (design.lanes(), design.zones());
        Self {
            monitor: FddMonitor::new(design),
            last_profiles: None,
            y_prev: vec![0.0; lanes],
            u_prev: vec![0.0; zones],
            have_previous: false,
            dy: vec![0.0; lanes],
            du: vec![0.0; zones],
            y0: design.output_offset().to_vec(),
            u0: design.input_offset().to_vec(),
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
        if lane_pct.len() != self.y_prev.len()
            || applied_pct.len() != self.u_prev.len()
            || !lane_pct.iter().chain(applied_pct).all(|v| v.is_finite())
        {
            self.refuse();
            return None;
        }
        if self.last_profiles.is_none_or(|p| p + 1 != profiles) {
            self.monitor.reset();
            self.have_previous = false;
        }
        self.last_profiles = Some(profiles);
        let first = !self.have_previous;
        difference(lane_pct, &mut self.y_prev, &self.y0, &mut self.dy);
        difference(applied_pct, &mut self.u_prev, &self.u0, &mut self.du);
        self.have_previous = true;
        if first {
            // Nothing to difference against yet: the window starts with the next traverse.
            return Some(self.monitor.residuals());
        }
        if self.monitor.step(&self.dy, &self.du).is_err() {
            self.refuse();
            return None;
        }
        Some(self.monitor.residuals())
    }

    /// The window restarts with the next traverse.
    fn refuse(&mut self) {
        self.last_profiles = None;
        self.have_previous = false;
    }
}

/// out = now − previous + offset, and previous = now.
fn difference(now: &[f64], previous: &mut [f64], offset: &[f64], out: &mut [f64]) {
    for (((o, p), &x), &x0) in out.iter_mut().zip(previous.iter_mut()).zip(now).zip(offset) {
        *o = x - *p + x0;
        *p = x;
    }
}
