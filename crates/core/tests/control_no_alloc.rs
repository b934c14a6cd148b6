//! `step()` must not allocate once constructed and warmed up (the first step after a change of
//! zone roles may: the industrial gain is refactored then). Its own test binary, for its global
//! allocator.

mod control_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use control_common::*;
use filmcd_core::control::{CdController, ControlInput, Imc, Industrial, StepStatus};

struct Counting;
// Per thread: the test harness runs tests on parallel threads.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    // `try_with`: the thread-locals may be gone while a thread shuts down.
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

/// Warm-up steps before counting: the first step after construction sets the zone roles (the
/// industrial controller refactors its gain then) and clarabel's internal timers register their
/// names during its first solves.
const WARM_UP: usize = 10;

/// Allocations made by `steps` closed-loop steps after the warm-up.
fn allocations_in_steps(ctrl: &mut dyn CdController, steps: usize) -> usize {
    let model = plant_model();
    let roles = roles(model.zones);
    let mut applied = vec![50.0; model.zones];
    let mut plant = Plant::at_rest(model.clone(), &applied, disturbance(model.lanes, 51, 3.0));
    let valid = vec![true; model.lanes];
    let mut out = vec![0.0; model.zones];
    // Precompute the measured profiles so the loop itself allocates nothing.
    let mut profiles = Vec::with_capacity(steps + WARM_UP);
    ctrl.reset_to(&applied);
    for i in 0..steps + WARM_UP {
        profiles.push(plant.profile());
        let input = ControlInput {
            lane_profile_pct: &profiles[i],
            lane_valid: &valid,
            applied_pct: &applied,
            roles: &roles,
        };
        COUNTING.with(|c| c.set(i >= WARM_UP));
        let st = ctrl.step(&input, &mut out);
        COUNTING.with(|c| c.set(false));
        assert_eq!(st, StepStatus::Updated);
        applied.copy_from_slice(&out);
        plant.apply(&applied);
    }
    ALLOCS.with(|n| n.get())
}

/// The IMC's own code does not allocate; clarabel 0.11.1 does, once per solve, inside its
/// internal timers (`InnerTimer::reset` clears the "solve" timer's map of sub-timers, so the
/// nested "IP iteration" map is created afresh on every solve: one ~400-byte allocation, freed
/// in the next solve). Anything more per step is ours and fails this test.
#[test]
fn imc_step_allocates_only_clarabels_timer_map() {
    let mut imc = Imc::new(mismatched(0.85, 1.15), imc_tuning()).unwrap();
    let steps = 200;
    assert_eq!(allocations_in_steps(&mut imc, steps), steps);
}

#[test]
fn industrial_step_does_not_allocate() {
    let mut ind = Industrial::new(mismatched(0.85, 1.15), industrial_tuning()).unwrap();
    assert_eq!(allocations_in_steps(&mut ind, 200), 0);
}
