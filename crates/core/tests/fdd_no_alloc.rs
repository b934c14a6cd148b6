//! `FddMonitor::step` must not allocate: it runs once per valid traverse on the cycle path.
//! Its own test binary, for its global allocator.

mod fdd_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use fdd_common::*;
use filmcd_core::fdd::{DesignSettings, FddMonitor, Target, Threshold, design_lanes, design_modal};

struct Counting;
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations in the steps over a run (from the first, window filling included), with a
/// reset half-way and a refused input.
fn allocations(mon: &mut FddMonitor, run: &Run) -> usize {
    ALLOCS.with(|n| n.set(0));
    let bad = vec![f64::NAN; run.y[0].len()];
    let mut exceeded = 0;
    for (k, (y, u)) in run.y.iter().zip(&run.u).enumerate() {
        COUNTING.with(|c| c.set(true));
        if k == run.y.len() / 2 {
            mon.reset();
            assert!(mon.step(&bad, u).is_err());
        }
        let r = mon.step(y, u).expect("finite");
        exceeded += r.generators.iter().filter(|g| g.exceeds).count();
        COUNTING.with(|c| c.set(false));
    }
    // The thresholds below are tight, so the exceeding path (isolation) is exercised too.
    assert!(exceeded > 0);
    ALLOCS.with(|n| n.get())
}

fn tight(n: usize) -> Vec<Threshold> {
    vec![
        Threshold {
            centre: 0.0,
            limit: 1e-3,
        };
        n
    ]
}

#[test]
fn monitor_step_does_not_allocate_at_49_zones() {
    let modal = line_modal(49);
    let mut d = design_modal(&modal, &Target::all(49), &DesignSettings::default()).unwrap();
    d.set_thresholds(&tight(50)).unwrap();
    let run = simulate(&modal.to_full().unwrap(), 300, Fault::None, 0.05, 0.01, 1);
    let mut mon = FddMonitor::new(&d);
    assert_eq!(allocations(&mut mon, &run), 0);
}

#[test]
fn monitor_step_does_not_allocate_in_lane_coordinates() {
    let model = thesis_model();
    let mut d = design_lanes(&model, &Target::all(8), &DesignSettings::default()).unwrap();
    d.set_thresholds(&tight(9)).unwrap();
    let run = simulate(&model, 300, Fault::None, 0.05, 0.01, 2);
    let mut mon = FddMonitor::new(&d);
    assert_eq!(allocations(&mut mon, &run), 0);
}
