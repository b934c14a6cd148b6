//! LaneMapper::push/flush never allocate after construction (counting global allocator).

use filmcd_core::lanemap::{LaneMapConfig, LaneMapConfigRaw, LaneMapper, PushOutcome};
use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn mapping_traverses_does_not_allocate_after_new() {
    let raw = LaneMapConfigRaw {
        max_samples_per_traverse: 3000,
        // The MD level separation runs per traverse too.
        md_filter_s: 1.0,
        ..Default::default()
    };
    let cfg = LaneMapConfig::from_raw(&raw).unwrap();
    // Prepare all samples first: zigzag over 0..=4200 mm, sheet on 100..=4100 mm, MD drift,
    // a spike and duplicates, plus more samples than the buffer holds on the last traverse.
    let mut samples = Vec::new();
    // Traverse ids 100..=103, then the gauge restarts at 0: the resynchronisation is on the
    // measured path too.
    for k in 0..12u32 {
        let id = if k < 4 { 100 + k } else { k - 4 };
        let n = if k == 11 { 3100 } else { 2800 };
        let dir = if k.is_multiple_of(2) {
            Direction::Forward
        } else {
            Direction::Reverse
        };
        for i in 0..n {
            let x = 4200.0 * i as f64 / (n - 1) as f64;
            let cd = if dir == Direction::Forward {
                x
            } else {
                4200.0 - x
            };
            let t = f64::from(k) * 18.0 + 16.8 * i as f64 / n as f64;
            let on = (100.0..=4100.0).contains(&cd);
            let mut v = if on {
                50.0 * (1.0 + 0.01 * (cd / 300.0).sin() + 0.001 * t)
            } else {
                0.0
            };
            if i == 700 {
                v *= 1.5;
            }
            let s = GaugeSample {
                traverse: id,
                direction: dir,
                seq: i,
                cd_mm: cd as f32,
                timestamp_us: (t * 1e6) as u64,
                value_um: v as f32,
                flags: if on {
                    SampleFlags::NONE
                } else {
                    SampleFlags::NO_SHEET
                },
            };
            samples.push(s);
            if i % 97 == 0 {
                samples.push(s);
            }
        }
    }
    let mut m = LaneMapper::new(&cfg);
    ALLOCS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let mut completed = 0;
    for s in &samples {
        if m.push(s) == PushOutcome::Completed {
            completed += 1;
        }
    }
    m.flush();
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations while mapping"
    );
    assert_eq!(completed, 6, "100..=102, then 4..=6 after the restart");
    assert_eq!(m.counters().traverse_resyncs, 1);
    assert!(m.profile().is_valid());
    assert!(m.counters().samples_overflowed > 0 && m.counters().samples_duplicate > 0);
    assert!(m.profile().partition.is_some());
}
