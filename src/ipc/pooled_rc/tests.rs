//! Slot counts are compared with what the thread had in use before (libtest may run tests on
//! one thread); the fallback counters are process-wide, so tests compare them as lower bounds.

use super::*;
use std::rc::Rc;

/// Counts its drops and abandonments through shared cells.
#[derive(Debug)]
struct Probe {
    drops: Rc<Cell<u32>>,
    abandoned: Rc<Cell<u32>>,
    _fill: [u64; 2],
}

// SAFETY (test only): probes never leave their thread; `Send` is a bound of the policy.
unsafe impl Send for Probe {}

impl Drop for Probe {
    fn drop(&mut self) {
        self.drops.set(self.drops.get() + 1);
    }
}

impl Abandonable for Probe {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        let p = unsafe { this.as_ref() };
        p.abandoned.set(p.abandoned.get() + 1);
        // Release the counters, as a real state would release its process-local parts.
        unsafe { core::ptr::drop_in_place(&raw mut (*this.as_ptr()).drops) };
        unsafe { core::ptr::drop_in_place(&raw mut (*this.as_ptr()).abandoned) };
    }
}

fn probe() -> (Probe, Rc<Cell<u32>>, Rc<Cell<u32>>) {
    let drops = Rc::new(Cell::new(0));
    let abandoned = Rc::new(Cell::new(0));
    let p = Probe {
        drops: drops.clone(),
        abandoned: abandoned.clone(),
        _fill: [0; 2],
    };
    (p, drops, abandoned)
}

#[derive(Debug)]
struct Big([u8; 4 * SLOT_BYTES]);
unsafe impl Send for Big {}
impl Abandonable for Big {
    unsafe fn abandon_in_place(_: NonNull<Self>) {}
}

#[test]
fn a_small_state_lives_in_a_slot_shared_by_its_clones_and_drops_once() {
    let (p, drops, _) = probe();
    let before = slots_in_use();
    let a = <PooledRc<Probe> as ArcSyncPolicy<Probe>>::new(p).unwrap();
    assert!(a.is_pooled());
    assert_eq!(slots_in_use(), before + 1);
    let b = a.clone();
    assert_eq!(a.ref_count(), 2);
    assert!(
        core::ptr::eq(&*a.lock(), &*b.lock()),
        "clones share one value"
    );
    drop(a);
    assert_eq!(drops.get(), 0, "a clone is still alive");
    assert_eq!(b.ref_count(), 1);
    drop(b);
    assert_eq!(drops.get(), 1);
    assert_eq!(slots_in_use(), before, "the slot went back to the pool");
}

#[test]
fn a_state_larger_than_a_slot_goes_to_the_heap_and_is_counted() {
    let (unfit, before) = (fallbacks().unfit, slots_in_use());
    let big = PooledRc::new(Big([7; 4 * SLOT_BYTES]));
    assert!(!big.is_pooled());
    assert_eq!((*big.lock()).0[4 * SLOT_BYTES - 1], 7);
    assert!(fallbacks().unfit > unfit);
    assert_eq!(slots_in_use(), before);
}

#[test]
fn an_exhausted_pool_falls_back_to_the_heap_and_recovers_when_slots_return() {
    let (exhausted, before) = (fallbacks().exhausted, slots_in_use());
    let held: Vec<_> = (before..SLOTS_PER_THREAD)
        .map(|_| PooledRc::new(probe().0))
        .collect();
    assert!(held.iter().all(PooledRc::is_pooled));
    assert_eq!(slots_in_use(), SLOTS_PER_THREAD);
    let (p, drops, _) = probe();
    let overflow = PooledRc::new(p);
    assert!(!overflow.is_pooled());
    assert!(fallbacks().exhausted > exhausted);
    drop(overflow);
    assert_eq!(drops.get(), 1, "a heap state drops like a pooled one");
    drop(held);
    assert_eq!(slots_in_use(), before);
    assert!(PooledRc::new(probe().0).is_pooled());
}

#[test]
fn slots_are_per_thread() {
    let before = slots_in_use();
    let _mine = PooledRc::new(probe().0);
    assert_eq!(slots_in_use(), before + 1);
    let theirs = std::thread::spawn(|| {
        let _t = PooledRc::new(probe().0);
        slots_in_use()
    })
    .join()
    .unwrap();
    assert_eq!(
        theirs, 1,
        "the other thread started from an empty pool of its own"
    );
    assert_eq!(slots_in_use(), before + 1);
}

#[test]
fn abandoning_the_last_reference_abandons_the_value_instead_of_dropping_it() {
    let (p, drops, abandoned) = probe();
    let before = slots_in_use();
    let a = PooledRc::new(p);
    let b = a.clone();
    let mut a = core::mem::ManuallyDrop::new(a);
    unsafe { PooledRc::abandon_in_place(NonNull::from(&mut *a)) };
    assert_eq!(b.ref_count(), 1, "a shared reference only lets go");
    assert_eq!(abandoned.get(), 0);
    let mut b = core::mem::ManuallyDrop::new(b);
    unsafe { PooledRc::abandon_in_place(NonNull::from(&mut *b)) };
    assert_eq!(abandoned.get(), 1);
    assert_eq!(drops.get(), 0);
    assert_eq!(
        slots_in_use(),
        before,
        "the slot itself is process-local and returned"
    );
}
