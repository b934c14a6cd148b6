//! How many setpoint frames per second the die-bolt writer sustains over cannelloni on
//! loopback against the plant's hub, and what one `on_cycle` costs.
//!
//! Run: `cargo bench -p filmcd --bench can_writer [-- --json]` (FILMCD_BENCH_SECS=3 by default;
//! `--json`: one JSON object of the figures on stdout, the text on stderr).
//! The writer drives the largest map that fits the CANopen node range (2032 zones, 508 RPDO
//! frames per write) every cycle, as fast as it can; a plant thread drains the hub, feeds the
//! heater emulation and sends its status frames back, as in the HIL.

use filmcd::can::CanBus;
use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::can::memory::MemoryHub;
use filmcd::can::writer::BoltWriter;
use filmcd::config::writer::BoltWriterConfigRaw;
use filmcd_bench::{BenchArgs, Percentiles};
use filmcd_plant::bus::{CanHub, HubConfig};
use filmcd_plant::heaters::{HeaterNodes, HeaterNodesConfigRaw};
use serde_json::{Value, json};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread;
use std::time::{Duration, Instant};

const ZONES: usize = 2032;

fn writer_cfg() -> BoltWriterConfigRaw {
    BoltWriterConfigRaw {
        zones: ZONES,
        zones_per_node: 16,
        first_node_id: 1,
        max_move_pct_per_write: 0.5,
        write_every_cycles: 1,
        heartbeat_timeout_cycles: 1_000_000,
        startup_timeout_cycles: 0,
        reconnect_backoff_min_cycles: 1,
        reconnect_backoff_max_cycles: 16,
        safe_start_pct: 50.0,
        setpoint_min_pct: 0.0,
        setpoint_max_pct: 100.0,
    }
}

/// Prints one line of `on_cycle` timings and returns them as JSON (µs).
fn report_latency(args: &BenchArgs, name: &str, us: &[f64]) -> Value {
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    let p = Percentiles::of(us);
    args.say(format!(
        "{name}: on_cycle µs mean {mean:.1}  p50 {:.1}  p99 {:.1}  max {:.1}  ({} cycles)",
        p.p50, p.p99, p.max, p.samples
    ));
    json!({ "mean": mean, "p50": p.p50, "p99": p.p99, "max": p.max, "samples": p.samples })
}

fn target(cycle: u64) -> Vec<f64> {
    (0..ZONES)
        .map(|z| 50.0 + 10.0 * ((z as f64 * 0.01 + cycle as f64 * 0.1).sin()))
        .collect()
}

fn cannelloni_throughput(args: &BenchArgs, secs: f64) -> Value {
    let hub = Arc::new(CanHub::start(HubConfig::new("127.0.0.1:0".parse().unwrap())).unwrap());
    let stop = Arc::new(AtomicBool::new(false));
    let received = Arc::new(AtomicU64::new(0));
    let plant = {
        let (hub, stop, received) = (hub.clone(), stop.clone(), received.clone());
        thread::spawn(move || {
            let raw = HeaterNodesConfigRaw {
                zones_per_node: 16,
                first_node_id: 1,
                heartbeat_period_s: 0.1,
                status_period_s: 0.1,
                rate_limit_pct_per_s: 5.0,
                output_tau_s: 1.0,
                initial_applied_pct: 50.0,
                // Measures the setpoint path, not the NMT start-up.
                boot_operational: true,
            };
            let mut heaters = HeaterNodes::new(raw.validate(ZONES, "bench").unwrap());
            let mut out = Vec::with_capacity(4 * ZONES);
            let mut last = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                if let Some(f) = hub.recv_timeout(Duration::from_millis(1)) {
                    received.fetch_add(1, Ordering::Relaxed);
                    heaters.on_frame(&f);
                    while let Some(f) = hub.try_recv() {
                        received.fetch_add(1, Ordering::Relaxed);
                        heaters.on_frame(&f);
                    }
                }
                let now = Instant::now();
                heaters.step((now - last).as_secs_f64(), &mut out);
                last = now;
                for f in out.drain(..) {
                    hub.send(&f);
                }
            }
        })
    };
    let mut cfg = CannelloniConfig::new(hub.local_addr());
    cfg.tx_buffer_bytes = 256 * 1024;
    let mut bus = CannelloniBus::connect(cfg).unwrap();
    while hub.client_count() < 1 {
        thread::sleep(Duration::from_millis(1));
    }
    let mut writer = BoltWriter::new(writer_cfg().validate("bench").unwrap()).unwrap();
    let manual = vec![None; ZONES];
    let targets: Vec<Vec<f64>> = (0..64).map(target).collect();
    let mut lat = Vec::new();
    let t0 = Instant::now();
    let mut cycle = 0u64;
    while t0.elapsed().as_secs_f64() < secs {
        let t = Instant::now();
        writer.on_cycle(
            cycle,
            Some(&targets[(cycle % 64) as usize]),
            &manual,
            false,
            &mut bus,
        );
        lat.push(t.elapsed().as_secs_f64() * 1e6);
        cycle += 1;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    // Let the hub catch up with what is already on the wire before counting.
    let sent = writer.report().counters.frames_sent;
    let t_drain = Instant::now();
    while received.load(Ordering::Relaxed) < sent && t_drain.elapsed() < Duration::from_secs(5) {
        let _ = bus.try_recv();
        thread::sleep(Duration::from_millis(1));
    }
    let drain_s = t_drain.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    plant.join().unwrap();
    let c = writer.report().counters;
    let got = received.load(Ordering::Relaxed);
    let frames_per_write = writer.zone_map().setpoint_frame_count();
    args.say(format!(
        "cannelloni loopback, {ZONES} zones ({frames_per_write} frames/write): {cycle} cycles in {elapsed:.2} s"
    ));
    args.say(format!(
        "  frames sent {sent} ({:.0}/s), received by hub {got} ({:.0}/s incl. {drain_s:.2} s drain), \
         tx-buffer-full/bus errors {}, reconnects {}, status rx {}",
        sent as f64 / elapsed,
        got as f64 / (elapsed + drain_s),
        c.bus_errors,
        c.reconnects,
        c.rx_frames
    ));
    json!({
        "frames_per_write": frames_per_write,
        "cycles": cycle,
        "seconds": elapsed,
        "frames_sent_per_s": sent as f64 / elapsed,
        "frames_received_per_s": got as f64 / (elapsed + drain_s),
        "bus_errors": c.bus_errors,
        "reconnects": c.reconnects,
        "on_cycle_us": report_latency(args, "  cannelloni", &lat),
    })
}

fn memory_cycle_cost(args: &BenchArgs, secs: f64) -> Value {
    let hub = MemoryHub::new(1024);
    let mut bus = hub.endpoint();
    let mut sink = hub.endpoint();
    let mut writer = BoltWriter::new(writer_cfg().validate("bench").unwrap()).unwrap();
    let manual = vec![None; ZONES];
    let targets: Vec<Vec<f64>> = (0..64).map(target).collect();
    let mut lat = Vec::new();
    let t0 = Instant::now();
    let mut cycle = 0u64;
    while t0.elapsed().as_secs_f64() < secs {
        let t = Instant::now();
        writer.on_cycle(
            cycle,
            Some(&targets[(cycle % 64) as usize]),
            &manual,
            false,
            &mut bus,
        );
        lat.push(t.elapsed().as_secs_f64() * 1e6);
        while let Ok(Some(_)) = sink.try_recv() {}
        cycle += 1;
    }
    report_latency(args, &format!("in-memory bus, {ZONES} zones"), &lat)
}

fn main() {
    let secs: f64 = std::env::var("FILMCD_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let args = BenchArgs::from_env("can_writer [--json]", false);
    let memory = memory_cycle_cost(&args, secs.min(2.0));
    let cannelloni = cannelloni_throughput(&args, secs);
    if args.json {
        println!(
            "{}",
            json!({
                "bench": "can_writer",
                "zones": ZONES,
                "statistic": "nearest-rank percentiles of on_cycle over one run, µs",
                "memory_on_cycle_us": memory,
                "cannelloni": cannelloni,
            })
        );
    }
}
