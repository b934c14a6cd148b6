//! The lane mapper follows a gauge whose traverse counter restarts (a reboot) or jumps, and is
//! not thrown off by late samples or one stray id.

use filmcd_core::lanemap::{LaneMapConfig, LaneMapConfigRaw, LaneMapper, TraverseGuard};
use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};

const N: u32 = 600;

/// One traverse over 0..=1200 mm, sheet on 100..=1100 mm, no end-of-traverse flag (the next
/// traverse's first sample completes it).
fn traverse(id: u32, t0_s: u64) -> Vec<GaugeSample> {
    let dir = if id.is_multiple_of(2) {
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
                traverse: id,
                direction: dir,
                seq: i,
                cd_mm: cd as f32,
                timestamp_us: t0_s * 1_000_000 + u64::from(i) * 10_000,
                value_um: if on {
                    (50.0 + (cd / 200.0).sin()) as f32
                } else {
                    0.3
                },
                flags: if on {
                    SampleFlags::NONE
                } else {
                    SampleFlags::NO_SHEET
                },
            }
        })
        .collect()
}

fn mapper(resync_traverses: u32) -> LaneMapper {
    let raw = LaneMapConfigRaw {
        lanes: 60,
        zones: 12,
        max_samples_per_traverse: 1000,
        ..Default::default()
    };
    LaneMapper::with_guard(
        &LaneMapConfig::from_raw(&raw).unwrap(),
        TraverseGuard {
            resync_traverses,
            jump_max: 10,
        },
    )
}

/// Feeds the traverses `ids` in turn (one per 10 s of process time from `t0_s`); returns the
/// ids of the valid profiles completed meanwhile.
fn feed(m: &mut LaneMapper, ids: &[u32], t0_s: u64) -> Vec<u32> {
    let mut done = Vec::new();
    for (k, &id) in ids.iter().enumerate() {
        for s in traverse(id, t0_s + 10 * k as u64) {
            let before = m.counters().traverses_completed;
            m.push(&s);
            if m.counters().traverses_completed > before && m.profile().is_valid() {
                done.push(m.profile().traverse);
            }
        }
    }
    done
}

#[test]
fn gauge_reboot_resynchronises_the_lane_map_and_raises_gauge_traverse_reset() {
    let mut m = mapper(3);
    assert_eq!(feed(&mut m, &[40, 41, 42, 43], 0), [40, 41, 42]);
    assert!(!m.traverse_reset_active());
    // The gauge reboots: its counter starts again at 0. Traverse 0 alone is a stray.
    assert!(feed(&mut m, &[0], 40).is_empty());
    assert!(
        !m.traverse_reset_active(),
        "one traverse of late ids is not a reset"
    );
    // 1 after 0: a sequence of its own while the old one stands still.
    assert!(feed(&mut m, &[1], 50).is_empty());
    assert!(m.traverse_reset_active());
    assert_eq!(m.counters().traverse_resyncs, 0);
    // After 0, 1, 2 complete (3 started) the new sequence is adopted; 3 itself was partly
    // dropped, so the first profile of the new sequence is traverse 4.
    assert!(feed(&mut m, &[2, 3], 60).is_empty());
    assert_eq!(m.counters().traverse_resyncs, 1);
    assert_eq!(
        m.counters().samples_discarded,
        u64::from(N),
        "the old open traverse 43"
    );
    assert!(
        m.traverse_reset_active(),
        "active until a traverse completes"
    );
    assert_eq!(feed(&mut m, &[4, 5, 6], 80), [4, 5]);
    assert!(!m.traverse_reset_active());
    assert_eq!(m.counters().traverses_missed, 0);
}

#[test]
fn resync_count_sets_how_many_consistent_traverses_are_needed() {
    let mut m = mapper(1);
    feed(&mut m, &[40, 41], 0);
    feed(&mut m, &[0], 20);
    assert_eq!(m.counters().traverse_resyncs, 0);
    feed(&mut m, &[1], 30);
    assert_eq!(
        m.counters().traverse_resyncs,
        1,
        "one completed traverse is enough"
    );
    assert!(m.traverse_reset_active());
    assert_eq!(feed(&mut m, &[2, 3], 40), [2]);
}

#[test]
fn a_counter_jump_is_followed_like_a_restart() {
    let mut m = mapper(2);
    feed(&mut m, &[5, 6, 7], 0);
    let j = 3_000_000_000;
    assert!(feed(&mut m, &[j, j + 1, j + 2], 30).is_empty());
    assert_eq!(m.counters().traverse_resyncs, 1);
    assert!(m.counters().samples_jumped >= u64::from(2 * N));
    assert_eq!(feed(&mut m, &[j + 3, j + 4], 60), [j + 3]);
}

#[test]
fn one_frame_with_a_huge_traverse_id_is_dropped_without_stopping_the_map() {
    let mut m = mapper(3);
    feed(&mut m, &[10, 11], 0);
    let mut stray = traverse(4_000_000_000, 20);
    stray.truncate(52); // one frame's worth
    for s in &stray {
        m.push(s);
    }
    assert_eq!(m.counters().samples_jumped, 52);
    // Traverse 11 is still open and completes; the map goes on as if nothing happened.
    assert_eq!(feed(&mut m, &[12, 13, 14], 20), [11, 12, 13]);
    assert_eq!(m.counters().traverse_resyncs, 0);
    assert!(!m.traverse_reset_active());
}

#[test]
fn late_samples_of_every_traverse_never_add_up_to_a_resync() {
    let mut m = mapper(2);
    let mut valid = Vec::new();
    for id in 0..12u32 {
        valid.extend(feed(&mut m, &[id], 10 * u64::from(id)));
        if id >= 2 {
            // A sample of the traverse before last, arriving late in each traverse.
            let late = traverse(id - 2, 0)[300];
            m.push(&late);
        }
    }
    assert_eq!(valid, (0..11).collect::<Vec<_>>());
    assert_eq!(m.counters().traverse_resyncs, 0);
    assert!(m.counters().samples_stale >= 10);
}
