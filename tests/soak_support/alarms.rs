//! The alarm watcher: a `subscribe` client of the control socket that keeps every alarm event
//! with the wall time it arrived, reconnecting while the runtime is away (killed, restarting).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use filmcd::control_socket::client::Client;
use serde_json::json;

#[derive(Debug, Clone)]
pub struct AlarmEvent {
    pub at: Instant,
    pub alarm: String,
    pub zone: Option<u64>,
    /// `raised`, `cleared`, `suppressed`, …
    pub state: String,
}

#[derive(Default)]
struct Seen {
    events: Vec<AlarmEvent>,
    traverse_events: u64,
    subscriptions: u64,
    lagged: u64,
}

pub struct AlarmWatch {
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl AlarmWatch {
    pub fn start(socket: PathBuf) -> Self {
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (seen.clone(), stop.clone());
        let thread = std::thread::spawn(move || run(&socket, &s, &st));
        Self {
            seen,
            stop,
            thread: Some(thread),
        }
    }

    pub fn events(&self) -> Vec<AlarmEvent> {
        self.lock().events.clone()
    }

    pub fn traverse_events(&self) -> u64 {
        self.lock().traverse_events
    }

    /// Events the socket said this watcher missed (it read too slowly).
    pub fn lagged(&self) -> u64 {
        self.lock().lagged
    }

    pub fn subscriptions(&self) -> u64 {
        self.lock().subscriptions
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Seen> {
        self.seen.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn finish(mut self) -> Vec<AlarmEvent> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.events()
    }
}

impl Drop for AlarmWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn run(socket: &std::path::Path, seen: &Mutex<Seen>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        // A long read timeout: a runtime that dies closes the socket (end of file at once),
        // while a quiet stretch (a scan gap: no traverse events) must not end the stream and
        // lose the events that follow while it reconnects.
        let Ok(mut c) = Client::connect(socket, Duration::from_secs(60)) else {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        if !matches!(c.request(&json!({"cmd": "subscribe"})), Ok(Ok(_))) {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        }
        seen.lock().unwrap_or_else(|p| p.into_inner()).subscriptions += 1;
        // Events until the runtime goes (or a read times out: it is away or stuck).
        while !stop.load(Ordering::Relaxed) {
            let Ok(v) = c.read_line() else { break };
            let mut s = seen.lock().unwrap_or_else(|p| p.into_inner());
            match v["event"].as_str() {
                Some("alarm") => s.events.push(AlarmEvent {
                    at: Instant::now(),
                    alarm: v["alarm"].as_str().unwrap_or_default().to_string(),
                    zone: v["zone"].as_u64(),
                    state: v["state"].as_str().unwrap_or_default().to_string(),
                }),
                Some("traverse") => s.traverse_events += 1,
                Some("lagged") => s.lagged += v["missed"].as_u64().unwrap_or(1),
                _ => {}
            }
        }
    }
}
