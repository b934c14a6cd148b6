//! The independent bus observer: a cannelloni client of its own on the plant's hub (which
//! hands every client every frame), decoding each frame with the die-bolt codec of
//! `core::wire` and checking it: a known identifier, its length, every value in range, and no
//! setpoint jump beyond the writer's move limit from both what the zone was last sent and what
//! its heater last reported applied (so a restart of the runtime or of the heaters is judged
//! against what the heater really holds). It reconnects when the hub goes (a plant restart).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::can::{CanBus, CanFrame};
use filmcd_core::wire::diebolt::{
    COUNTS_PER_PCT, DieBoltMessage, NMT_COB_ID, NMT_DLC, NmtCommand, ZoneMap,
};

/// What the observer saw; `problems` holds the first few violations in words.
#[derive(Debug, Default, Clone)]
pub struct BusReport {
    pub frames: u64,
    pub setpoint_frames: u64,
    pub status_frames: u64,
    pub heartbeats: u64,
    pub boot_ups: u64,
    pub nmt_commands: u64,
    pub emergencies: u64,
    pub undecodable: u64,
    pub out_of_range: u64,
    pub jumps: u64,
    /// The largest setpoint move seen against both references (what the check bounds), %.
    pub largest_move_pct: f64,
    pub connects: u64,
    pub problems: Vec<String>,
}

pub struct Limits {
    pub setpoint_min_pct: f64,
    pub setpoint_max_pct: f64,
    pub max_move_pct: f64,
}

/// One count of the wire's resolution, and a little for the float.
const QUANTUM: f64 = 1.0 / COUNTS_PER_PCT + 1e-9;
const PROBLEMS_KEPT: usize = 20;

struct Check {
    map: ZoneMap,
    limits: Limits,
    last_sent: Vec<Option<f64>>,
    last_applied: Vec<Option<f64>>,
    report: BusReport,
}

impl Check {
    fn problem(&mut self, what: String) {
        if self.report.problems.len() < PROBLEMS_KEPT {
            self.report.problems.push(what);
        }
    }

    fn frame(&mut self, f: &CanFrame) {
        self.report.frames += 1;
        if f.id() == NMT_COB_ID && !f.is_extended() {
            let d = f.data();
            let ok = f.len() == NMT_DLC
                && NmtCommand::from_code(d[0]).is_some()
                && self.map.node_ids().contains(&d[1]);
            if ok {
                self.report.nmt_commands += 1;
            } else {
                self.report.undecodable += 1;
                self.problem(format!("NMT frame not of this line: {:?}", d));
            }
            return;
        }
        let msg = match self.map.decode(f) {
            Ok(m) => m,
            Err(e) => {
                self.report.undecodable += 1;
                self.problem(format!("undecodable frame: {e}"));
                return;
            }
        };
        match msg {
            DieBoltMessage::Setpoints {
                first_zone,
                count,
                pct,
            } => {
                self.report.setpoint_frames += 1;
                for (i, &v) in pct.iter().enumerate().take(count) {
                    self.setpoint(first_zone + i, v);
                }
            }
            DieBoltMessage::Status(s) => {
                self.report.status_frames += 1;
                for v in [s.applied_pct, s.output_pct] {
                    if !(0.0..=100.0).contains(&v) {
                        self.report.out_of_range += 1;
                        self.problem(format!("zone {} status value {v} %", s.zone + 1));
                    }
                }
                if let Some(a) = self.last_applied.get_mut(s.zone) {
                    *a = Some(s.applied_pct);
                }
            }
            DieBoltMessage::Heartbeat { state, .. } => {
                self.report.heartbeats += 1;
                if state == filmcd_core::wire::diebolt::NmtState::BootUp {
                    self.report.boot_ups += 1;
                }
            }
            DieBoltMessage::Emergency(_) => self.report.emergencies += 1,
        }
    }

    fn setpoint(&mut self, zone: usize, v: f64) {
        let (lo, hi) = (self.limits.setpoint_min_pct, self.limits.setpoint_max_pct);
        if !(v >= lo - QUANTUM && v <= hi + QUANTUM) {
            self.report.out_of_range += 1;
            self.problem(format!(
                "zone {} setpoint {v} % outside {lo}..{hi} %",
                zone + 1
            ));
        }
        // A move is a jump only if it is beyond the limit from both references.
        let moves: Vec<f64> = [self.last_sent[zone], self.last_applied[zone]]
            .into_iter()
            .flatten()
            .map(|r| (v - r).abs())
            .collect();
        if let Some(m) = moves.iter().copied().reduce(f64::min) {
            self.report.largest_move_pct = self.report.largest_move_pct.max(m);
            if m > self.limits.max_move_pct + 2.0 * QUANTUM {
                self.report.jumps += 1;
                let (s, a) = (self.last_sent[zone], self.last_applied[zone]);
                self.problem(format!(
                    "zone {} setpoint jumped to {v} % (last sent {s:?}, applied {a:?})",
                    zone + 1
                ));
            }
        }
        self.last_sent[zone] = Some(v);
    }
}

pub struct BusObserver {
    stop: Arc<AtomicBool>,
    shared: Arc<Mutex<Check>>,
    thread: Option<JoinHandle<()>>,
}

impl BusObserver {
    pub fn start(hub: std::net::SocketAddr, map: ZoneMap, limits: Limits) -> Self {
        let shared = Arc::new(Mutex::new(Check {
            map,
            limits,
            last_sent: vec![None; map.zones()],
            last_applied: vec![None; map.zones()],
            report: BusReport::default(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (shared.clone(), stop.clone());
        let thread = std::thread::spawn(move || run(hub, &s, &st));
        Self {
            stop,
            shared,
            thread: Some(thread),
        }
    }

    pub fn report(&self) -> BusReport {
        self.shared
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .report
            .clone()
    }

    pub fn finish(mut self) -> BusReport {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.report()
    }
}

impl Drop for BusObserver {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Reads the hub as fast as frames come (the hub drops a client that falls 200 ms behind),
/// reconnecting every 100 ms while it is away.
fn run(hub: std::net::SocketAddr, shared: &Mutex<Check>, stop: &AtomicBool) {
    let mut cfg = CannelloniConfig::new(hub);
    cfg.connect_timeout = Duration::from_millis(200);
    let mut bus = CannelloniBus::disconnected(cfg);
    let mut batch = Vec::with_capacity(256);
    let mut last_try = Instant::now() - Duration::from_secs(1);
    while !stop.load(Ordering::Relaxed) {
        if !bus.is_connected() {
            if last_try.elapsed() < Duration::from_millis(100) {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            last_try = Instant::now();
            if bus.reconnect().is_ok() {
                shared
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .report
                    .connects += 1;
            }
            continue;
        }
        loop {
            match bus.try_recv() {
                Ok(Some(f)) => {
                    batch.push(f);
                    if batch.len() == batch.capacity() {
                        break;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    if bus.reconnect().is_ok() {
                        shared
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .report
                            .connects += 1;
                    }
                    break;
                }
            }
        }
        if batch.is_empty() {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        let mut c = shared.lock().unwrap_or_else(|p| p.into_inner());
        for f in batch.drain(..) {
            c.frame(&f);
        }
    }
}
