//! Hostile and unlucky clients of the control socket (over the fake line): a subscriber that
//! never reads, a client that stops reading its answers, oversized zone sets. Each is dropped or
//! refused, counted in `stats.socket`, and holds up nobody else.

mod socket_common;

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use filmcd::config::writer::SetpointLimits;
use serde_json::{Value, json};
use socket_common::{Harness, start_with};

fn socket_stats(h: &Harness) -> Value {
    h.ask(json!({"cmd": "stats"})).unwrap()["socket"].clone()
}

/// Publishes a new traverse on the fake line every millisecond until dropped: a subscriber
/// event per socket poll.
struct Traverses {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Traverses {
    fn start(h: &Harness) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (line, s2) = (h.line.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            while !s2.load(Ordering::Relaxed) {
                {
                    let mut l = line.lock().unwrap();
                    l.profile.profiles += 1;
                    l.profile.traverse += 1;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Traverses {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Reads what the server sent until it closes (end of stream or reset); fails on a timeout.
fn assert_closed(s: &mut UnixStream) {
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut buf = [0u8; 65536];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return,
            Err(e) => panic!("the server never closed the connection: {e}"),
        }
    }
}

fn wait_until(what: &str, limit: Duration, mut f: impl FnMut() -> bool) -> Duration {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed() < limit,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    t.elapsed()
}

#[test]
fn a_subscriber_that_never_reads_is_dropped_and_counted_while_others_keep_their_events() {
    let h = start_with(SetpointLimits::FULL, |r| {
        r.write_timeout_s = 0.3;
        r.poll_interval_ms = 1.0;
    });
    // Subscribes, then never reads a byte.
    let mut silent = UnixStream::connect(h.path()).unwrap();
    silent.write_all(b"{\"cmd\":\"subscribe\"}\n").unwrap();
    let mut reader = h.client();
    reader
        .request(&json!({"cmd": "subscribe"}))
        .unwrap()
        .unwrap();
    let traverses = Traverses::start(&h);
    // The reader drains its stream on a thread of its own for the whole test.
    let got = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let g2 = got.clone();
    let reading = std::thread::spawn(move || {
        while let Ok(v) = reader.read_line() {
            if v["event"] == "traverse" {
                g2.fetch_add(1, Ordering::Relaxed);
            }
        }
    });
    let took = wait_until(
        "the silent subscriber's drop",
        Duration::from_secs(60),
        || socket_stats(&h)["subscribers_dropped"] == 1,
    );
    eprintln!("silent subscriber dropped after {took:?}");
    // The server closed it: after the buffered events, end of stream.
    assert_closed(&mut silent);
    // The reading subscriber was never dropped and still gets events after the drop.
    let before = got.load(Ordering::Relaxed);
    wait_until("events after the drop", Duration::from_secs(10), || {
        got.load(Ordering::Relaxed) > before + 10
    });
    let s = socket_stats(&h);
    assert_eq!(s["subscribers_dropped"], 1, "{s}");
    assert_eq!(s["open"]["engineer"], 2, "the reader and this request: {s}");
    drop(traverses);
    drop(h);
    let _ = reading.join();
}

#[test]
fn a_client_that_stops_reading_its_answers_is_closed_and_counted() {
    let h = start_with(SetpointLimits::FULL, |r| r.write_timeout_s = 0.3);
    let mut c = UnixStream::connect(h.path()).unwrap();
    // Thousands of `profile` answers (a few KiB each) against a socket buffer of a few hundred
    // KiB: the server's writes stall once it is full. Written from a thread, as the server
    // stops reading too once its answer is stuck.
    let mut w = c.try_clone().unwrap();
    let writer = std::thread::spawn(move || {
        for _ in 0..5000 {
            if w.write_all(b"{\"cmd\":\"profile\"}\n").is_err() {
                return;
            }
        }
    });
    let took = wait_until("the write timeout", Duration::from_secs(30), || {
        socket_stats(&h)["write_timeouts"] == 1
    });
    eprintln!("non-reading client closed after {took:?}");
    // Everything it had been sent, then the end of the stream (a reset: the server closed with
    // requests of ours unread).
    assert_closed(&mut c);
    let _ = writer.join();
    // Others were served all along, and the slot is free again.
    let s = socket_stats(&h);
    assert_eq!(s["open"]["engineer"], 1, "only this request: {s}");
}

#[test]
fn idle_timeouts_and_refusals_are_counted() {
    let h = start_with(SetpointLimits::FULL, |r| {
        r.idle_timeout_s = 0.2;
        r.max_connections = 3;
        r.reserved_operator_connections = 0;
        r.reserved_engineer_connections = 0;
    });
    let mut idle: Vec<_> = (0..3).map(|_| h.client()).collect();
    // A fourth is refused while the three are open.
    let v = h.client().read_line().unwrap();
    assert_eq!(v["error"]["code"], "too-many-connections");
    for c in &mut idle {
        assert_eq!(c.read_line().unwrap()["error"]["code"], "idle-timeout");
    }
    drop(idle);
    let mut s = Value::Null;
    wait_until("the slots freed", Duration::from_secs(5), || {
        s = h
            .client()
            .request(&json!({"cmd": "stats"}))
            .unwrap()
            .map(|v| v["socket"].clone())
            .unwrap_or(Value::Null);
        s != Value::Null
    });
    assert_eq!(s["idle_timeouts"], 3, "{s}");
    assert!(s["refused_no_slot"].as_u64() >= Some(1), "{s}");
    assert!(s["accepted"].as_u64() >= Some(5), "{s}");
}

#[test]
fn a_huge_zone_set_is_refused_at_once_and_sends_nothing() {
    let h = start_with(SetpointLimits::FULL, |_| {});
    // 60 KiB of full-width ranges: tens of millions of zones if expanded.
    let zones = vec!["1-49"; 12_000].join(",");
    let t = Instant::now();
    let e = h
        .ask(json!({"cmd": "set-zone-mode", "zones": zones, "mode": "manual"}))
        .unwrap_err();
    assert_eq!(e, "bad-argument");
    let list: Vec<u64> = vec![7; 10_000];
    let e = h
        .ask(json!({"cmd": "set-zone-mode", "zones": list, "mode": "manual"}))
        .unwrap_err();
    assert_eq!(e, "bad-argument");
    let e = h
        .ask(json!({"cmd": "set-zone-mode", "zones": "1-18446744073709551615", "mode": "manual"}))
        .unwrap_err();
    assert_eq!(e, "out-of-range");
    eprintln!("three hostile zone sets refused in {:?}", t.elapsed());
    assert!(h.sent().is_empty());
}

#[test]
fn publish_errors_of_every_topic_are_shown_in_stats() {
    let h = start_with(SetpointLimits::FULL, |_| {});
    {
        let mut l = h.line.lock().unwrap();
        l.writer.stamp.publish_errors = 4;
        l.setpoints.stamp.publish_errors = 2;
        l.stats.stamp.publish_errors = 1;
    }
    h.settle();
    let v = h.ask(json!({"cmd": "stats"})).unwrap();
    let p = &v["publish_errors"];
    assert_eq!(p["writer-status"], 4, "{p}");
    assert_eq!(p["setpoints"], 2, "{p}");
    assert_eq!(p["stats"], 1, "{p}");
    assert_eq!(p["lane-profile"], 0, "{p}");
    // The fake line publishes no gauge batch: not seen yet, not zero.
    assert_eq!(p["gauge-batch"], Value::Null, "{p}");
}
