//! Latency of the die-bolt path: from the control task's publish of new `Setpoints` on
//! iceoryx2 to the arrival at the plant of the CAN frame carrying them, over cannelloni on
//! loopback.
//!
//! Run: `cargo bench -p filmcd --bench can_latency [-- --json]` (FILMCD_BENCH_SAMPLES=2000 by
//! default; `--json`: one JSON object of the figures on stdout, the table on stderr).
//!
//! Three threads, as in the HIL: the plant (the `CanHub` cannelloni server plus `HeaterNodes`,
//! which answer status so the writer starts), the writer (`WriterTask` in a `Scheduler` on
//! CLOCK_MONOTONIC, the runtime's own config from `runtime-config/line.toml` with the writer
//! period set to one cycle) and a stand-in control task with its own iceoryx2 node. The
//! control thread publishes a new zone-0 target every 2–3 writer periods (jittered so it does
//! not phase-lock with the writer's cycle), one step of 0.01 % so the writer's per-move limit
//! lets it out at once; the plant timestamps each RPDO whose zone-0 value changed. A sample is
//! matched to its publish by value (the values repeat only every `DISTINCT` publishes).
//!
//! What is measured: iceoryx2 publish → the writer's next cycle (it polls once per cycle, so
//! about half a period on average) → `BoltWriter` encoding → TCP loopback → the hub's client
//! thread decoding → the channel to the plant thread. Threads run at normal priority.

use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::can::writer::BoltWriter;
use filmcd::clock::{Clock, MonotonicClock, Nanos};
use filmcd::config::RuntimeConfig;
use filmcd::ids::TaskId;
use filmcd::ipc::Ipc;
use filmcd::scheduler::{NoInputs, Scheduler};
use filmcd::shm::{Setpoints, Stats, WriterStatus, topic};
use filmcd::tasks::busrec::Unrecorded;
use filmcd::tasks::writer::{WriterTask, ZoneStart};
use filmcd_bench::{BenchArgs, quantile};
use filmcd_core::wire::diebolt::{DieBoltMessage, ZoneMap};
use filmcd_plant::bus::{CanHub, HubConfig};
use filmcd_plant::heaters::{HeaterNodes, HeaterNodesConfigRaw};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::Duration;

/// Zone-0 targets cycle through this many distinct values, 0.01 % apart (the wire resolution).
const DISTINCT: u32 = 400;
/// Lowest zone-0 target, in 0.01 % counts; the wrap back from the top is a 3.99 % move, inside
/// the config's 5 % per-write limit.
const BASE_COUNTS: u32 = 4800;
/// How far past the cursor an arrival may be and still match its publish.
const MATCH_WINDOW: usize = 8;

fn target_counts(i: usize) -> u32 {
    BASE_COUNTS + (i as u32 % DISTINCT)
}

/// The shipped runtime config with the scheduler at `period_ms`, the writer sending every
/// cycle, and the overrun safe state out of reach (a latched hold would stop the samples; the
/// overruns are counted and reported instead). Cycle counts derive from the periods as live.
fn runtime_config(period_ms: f64, line_id: &str) -> anyhow::Result<RuntimeConfig> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("runtime-config/line.toml");
    let mut table: toml::Table = std::fs::read_to_string(&path)?.parse()?;
    let set = |t: &mut toml::Table, section: &str, key: &str, v: toml::Value| {
        if let Some(s) = t.get_mut(section).and_then(|s| s.as_table_mut()) {
            s.insert(key.into(), v);
        }
    };
    set(&mut table, "line", "id", line_id.into());
    set(&mut table, "scheduler", "period_ms", period_ms.into());
    set(
        &mut table,
        "scheduler",
        "overrun_limit",
        1_000_000i64.into(),
    );
    set(&mut table, "writer", "write_period_ms", period_ms.into());
    if let Some(tasks) = table.get_mut("tasks").and_then(|t| t.as_table_mut()) {
        for task in tasks.iter_mut().filter_map(|(_, t)| t.as_table_mut()) {
            task.insert("budget_ms".into(), period_ms.min(2.0).into());
        }
    }
    table.remove("socket");
    Ok(RuntimeConfig::from_toml(&path, &toml::to_string(&table)?)?)
}

/// The plant's heater nodes for `map`, all starting at 50 % applied.
fn heater_nodes(map: &ZoneMap) -> anyhow::Result<HeaterNodes> {
    let raw = HeaterNodesConfigRaw {
        zones_per_node: map.zones_per_node(),
        first_node_id: map.first_node_id(),
        heartbeat_period_s: 0.1,
        status_period_s: 0.1,
        rate_limit_pct_per_s: 5.0,
        output_tau_s: 1.0,
        initial_applied_pct: 50.0,
        // Measures the setpoint path, not the NMT start-up.
        boot_operational: true,
    };
    Ok(HeaterNodes::new(
        raw.validate(map.zones(), "bench.heaters")?,
    ))
}

/// Plant loop: serve the heaters and timestamp every RPDO whose zone-0 value changed.
fn plant(
    hub: Arc<CanHub>,
    mut heaters: HeaterNodes,
    stop: Arc<AtomicBool>,
    cap: usize,
) -> Vec<(u32, Nanos)> {
    let clock = MonotonicClock;
    let map = *heaters.zone_map();
    let mut arrivals = Vec::with_capacity(cap);
    let mut last_zone0 = None;
    let mut out = Vec::with_capacity(4 * map.zones());
    let mut last = clock.now();
    while !stop.load(Ordering::Relaxed) {
        let mut next = hub.recv_timeout(Duration::from_millis(1));
        while let Some(f) = next {
            let now = clock.now();
            if let Ok(DieBoltMessage::Setpoints {
                first_zone: 0, pct, ..
            }) = map.decode(&f)
            {
                let counts = (pct[0] * 100.0).round() as u32;
                if last_zone0 != Some(counts) {
                    last_zone0 = Some(counts);
                    arrivals.push((counts, now));
                }
            }
            heaters.on_frame(&f);
            next = hub.try_recv();
        }
        let now = clock.now();
        heaters.step((now - last) as f64 * 1e-9, &mut out);
        last = now;
        for f in out.drain(..) {
            hub.send(&f);
        }
    }
    arrivals
}

/// Writer thread: builds the task and scheduler on the cycle thread (ports are !Send), hands
/// back the stop handle once its ports exist, runs until stopped and returns the timing stats.
fn writer(
    cfg: RuntimeConfig,
    peer: std::net::SocketAddr,
    ready: mpsc::Sender<Arc<AtomicBool>>,
) -> anyhow::Result<Stats> {
    let ipc = Ipc::open(&cfg.line_id, "bench-writer")?;
    let mut cc = CannelloniConfig::new(peer);
    cc.connect_timeout = cfg.writer.connect_timeout;
    let bus = Unrecorded(CannelloniBus::connect(cc)?);
    let task = WriterTask::new(
        BoltWriter::new(cfg.writer.bolt.clone())?,
        Box::new(bus),
        ipc.subscriber(topic::SETPOINTS)?,
        ipc.publisher(topic::WRITER_STATUS)?,
        cfg.writer.control_timeout_cycles,
        ZoneStart::default(),
    );
    let mut sched = Scheduler::new(MonotonicClock, cfg.scheduler.clone(), Box::new(NoInputs));
    sched.add(Box::new(task), cfg.task(TaskId::BoltWriter).clone());
    ready.send(sched.stop_handle())?;
    sched.run(None);
    sched.refresh_stats();
    Ok(*sched.stats())
}

/// Control stand-in: waits for the writer to start, then publishes `samples` new zone-0
/// targets, returning (target counts, publish time) for each.
fn control(
    line_id: &str,
    zones: usize,
    period_ns: Nanos,
    samples: usize,
) -> anyhow::Result<Vec<(u32, Nanos)>> {
    let clock = MonotonicClock;
    let ipc = Ipc::open(line_id, "bench-control")?;
    let out = ipc.publisher::<Setpoints>(topic::SETPOINTS)?;
    let status_in = ipc.subscriber::<WriterStatus>(topic::WRITER_STATUS)?;
    let mut status = Box::<WriterStatus>::default();
    let give_up = clock.now() + 10_000_000_000;
    while status.started == 0 {
        anyhow::ensure!(clock.now() < give_up, "writer did not start within 10 s");
        status_in.latest(&mut status)?;
        thread::sleep(Duration::from_millis(5));
    }
    let mut sp = Box::<Setpoints>::default();
    sp.zones = zones as u32;
    sp.initialised = 1;
    sp.target_pct[..zones].fill(50.0);
    let mut published = Vec::with_capacity(samples);
    // xorshift64: jitter of the publish instant within one writer period.
    let mut rng: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut last = clock.now();
    for i in 0..samples {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        // From the last actual publish, not a fixed grid: a thread woken late must not then
        // publish twice within one writer cycle (the first would never be sent).
        clock.sleep_until(last + 2 * period_ns + rng % period_ns);
        let counts = target_counts(i);
        sp.target_pct[0] = f64::from(counts) / 100.0;
        sp.steps = i as u64 + 1;
        sp.stamp.cycle = i as u64;
        let t = clock.now();
        out.publish(&sp)?;
        published.push((counts, t));
        last = t;
    }
    // Let the last write reach the plant before the caller stops it.
    thread::sleep(Duration::from_nanos(5 * period_ns));
    Ok(published)
}

/// Latency per publish in µs, by value; publishes whose value never arrived are left out.
fn match_latencies(published: &[(u32, Nanos)], arrivals: &[(u32, Nanos)]) -> Vec<f64> {
    let mut lat = Vec::with_capacity(published.len());
    let mut cursor = 0;
    for &(counts, t_pub) in published {
        let end = (cursor + MATCH_WINDOW).min(arrivals.len());
        let hit = (cursor..end).find(|&j| arrivals[j].0 == counts && arrivals[j].1 >= t_pub);
        if let Some(j) = hit {
            lat.push((arrivals[j].1 - t_pub) as f64 * 1e-3);
            cursor = j + 1;
        }
    }
    lat
}

struct Outcome {
    period_ms: f64,
    published: usize,
    lat_us: Vec<f64>,
    stats: Stats,
}

fn run(period_ms: f64, samples: usize) -> anyhow::Result<Outcome> {
    let line_id = format!("canlat{}p{}", std::process::id(), period_ms as u64);
    let cfg = runtime_config(period_ms, &line_id)?;
    let heaters = heater_nodes(&cfg.writer.bolt.zone_map)?;
    let zones = cfg.zones;
    let period_ns = cfg.scheduler.period.as_nanos() as Nanos;
    let hub = Arc::new(CanHub::start(HubConfig::new("127.0.0.1:0".parse()?))?);
    let stop_plant = Arc::new(AtomicBool::new(false));
    let plant_thread = {
        let (hub, stop) = (hub.clone(), stop_plant.clone());
        thread::spawn(move || plant(hub, heaters, stop, 4 * samples + 64))
    };
    let (ready_tx, ready_rx) = mpsc::channel();
    let peer = hub.local_addr();
    let writer_thread = thread::spawn(move || writer(cfg, peer, ready_tx));
    let stop_writer = ready_rx.recv_timeout(Duration::from_secs(10));
    let published = match stop_writer {
        Ok(_) => control(&line_id, zones, period_ns, samples),
        Err(_) => Err(anyhow::anyhow!("writer thread failed to start")),
    };
    if let Ok(stop) = &stop_writer {
        stop.store(true, Ordering::Relaxed);
    }
    let stats = writer_thread
        .join()
        .map_err(|_| anyhow::anyhow!("writer thread panicked"))??;
    stop_plant.store(true, Ordering::Relaxed);
    let arrivals = plant_thread
        .join()
        .map_err(|_| anyhow::anyhow!("plant thread panicked"))?;
    let published = published?;
    Ok(Outcome {
        period_ms,
        published: published.len(),
        lat_us: match_latencies(&published, &arrivals),
        stats,
    })
}

/// Prints the table (through `args`) and returns the figures as JSON.
fn print_table(args: &BenchArgs, outcomes: &mut [Outcome]) -> serde_json::Value {
    args.say("");
    args.say(
        "| writer period | samples (matched/published) | p50 µs | p99 µs | max µs | mean µs \
         | cycle-start p99 µs | overruns |",
    );
    args.say("|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for o in outcomes.iter_mut() {
        let lat = &mut o.lat_us;
        if lat.is_empty() {
            args.say(format!(
                "| {} ms | 0/{} | – | – | – | – | – | – |",
                o.period_ms, o.published
            ));
            rows.push(serde_json::json!({
                "writer_period_ms": o.period_ms, "published": o.published, "matched": 0,
            }));
            continue;
        }
        lat.sort_by(f64::total_cmp);
        let mean = lat.iter().sum::<f64>() / lat.len() as f64;
        let (p50, p99, max) = (quantile(lat, 0.5), quantile(lat, 0.99), lat[lat.len() - 1]);
        args.say(format!(
            "| {} ms | {}/{} | {p50:.0} | {p99:.0} | {max:.0} | {mean:.0} | {:.0} | {} |",
            o.period_ms,
            lat.len(),
            o.published,
            o.stats.cycle_start_latency.p99_us,
            o.stats.overruns,
        ));
        rows.push(serde_json::json!({
            "writer_period_ms": o.period_ms,
            "published": o.published,
            "matched": lat.len(),
            "latency_us": { "p50": p50, "p99": p99, "max": max, "mean": mean },
            "cycle_start_p99_us": o.stats.cycle_start_latency.p99_us,
            "overruns": o.stats.overruns,
        }));
    }
    serde_json::json!(rows)
}

fn main() -> anyhow::Result<()> {
    let args = BenchArgs::from_env("can_latency [--json]", false);
    let samples: usize = std::env::var("FILMCD_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let mut outcomes = Vec::new();
    for period_ms in [1.0, 10.0] {
        eprintln!("writer period {period_ms} ms: {samples} publishes…");
        outcomes.push(run(period_ms, samples)?);
    }
    let rows = print_table(&args, &mut outcomes);
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "can_latency",
                "statistic": "nearest-rank percentiles of publish → frame at the plant, one run",
                "periods": rows,
            })
        );
    }
    Ok(())
}
