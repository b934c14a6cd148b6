//! A fake line for the control-socket tests: a bolt-writer that applies `shm::Command`s the
//! way the real one is specified to (one cycle later, with the same refusals), without iceoryx2.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use filmcd::clock::{Clock, MonotonicClock, VirtualClock};
use filmcd::config::socket::RawSocket;
use filmcd::config::writer::SetpointLimits;
use filmcd::control_socket::client::Client;
use filmcd::control_socket::{self, Backend, BackendError, Snapshot, SocketHandle};
use filmcd::shm::{Command, LaneProfile, Setpoints, Stats, WriterStatus, ZONE_MANUAL};
use serde_json::Value;

pub const ZONES: usize = 49;

/// What the test controls and inspects; the fake backend reads it on every poll.
pub struct FakeLine {
    pub writer: Box<WriterStatus>,
    pub setpoints: Box<Setpoints>,
    pub profile: Box<LaneProfile>,
    pub stats: Box<Stats>,
    /// Every command the socket sent, in order.
    pub sent: Vec<Command>,
    pending: Vec<Command>,
    /// When set, commands are taken but never confirmed (a stuck writer).
    pub mute: bool,
    /// When set, every command is refused with this code.
    pub refuse_with: Option<u32>,
}

impl FakeLine {
    fn new() -> Self {
        let mut writer: Box<WriterStatus> = Box::default();
        writer.zones = ZONES as u32;
        writer.started = 1;
        for z in 0..ZONES {
            writer.sent_pct[z] = 40.0 + z as f64 * 0.1;
            writer.applied_pct[z] = writer.sent_pct[z];
            writer.manual_pct[z] = writer.sent_pct[z];
            writer.available[z] = 1;
        }
        let mut setpoints: Box<Setpoints> = Box::default();
        setpoints.zones = ZONES as u32;
        setpoints.initialised = 1;
        let mut profile: Box<LaneProfile> = Box::default();
        profile.lanes = 245;
        profile.zones = ZONES as u32;
        profile.valid = 1;
        profile.traverse = 1;
        profile.profiles = 1;
        profile.stats.mean_um = 50.0;
        let stats = Box::new(Stats {
            cycles: 1,
            period_us: 10_000.0,
            ..Default::default()
        });
        Self {
            writer,
            setpoints,
            profile,
            stats,
            sent: Vec::new(),
            pending: Vec::new(),
            mute: false,
            refuse_with: None,
        }
    }

    /// One cycle of the fake runtime: the writer applies what arrived since the last one.
    fn cycle(&mut self) {
        let c = self.writer.stamp.cycle + 1;
        self.writer.stamp.cycle = c;
        self.setpoints.stamp.cycle = c;
        self.stats.cycles = c;
        self.stats.stamp.cycle = c;
        if self.mute {
            return;
        }
        for cmd in std::mem::take(&mut self.pending) {
            let status = self.refuse_with.unwrap_or_else(|| self.apply(&cmd));
            self.writer.last_command_id = cmd.id;
            self.writer.last_command_cycle = c;
            self.writer.last_command_status = status;
        }
    }

    fn apply(&mut self, cmd: &Command) -> u32 {
        let zones = cmd.zone_first as usize..=cmd.zone_last as usize;
        let in_range = cmd.zone_first <= cmd.zone_last && (cmd.zone_last as usize) < ZONES;
        match cmd.kind {
            Command::SET_MANUAL | Command::SET_AUTO | Command::SET_MANUAL_SETPOINT if !in_range => {
                Command::REFUSED_ZONE_RANGE
            }
            Command::SET_MANUAL => {
                for z in zones {
                    self.writer.mode[z] = ZONE_MANUAL;
                    self.writer.manual_pct[z] = self.writer.sent_pct[z];
                }
                0
            }
            Command::SET_AUTO => {
                zones.for_each(|z| self.writer.mode[z] = 0);
                0
            }
            Command::SET_MANUAL_SETPOINT => {
                if !(cmd.value.is_finite() && (0.0..=100.0).contains(&cmd.value)) {
                    return Command::REFUSED_VALUE;
                }
                if zones.clone().any(|z| self.writer.mode[z] != ZONE_MANUAL) {
                    return Command::REFUSED_NOT_MANUAL;
                }
                zones.for_each(|z| self.writer.manual_pct[z] = cmd.value);
                0
            }
            Command::SET_CONTROLLER => {
                self.setpoints.controller = cmd.value as u8;
                0
            }
            Command::HOLD => {
                self.writer.holding = 1;
                0
            }
            Command::RESUME => {
                self.writer.holding = 0;
                0
            }
            _ => Command::REFUSED_UNKNOWN,
        }
    }
}

pub struct FakeBackend {
    line: Arc<Mutex<FakeLine>>,
    snap: Snapshot,
}

impl Backend for FakeBackend {
    fn poll(&mut self) -> Result<(), BackendError> {
        let mut l = self.line.lock().unwrap();
        l.cycle();
        self.snap.writer = Some(l.writer.clone());
        self.snap.setpoints = Some(l.setpoints.clone());
        self.snap.profile = Some(l.profile.clone());
        self.snap.stats = Some(l.stats.clone());
        Ok(())
    }
    fn snapshot(&self) -> &Snapshot {
        &self.snap
    }
    fn send(&mut self, cmd: &Command) -> Result<(), BackendError> {
        let mut l = self.line.lock().unwrap();
        l.sent.push(*cmd);
        l.pending.push(*cmd);
        Ok(())
    }
}

pub struct Harness {
    pub line: Arc<Mutex<FakeLine>>,
    pub dir: PathBuf,
    pub handle: Option<SocketHandle>,
}

impl Harness {
    pub fn path(&self) -> PathBuf {
        self.dir.join("control.sock")
    }
    pub fn client(&self) -> Client {
        Client::connect(&self.path(), Duration::from_secs(5)).unwrap()
    }
    /// One request; `Ok(result)` or `Err(code)`.
    pub fn ask(&self, req: Value) -> Result<Value, String> {
        self.client().request(&req).unwrap().map_err(|r| r.code)
    }
    pub fn sent(&self) -> Vec<Command> {
        self.line.lock().unwrap().sent.clone()
    }
    /// Waits until the socket has polled the fake line twice more, so a change made to it
    /// is in the socket's snapshot.
    pub fn settle(&self) {
        let c0 = self.line.lock().unwrap().writer.stamp.cycle;
        self.wait_for("two more polls", |l| l.writer.stamp.cycle >= c0 + 2);
    }
    /// Waits until `f` holds for the fake line (the socket polls every few ms).
    pub fn wait_for(&self, what: &str, f: impl Fn(&FakeLine) -> bool) {
        let t = Instant::now();
        while !f(&self.line.lock().unwrap()) {
            assert!(
                t.elapsed() < Duration::from_secs(5),
                "timed out waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        drop(self.handle.take());
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn temp_dir(tag: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "filmcd-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Starts a socket over a fresh fake line, with `tune` applied to the default raw config.
pub fn start_with(limits: SetpointLimits, tune: impl FnOnce(&mut RawSocket)) -> Harness {
    start_full(limits, tune, |_| {})
}

/// As [`start_with`], with `prep` applied to the fake line before the socket first sees it.
pub fn start_full(
    limits: SetpointLimits,
    tune: impl FnOnce(&mut RawSocket),
    prep: impl FnOnce(&mut FakeLine),
) -> Harness {
    launch(limits, tune, prep, Box::new(MonotonicClock))
}

fn launch(
    limits: SetpointLimits,
    tune: impl FnOnce(&mut RawSocket),
    prep: impl FnOnce(&mut FakeLine),
    clock: Box<dyn Clock>,
) -> Harness {
    let dir = temp_dir("sock");
    let mut raw = RawSocket {
        path: dir.join("control.sock").to_string_lossy().into_owned(),
        persist_path: dir.join("state.json").to_string_lossy().into_owned(),
        poll_interval_ms: 2.0,
        ..Default::default()
    };
    tune(&mut raw);
    let cfg = filmcd::config::socket::validate(raw).unwrap();
    let mut fake = FakeLine::new();
    prep(&mut fake);
    let line = Arc::new(Mutex::new(fake));
    let l2 = line.clone();
    let handle = control_socket::spawn_with_clock(
        cfg,
        "test-line".into(),
        ZONES,
        limits,
        clock,
        0,
        None,
        move || {
            Ok(FakeBackend {
                line: l2,
                snap: Snapshot::default(),
            })
        },
    )
    .unwrap();
    let h = Harness {
        line,
        dir,
        handle: Some(handle),
    };
    // The first poll fills the snapshot; before it, reads answer "unavailable".
    h.wait_for("first poll", |l| l.writer.stamp.cycle > 1);
    h
}

/// A socket whose alarm times and shelve expiries follow `clock`.
pub fn start_on_clock(clock: Arc<VirtualClock>) -> Harness {
    launch(SetpointLimits::FULL, |_| {}, |_| {}, Box::new(clock))
}

pub fn start() -> Harness {
    start_with(SetpointLimits::FULL, |_| {})
}
