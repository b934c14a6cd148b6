//! Acceptance of the gauge path in-process: emulated zigzag scan → LaneMapper.

use filmcd_core::lanemap::{
    LaneMapConfig, LaneMapConfigRaw, LaneMapper, MappedProfile, PushOutcome, TraverseStatus,
};
use filmcd_core::wire::gauge::{GaugeSample, SampleFlags};
use filmcd_plant::gauge::{
    GaugeEmulator, GaugeEmulatorConfig, GaugeEmulatorConfigRaw, SheetProfile,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// These tests exercise the profile filter (pole 0.7), the tilt pole 0.8 and a one-lane edge
/// trim, which a line may configure; the shipped line.toml runs the filter off (α 0, tilt 0.5,
/// no trim), tuned for the closed loop of the simulations.
fn filtered_raw() -> LaneMapConfigRaw {
    LaneMapConfigRaw {
        filter_alpha: 0.7,
        tilt_alpha: 0.8,
        edge_trim_lanes: Some(1.0),
        ..Default::default()
    }
}

fn filtered_cfg() -> LaneMapConfig {
    LaneMapConfig::from_raw(&filtered_raw()).unwrap()
}

const WIDTH: f64 = 4000.0;
const MEAN: f64 = 100.0;

/// Smooth CD profile with optional MD sinusoid of `md_amp` (fraction) and period `md_period_s`.
struct Sheet {
    cd_amp: f64,
    md_amp: f64,
    md_period_s: f64,
    md_phase: f64,
}

impl Sheet {
    fn cd(&self, x: f64) -> f64 {
        let u = x / WIDTH * std::f64::consts::TAU;
        MEAN * (1.0 + self.cd_amp * ((3.0 * u).sin() + 0.5 * (7.0 * u).cos()))
    }
}

impl SheetProfile for Sheet {
    fn width_mm(&self) -> f64 {
        WIDTH
    }
    fn thickness_um(&self, x: f64, t: f64) -> f64 {
        let md = self.md_amp * (std::f64::consts::TAU * t / self.md_period_s + self.md_phase).sin();
        self.cd(x) * (1.0 + md)
    }
}

fn emulator(noise: f64, seed: u64) -> GaugeEmulator {
    let raw = GaugeEmulatorConfigRaw {
        noise_2sigma_pct: noise,
        ..Default::default()
    };
    GaugeEmulator::new(&GaugeEmulatorConfig::from_raw(&raw).unwrap(), seed)
}

/// Time from one traverse start to the next (traverse plus dwell), s.
fn cycle_s() -> f64 {
    let c = GaugeEmulatorConfig::default();
    (WIDTH + 2.0 * c.margin_mm) / (c.speed_m_s * 1000.0) + c.dwell_s
}

/// All samples of the first `traverses` traverses.
fn scan(sheet: &Sheet, noise: f64, traverses: u32, seed: u64) -> Vec<GaugeSample> {
    let mut g = emulator(noise, seed);
    let mut out = Vec::new();
    g.advance(cycle_s() * f64::from(traverses) - 0.5, sheet, &mut out);
    out.retain(|s| s.traverse < traverses);
    out
}

fn map_all(cfg: &LaneMapConfig, samples: &[GaugeSample]) -> (LaneMapper, Vec<MappedProfile>) {
    let mut m = LaneMapper::new(cfg);
    let mut profiles = Vec::new();
    for s in samples {
        if m.push(s) == PushOutcome::Completed {
            profiles.push(m.profile().clone());
        }
    }
    (m, profiles)
}

/// True lane averages (% of their mean) of the CD profile on the lane grid from the true edges.
fn true_lane_pct(sheet: &Sheet, cfg: &LaneMapConfig) -> Vec<f64> {
    let m = cfg.lanes;
    let trim_lanes = match cfg.edge_trim {
        filmcd_core::lanemap::EdgeTrim::Lanes(k) => k,
        filmcd_core::lanemap::EdgeTrim::Mm(t) => t / (WIDTH / m as f64),
    };
    let w = WIDTH / (m as f64 + 2.0 * trim_lanes);
    let a = trim_lanes * w;
    let lanes: Vec<f64> = (0..m)
        .map(|j| {
            (0..200)
                .map(|i| sheet.cd(a + w * (j as f64 + (i as f64 + 0.5) / 200.0)))
                .sum::<f64>()
                / 200.0
        })
        .collect();
    let mean = lanes.iter().sum::<f64>() / m as f64;
    lanes.iter().map(|h| (h - mean) / mean * 100.0).collect()
}

fn rms_diff(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

#[test]
fn known_cd_profile_without_noise_maps_to_true_lane_averages() {
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.0,
        md_period_s: 1.0,
        md_phase: 0.0,
    };
    let cfg = filtered_cfg();
    let (_, profiles) = map_all(&cfg, &scan(&sheet, 0.0, 4, 1));
    assert_eq!(profiles.len(), 4);
    let truth = true_lane_pct(&sheet, &cfg);
    for p in &profiles {
        assert!(p.is_valid());
        let rms = rms_diff(&p.lane_raw_pct, &truth);
        assert!(rms < 0.02, "traverse {} raw RMS error {rms} %", p.traverse);
        let rms = rms_diff(&p.lane_pct, &truth);
        assert!(
            rms < 0.02,
            "traverse {} filtered RMS error {rms} %",
            p.traverse
        );
    }
}

#[test]
fn detected_edges_are_within_one_lane_of_the_sheet_edges() {
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.0,
        md_period_s: 1.0,
        md_phase: 0.0,
    };
    let (left, right) = emulator(0.2, 2).sheet_edges_mm(WIDTH);
    for mode in ["no_sheet_flag", "thickness_drop"] {
        let raw = LaneMapConfigRaw {
            edge_detection: mode.into(),
            ..filtered_raw()
        };
        let cfg = LaneMapConfig::from_raw(&raw).unwrap();
        let lane_mm = WIDTH / cfg.lanes as f64;
        let (_, profiles) = map_all(&cfg, &scan(&sheet, 0.2, 3, 2));
        assert_eq!(profiles.len(), 3);
        for p in &profiles {
            assert!(p.is_valid(), "{mode}");
            assert!(
                (p.left_edge_mm - left).abs() < lane_mm,
                "{mode}: left {} vs {left}",
                p.left_edge_mm
            );
            assert!(
                (p.right_edge_mm - right).abs() < lane_mm,
                "{mode}: right {} vs {right}",
                p.right_edge_mm
            );
        }
    }
}

#[test]
fn md_sinusoid_of_3_to_10_traverses_stays_out_of_the_cd_profile() {
    let cfg = filtered_cfg();
    for period in [3.0, 4.0, 5.0, 7.0, 10.0] {
        for phase in [0.0, 1.0, 2.0, 3.0, 4.0, 5.0] {
            let sheet = Sheet {
                cd_amp: 0.0,
                md_amp: 0.02,
                md_period_s: period * cycle_s(),
                md_phase: phase,
            };
            let (_, profiles) = map_all(&cfg, &scan(&sheet, 0.2, 21, 3));
            let p = &profiles[19];
            assert!(p.is_valid());
            assert!(
                p.stats.filtered_2sigma_pct < 0.3,
                "period {period} traverses, phase {phase}: CD 2σ {} %",
                p.stats.filtered_2sigma_pct
            );
            let part = p.partition.unwrap();
            assert!(part.md_2sigma_pct > 5.0 * part.cd_2sigma_pct, "{part:?}");
        }
    }
}

#[test]
fn traverse_with_a_long_scan_gap_is_invalid_and_a_short_one_is_not() {
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.0,
        md_period_s: 1.0,
        md_phase: 0.0,
    };
    let cfg = filtered_cfg(); // invalid_fraction_max 0.2
    let traverse_s = cycle_s() - GaugeEmulatorConfig::default().dwell_s;
    for (gap_fraction, expect_valid) in [(0.1, true), (0.35, false)] {
        let mut g = emulator(0.2, 4);
        let mut samples = Vec::new();
        // Traverse 0 whole, then a gap in the middle of traverse 1.
        let t1 = cycle_s();
        let gap_start = t1 + 0.5 * traverse_s;
        g.advance(gap_start, &sheet, &mut samples);
        g.set_scan_gap(true);
        g.advance(gap_start + gap_fraction * traverse_s, &sheet, &mut samples);
        g.set_scan_gap(false);
        g.advance(3.0 * cycle_s() - 0.5, &sheet, &mut samples);
        let (m, profiles) = map_all(&cfg, &samples);
        assert_eq!(profiles.len(), 3);
        assert_eq!(profiles[1].traverse, 1);
        assert_eq!(
            profiles[1].is_valid(),
            expect_valid,
            "gap {gap_fraction}: {:?}",
            profiles[1].status
        );
        let invalid_lanes = profiles[1].lane_valid.iter().filter(|v| !**v).count();
        assert!(
            invalid_lanes > cfg.max_hole_lanes,
            "gap {gap_fraction} left {invalid_lanes} invalid lanes"
        );
        if !expect_valid {
            assert_eq!(profiles[1].status, TraverseStatus::TooManyInvalidLanes);
            assert_eq!(
                profiles[1].lane_pct, profiles[0].lane_pct,
                "invalid traverse must not touch the filter"
            );
            assert_eq!(m.counters().traverses_invalid, 1);
        }
        assert!(profiles[2].is_valid());
    }
}

#[test]
fn frame_loss_reordering_and_duplication_are_tolerated() {
    use filmcd_core::wire::gauge::{
        MAX_FRAME_LEN, MAX_SAMPLES_PER_FRAME, decode_frame, encode_frame,
    };
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.005,
        md_period_s: 5.0 * cycle_s(),
        md_phase: 0.3,
    };
    let samples = scan(&sheet, 0.2, 6, 5);
    let cfg = filtered_cfg();
    let (_, clean) = map_all(&cfg, &samples);
    // Frames of 40 samples; drop 3 %, duplicate 5 %, swap neighbours 10 % (not across the frame
    // carrying the end-of-traverse sample, which would legitimately close the traverse early).
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut frames: Vec<Vec<u8>> = Vec::new();
    for (i, chunk) in samples.chunks(40).enumerate() {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(i as u32, chunk, &mut buf).unwrap();
        let f = buf[..n].to_vec();
        if rng.random_bool(0.03) {
            continue;
        }
        if rng.random_bool(0.05) {
            frames.push(f.clone());
        }
        frames.push(f);
    }
    for i in 1..frames.len() {
        if rng.random_bool(0.1) {
            frames.swap(i - 1, i);
        }
    }
    let mut m = LaneMapper::new(&cfg);
    let mut out = [GaugeSample::default(); MAX_SAMPLES_PER_FRAME];
    let mut lossy = Vec::new();
    for f in &frames {
        let n = decode_frame(f, &mut out).unwrap();
        for s in &out[..n] {
            if m.push(s) == PushOutcome::Completed {
                lossy.push(m.profile().clone());
            }
        }
    }
    m.flush();
    lossy.push(m.profile().clone());
    assert!(m.counters().samples_duplicate > 0);
    for c in &clean[2..] {
        let l = lossy.iter().find(|p| p.traverse == c.traverse).unwrap();
        assert!(l.is_valid());
        let rms = rms_diff(&l.lane_pct, &c.lane_pct);
        assert!(
            rms < 0.05,
            "traverse {}: lossy vs clean RMS {rms} %",
            c.traverse
        );
    }
}

#[test]
fn same_samples_in_any_order_give_bit_identical_profiles() {
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.01,
        md_period_s: 4.0 * cycle_s(),
        md_phase: 0.0,
    };
    let samples = scan(&sheet, 0.2, 4, 6);
    let cfg = filtered_cfg();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut in_order, mut shuffled) = (Vec::new(), Vec::new());
    for k in 0..4 {
        let mut t: Vec<GaugeSample> = samples
            .iter()
            .copied()
            .filter(|s| s.traverse == k)
            .collect();
        // One duplicated sample per traverse, fed in scan order to one mapper and shuffled to the
        // other (end-of-traverse sample kept last: it closes the traverse).
        t.insert(11, t[10]);
        in_order.extend(t.iter().copied());
        let end = t.pop().unwrap();
        assert!(end.flags.contains(SampleFlags::END_OF_TRAVERSE));
        t.shuffle(&mut rng);
        t.push(end);
        shuffled.extend(t);
    }
    let (_, ordered) = map_all(&cfg, &in_order);
    let (m, reordered) = map_all(&cfg, &shuffled);
    assert_eq!(ordered.len(), 4);
    for (a, b) in ordered.iter().zip(&reordered) {
        assert!(a == b, "traverse {} differs", a.traverse);
    }
    assert_eq!(m.counters().samples_duplicate, 4);
}

#[test]
fn replayed_and_out_of_order_traverses_are_dropped_and_counted() {
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.0,
        md_period_s: 1.0,
        md_phase: 0.0,
    };
    let samples = scan(&sheet, 0.2, 4, 8);
    let cfg = filtered_cfg();
    let (mut m, profiles) = map_all(&cfg, &samples);
    assert_eq!(profiles.len(), 4);
    let before = m.profile().clone();
    let replay: Vec<GaugeSample> = samples
        .iter()
        .copied()
        .filter(|s| s.traverse == 2 || s.traverse == 3)
        .collect();
    for s in &replay {
        assert_eq!(m.push(s), PushOutcome::Stale);
    }
    assert_eq!(m.counters().traverses_stale, 2);
    assert_eq!(m.counters().samples_stale, replay.len() as u64);
    assert_eq!(m.profile(), &before);
}

#[test]
fn emulated_gauge_reboot_is_followed_after_the_resync_traverses() {
    let sheet = Sheet {
        cd_amp: 0.01,
        md_amp: 0.0,
        md_period_s: 1.0,
        md_phase: 0.0,
    };
    let mut g = emulator(0.2, 3);
    let mut samples = Vec::new();
    // Six traverses, then the reboot, then eight more.
    g.advance(cycle_s() * 6.0 - 0.5, &sheet, &mut samples);
    g.restart_traverse_counter();
    g.advance(cycle_s() * 14.0 - 0.5, &sheet, &mut samples);
    let ids: Vec<u32> = samples.iter().map(|s| s.traverse).collect();
    assert!(ids.windows(2).any(|w| w[1] < w[0]), "the counter went back");
    let (m, profiles) = map_all(&filtered_cfg(), &samples);
    assert_eq!(m.counters().traverse_resyncs, 1);
    // 0..=5 complete (end-of-traverse flags); the new 0, 1, 2 are dropped while they make the
    // resync, 3 was partly dropped, 4..=7 are mapped.
    let ids: Vec<u32> = profiles.iter().map(|p| p.traverse).collect();
    assert_eq!(ids, [0, 1, 2, 3, 4, 5, 4, 5, 6, 7]);
    assert!(profiles[5..].iter().all(|p| p.is_valid()));
}
