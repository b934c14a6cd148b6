//! `BoltWriter::on_cycle` does not allocate after construction (cycle-path rule), over the
//! in-memory bus, through startup, writes, rx draining, a disconnect and a reconnect.

use filmcd::can::CanBus;
use filmcd::can::memory::MemoryHub;
use filmcd::can::writer::BoltWriter;
use filmcd::config::writer::BoltWriterConfigRaw;
use filmcd_core::wire::diebolt::{FaultBits, NmtState, ZoneStatus};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// Counts only allocations made on the measuring thread while measuring, so the test
// harness's own threads do not disturb the figure.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn measured<R>(f: impl FnOnce() -> R) -> (R, u64) {
    ALLOCS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCS.with(Cell::get))
}

#[test]
fn on_cycle_does_not_allocate() {
    let raw = BoltWriterConfigRaw {
        zones: 49,
        zones_per_node: 16,
        first_node_id: 1,
        max_move_pct_per_write: 1.0,
        write_every_cycles: 2,
        heartbeat_timeout_cycles: 10,
        startup_timeout_cycles: 3,
        reconnect_backoff_min_cycles: 1,
        reconnect_backoff_max_cycles: 4,
        safe_start_pct: 40.0,
        setpoint_min_pct: 0.0,
        setpoint_max_pct: 100.0,
    };
    let cfg = raw.validate("can.writer").unwrap();
    let map = cfg.zone_map;
    let hub = MemoryHub::new(4096);
    let mut bus = hub.endpoint();
    let link = bus.link_switch();
    let mut nodes = hub.endpoint();
    let mut writer = BoltWriter::new(cfg).unwrap();
    let mut target = vec![50.0; 49];
    let manual: Vec<Option<f64>> = (0..49).map(|z| (z == 7).then_some(33.0)).collect();
    let status: Vec<_> = (0..49)
        .map(|z| {
            let s = ZoneStatus {
                zone: z,
                applied_pct: 45.0,
                output_pct: 45.0,
                faults: FaultBits(0),
            };
            map.encode_status(&s).unwrap()
        })
        .collect();
    let heartbeats: Vec<_> = map
        .node_ids()
        .map(|n| map.encode_heartbeat(n, NmtState::Operational).unwrap())
        .collect();

    // The counter itself sees allocations on this thread.
    let (v, probe) = measured(|| Vec::<u8>::with_capacity(8));
    assert_eq!((v.capacity() >= 8, probe), (true, 1));

    let mut total = 0;
    for cycle in 0..200u64 {
        if cycle % 5 == 0 {
            for f in status.iter().chain(&heartbeats) {
                nodes.send(f).unwrap();
            }
        }
        link.set_up(!(100..110).contains(&cycle));
        target[3] = if cycle % 17 == 0 { f64::NAN } else { 60.0 };
        let (_, n) = measured(|| {
            writer.on_cycle(cycle, Some(&target), &manual, cycle % 50 == 49, &mut bus);
        });
        total += n;
        while nodes.try_recv().unwrap().is_some() {}
    }
    let r = writer.report();
    assert!(r.started && r.counters.frames_sent > 0 && r.counters.reconnects > 0);
    assert_eq!(total, 0, "on_cycle allocated {total} times over 200 cycles");
}
