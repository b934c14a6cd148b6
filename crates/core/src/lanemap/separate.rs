//! MD/CD separation of a zigzag scan and the exponential profile filter.
//!
//! The head crosses the sheet while the sheet moves, so lane j of traverse k is measured at its
//! own time t_kj (thesis §2.8: the measurements form a zigzag). Thickness is modelled as
//! h(j, t) = c_j + md(t): a CD profile plus an MD variation that depends on time only. Per traverse:
//!
//! 1. p_j = (h_j − h̄)/h̄ · 100, the % deviation from the full-scan mean (thesis Eq. 4.3); this
//!    removes md at the traverse's mean time.
//! 2. σ = least-squares slope of p against τ_j = t_j − t̄ (%/s). It is the MD slope s plus the CD
//!    tilt seen through the scan direction: σ = s + dir·g, where g is the CD tilt expressed per
//!    second of scan. One traverse cannot split the two.
//! 3. Consecutive traverse means give a lagged but CD-free MD slope d = Δh̄/(h̄ Δt̄). Because the
//!    direction alternates, dir·(σ − d) = g + dir·(s − d): the lag error flips sign every traverse
//!    while the CD tilt does not, so a slow filter (pole `tilt_alpha`) over these observations
//!    learns g and averages the lag error away.
//! 4. ŝ = σ − dir·ĝ is this traverse's own MD slope without lag; y_j = p_j − ŝ·τ_j is its CD
//!    profile. A pure MD drift is removed exactly; a static CD tilt is kept exactly.
//!
//! Both filters start as running averages (pole min(α, (n−1)/n)) so the first profile does not
//! linger with weight αⁿ.

use super::md::MdLevel;
use crate::wire::gauge::Direction;

/// Tilt innovations beyond this many running mean sizes are clipped.
const TILT_CLIP: f64 = 4.0;
/// Pole of the running mean size of the tilt innovations.
const TILT_DEV_POLE: f64 = 0.9;
/// Smallest innovation scale, %/s of scan: 0.001 %/s is a 0.02 % tilt over a 20 s scan.
const TILT_DEV_FLOOR: f64 = 1e-3;

/// Tuning of the separation and the profile filter (from `[lanemap]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SeparationTuning {
    pub filter_alpha: f64,
    pub tilt_alpha: f64,
    /// σ of the MD-level low-pass in time, s; 0 = straight-line MD removal only.
    pub md_filter_s: f64,
    pub md_persist_alpha: f64,
}

#[derive(Debug, Clone)]
pub(crate) struct Separator {
    /// (traverse, mean µm, mean time s) of the last valid traverse.
    prev: Option<(u32, f64, f64)>,
    tilt: f64,
    tilt_n: u32,
    /// Running mean |innovation| of the tilt observations, %/s (robust scale for clipping).
    tilt_dev: f64,
    filt_n: u32,
    /// This traverse's CD profile, % (MD removed, unfiltered).
    pub raw_pct: Vec<f64>,
    /// Exponentially filtered CD profile, %.
    pub filtered_pct: Vec<f64>,
    tau: Vec<f64>,
    md: MdLevel,
}

/// Per-traverse quantities the separation found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Separated {
    pub mean_um: f64,
    /// MD slope removed from this traverse, %/s.
    pub md_slope_pct_s: f64,
    /// 2σ of the MD level divided out beyond the slope (`md`), %; 0 when off.
    pub md_level_2sigma_pct: f64,
}

impl Separator {
    pub(crate) fn new(lanes: usize) -> Self {
        Self {
            prev: None,
            tilt: 0.0,
            tilt_n: 0,
            tilt_dev: 0.0,
            filt_n: 0,
            raw_pct: vec![0.0; lanes],
            filtered_pct: vec![0.0; lanes],
            tau: vec![0.0; lanes],
            md: MdLevel::new(lanes),
        }
    }

    /// Huber-clips a tilt innovation at `TILT_CLIP`× its running mean size. A kink in the MD
    /// (a new speed or mass-flow knot) between two traverses makes the lagged slope d wrong for
    /// one or two observations, by far more than usual; clipped, it cannot throw the tilt off,
    /// while a real tilt change (consistent innovations) still gets through as the scale adapts.
    fn clip_tilt_innovation(&mut self, innovation: f64) -> f64 {
        if self.tilt_n <= 2 {
            self.tilt_dev = innovation.abs().max(TILT_DEV_FLOOR);
            return innovation;
        }
        let lim = TILT_CLIP * self.tilt_dev;
        let clipped = innovation.clamp(-lim, lim);
        self.tilt_dev = (TILT_DEV_POLE * self.tilt_dev + (1.0 - TILT_DEV_POLE) * clipped.abs())
            .max(TILT_DEV_FLOOR);
        clipped
    }

    /// Forget the previous traverse (after an invalid or missing one) without losing the filters.
    pub(crate) fn break_sequence(&mut self) {
        self.prev = None;
    }

    pub(crate) fn update(
        &mut self,
        traverse: u32,
        dir: Direction,
        lane_um: &[f64],
        lane_t: &[f64],
        lane_ok: &[bool],
        tuning: &SeparationTuning,
    ) -> Option<Separated> {
        let (filter_alpha, tilt_alpha) = (tuning.filter_alpha, tuning.tilt_alpha);
        let (mut n, mut hsum, mut tsum) = (0usize, 0.0, 0.0);
        for ((&h, &t), _) in lane_um
            .iter()
            .zip(lane_t)
            .zip(lane_ok)
            .filter(|(_, ok)| **ok)
        {
            n += 1;
            hsum += h;
            tsum += t;
        }
        if n < 2 {
            return None;
        }
        let mean = hsum / n as f64;
        let t_mean = tsum / n as f64;
        if !(mean > 0.0 && mean.is_finite()) {
            return None;
        }
        let (mut stp, mut stt) = (0.0, 0.0);
        for j in 0..lane_um.len() {
            if lane_ok[j] {
                let p = (lane_um[j] - mean) / mean * 100.0;
                let tau = lane_t[j] - t_mean;
                self.raw_pct[j] = p;
                self.tau[j] = tau;
                stp += tau * p;
                stt += tau * tau;
            } else {
                self.raw_pct[j] = 0.0;
                self.tau[j] = 0.0;
            }
        }
        let sigma = if stt > 0.0 { stp / stt } else { 0.0 };
        let sign = dir.sign();
        if let Some((k, m_prev, t_prev)) = self.prev {
            let dt = t_mean - t_prev;
            if traverse == k.wrapping_add(1) && dt > 0.0 {
                let d = (mean - m_prev) / mean * 100.0 / dt;
                self.tilt_n = self.tilt_n.saturating_add(1);
                let a = tilt_alpha.min(f64::from(self.tilt_n - 1) / f64::from(self.tilt_n));
                let innovation = sign * (sigma - d) - self.tilt;
                self.tilt += (1.0 - a) * self.clip_tilt_innovation(innovation);
            }
        }
        let md_slope = if self.tilt_n > 0 {
            sigma - sign * self.tilt
        } else {
            0.0
        };
        for ((raw, &tau), _) in self
            .raw_pct
            .iter_mut()
            .zip(&self.tau)
            .zip(lane_ok)
            .filter(|(_, ok)| **ok)
        {
            *raw -= md_slope * tau;
        }
        let md_level_2sigma_pct = if tuning.md_filter_s > 0.0 {
            self.md.remove(
                &mut self.raw_pct,
                lane_t,
                lane_ok,
                tuning.md_filter_s,
                tuning.md_persist_alpha,
            )
        } else {
            0.0
        };
        self.filt_n = self.filt_n.saturating_add(1);
        let a = filter_alpha.min(f64::from(self.filt_n - 1) / f64::from(self.filt_n));
        for ((raw, filt), _) in self
            .raw_pct
            .iter()
            .zip(&mut self.filtered_pct)
            .zip(lane_ok)
            .filter(|(_, ok)| **ok)
        {
            *filt = a * *filt + (1.0 - a) * *raw;
        }
        self.prev = Some((traverse, mean, t_mean));
        Some(Separated {
            mean_um: mean,
            md_slope_pct_s: md_slope,
            md_level_2sigma_pct,
        })
    }
}
