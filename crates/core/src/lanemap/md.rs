//! MD/CD separation beyond a straight line: the MD level along one traverse, estimated against
//! the CD estimate and divided out (thesis §2.8: the zigzag mixes MD into the CD profile).
//!
//! `separate` removes the traverse mean and the MD slope. What is left of the MD variation inside
//! a traverse (its curvature, a fast-nip speed knot, a mass-flow change) aliases into the profile
//! as a CD shape that changes every traverse, and a controller chases it. Model, per lane j of
//! traverse k measured at time t_j: `y_j = c_j + m(t_j) + noise`, c the CD profile and m the MD
//! level left after the slope step.
//!
//! 1. S_j = Gaussian low-pass of y in time (σ = `md_filter_s`; the head moves at constant speed,
//!    so it is also a low-pass across the lanes): S = LP(c) + m, the smooth part of the traverse;
//!    y − S is the short-wavelength CD profile (plus noise), which MD cannot reach;
//! 2. one traverse cannot tell the smooth CD part LP(c) from m, but LP(c) repeats at the same
//!    lanes traverse after traverse while m does not (it is random in time, and the scan direction
//!    alternates). ĉ_s, the CD estimate of the smooth part, is the per-lane average of S over the
//!    previous traverses: ĉ_s ← a·ĉ_s + (1 − a)·S (pole a = `md_persist_alpha`);
//! 3. the MD level is m̂_j = (S_j − ĉ_s,j)/(1 + ĉ_s,j), i.e. y/(1 + ĉ) low-passed in time, and it
//!    is divided out: y'_j = (1 + y_j)/(1 + m̂_j) − 1 (fractions), re-centred to zero mean over
//!    the valid lanes (Eq. 4.3).
//!
//! ĉ_s is built from the measurements alone, never from the separated output, so there is no
//! loop inside the lane map. A CD change of long wavelength reaches the profile through a filter
//! of pole a, one of short wavelength at once; MD that is not repeated at the same lanes is
//! removed. Buffers are sized in `new`; nothing allocates per traverse.

/// Gaussian kernel cut-off, in σ.
const KERNEL_SIGMAS: f64 = 3.0;

#[derive(Debug, Clone)]
pub(crate) struct MdLevel {
    /// S: the traverse low-passed in time, fraction.
    level: Vec<f64>,
    /// ĉ_s: per-lane average of S over the previous traverses, fraction.
    cd_smooth: Vec<f64>,
    cd_smooth_n: u32,
    /// Work buffer: the profile in fractions.
    frac: Vec<f64>,
}

impl MdLevel {
    pub(crate) fn new(lanes: usize) -> Self {
        Self {
            level: vec![0.0; lanes],
            cd_smooth: vec![0.0; lanes],
            cd_smooth_n: 0,
            frac: vec![0.0; lanes],
        }
    }

    /// Divides the MD level out of `profile_pct` (in place, valid lanes only). `lane_t` must be
    /// monotone in the lane index (one scan). Returns the 2σ of the MD level removed, %.
    pub(crate) fn remove(
        &mut self,
        profile_pct: &mut [f64],
        lane_t: &[f64],
        lane_ok: &[bool],
        filter_s: f64,
        persist_alpha: f64,
    ) -> f64 {
        let m = profile_pct.len();
        for j in 0..m {
            self.frac[j] = if lane_ok[j] {
                profile_pct[j] / 100.0
            } else {
                0.0
            };
        }
        self.low_pass(lane_t, lane_ok, filter_s);
        let first = self.cd_smooth_n == 0;
        self.cd_smooth_n = self.cd_smooth_n.saturating_add(1);
        // A running average at the start, as the profile filter does.
        let n = f64::from(self.cd_smooth_n);
        let a = persist_alpha.min((n - 1.0) / n);
        let (mut sum, mut sum2, mut count) = (0.0, 0.0, 0usize);
        for j in (0..m).filter(|&j| lane_ok[j]) {
            let c = if first {
                self.level[j]
            } else {
                self.cd_smooth[j]
            };
            let md = (self.level[j] - c) / (1.0 + c);
            let y = ((1.0 + self.frac[j]) / (1.0 + md) - 1.0) * 100.0;
            // A non-finite result (a lane near −100 %) leaves the lane as it was.
            if y.is_finite() {
                profile_pct[j] = y;
                sum2 += md * md;
            }
            self.cd_smooth[j] = if first {
                self.level[j]
            } else {
                a * self.cd_smooth[j] + (1.0 - a) * self.level[j]
            };
            sum += profile_pct[j];
            count += 1;
        }
        if count == 0 {
            return 0.0;
        }
        let mean = sum / count as f64;
        for j in (0..m).filter(|&j| lane_ok[j]) {
            profile_pct[j] -= mean;
        }
        2.0 * (sum2 / count as f64).sqrt() * 100.0
    }

    /// Gaussian low-pass in time of `frac` into `level` over the valid lanes. Lane times are
    /// monotone in the index, so the kernel window is a contiguous run of lanes.
    fn low_pass(&mut self, lane_t: &[f64], lane_ok: &[bool], sigma_s: f64) {
        let m = self.frac.len();
        let reach = KERNEL_SIGMAS * sigma_s;
        let inv = 1.0 / (2.0 * sigma_s * sigma_s);
        let (mut lo, mut hi) = (0usize, 0usize);
        for j in 0..m {
            if !lane_ok[j] {
                self.level[j] = 0.0;
                continue;
            }
            let tj = lane_t[j];
            // Move the window [lo, hi) to the lanes within `reach` of t_j (t monotone in j).
            while lo < j && (!lane_ok[lo] || (lane_t[lo] - tj).abs() > reach) {
                lo += 1;
            }
            hi = hi.max(j);
            while hi < m && (!lane_ok[hi] || (lane_t[hi] - tj).abs() <= reach) {
                hi += 1;
            }
            let (mut sw, mut swr) = (0.0, 0.0);
            for i in lo..hi {
                if lane_ok[i] {
                    let dt = lane_t[i] - tj;
                    let w = (-dt * dt * inv).exp();
                    sw += w;
                    swr += w * self.frac[i];
                }
            }
            self.level[j] = if sw > 0.0 { swr / sw } else { 0.0 };
        }
    }
}
