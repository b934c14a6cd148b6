//! Socket client churn for the whole run: short `status` connections every 50 ms, a few idle
//! connections held and replaced, and subscribers that never read (each dropped by the runtime
//! after its write timeout or by us), while an operator's requests must still get through.

use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use filmcd::control_socket::client::Client;
use serde_json::json;

#[derive(Default)]
pub struct ChurnCounts {
    pub requests_ok: AtomicU64,
    pub requests_failed: AtomicU64,
    pub idle_opened: AtomicU64,
    pub deaf_subscribers: AtomicU64,
}

pub struct Churn {
    pub counts: Arc<ChurnCounts>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Idle connections held at once, and subscribers that do not read.
const IDLE: usize = 4;
const DEAF: usize = 2;

impl Churn {
    pub fn start(socket: PathBuf) -> Self {
        let counts = Arc::new(ChurnCounts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (c, s) = (counts.clone(), stop.clone());
        let thread = std::thread::spawn(move || run(&socket, &c, &s));
        Self {
            counts,
            stop,
            thread: Some(thread),
        }
    }

    pub fn finish(mut self) -> Arc<ChurnCounts> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.counts.clone()
    }
}

impl Drop for Churn {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn run(socket: &std::path::Path, c: &ChurnCounts, stop: &AtomicBool) {
    let mut idle: Vec<(Instant, UnixStream)> = Vec::new();
    let mut deaf: Vec<(Instant, Client)> = Vec::new();
    let mut n = 0u64;
    while !stop.load(Ordering::Relaxed) {
        n += 1;
        let ok = Client::connect(socket, Duration::from_secs(2))
            .ok()
            .and_then(|mut cl| cl.request(&json!({"cmd": "status"})).ok())
            .is_some_and(|r| r.is_ok());
        let counter = if ok {
            &c.requests_ok
        } else {
            &c.requests_failed
        };
        counter.fetch_add(1, Ordering::Relaxed);
        // Idle connections live 3 s, deaf subscribers 8 s, then make way for new ones.
        idle.retain(|(t, _)| t.elapsed() < Duration::from_secs(3));
        deaf.retain(|(t, _)| t.elapsed() < Duration::from_secs(8));
        if n.is_multiple_of(10)
            && idle.len() < IDLE
            && let Ok(s) = UnixStream::connect(socket)
        {
            c.idle_opened.fetch_add(1, Ordering::Relaxed);
            idle.push((Instant::now(), s));
        }
        if n.is_multiple_of(40)
            && deaf.len() < DEAF
            && let Ok(mut cl) = Client::connect(socket, Duration::from_secs(2))
            && cl.send_raw(b"{\"cmd\":\"subscribe\"}\n").is_ok()
        {
            c.deaf_subscribers.fetch_add(1, Ordering::Relaxed);
            deaf.push((Instant::now(), cl));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
