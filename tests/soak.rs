//! Soak and chaos: the plant and the runtime (with its control task in a process of its own)
//! run for a span of line time at a high time scale, on the wall clock (the lockstep mode
//! cannot kill processes mid-tick), under a mixed fault schedule (`soak_support::schedule`):
//! heater nodes silent, gauge scan gaps and reboots, the control task, the plant and the
//! runtime killed with SIGKILL and started again, the MQTT broker of the runtime's Sparkplug B
//! client and the PostgreSQL server its historian replicates to killed and started again,
//! socket clients churning all the while. An independent observer on the bus decodes every
//! frame, an independent Sparkplug host every MQTT message.
//! It asserts:
//! - no frame undecodable or out of range, no setpoint jump beyond the writer's move limit
//!   (at any restart or elsewhere);
//! - every fault raises its alarm and clears it; no alarm raised but in a fault's window (its
//!   span and a grace after it) or one of the load-driven ones;
//! - operators get through the churn (every acknowledgement after a fault answered);
//! - each process incarnation's file descriptors and resident memory stay within a bound of
//!   their level after warm-up;
//! - the CD 2σ of the plant's true profile (its truth log) comes back after every fault to
//!   within a bound of its level before the first;
//! - after each broker restart the runtime's client is back: NBIRTH with a larger bdSeq, DBIRTH,
//!   DDATA and NDATA, Sparkplug's seq rules kept over the whole run, and the cycle and the bus
//!   untouched (overruns and CAN frame rates in the broker's window as elsewhere);
//! - after each PostgreSQL server restart the historian's replicator has a new session and no
//!   backlog before the next fault, and at the end the server holds exactly the SQLite file's
//!   rows, every runtime incarnation's: none lost, none twice, every value equal.
//!
//! Without mosquitto or a python for the Sparkplug host the soak runs without `[sparkplug]`
//! and says SKIPPED for the broker restarts; without PostgreSQL's server binaries it runs
//! without `[historian.postgres]` and says SKIPPED for the server restarts.
//!
//! `FILMCD_SOAK_HOURS` (default 2) sets the line time, `FILMCD_SOAK_SCALE` the time scale
//! (default 60 up to 2 h, else what puts the span in 14 min), `FILMCD_SOAK_REPORT` a file for
//! the figures as JSON. `bash tests/soak.sh [hours]` runs it.

mod common;
mod pg_support;
mod soak_support;
mod sparkplug_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use filmcd::control_socket::client::Client;
use filmcd_core::wire::diebolt::ZoneMap;
use serde_json::{Value, json};
use soak_support::alarms::{AlarmEvent, AlarmWatch};
use soak_support::churn::Churn;
use soak_support::mqtt::{Mark, Mqtt, sparkplug_checks};
use soak_support::observer::{BusObserver, Limits};
use soak_support::postgres::Pg;
use soak_support::probe::Series;
use soak_support::schedule::{self, Fault, Servers, Slot};
use soak_support::truth;
use sparkplug_support::{is, start_broker};

/// Process seconds of closed loop before the first fault: the loop settles and the 2σ it
/// settles at is the level every fault must come back to.
const SETTLE_PROCESS_S: f64 = 1800.0;
/// Process seconds after each fault in which the 2σ must come back (the plant's 60 s delay and
/// 120 s lag, and after a plant restart its heaters' climb back to the runtime's setpoints).
const RECOVERY_PROCESS_S: f64 = 900.0;
/// The 2σ has come back when the median of three consecutive records is within this factor of
/// the settled level, or this much above it (whichever is larger).
const RECOVERY_FACTOR: f64 = 1.5;
const RECOVERY_ABS_PCT: f64 = 0.05;
/// A fault's alarm may arrive this long after its start (the heartbeat and stale timeouts,
/// a loaded host) and must have cleared this long after its end, wall seconds.
const RAISE_GRACE_S: f64 = 6.0;
const CLEAR_GRACE_S: f64 = 20.0;
/// Alarms a host loaded far beyond its cores raises by itself: datagrams the kernel drops leave
/// traverses invalid (as `hil_demo_litter.rs` lets them pass), and a cycle thread starved of
/// the CPU for five periods in a row latches the safe state (seen at load 13 on 2 cores, with a
/// workspace build beside the run). Counted by name in the report, not failed.
const LOAD_DRIVEN: [&str; 3] = [
    "profile-invalid",
    "no-new-traverse",
    "cycle-overrun-safe-state",
];
/// Resource bounds per incarnation after its warm-up: resident memory at most this factor of
/// its warm-up peak plus this much, descriptors at most this many more.
const WARM_UP: Duration = Duration::from_secs(15);
const RSS_FACTOR: f64 = 1.25;
const RSS_SLACK_KB: u64 = 16 * 1024;
const FD_SLACK: u64 = 8;
/// The heater node silenced (the line's third of seven).
const SILENT_NODE: u32 = 3;
fn mark(run: &Run, mqtt: Option<&Mqtt>, bus: &BusObserver) -> Mark {
    let b = bus.report();
    Mark {
        at: Instant::now(),
        host: mqtt.map_or(0, |m| m.host.len()),
        runtime_n: run.runtime_n,
        overruns: request(&run.socket(), &json!({"cmd": "stats"}), 2)
            .ok()
            .and_then(|v| v["overruns"].as_u64()),
        setpoint_frames: b.setpoint_frames,
        status_frames: b.status_frames,
    }
}

struct Run {
    hil: Hil,
    plant: Option<Child>,
    runtime: Option<Child>,
    control: Option<Child>,
    plant_n: usize,
    runtime_n: usize,
    control_n: usize,
    truth_logs: Vec<(PathBuf, Instant)>,
    series: Vec<Series>,
}

impl Run {
    fn spawn(&self, cmd: &mut Command, log: &str) -> Child {
        cmd.stdout(Stdio::from(
            std::fs::File::create(self.hil.path(&format!("{log}.log"))).unwrap(),
        ))
        .stderr(Stdio::from(
            std::fs::File::create(self.hil.path(&format!("{log}.err"))).unwrap(),
        ))
        .spawn()
        .unwrap()
    }

    fn start_plant(&mut self, scenario: &str) {
        self.plant_n += 1;
        let n = self.plant_n;
        let sc = self.hil.path(&format!("scenario-{n}.toml"));
        std::fs::write(&sc, scenario).unwrap();
        let truth = self.hil.path(&format!("truth-{n}.jsonl"));
        let mut cmd = Command::new(plant_bin());
        cmd.arg("--config")
            .arg(&self.hil.plant_cfg)
            .arg("--scenario")
            .arg(&sc)
            .arg("--truth-log")
            .arg(&truth)
            .arg("--status-file")
            .arg(self.hil.path(&format!("plant-status-{n}.json")));
        let child = self.spawn(&mut cmd, &format!("plant-{n}"));
        self.truth_logs.push((truth, Instant::now()));
        self.series
            .push(Series::new(&format!("plant #{n}"), child.id(), WARM_UP));
        self.plant = Some(child);
    }

    fn start_runtime(&mut self) {
        self.runtime_n += 1;
        let n = self.runtime_n;
        let mut cmd = Command::new(filmcd_bin());
        cmd.args(["run", "--config"]).arg(&self.hil.runtime_cfg);
        let child = self.spawn(&mut cmd, &format!("runtime-{n}"));
        self.series
            .push(Series::new(&format!("runtime #{n}"), child.id(), WARM_UP));
        self.runtime = Some(child);
    }

    fn start_control(&mut self) {
        self.control_n += 1;
        let n = self.control_n;
        let mut cmd = Command::new(filmcd_bin());
        cmd.args(["task", "control", "--config"])
            .arg(&self.hil.runtime_cfg);
        let child = self.spawn(&mut cmd, &format!("control-{n}"));
        self.series.push(Series::new(
            &format!("control task #{n}"),
            child.id(),
            WARM_UP,
        ));
        self.control = Some(child);
    }

    fn sample(&mut self) {
        let live: Vec<u32> = [&self.plant, &self.runtime, &self.control]
            .into_iter()
            .flatten()
            .map(|c| c.id())
            .collect();
        for s in self.series.iter_mut().filter(|s| live.contains(&s.pid)) {
            s.take();
        }
    }

    fn socket(&self) -> PathBuf {
        self.hil.path("control.sock")
    }
}

fn kill9(child: &mut Option<Child>) {
    if let Some(mut c) = child.take() {
        let _ = c.kill();
        let _ = c.wait();
    }
}

/// SIGTERM, as a supervisor stops it; SIGKILL after 10 s.
fn term(child: &mut Option<Child>) {
    if let Some(mut c) = child.take() {
        // SAFETY: kill(2) on our own child, not yet reaped.
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = c.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        kill9(&mut self.control);
        kill9(&mut self.runtime);
        kill9(&mut self.plant);
    }
}

/// One operator request with retries (the host is loaded; the runtime may be starting).
fn request(socket: &Path, req: &Value, tries: usize) -> Result<Value, String> {
    let mut last = String::new();
    for _ in 0..tries {
        match Client::connect(socket, Duration::from_secs(5)).map(|mut c| c.request(req)) {
            Ok(Ok(Ok(v))) => return Ok(v),
            Ok(Ok(Err(r))) => return Err(format!("{}: {}", r.code, r.message)),
            Ok(Err(e)) | Err(e) => last = e.to_string(),
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    Err(last)
}

fn sleep_until(t: Instant, run: &mut Run) {
    while Instant::now() < t {
        run.sample();
        std::thread::sleep(
            t.saturating_duration_since(Instant::now())
                .min(Duration::from_millis(500)),
        );
    }
}

fn config(hil: &mut Hil, scale: f64) -> Limits {
    set(&mut hil.rt, "tasks.control.process", "external");
    // The demo's rule: a step takes effect within a quarter traverse of wall time (a 21.4 s
    // traverse at 49 zones).
    set(
        &mut hil.rt,
        "control.solve_deadline_ms",
        (21.4e3 / scale / 4.0).min(500.0),
    );
    // Stale after 1 s of wall time without a sample (a 3 s scan gap is then plainly one).
    set(&mut hil.rt, "gauge.stale_timeout_s", 1.0);
    // Limits inside 0–100 % so the observer's range check means something.
    let limits = Limits {
        setpoint_min_pct: 20.0,
        setpoint_max_pct: 80.0,
        max_move_pct: 5.0,
    };
    set(
        &mut hil.rt,
        "writer.setpoint_min_pct",
        limits.setpoint_min_pct,
    );
    set(
        &mut hil.rt,
        "writer.setpoint_max_pct",
        limits.setpoint_max_pct,
    );
    set(&mut hil.rt, "writer.max_move_pct", limits.max_move_pct);
    set(
        &mut hil.rt,
        "socket.manual_min_pct",
        limits.setpoint_min_pct,
    );
    set(
        &mut hil.rt,
        "socket.manual_max_pct",
        limits.setpoint_max_pct,
    );
    hil.write();
    limits
}

fn env_f64(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// The alarm-event check of one slot: for each requirement, a `raised` event of one of its
/// alarms in the slot's window and a `cleared` of the same alarm after it.
fn slot_alarms(slot: &Slot, t0: Instant, events: &[AlarmEvent]) -> Vec<String> {
    let at = |s: f64| t0 + Duration::from_secs_f64(s.max(0.0));
    let (from, raise_by, clear_by) = (
        at(slot.start_s - 0.5),
        at(slot.end_s() + RAISE_GRACE_S),
        at(slot.end_s() + CLEAR_GRACE_S),
    );
    let mut missing = Vec::new();
    for any_of in slot.fault.expected() {
        let met = any_of.iter().any(|name| {
            events
                .iter()
                .filter(|e| e.alarm == *name && e.state == "raised")
                .filter(|e| e.at >= from && e.at <= raise_by)
                .any(|r| {
                    events.iter().any(|c| {
                        c.alarm == *name
                            && c.zone == r.zone
                            && c.state == "cleared"
                            && c.at > r.at
                            && c.at <= clear_by
                    })
                })
        });
        if !met {
            missing.push(format!(
                "round {} {} at {:.1} s: no {} raised and cleared",
                slot.round,
                slot.fault.name(),
                slot.start_s,
                any_of.join(" or ")
            ));
        }
    }
    missing
}

#[test]
fn soak_under_a_mixed_fault_schedule_keeps_the_bus_the_alarms_the_resources_and_the_2sigma() {
    plant_bin();
    let hours = env_f64("FILMCD_SOAK_HOURS").unwrap_or(2.0);
    assert!(hours > 0.0, "FILMCD_SOAK_HOURS must be positive");
    let scale = env_f64("FILMCD_SOAK_SCALE").unwrap_or(if hours <= 2.0 {
        60.0
    } else {
        (hours * 3600.0 / 840.0).clamp(60.0, 200.0)
    });
    let line_s = hours * 3600.0;
    let mut hil = Hil::new("soak", 10.0, scale);
    let limits = config(&mut hil, scale);
    let mut mqtt = match Mqtt::start(&mut hil) {
        Ok(m) => Some(m),
        Err(e) => {
            eprintln!("SKIPPED (soak): MQTT broker restarts — {e}");
            None
        }
    };
    let mut pg = match Pg::start(&mut hil) {
        Ok(p) => Some(p),
        Err(e) => {
            eprintln!("SKIPPED (soak): PostgreSQL server restarts — {e}");
            None
        }
    };
    let cfg = filmcd::config::RuntimeConfig::load(&hil.runtime_cfg).unwrap();
    let map = ZoneMap::new(
        cfg.zones,
        cfg.can.zones_per_node as usize,
        cfg.can.first_node_id,
    )
    .unwrap();
    let filmcd::config::CanTransport::Cannelloni(hub) = cfg.can.transport else {
        panic!("the soak line talks cannelloni to the plant's hub");
    };

    let settle_s = SETTLE_PROCESS_S / scale;
    let recovery_s = RECOVERY_PROCESS_S / scale;
    let servers = Servers {
        mqtt: mqtt.is_some(),
        postgres: pg.is_some(),
    };
    let slots = schedule::plan(line_s / scale - settle_s, recovery_s, servers);
    let restarts: Vec<f64> = slots
        .iter()
        .filter(|s| s.fault == Fault::PlantRestart)
        .map(|s| s.end_s())
        .collect();
    let plant_until = |at: f64| {
        restarts
            .iter()
            .copied()
            .find(|&r| r > at + 1e-9)
            .unwrap_or(f64::INFINITY)
    };

    let mut run = Run {
        hil,
        plant: None,
        runtime: None,
        control: None,
        plant_n: 0,
        runtime_n: 0,
        control_n: 0,
        truth_logs: Vec::new(),
        series: Vec::new(),
    };
    let wall = Instant::now();
    // The schedule's clock starts after the settling time; the first plant's scenario is
    // planned from its own start, `settle_s` before it.
    let t0 = wall + Duration::from_secs_f64(settle_s);
    run.start_plant(&schedule::scenario(
        &slots,
        -settle_s,
        plant_until(-settle_s),
        scale,
        SILENT_NODE,
    ));
    run.start_runtime();
    run.start_control();
    let observer = BusObserver::start(hub, map, limits);
    let watch = AlarmWatch::start(run.socket());
    let churn = Churn::start(run.socket());
    let status = request(&run.socket(), &json!({"cmd": "status"}), 60)
        .unwrap_or_else(|e| panic!("the runtime never answered: {e}"));
    eprintln!(
        "soak: {hours} h of line time at {scale}×: {} faults in {} rounds, settle {settle_s:.0} s, \
         recovery {recovery_s:.1} s wall; status {status}",
        slots.len(),
        slots.last().map_or(0, |s| s.round + 1)
    );

    let mut failures: Vec<String> = Vec::new();
    let mut marks: Vec<Mark> = Vec::new();
    sleep_until(t0, &mut run);
    for slot in &slots {
        sleep_until(t0 + Duration::from_secs_f64(slot.start_s), &mut run);
        marks.push(mark(&run, mqtt.as_ref(), &observer));
        let up_at = t0 + Duration::from_secs_f64(slot.end_s());
        match slot.fault {
            Fault::BrokerRestart => {
                let Some(m) = mqtt.as_mut() else {
                    unreachable!("a broker restart is planned only with a broker")
                };
                let from = m.host.len();
                m.broker.kill9();
                m.gate.shut();
                sleep_until(up_at, &mut run);
                m.starts += 1;
                m.broker = start_broker(&m.bin, &run.hil.dir, m.port, m.starts);
                // The host resubscribes first (its own retry), then the runtime may come back.
                let give_up = Instant::now() + Duration::from_secs(20);
                while m.host.find(from, |v| v["event"] == "connected").is_none()
                    && Instant::now() < give_up
                {
                    sleep_until(Instant::now() + Duration::from_millis(100), &mut run);
                }
                m.gate.open();
            }
            Fault::PgRestart => {
                let Some(p) = pg.as_mut() else {
                    unreachable!("a server restart is planned only with a server")
                };
                let socket = run.socket();
                match p.kill(&socket) {
                    Ok(before) => {
                        sleep_until(up_at, &mut run);
                        // Caught up before the operator's acknowledgement, a second before the
                        // next fault.
                        let by = (slot.next_s - 1.0).max(slot.end_s() + 1.0);
                        let give_up = t0 + Duration::from_secs_f64(by);
                        let nap = &mut |t| sleep_until(t, &mut run);
                        failures.extend(p.restart(slot.round, &socket, &before, give_up, nap));
                    }
                    Err(e) => failures.push(format!("round {}: {e}", slot.round)),
                }
            }
            Fault::ControlKill => {
                kill9(&mut run.control);
                sleep_until(up_at, &mut run);
                run.start_control();
            }
            Fault::RuntimeKill => {
                kill9(&mut run.runtime);
                sleep_until(up_at, &mut run);
                run.start_runtime();
                // Back with the operator's state (every zone in auto), within 30 s.
                let back = Instant::now();
                let mut last = Err(String::new());
                while back.elapsed() < Duration::from_secs(30) {
                    last = request(&run.socket(), &json!({"cmd": "zones"}), 1);
                    let auto = last.as_ref().ok().and_then(|z| {
                        z["zones"]
                            .as_array()
                            .map(|a| a.iter().filter(|z| z["mode"] == "auto").count())
                    });
                    if auto == Some(cfg.zones) {
                        break;
                    }
                    sleep_until(Instant::now() + Duration::from_millis(500), &mut run);
                }
                if back.elapsed() >= Duration::from_secs(30) {
                    failures.push(format!(
                        "round {}: the restarted runtime did not come back with every zone in auto: {last:?}",
                        slot.round
                    ));
                }
                // Its embedded historian (SQLite, killed mid-write with it) writes again.
                let writes = wait_for(Duration::from_secs(30), || {
                    let st = request(&run.socket(), &json!({"cmd": "status"}), 1).ok()?;
                    let h = &st["services"]["historian"];
                    (h["broken"] == false && h["written"].as_u64() > Some(0)).then_some(())
                });
                if writes.is_none() {
                    failures.push(format!(
                        "round {}: the restarted runtime's historian did not write again",
                        slot.round
                    ));
                }
            }
            Fault::PlantRestart => {
                kill9(&mut run.plant);
                sleep_until(up_at, &mut run);
                let at = slot.end_s();
                run.start_plant(&schedule::scenario(
                    &slots,
                    at,
                    plant_until(at),
                    scale,
                    SILENT_NODE,
                ));
            }
            // In the plant's scenario.
            Fault::SilentNode | Fault::ScanGap | Fault::GaugeReset => {}
        }
        // The operator acknowledges once the fault is over: never locked out by the churn.
        sleep_until(
            t0 + Duration::from_secs_f64((slot.end_s() + 1.0).min(slot.next_s)),
            &mut run,
        );
        if let Err(e) = request(
            &run.socket(),
            &json!({"cmd": "ack-alarm", "alarm": "all"}),
            6,
        ) && !e.starts_with("not-raised")
        {
            failures.push(format!(
                "round {} {}: operator's ack-alarm failed: {e}",
                slot.round,
                slot.fault.name()
            ));
        }
    }
    let end = t0 + Duration::from_secs_f64(slots.last().map_or(0.0, |s| s.next_s));
    sleep_until(end, &mut run);
    marks.push(mark(&run, mqtt.as_ref(), &observer));
    let wall_s = wall.elapsed().as_secs_f64();
    // Every row sent before the runtime stops; its final pass then sends the last few.
    let replicator_at_end = pg.as_ref().map(|p| {
        p.caught_up(&run.socket()).unwrap_or_else(|e| {
            failures.push(e);
            Value::Null
        })
    });

    // The end: as a supervisor stops them.
    let churn = churn.finish();
    term(&mut run.control);
    term(&mut run.runtime);
    let (subscriptions, lagged) = (watch.subscriptions(), watch.lagged());
    let events = watch.finish();
    let bus = observer.finish();
    term(&mut run.plant);

    // Alarms: every fault's raised and cleared; nothing else but the load-driven ones.
    for slot in &slots {
        failures.extend(slot_alarms(slot, t0, &events));
    }
    if lagged > 0 {
        failures.push(format!("the alarm watcher missed {lagged} events"));
    }
    let explained = |e: &AlarmEvent| {
        slots.iter().any(|s| {
            let from = t0 + Duration::from_secs_f64((s.start_s - 0.5).max(0.0));
            let to = t0 + Duration::from_secs_f64(s.end_s() + RAISE_GRACE_S);
            e.at >= from && e.at <= to
        })
    };
    let stray: Vec<String> = events
        .iter()
        .filter(|e| e.state == "raised" && !LOAD_DRIVEN.contains(&e.alarm.as_str()))
        .filter(|e| !explained(e))
        .map(|e| {
            format!(
                "{} (zone {:?}) at {:.1} s",
                e.alarm,
                e.zone,
                e.at.saturating_duration_since(t0).as_secs_f64()
            )
        })
        .collect();
    if !stray.is_empty() {
        failures.push(format!("alarms outside any fault: {stray:?}"));
    }
    let mut load_driven = std::collections::BTreeMap::<&str, u32>::new();
    for e in events
        .iter()
        .filter(|e| e.state == "raised" && LOAD_DRIVEN.contains(&e.alarm.as_str()))
    {
        *load_driven.entry(e.alarm.as_str()).or_default() += 1;
    }

    // The bus.
    if bus.undecodable + bus.out_of_range + bus.jumps > 0 {
        failures.push(format!("bus: {:?}", bus.problems));
    }
    if bus.setpoint_frames == 0 || bus.status_frames == 0 {
        failures.push(format!("the observer saw no traffic: {bus:?}"));
    }

    // Resources per incarnation.
    let mut resources = Vec::new();
    for s in &run.series {
        let ok = s.late_samples < 3
            || (s.late_rss_kb as f64 <= s.warm_rss_kb as f64 * RSS_FACTOR + RSS_SLACK_KB as f64
                && s.late_fds <= s.warm_fds + FD_SLACK);
        if !ok {
            failures.push(format!(
                "{}: fds {} → {}, RSS {} → {} kB over {:.0} s",
                s.name,
                s.warm_fds,
                s.late_fds,
                s.warm_rss_kb,
                s.late_rss_kb,
                s.lifetime().as_secs_f64()
            ));
        }
        resources.push(json!({
            "process": s.name, "lifetime_s": s.lifetime().as_secs_f64().round(),
            "fds_warm": s.warm_fds, "fds_late": s.late_fds,
            "rss_warm_kb": s.warm_rss_kb, "rss_late_kb": s.late_rss_kb,
        }));
    }

    // The 2σ: settled before the first fault, back after each.
    let model = &cfg.control.model;
    let mut series = Vec::new();
    for (log, spawned) in &run.truth_logs {
        let s = truth::two_sigma_series(log, model, cfg.control.edge_zones)
            .unwrap_or_else(|e| panic!("{e}"));
        series.push((*spawned, s));
    }
    // The true 2σ of the records whose wall time falls in [from_s, to_s) of the schedule
    // (negative: the settling time), from whichever plant incarnation was running.
    let at = |s: f64| {
        if s >= 0.0 {
            t0 + Duration::from_secs_f64(s)
        } else {
            t0 - Duration::from_secs_f64(-s)
        }
    };
    let window = |from_s: f64, to_s: f64| -> Vec<f64> {
        let (a, b) = (at(from_s), at(to_s));
        let mut v = Vec::new();
        for (spawned, s) in &series {
            for &(t, sig) in s {
                let when = *spawned + Duration::from_secs_f64(t / scale);
                if when >= a && when < b {
                    v.push(sig);
                }
            }
        }
        v
    };
    let open_loop = truth::median(
        series
            .first()
            .map(|(_, s)| s.iter().take(6).map(|x| x.1).collect())
            .unwrap_or_default(),
    );
    let settled = truth::median(window(-0.3 * settle_s, 0.0));
    assert!(
        settled.is_finite(),
        "no truth records before the first fault"
    );
    let bound = (settled * RECOVERY_FACTOR).max(settled + RECOVERY_ABS_PCT);
    let mut recoveries = Vec::new();
    for slot in &slots {
        let v = window(slot.end_s(), slot.next_s);
        let back = v
            .windows(3)
            .position(|w| truth::median(w.to_vec()) <= bound)
            .map(|i| i as f64 * 0.5);
        let worst = v.iter().copied().fold(f64::NAN, f64::max);
        if back.is_none() {
            failures.push(format!(
                "round {} {}: the 2σ did not come back within {bound:.3} % (worst {worst:.3} %, {} records)",
                slot.round,
                slot.fault.name(),
                v.len()
            ));
        }
        // The alarms raised in the fault's window, as the watcher saw them.
        let (from, to) = (at(slot.start_s - 0.5), at(slot.end_s() + RAISE_GRACE_S));
        let mut raised: Vec<&str> = events
            .iter()
            .filter(|e| e.state == "raised" && e.at >= from && e.at <= to)
            .map(|e| e.alarm.as_str())
            .collect();
        raised.sort_unstable();
        raised.dedup();
        recoveries.push(json!({
            "round": slot.round, "fault": slot.fault.name(), "alarms_raised": raised,
            "worst_2sigma_pct": worst, "back_after_traverses": back,
        }));
    }

    // The Sparkplug client: back after every broker restart, the cycle and the bus untouched.
    let sparkplug = mqtt.as_ref().map_or(Value::Null, |m| {
        // A clean stop's DDEATH and NDEATH, then every message the host saw.
        let _ = wait_for(Duration::from_secs(5), || {
            m.host
                .find(marks.last().map_or(0, |k| k.host), is("NDEATH"))
        });
        let (report, problems) = sparkplug_checks(&m.host.all(), &slots, &marks);
        failures.extend(problems);
        report
    });

    // The historian's server: every restart's alarm (checked with the other faults'), and the
    // server's rows those of the SQLite file.
    let postgres = pg.as_ref().map_or(Value::Null, |p| {
        let (rows, problems) = p.compare(&run.hil.path("history.sqlite"));
        failures.extend(problems);
        let unreachable = |state: &str| {
            events
                .iter()
                .filter(|e| e.alarm == "historian-server-unreachable" && e.state == state)
                .count()
        };
        json!({
            "server_kills": p.kills, "restarts": p.restarts,
            "unreachable_raised": unreachable("raised"),
            "unreachable_cleared": unreachable("cleared"),
            "replicator_at_end": replicator_at_end, "rows": rows,
        })
    });

    let mut faults = std::collections::BTreeMap::<&str, u32>::new();
    for s in &slots {
        *faults.entry(s.fault.name()).or_default() += 1;
    }
    let report = json!({
        "hours": hours, "scale": scale, "wall_s": wall_s.round(),
        "line_s": (wall_s * scale).round(),
        "rounds": slots.last().map_or(0, |s| s.round + 1),
        "faults": faults,
        "open_loop_2sigma_pct": open_loop,
        "settled_2sigma_pct": settled,
        "recovery_bound_pct": bound,
        "recoveries": recoveries,
        "bus": {
            "frames": bus.frames, "setpoint_frames": bus.setpoint_frames,
            "status_frames": bus.status_frames, "heartbeats": bus.heartbeats,
            "boot_ups": bus.boot_ups, "nmt_commands": bus.nmt_commands,
            "emergencies": bus.emergencies, "undecodable": bus.undecodable,
            "out_of_range": bus.out_of_range, "jumps": bus.jumps,
            "largest_move_pct": bus.largest_move_pct, "connects": bus.connects,
        },
        "alarm_events": events.len(),
        "alarm_subscriptions": subscriptions,
        "load_driven_alarms": load_driven,
        "sparkplug": sparkplug,
        "postgres": postgres,
        "socket_churn": {
            "requests_ok": churn.requests_ok.load(std::sync::atomic::Ordering::Relaxed),
            "requests_failed": churn.requests_failed.load(std::sync::atomic::Ordering::Relaxed),
            "idle_connections": churn.idle_opened.load(std::sync::atomic::Ordering::Relaxed),
            "deaf_subscribers": churn.deaf_subscribers.load(std::sync::atomic::Ordering::Relaxed),
        },
        "resources": resources,
        "plant_timing": (1..=run.plant_n)
            .map(|n| serde_json::from_str::<Value>(&run.hil.read(&format!("plant-status-{n}.json")))
                .unwrap_or(Value::Null))
            .collect::<Vec<_>>(),
        "failures": failures,
    });
    eprintln!("soak report: {report:#}");
    if let Ok(p) = std::env::var("FILMCD_SOAK_REPORT") {
        std::fs::write(p, format!("{report:#}\n")).unwrap();
    }
    assert!(failures.is_empty(), "soak failures: {failures:#?}");
}
