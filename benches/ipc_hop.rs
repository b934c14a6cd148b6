//! One iceoryx2 hop of the lane-map → control payload ([`LaneProfile`], ~16 KB, 245 lanes
//! filled), through the runtime's own [`Ipc`] wrappers (each thread opens its own node:
//! iceoryx2 ports are single-threaded), in one of two modes:
//! - `--mode in-place` (the default, what the tasks do): the producer loans a zeroed chunk
//!   (`Pub::loan`), writes the payload's used fields into it (as the lane-map task writes its
//!   mapper's profile) and sends it; the subscriber takes the sample (`Sub::next`) and reads the
//!   fields it checks where they lie;
//! - `--mode copy` (before): the producer copies a whole prepared payload in by value
//!   (`Pub::publish`) and the subscriber copies the whole sample out (`Sub::latest_one`), then
//!   reads the same fields from its copy.
//!
//! A hop runs from just before the loan (or `publish`) in one thread to just after the
//! subscriber has read the hop index, the send time and the check fields in the other.
//!
//! Run: `cargo bench -p filmcd --bench ipc_hop -- --hops 100000` (`--warmup N`, default 1000;
//! `--priority P` puts both threads on SCHED_FIFO P, pinned to CPUs 0 and 1 so the two spinning
//! threads never share a core; `--payload stats` sends the ~1.8 KB [`Stats`] instead, which
//! separates iceoryx2's fixed cost from the cost of moving 16 KB).
//!
//! The publisher stamps CLOCK_MONOTONIC into the payload, sends, and waits for the subscriber's
//! acknowledgement before the next send, so each hop is measured unqueued (the runtime sends
//! one profile per cycle, never a burst). The subscriber busy-polls. The line id carries the pid
//! so parallel test runs never share the service.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread;
use std::time::Duration;

use anyhow::bail;
use clap::Parser;
use filmcd::clock::{Clock, MonotonicClock, Nanos};
use filmcd::config::RtConfig;
use filmcd::ipc::{Ipc, Pub, Sub};
use filmcd::rt;
use filmcd::shm::{LaneProfile, Stats, ZeroValid, topic};
use filmcd_bench::{quantile, sorted_us};
use filmcd_core::response::SpatialResponse;
use iceoryx2::prelude::ZeroCopySend;

/// A hop that takes longer than this is a lost sample, not a slow one.
const ACK_TIMEOUT: Duration = Duration::from_secs(2);

/// `cargo bench -p filmcd --bench ipc_hop -- [flags]`
#[derive(clap::Parser)]
struct Args {
    /// Measured hops.
    #[arg(long, default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1..))]
    hops: u64,
    /// Hops sent before measuring.
    #[arg(long, default_value_t = 1000)]
    warmup: u64,
    /// SCHED_FIFO priority of both threads, pinned to CPUs 0 and 1; 0 = normal scheduler, unpinned.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(i32).range(0..=99))]
    priority: i32,
    /// The payload to send.
    #[arg(long, value_enum, default_value_t = Payload::LaneProfile)]
    payload: Payload,
    /// How the payload is written and read.
    #[arg(long, value_enum, default_value_t = Mode::InPlace)]
    mode: Mode,
    /// One JSON object of the figures on stdout (the table goes to stderr).
    #[arg(long)]
    json: bool,
    /// Passed by `cargo bench` to benches without the libtest harness.
    #[arg(long, hide = true)]
    bench: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Payload {
    LaneProfile,
    Stats,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Mode {
    /// Written into the loaned chunk and read where it lies.
    InPlace,
    /// Copied in and out by value.
    Copy,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::InPlace => "in-place",
            Mode::Copy => "copy",
        }
    }
}

/// What the two threads share: the subscriber's readiness, its acknowledgement (hops
/// received so far) and an abort flag either side raises on error.
#[derive(Default)]
struct Handshake {
    ready: AtomicBool,
    acked: AtomicU64,
    abort: AtomicBool,
}

/// A payload the hop carries, and where the bench keeps the hop index and send time in it
/// (bench-only meanings of ordinary fields).
trait HopPayload: core::fmt::Debug + ZeroCopySend + Copy + ZeroValid + 'static {
    const TOPIC: &'static str;
    /// A representative value, on the heap (a `LaneProfile` is 16 KB).
    fn filled() -> Box<Self>;
    /// Writes the fields of `self` (a `filled` value) a producer sets into a zeroed `slot`, as
    /// a task writes its state into the loaned chunk.
    fn write_into(&self, slot: &mut Self);
    fn mark(&mut self, seq: u64, t_send: Nanos);
    /// (hop index, send time).
    fn marks(&self) -> (u64, Nanos);
    /// The content `filled` put in arrived unchanged.
    fn intact(&self) -> bool;
}

impl HopPayload for LaneProfile {
    const TOPIC: &'static str = topic::LANE_PROFILE;

    /// The real-life profile of the thesis (§4.1.1: 49 zones, 245 lanes), every lane valid,
    /// each zone's value read at its centre lane.
    fn filled() -> Box<Self> {
        let geom = SpatialResponse::thesis_49();
        let mut p = Box::<LaneProfile>::default();
        p.lanes = geom.lanes as u32;
        p.zones = geom.zones as u32;
        p.valid = 1;
        p.right_edge_mm = 10.0 * geom.lanes as f64;
        for l in 0..geom.lanes {
            p.lane_pct[l] = 0.8 * (l as f64 * 0.13).sin();
            p.lane_valid[l] = 1;
        }
        for z in 0..geom.zones {
            p.zone_pct[z] = p.lane_pct[geom.centre_lane(z).round() as usize];
        }
        p
    }
    fn write_into(&self, slot: &mut Self) {
        let (lanes, zones) = (self.lanes as usize, self.zones as usize);
        slot.lanes = self.lanes;
        slot.zones = self.zones;
        slot.valid = self.valid;
        slot.right_edge_mm = self.right_edge_mm;
        slot.lane_pct[..lanes].copy_from_slice(&self.lane_pct[..lanes]);
        slot.lane_valid[..lanes].copy_from_slice(&self.lane_valid[..lanes]);
        slot.zone_pct[..zones].copy_from_slice(&self.zone_pct[..zones]);
    }
    fn mark(&mut self, seq: u64, t_send: Nanos) {
        self.stamp.cycle = seq;
        self.traverse = t_send;
    }
    fn marks(&self) -> (u64, Nanos) {
        (self.stamp.cycle, self.traverse)
    }
    fn intact(&self) -> bool {
        let geom = SpatialResponse::thesis_49();
        self.lanes as usize == geom.lanes && self.lane_valid[geom.lanes - 1] == 1
    }
}

impl HopPayload for Stats {
    const TOPIC: &'static str = topic::STATS;

    fn filled() -> Box<Self> {
        Box::new(Stats {
            period_us: 1000.0,
            ..Stats::default()
        })
    }
    fn write_into(&self, slot: &mut Self) {
        slot.period_us = self.period_us;
    }
    fn mark(&mut self, seq: u64, t_send: Nanos) {
        self.stamp.cycle = seq;
        self.cycles = t_send;
    }
    fn marks(&self) -> (u64, Nanos) {
        (self.stamp.cycle, self.cycles)
    }
    fn intact(&self) -> bool {
        self.period_us == 1000.0
    }
}

/// SCHED_FIFO on `cpu` for the calling thread when a priority is asked; refusals are reported.
fn realtime(priority: i32, cpu: usize) -> String {
    if priority == 0 {
        return "normal".into();
    }
    let g = rt::apply(&RtConfig {
        mlockall: true,
        priority: Some(priority),
        cpu_affinity: vec![cpu],
    });
    format!(
        "FIFO {:?} on CPU {cpu} (pinned {})",
        g.fifo_priority, g.affinity
    )
}

/// One hop's send in `mode`.
fn send<P: HopPayload>(
    p: &Pub<P>,
    mode: Mode,
    src: &mut P,
    seq: u64,
    t_send: Nanos,
) -> anyhow::Result<()> {
    match mode {
        Mode::InPlace => {
            let mut slot = p.loan()?;
            src.write_into(&mut slot);
            slot.mark(seq, t_send);
            slot.send()?;
        }
        Mode::Copy => {
            src.mark(seq, t_send);
            p.publish(src)?;
        }
    }
    Ok(())
}

/// One hop's receive in `mode`: the hop's marks and whether it is intact, once one arrived.
fn receive<P: HopPayload>(
    s: &Sub<P>,
    mode: Mode,
    out: &mut P,
) -> anyhow::Result<Option<((u64, Nanos), bool)>> {
    Ok(match mode {
        Mode::InPlace => s.next()?.map(|p| (p.marks(), p.intact())),
        Mode::Copy => s.latest_one(out)?.then(|| (out.marks(), out.intact())),
    })
}

/// Sends `total` payloads, one per acknowledgement; returns the duration of each send.
fn publisher<P: HopPayload>(
    line: &str,
    mode: Mode,
    total: usize,
    hs: &Handshake,
) -> anyhow::Result<Vec<u64>> {
    let clock = MonotonicClock;
    let ipc = Ipc::open(line, "hop-pub")?;
    while !hs.ready.load(Ordering::Acquire) {
        if hs.abort.load(Ordering::Relaxed) {
            bail!("subscriber failed to start");
        }
        thread::sleep(Duration::from_millis(1));
    }
    let p = ipc.publisher::<P>(P::TOPIC)?;
    let mut msg = P::filled();
    let mut publish_ns = Vec::with_capacity(total);
    for seq in 0..total as u64 {
        let t_send = clock.now();
        send(&p, mode, &mut msg, seq, t_send)?;
        publish_ns.push(clock.now() - t_send);
        let give_up = t_send + ACK_TIMEOUT.as_nanos() as u64;
        while hs.acked.load(Ordering::Acquire) <= seq {
            if hs.abort.load(Ordering::Relaxed) {
                bail!("subscriber aborted at hop {seq}");
            }
            if clock.now() > give_up {
                bail!("hop {seq} not acknowledged within {ACK_TIMEOUT:?}");
            }
            std::hint::spin_loop();
        }
    }
    Ok(publish_ns)
}

/// Busy-polls for `total` payloads; returns each hop's latency (read − send).
fn subscriber<P: HopPayload>(
    line: &str,
    mode: Mode,
    total: usize,
    hs: &Handshake,
) -> anyhow::Result<Vec<u64>> {
    let clock = MonotonicClock;
    let ipc = Ipc::open(line, "hop-sub")?;
    let s = ipc.subscriber::<P>(P::TOPIC)?;
    hs.ready.store(true, Ordering::Release);
    let mut out = P::boxed_zeroed();
    let mut hop_ns = Vec::with_capacity(total);
    let mut expected = 0u64;
    while (expected as usize) < total {
        if hs.abort.load(Ordering::Relaxed) {
            bail!("publisher aborted at hop {expected}");
        }
        let Some(((seq, t_send), intact)) = receive(&s, mode, &mut out)? else {
            std::hint::spin_loop();
            continue;
        };
        let t_recv = clock.now();
        if seq != expected || !intact {
            bail!("hop {expected}: received hop {seq}, intact {intact}");
        }
        hop_ns.push(t_recv.saturating_sub(t_send));
        expected += 1;
        hs.acked.store(expected, Ordering::Release);
    }
    Ok(hop_ns)
}

/// A line of the text report: stdout, or stderr under `--json`.
fn say(json: bool, line: String) {
    if json {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
}

/// Prints one table row and returns its figures (µs) as JSON.
fn row(json: bool, name: &str, ns: &[u64]) -> serde_json::Value {
    let us = sorted_us(ns);
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    let q = |p| quantile(&us, p);
    say(
        json,
        format!(
            "| {name} | {} | {mean:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            us.len(),
            q(0.5),
            q(0.9),
            q(0.99),
            q(0.999),
            q(1.0)
        ),
    );
    serde_json::json!({
        "samples": us.len(), "mean": mean, "p50": q(0.5), "p90": q(0.9), "p99": q(0.99),
        "p999": q(0.999), "max": q(1.0),
    })
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let a = Args::parse();
    if a.payload == Payload::Stats {
        run::<Stats>(&a, "Stats")
    } else {
        run::<LaneProfile>(&a, "LaneProfile")
    }
}

fn run<P: HopPayload>(a: &Args, name: &str) -> anyhow::Result<()> {
    let warmup = a.warmup as usize;
    let total = warmup + a.hops as usize;
    let line = format!("bench-hop-{}", std::process::id());
    let hs = Arc::new(Handshake::default());

    let (prio, mode) = (a.priority, a.mode);
    let sub = {
        let (hs, line) = (hs.clone(), line.clone());
        thread::spawn(move || {
            let sched = realtime(prio, 1);
            let r = subscriber::<P>(&line, mode, total, &hs).map(|v| (v, sched));
            if r.is_err() {
                hs.abort.store(true, Ordering::Relaxed);
            }
            r
        })
    };
    let pub_sched = realtime(prio, 0);
    let published = publisher::<P>(&line, mode, total, &hs);
    if published.is_err() {
        hs.abort.store(true, Ordering::Relaxed);
    }
    let received = sub
        .join()
        .map_err(|_| anyhow::anyhow!("subscriber thread panicked"))?;
    let (publish_ns, (hop_ns, sub_sched)) = (published?, received?);

    say(
        a.json,
        format!(
            "ipc_hop: {name} {} bytes, {} mode, {} hops after {} warm-up, line {line}; \
             publisher {pub_sched}, subscriber {sub_sched}",
            size_of::<P>(),
            mode.name(),
            a.hops,
            a.warmup
        ),
    );
    say(a.json, String::new());
    say(
        a.json,
        "| µs | samples | mean | p50 | p90 | p99 | p99.9 | max |".into(),
    );
    say(a.json, "|---|---|---|---|---|---|---|---|".into());
    let hop = row(a.json, "hop: send → payload read", &hop_ns[warmup..]);
    let send = row(
        a.json,
        "send alone (loan, write, send / publish)",
        &publish_ns[warmup..],
    );
    say(
        a.json,
        format!(
            "RESULT hops={} priority={prio} mode={} bytes={} hop_p50_us={:.2} hop_p99_us={:.2}",
            a.hops,
            mode.name(),
            size_of::<P>(),
            hop["p50"].as_f64().unwrap_or(f64::NAN),
            hop["p99"].as_f64().unwrap_or(f64::NAN)
        ),
    );
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "ipc_hop",
                "unit": "us",
                "payload": name,
                "bytes": size_of::<P>(),
                "mode": mode.name(),
                "priority": prio,
                "hops": a.hops,
                "statistic": "nearest-rank percentiles over the hops of one run",
                "hop": hop,
                "send": send,
            })
        );
    }
    Ok(())
}
