//! The cycle path does not allocate in steady state: the full runtime runs against the HIL
//! plant in this process, with a counting allocator armed on the cycle thread after warm-up,
//! over 10,000 cycles in which traverses are mapped, the controller steps and the writer sends.
//! Zero allocations of any size are allowed, iceoryx2's loans included (src/ipc/ gives them
//! pooled states, see `LineService`).
//!
//! The counter is armed per thread and counts into the counter the arming test chose, so the
//! tests of this file can run in parallel without seeing each other's allocations.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use common::*;
use filmcd::config::RuntimeConfig;
use filmcd::ipc::{Ipc, Latest, pool_fallbacks};
use filmcd::runtime::{RunOptions, run_live};
use filmcd::shm::{Stamp, ZeroValid};
use iceoryx2::prelude::*;

/// Allocations counted by one arming, and the size of the last one.
struct Counter {
    count: AtomicU64,
    last_size: AtomicU64,
}

impl Counter {
    const fn new() -> Self {
        Self {
            count: AtomicU64::new(0),
            last_size: AtomicU64::new(0),
        }
    }
    fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }
}

thread_local!(static ARMED: Cell<Option<&'static Counter>> = const { Cell::new(None) });

fn arm(c: Option<&'static Counter>) {
    ARMED.with(|a| a.set(c));
}

fn count(l: Layout) {
    // `try_with`: the allocator also runs while thread-locals are being torn down.
    if let Ok(Some(c)) = ARMED.try_with(Cell::get) {
        c.count.fetch_add(1, Ordering::Relaxed);
        c.last_size.store(l.size() as u64, Ordering::Relaxed);
    }
}

struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count(l);
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count(l);
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count(Layout::from_size_align(n, l.align()).unwrap_or(l));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const WARM_UP: u64 = 1_000;
const MEASURED: u64 = 10_000;

static CYCLE_PATH: Counter = Counter::new();
static ARMED_CYCLES: AtomicU64 = AtomicU64::new(0);

fn hook(cycle: u64) {
    let armed = cycle >= WARM_UP && cycle != u64::MAX;
    if armed {
        ARMED_CYCLES.fetch_add(1, Ordering::Relaxed);
    }
    arm(armed.then_some(&CYCLE_PATH));
}

#[test]
fn cycle_path_does_not_allocate_over_10000_cycles() {
    let hil = Hil::new("alloc", 2.0, 50.0);
    let _plant = hil.start_plant(&[]);
    let cfg = RuntimeConfig::load(&hil.runtime_cfg).unwrap();
    let opts = RunOptions {
        max_cycles: Some(WARM_UP + MEASURED),
        cycle_hook: Some(hook),
        ..Default::default()
    };
    let stats = run_live(&cfg, &opts, Arc::new(AtomicBool::new(false))).unwrap();
    assert_eq!(stats.cycles, WARM_UP + MEASURED);
    assert!(
        stats.tasks.iter().all(|t| t.runs == WARM_UP + MEASURED),
        "every task ran every cycle"
    );
    assert!(ARMED_CYCLES.load(Ordering::Relaxed) >= MEASURED);
    eprintln!(
        "cycle path: {} allocations over {} armed cycles",
        CYCLE_PATH.count(),
        ARMED_CYCLES.load(Ordering::Relaxed)
    );
    assert_eq!(
        CYCLE_PATH.count(),
        0,
        "allocations on the cycle path after warm-up (last size {})",
        CYCLE_PATH.last_size.load(Ordering::Relaxed)
    );
    assert_eq!(
        pool_fallbacks().exhausted,
        0,
        "no loan state fell back to the heap"
    );
}

static PROVOKED: Counter = Counter::new();

#[test]
fn the_counter_sees_an_allocation_made_while_armed() {
    arm(Some(&PROVOKED));
    let b = std::hint::black_box(Box::new([0u8; 48]));
    arm(None);
    drop(b);
    assert_eq!(PROVOKED.count(), 1);
    assert_eq!(PROVOKED.last_size.load(Ordering::Relaxed), 48);
}

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("filmcd.test.AllocProbe.v1")]
struct Probe {
    stamp: Stamp,
    value: [f64; 8],
}

const HOPS: u64 = 1_000;
static LINE_SERVICE_HOPS: Counter = Counter::new();

/// The hop the cycle makes for every task output, without the runtime around it.
#[test]
fn publishing_and_receiving_through_ipc_does_not_allocate() {
    let ipc = Ipc::open(&unique("hop"), "test").unwrap();
    let publisher = ipc.publisher::<Probe>("probe").unwrap();
    let subscriber = ipc.subscriber::<Probe>("probe").unwrap();
    let (mut got, mut received) = (Probe::default(), 0);
    for k in 0..WARM_UP + HOPS {
        if k == WARM_UP {
            arm(Some(&LINE_SERVICE_HOPS));
        }
        let p = Probe {
            stamp: Stamp {
                cycle: k,
                alarms: 0,
                publish_errors: 0,
            },
            value: [k as f64; 8],
        };
        publisher.publish(&p).unwrap();
        received += subscriber.latest(&mut got).unwrap();
    }
    arm(None);
    assert_eq!(received as u64, WARM_UP + HOPS);
    assert_eq!(got.stamp.cycle, WARM_UP + HOPS - 1);
    assert_eq!(
        LINE_SERVICE_HOPS.count(),
        0,
        "last size {}",
        LINE_SERVICE_HOPS.last_size.load(Ordering::Relaxed)
    );
}

// SAFETY: a `Stamp` (u64 fields) and f64 values.
unsafe impl ZeroValid for Probe {}

static IN_PLACE_HOPS: Counter = Counter::new();

/// The hop the large payloads make: written into the loaned chunk, read where it lies, one
/// sample kept across hops as the control and writer tasks keep theirs.
#[test]
fn in_place_hops_do_not_allocate() {
    let ipc = Ipc::open(&unique("hop-in-place"), "test").unwrap();
    let publisher = ipc.publisher::<Probe>("probe").unwrap();
    let keeper = ipc.subscriber::<Probe>("probe").unwrap();
    let reader = ipc.subscriber::<Probe>("probe").unwrap();
    let mut kept = Latest::<Probe>::new();
    let (mut received, mut read) = (0, 0);
    for k in 0..WARM_UP + HOPS {
        if k == WARM_UP {
            arm(Some(&IN_PLACE_HOPS));
        }
        let mut slot = publisher.loan().unwrap();
        slot.stamp.cycle = k;
        slot.value = [k as f64; 8];
        slot.send().unwrap();
        received += keeper.refresh(&mut kept).unwrap();
        if let Some(p) = reader.latest_ref().unwrap() {
            read += u64::from(p.stamp.cycle == k);
        }
    }
    arm(None);
    assert_eq!(received as u64, WARM_UP + HOPS);
    assert_eq!(read, WARM_UP + HOPS);
    assert_eq!(kept.stamp.cycle, WARM_UP + HOPS - 1);
    assert_eq!(
        IN_PLACE_HOPS.count(),
        0,
        "last size {}",
        IN_PLACE_HOPS.last_size.load(Ordering::Relaxed)
    );
}

static STOCK_HOPS: Counter = Counter::new();

/// Why `LineService` exists: the stock `ipc::Service` allocates its loan state per publish.
/// If an iceoryx2 upgrade stops doing so, this fails and the pool can go.
#[test]
fn stock_ipc_service_allocates_once_per_loan() {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceName::new(&unique("stock-hop")).unwrap();
    let service = node
        .service_builder(&name)
        .publish_subscribe::<Probe>()
        .open_or_create()
        .unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();
    for k in 0..WARM_UP + HOPS {
        if k == WARM_UP {
            arm(Some(&STOCK_HOPS));
        }
        let sample = publisher.loan_uninit().unwrap();
        sample.write_payload(Probe::default()).send().unwrap();
        while subscriber.receive().unwrap().is_some() {}
    }
    arm(None);
    assert_eq!(STOCK_HOPS.count(), HOPS);
}
