//! Scanning-gauge emulator (thesis §2.8): a head traversing the moving sheet in a zigzag.
//!
//! The head runs from `margin_mm` left of the sheet to `margin_mm` right of it at `speed_m_s`,
//! dwells at the end, and comes back. It samples at `sample_rate_hz`, averaging the thickness
//! over its spot. Positions are in the gauge frame: 0 is the left end of travel, so the sheet
//! occupies [margin, margin + width]. The sheet under the head at time t is `thickness_um(cd, t)`:
//! MD variation is a function of t. Samples whose spot centre is off the sheet are flagged
//! no-sheet; the last sample of each traverse carries the end-of-traverse flag.

use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use thiserror::Error;

/// The sheet the gauge measures (defined with the line models).
pub use crate::line::SheetProfile;

/// `[gauge]` of the plant config, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaugeEmulatorConfigRaw {
    pub speed_m_s: f64,
    pub margin_mm: f64,
    pub dwell_s: f64,
    pub sample_rate_hz: f64,
    pub spot_mm: f64,
    /// Measurement noise, 2σ in % of the local thickness.
    pub noise_2sigma_pct: f64,
}

impl Default for GaugeEmulatorConfigRaw {
    fn default() -> Self {
        Self {
            speed_m_s: 0.25,
            margin_mm: 100.0,
            dwell_s: 1.0,
            sample_rate_hz: 200.0,
            spot_mm: 5.0,
            noise_2sigma_pct: 0.2,
        }
    }
}

/// Validated emulator configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaugeEmulatorConfig {
    pub speed_m_s: f64,
    pub margin_mm: f64,
    pub dwell_s: f64,
    pub sample_rate_hz: f64,
    pub spot_mm: f64,
    pub noise_2sigma_pct: f64,
}

/// A `[gauge]` value that failed validation.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{key}: {reason}")]
pub struct GaugeConfigError {
    pub key: String,
    pub reason: String,
}

fn check(
    key: &str,
    v: f64,
    lo: f64,
    hi: f64,
    strict_lo: bool,
    what: &str,
) -> Result<f64, GaugeConfigError> {
    let ok = v.is_finite() && v <= hi && if strict_lo { v > lo } else { v >= lo };
    if ok {
        Ok(v)
    } else {
        Err(GaugeConfigError {
            key: format!("gauge.{key}"),
            reason: format!("must be {what}, got {v}"),
        })
    }
}

impl GaugeEmulatorConfig {
    pub fn from_raw(r: &GaugeEmulatorConfigRaw) -> Result<Self, GaugeConfigError> {
        Ok(Self {
            speed_m_s: check(
                "speed_m_s",
                r.speed_m_s,
                0.0,
                10.0,
                true,
                "a positive number up to 10",
            )?,
            margin_mm: check(
                "margin_mm",
                r.margin_mm,
                0.0,
                10_000.0,
                false,
                "a length in 0..=10000",
            )?,
            dwell_s: check("dwell_s", r.dwell_s, 0.0, 600.0, false, "a time in 0..=600")?,
            sample_rate_hz: check(
                "sample_rate_hz",
                r.sample_rate_hz,
                0.0,
                100_000.0,
                true,
                "a positive rate up to 100000",
            )?,
            spot_mm: check(
                "spot_mm",
                r.spot_mm,
                0.0,
                1000.0,
                false,
                "a length in 0..=1000",
            )?,
            noise_2sigma_pct: check(
                "noise_2sigma_pct",
                r.noise_2sigma_pct,
                0.0,
                50.0,
                false,
                "a percentage in 0..=50",
            )?,
        })
    }
}

impl Default for GaugeEmulatorConfig {
    fn default() -> Self {
        match Self::from_raw(&GaugeEmulatorConfigRaw::default()) {
            Ok(c) => c,
            Err(e) => unreachable!("default gauge config is invalid: {e}"),
        }
    }
}

/// Points across the spot averaged per sample.
const SPOT_POINTS: usize = 5;

/// The emulated gauge head; see the module docs.
#[derive(Debug, Clone)]
pub struct GaugeEmulator {
    cfg: GaugeEmulatorConfig,
    rng: ChaCha8Rng,
    next_sample: u64,
    traverse: u32,
    traverse_start_s: f64,
    /// Travel (mm) of the open traverse, fixed at its start from the sheet width.
    travel_mm: f64,
    width_mm: f64,
    seq: u32,
    bias_pct: f64,
    scan_gap: bool,
    /// No sheet under the head (a sheet break): samples flagged no-sheet.
    no_sheet: bool,
    /// A restart of the traverse counter is due at the next traverse.
    restart_pending: bool,
}

impl GaugeEmulator {
    pub fn new(cfg: &GaugeEmulatorConfig, seed: u64) -> Self {
        Self {
            cfg: *cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            next_sample: 0,
            traverse: 0,
            traverse_start_s: 0.0,
            travel_mm: f64::NAN,
            width_mm: f64::NAN,
            seq: 0,
            bias_pct: 0.0,
            scan_gap: false,
            no_sheet: false,
            restart_pending: false,
        }
    }

    /// The gauge reboots (fault injection): from the next traverse its counter starts again
    /// at 0 or 1, whichever keeps the head's direction (even ids run forward).
    pub fn restart_traverse_counter(&mut self) {
        self.restart_pending = true;
    }

    /// Gauge calibration bias, % of reading (fault injection).
    pub fn set_bias_pct(&mut self, b: f64) {
        self.bias_pct = if b.is_finite() {
            b.clamp(-50.0, 50.0)
        } else {
            0.0
        };
    }

    /// While active no samples are emitted (the head keeps moving).
    pub fn set_scan_gap(&mut self, active: bool) {
        self.scan_gap = active;
    }

    /// While active the head scans on but finds no sheet (a sheet break).
    pub fn set_no_sheet(&mut self, active: bool) {
        self.no_sheet = active;
    }

    /// Time of one traverse without dwell for a sheet of `width_mm`, s.
    pub fn traverse_time_s(&self, width_mm: f64) -> f64 {
        (width_mm + 2.0 * self.cfg.margin_mm) / (self.cfg.speed_m_s * 1000.0)
    }

    /// Sheet edges in gauge coordinates, mm.
    pub fn sheet_edges_mm(&self, width_mm: f64) -> (f64, f64) {
        (self.cfg.margin_mm, self.cfg.margin_mm + width_mm)
    }

    /// Emits every sample due up to `t_s` (s since the emulator's time zero) into `out`.
    pub fn advance(&mut self, t_s: f64, sheet: &dyn SheetProfile, out: &mut Vec<GaugeSample>) {
        let dt = 1.0 / self.cfg.sample_rate_hz;
        let v = self.cfg.speed_m_s * 1000.0;
        loop {
            let t = self.next_sample as f64 * dt;
            // Also stops on a NaN target time.
            if !matches!(t.partial_cmp(&t_s), Some(Ordering::Less | Ordering::Equal)) {
                return;
            }
            if self.travel_mm.is_nan() {
                self.start_traverse(0.0, sheet);
            }
            // Move to the traverse this sample falls in (possibly past several while idle).
            while t >= self.traverse_start_s + self.travel_mm / v + self.cfg.dwell_s {
                let next = self.traverse_start_s + self.travel_mm / v + self.cfg.dwell_s;
                self.traverse = self.traverse.wrapping_add(1);
                if std::mem::take(&mut self.restart_pending) {
                    self.traverse %= 2;
                }
                self.start_traverse(next, sheet);
            }
            self.next_sample += 1;
            let run = (t - self.traverse_start_s) * v;
            if run > self.travel_mm {
                continue; // dwelling at the turnaround
            }
            let last = run + v * dt > self.travel_mm;
            let seq = self.seq;
            self.seq = self.seq.wrapping_add(1);
            if self.scan_gap {
                continue;
            }
            let direction = if self.traverse.is_multiple_of(2) {
                Direction::Forward
            } else {
                Direction::Reverse
            };
            let frame_pos = match direction {
                Direction::Forward => run,
                Direction::Reverse => self.travel_mm - run,
            };
            out.push(self.measure(sheet, frame_pos, t, direction, seq, last));
        }
    }

    fn start_traverse(&mut self, start_s: f64, sheet: &dyn SheetProfile) {
        let w = sheet.width_mm();
        self.width_mm = if w.is_finite() && w > 0.0 { w } else { 0.0 };
        self.travel_mm = self.width_mm + 2.0 * self.cfg.margin_mm;
        self.traverse_start_s = start_s;
        self.seq = 0;
    }

    fn measure(
        &mut self,
        sheet: &dyn SheetProfile,
        frame_pos: f64,
        t: f64,
        direction: Direction,
        seq: u32,
        last: bool,
    ) -> GaugeSample {
        let cd = frame_pos - self.cfg.margin_mm;
        let mut sum = 0.0;
        for i in 0..SPOT_POINTS {
            let x = cd + self.cfg.spot_mm * ((i as f64 + 0.5) / SPOT_POINTS as f64 - 0.5);
            if (0.0..=self.width_mm).contains(&x) {
                sum += sheet.thickness_um(x, t);
            }
        }
        let clean = sum / SPOT_POINTS as f64;
        let sigma = self.cfg.noise_2sigma_pct / 200.0 * clean;
        let noise = sigma * self.gaussian();
        // Over a break the gauge reads air: its noise around nothing.
        let value = if self.no_sheet {
            noise.abs()
        } else {
            clean * (1.0 + self.bias_pct / 100.0) + noise
        };
        let mut flags = SampleFlags::NONE;
        if self.no_sheet || !(0.0..=self.width_mm).contains(&cd) {
            flags = flags.with(SampleFlags::NO_SHEET);
        }
        if last {
            flags = flags.with(SampleFlags::END_OF_TRAVERSE);
        }
        GaugeSample {
            traverse: self.traverse,
            direction,
            seq,
            cd_mm: frame_pos as f32,
            timestamp_us: (t * 1e6).round() as u64,
            value_um: value as f32,
            flags,
        }
    }

    /// Standard normal by Box–Muller (keeps the dependency set to rand + rand_chacha).
    fn gaussian(&mut self) -> f64 {
        let u1: f64 = self.rng.random::<f64>().max(f64::MIN_POSITIVE);
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
