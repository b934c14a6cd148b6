//! LaneMapper stages on synthetic zigzag scans: spikes, holes, thickness-drop edges, zone table.

use filmcd_core::lanemap::{
    LaneMapConfig, LaneMapConfigRaw, LaneMapper, PushOutcome, TraverseStatus,
};
use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};

const N: u32 = 2000;

/// One traverse over 0..=1200 mm with the sheet on 100..=1100 mm; `f(cd)` gives the thickness.
fn traverse(k: u32, f: &dyn Fn(f64) -> f64) -> Vec<GaugeSample> {
    let dir = if k.is_multiple_of(2) {
        Direction::Forward
    } else {
        Direction::Reverse
    };
    (0..N)
        .map(|i| {
            let x = 1200.0 * f64::from(i) / f64::from(N - 1);
            let cd = if dir == Direction::Forward {
                x
            } else {
                1200.0 - x
            };
            let on = (100.0..=1100.0).contains(&cd);
            GaugeSample {
                traverse: k,
                direction: dir,
                seq: i,
                cd_mm: cd as f32,
                timestamp_us: u64::from(k) * 10_000_000 + u64::from(i) * 4_000,
                value_um: if on { f(cd) as f32 } else { 0.3 },
                flags: if on {
                    SampleFlags::NONE
                } else {
                    SampleFlags::NO_SHEET
                },
            }
        })
        .collect()
}

fn cfg(f: impl FnOnce(&mut LaneMapConfigRaw)) -> LaneMapConfig {
    let mut raw = LaneMapConfigRaw {
        lanes: 100,
        zones: 20,
        max_samples_per_traverse: 4000,
        ..Default::default()
    };
    f(&mut raw);
    LaneMapConfig::from_raw(&raw).unwrap()
}

fn run(m: &mut LaneMapper, samples: &[GaugeSample]) {
    for s in samples {
        m.push(s);
    }
    m.flush();
}

#[test]
fn isolated_spike_is_removed_and_counted() {
    let flat = |_: f64| 40.0;
    let mut spiky = traverse(0, &flat);
    spiky[900].value_um = 80.0;
    let mut with = LaneMapper::new(&cfg(|_| {}));
    run(&mut with, &spiky);
    assert_eq!(with.profile().stats.spikes_removed, 1);
    assert!(with.profile().lane_pct.iter().all(|v| v.abs() < 1e-9));
    let mut without = LaneMapper::new(&cfg(|r| r.spike_window = 0));
    run(&mut without, &spiky);
    assert!(
        without.profile().lane_pct.iter().any(|v| v.abs() > 1.0),
        "spike should show without removal"
    );
}

#[test]
fn short_holes_are_filled_and_long_ones_stay_invalid() {
    let ramp = |cd: f64| 40.0 + 0.001 * cd;
    let lane_mm = 1000.0 / 102.0; // default trim: one lane each side
    for (hole_lanes, filled) in [(2.0, true), (6.0, false)] {
        let start = 100.0 + lane_mm * 41.0 + 0.5;
        let end = start + lane_mm * hole_lanes - 1.0;
        let s: Vec<_> = traverse(0, &ramp)
            .into_iter()
            .filter(|s| !(start..end).contains(&f64::from(s.cd_mm)))
            .collect();
        let mut m = LaneMapper::new(&cfg(|_| {}));
        run(&mut m, &s);
        let p = m.profile();
        let invalid = p.lane_valid.iter().filter(|v| !**v).count();
        assert_eq!(
            invalid == 0,
            filled,
            "hole of {hole_lanes} lanes: {invalid} invalid"
        );
        assert_eq!(p.stats.holes_filled > 0, filled);
        assert!(p.is_valid());
    }
}

#[test]
fn thickness_drop_finds_edges_without_the_no_sheet_flag() {
    let flat = |_: f64| 40.0;
    let s: Vec<_> = traverse(0, &flat)
        .into_iter()
        .map(|s| GaugeSample {
            flags: SampleFlags::NONE,
            ..s
        })
        .collect();
    let mut m = LaneMapper::new(&cfg(|r| r.edge_detection = "thickness_drop".into()));
    run(&mut m, &s);
    let p = m.profile();
    assert!(p.is_valid());
    assert!(
        (p.left_edge_mm - 100.0).abs() < 1.0 && (p.right_edge_mm - 1100.0).abs() < 1.0,
        "{} {}",
        p.left_edge_mm,
        p.right_edge_mm
    );
}

#[test]
fn zone_table_averages_lanes_around_each_centre() {
    // Step profile: left half 1 % thick, right half 1 % thin; a centre table skewed to the left.
    let step = |cd: f64| if cd < 600.0 { 40.4 } else { 39.6 };
    let centres: Vec<f64> = (0..20).map(|n| 2.0 + 4.0 * f64::from(n)).collect();
    let mut m = LaneMapper::new(&cfg(|r| r.zone_centre_lanes = Some(centres)));
    run(&mut m, &traverse(0, &step));
    let p = m.profile();
    assert!(p.zone_valid.iter().all(|v| *v));
    // Zones 0..=11 span lanes 0..=49 (left half), 13..=19 lanes 52..=81 (right half).
    assert!(
        p.zone_pct[..12].iter().all(|z| (z - 1.0).abs() < 0.05),
        "{:?}",
        &p.zone_pct[..12]
    );
    assert!(
        p.zone_pct[13..].iter().all(|z| (z + 1.0).abs() < 0.05),
        "{:?}",
        &p.zone_pct[13..]
    );
}

#[test]
fn traverse_without_sheet_is_invalid_and_keeps_the_filter() {
    let flat = |cd: f64| 40.0 + 0.002 * cd;
    let mut m = LaneMapper::new(&cfg(|_| {}));
    run(&mut m, &traverse(0, &flat));
    let before = m.profile().lane_pct.clone();
    let off: Vec<_> = traverse(1, &flat)
        .into_iter()
        .map(|s| GaugeSample {
            flags: SampleFlags::NO_SHEET,
            ..s
        })
        .collect();
    for s in &off {
        assert_ne!(m.push(s), PushOutcome::Stale);
    }
    m.flush();
    assert_eq!(m.profile().status, TraverseStatus::NoSheet);
    assert_eq!(m.profile().lane_pct, before);
    assert_eq!(m.counters().traverses_invalid, 1);
}

/// Thickness with a CD profile `c(cd)` and an MD bow in time inside each traverse.
fn bowed_traverse(k: u32, c: &dyn Fn(f64) -> f64, bow_pct: f64) -> Vec<GaugeSample> {
    let mut s = traverse(k, &|cd| 40.0 * (1.0 + c(cd) / 100.0));
    let n = s.len() as f64;
    // Alternating bows, so they do not average to a fixed CD shape.
    let sign = if (k / 2).is_multiple_of(2) { 1.0 } else { -1.0 };
    for (i, x) in s.iter_mut().enumerate() {
        let u = 2.0 * i as f64 / (n - 1.0) - 1.0;
        let md = 1.0 + sign * bow_pct / 100.0 * (u * u - 1.0 / 3.0);
        if x.flags == SampleFlags::NONE {
            x.value_um = (f64::from(x.value_um) * md) as f32;
        }
    }
    s
}

fn worst_error_after(m: &mut LaneMapper, c: &dyn Fn(f64) -> f64, bow_pct: f64) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 0..24 {
        run(m, &bowed_traverse(k, c, bow_pct));
        let p = m.profile();
        assert!(p.is_valid());
        if k >= 16 {
            // Lane j's centre at cd = 100 + (j + 0.5)·10 mm; compare zero-mean shapes.
            let truth: Vec<f64> = (0..100).map(|j| c(105.0 + 10.0 * j as f64)).collect();
            let mt = truth.iter().sum::<f64>() / 100.0;
            let mp = p.lane_raw_pct.iter().sum::<f64>() / 100.0;
            for (t, y) in truth.iter().zip(&p.lane_raw_pct) {
                worst = worst.max(((t - mt) - (y - mp)).abs());
            }
        }
    }
    worst
}

#[test]
fn md_level_separation_removes_an_md_bow_and_keeps_the_cd_profile() {
    let c = |cd: f64| 0.8 * (cd / 1000.0 * std::f64::consts::PI * 3.0).sin();
    let off = worst_error_after(&mut LaneMapper::new(&cfg(|_| {})), &c, 1.0);
    let on = worst_error_after(
        &mut LaneMapper::new(&cfg(|r| {
            r.md_filter_s = 0.5;
            r.md_persist_alpha = 0.9;
        })),
        &c,
        1.0,
    );
    // Without it the bow (±0.67 %) lands in the CD profile; with it most of it is gone.
    assert!(
        off > 0.3,
        "the bow should alias without MD separation: {off}"
    );
    assert!(
        on < 0.4 * off,
        "MD separation left {on} % (without: {off} %)"
    );
    // No MD: the separation must not bend a static CD profile beyond what binning does.
    let binning = worst_error_after(&mut LaneMapper::new(&cfg(|_| {})), &c, 0.0);
    let clean = worst_error_after(&mut LaneMapper::new(&cfg(|r| r.md_filter_s = 0.5)), &c, 0.0);
    assert!(
        clean < binning + 0.01,
        "static CD profile off by {clean} % (binning alone: {binning} %)"
    );
}

#[test]
fn md_filter_keys_are_range_checked() {
    for bad in [-1.0, 61.0, f64::NAN] {
        let raw = LaneMapConfigRaw {
            md_filter_s: bad,
            ..Default::default()
        };
        let e = LaneMapConfig::from_raw(&raw).unwrap_err().to_string();
        assert!(e.starts_with("lanemap.md_filter_s:"), "{e}");
    }
    let raw = LaneMapConfigRaw {
        md_persist_alpha: 1.0,
        ..Default::default()
    };
    let e = LaneMapConfig::from_raw(&raw).unwrap_err().to_string();
    assert!(e.starts_with("lanemap.md_persist_alpha:"), "{e}");
}
