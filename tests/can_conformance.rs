//! One conformance suite for every `CanBus` implementation: in-memory hub, cannelloni TCP
//! client (through the plant's hub), SocketCAN (skipped with a message where the kernel has
//! no AF_CAN or no vcan0).

use filmcd::can::cannelloni::{CannelloniBus, CannelloniConfig};
use filmcd::can::memory::MemoryHub;
use filmcd::can::socketcan_bus::SocketCanBus;
use filmcd::can::{CanBus, CanBusError, CanFrame};
use filmcd_core::wire::cannelloni::HANDSHAKE;
use filmcd_plant::bus::{CanHub, HubConfig};
use std::any::Any;
use std::io::Write;
use std::net::TcpListener;
use std::thread;
use std::time::{Duration, Instant};

/// Two endpoints of one bus, plus ways to break the link of `a`.
struct Fixture {
    a: Box<dyn CanBus>,
    b: Box<dyn CanBus>,
    /// Cuts `a`'s link (and maybe `b`'s); false if the transport cannot be cut from here.
    cut: Box<dyn FnMut() -> bool>,
    /// Restores what `cut` broke (the endpoints still have to reconnect).
    restore: Box<dyn FnMut()>,
    /// Waits until frames sent now reach every endpoint (e.g. hub registration).
    settle: Box<dyn FnMut()>,
    _keep: Box<dyn Any>,
}

fn memory_fixture() -> Option<Fixture> {
    let hub = MemoryHub::new(8192);
    let a = hub.endpoint();
    let link = a.link_switch();
    let link2 = link.clone();
    Some(Fixture {
        a: Box::new(a),
        b: Box::new(hub.endpoint()),
        cut: Box::new(move || {
            link.set_up(false);
            true
        }),
        restore: Box::new(move || link2.set_up(true)),
        settle: Box::new(|| {}),
        _keep: Box::new(hub),
    })
}

fn wait_for_clients(hub: &CanHub, n: usize) {
    let t0 = Instant::now();
    while hub.client_count() < n && t0.elapsed() < Duration::from_secs(5) {
        thread::sleep(Duration::from_millis(1));
    }
    assert!(
        hub.client_count() >= n,
        "hub has {} clients, wanted {n}",
        hub.client_count()
    );
}

fn cannelloni_fixture() -> Option<Fixture> {
    let hub = std::sync::Arc::new(CanHub::start(HubConfig::new("127.0.0.1:0".parse().ok()?)).ok()?);
    let cfg = CannelloniConfig::new(hub.local_addr());
    let a = CannelloniBus::connect(cfg.clone()).ok()?;
    let b = CannelloniBus::connect(cfg).ok()?;
    wait_for_clients(&hub, 2);
    let (h1, h2) = (hub.clone(), hub.clone());
    Some(Fixture {
        a: Box::new(a),
        b: Box::new(b),
        cut: Box::new(move || {
            h1.disconnect_all();
            true
        }),
        restore: Box::new(|| {}),
        settle: Box::new(move || wait_for_clients(&h2, 2)),
        _keep: Box::new(hub),
    })
}

fn socketcan_fixture() -> Option<Fixture> {
    let open = |name| match SocketCanBus::open(name) {
        Ok(b) => Some(b),
        Err(CanBusError::Unavailable(why)) => {
            println!("SKIPPED SocketCAN conformance: {why}");
            None
        }
        Err(e) => {
            println!("SKIPPED SocketCAN conformance: cannot open vcan0: {e}");
            None
        }
    };
    let a = open("vcan0")?;
    let b = open("vcan0")?;
    Some(Fixture {
        a: Box::new(a),
        b: Box::new(b),
        cut: Box::new(|| false),
        restore: Box::new(|| {}),
        settle: Box::new(|| {}),
        _keep: Box::new(()),
    })
}

/// Polls `bus` until a frame arrives or 2 s pass.
fn recv_within(bus: &mut dyn CanBus) -> Result<Option<CanFrame>, CanBusError> {
    let t0 = Instant::now();
    loop {
        if let Some(f) = bus.try_recv()? {
            return Ok(Some(f));
        }
        if t0.elapsed() > Duration::from_secs(2) {
            return Ok(None);
        }
        thread::sleep(Duration::from_micros(100));
    }
}

fn sample_frames() -> Vec<CanFrame> {
    let mut frames = Vec::new();
    for dlc in 0..=8u8 {
        let data: Vec<u8> = (0..dlc).map(|i| i.wrapping_mul(37) ^ dlc).collect();
        frames.push(CanFrame::new_standard(0x100 + u32::from(dlc), &data).unwrap());
        frames.push(CanFrame::new_extended(0x1ABC_0000 + u32::from(dlc), &data).unwrap());
    }
    frames.push(CanFrame::new_standard(0x7FF, &[0xFF; 8]).unwrap());
    frames.push(CanFrame::new_extended(0x1FFF_FFFF, &[]).unwrap());
    frames.push(CanFrame::new_remote(0x705, false, 1).unwrap());
    frames
}

fn send_receive_keeps_order_all_dlcs_and_extended_ids(f: &mut Fixture) {
    let frames = sample_frames();
    for fr in &frames {
        f.a.send(fr).unwrap();
    }
    for (k, want) in frames.iter().enumerate() {
        assert_eq!(recv_within(&mut *f.b).unwrap(), Some(*want), "frame {k}");
    }
    // And the other way round.
    for fr in frames.iter().rev() {
        f.b.send(fr).unwrap();
    }
    for want in frames.iter().rev() {
        assert_eq!(recv_within(&mut *f.a).unwrap(), Some(*want));
    }
    assert_eq!(
        f.a.try_recv().unwrap(),
        None,
        "a sender does not hear itself"
    );
}

fn no_frame_lost_at_moderate_rate(f: &mut Fixture) {
    const N: u32 = 20_000;
    let mut next_rx = 0u32;
    for k in 0..N {
        let fr = CanFrame::new_extended(k & 0x1FFF_FFFF, &k.to_le_bytes()).unwrap();
        f.a.send(&fr).unwrap();
        // Drain as we go, like a cycle would: bursts of 200 frames.
        if k % 200 == 199 {
            while let Some(got) = f.b.try_recv().unwrap() {
                assert_eq!(got.data(), &next_rx.to_le_bytes(), "lost or reordered");
                next_rx += 1;
            }
        }
    }
    while next_rx < N {
        let got = recv_within(&mut *f.b)
            .unwrap()
            .expect("frames stopped arriving");
        assert_eq!(got.data(), &next_rx.to_le_bytes(), "lost or reordered");
        next_rx += 1;
    }
}

fn disconnect_gives_error_then_reconnect_works(f: &mut Fixture) {
    if !(f.cut)() {
        println!("SKIPPED disconnect test: this transport's link cannot be cut from a test");
        return;
    }
    let probe = CanFrame::new_standard(0x123, &[1]).unwrap();
    let t0 = Instant::now();
    let err = loop {
        if let Err(e) = f.a.send(&probe) {
            break e;
        }
        if let Err(e) = f.a.try_recv() {
            break e;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "no error after the link was cut"
        );
        thread::sleep(Duration::from_millis(1));
    };
    assert!(
        !f.a.is_connected(),
        "error {err} should leave the bus disconnected"
    );
    assert!(matches!(f.a.send(&probe), Err(CanBusError::Disconnected)));
    (f.restore)();
    f.a.reconnect().unwrap();
    f.b.reconnect().unwrap();
    (f.settle)();
    let after = CanFrame::new_standard(0x321, &[2, 3]).unwrap();
    f.a.send(&after).unwrap();
    // Frames queued before the cut may still arrive at b; the new one must come through.
    loop {
        let got = recv_within(&mut *f.b)
            .unwrap()
            .expect("nothing after reconnect");
        if got == after {
            break;
        }
    }
}

macro_rules! conformance {
    ($name:ident, $fixture:expr) => {
        mod $name {
            use super::*;

            #[test]
            fn send_receive_order_dlcs_extended() {
                if let Some(mut f) = $fixture {
                    send_receive_keeps_order_all_dlcs_and_extended_ids(&mut f);
                }
            }

            #[test]
            fn no_loss_at_moderate_rate() {
                if let Some(mut f) = $fixture {
                    no_frame_lost_at_moderate_rate(&mut f);
                }
            }

            #[test]
            fn disconnect_then_reconnect() {
                if let Some(mut f) = $fixture {
                    disconnect_gives_error_then_reconnect_works(&mut f);
                }
            }
        }
    };
}

conformance!(memory, memory_fixture());
conformance!(cannelloni, cannelloni_fixture());
conformance!(socketcan, socketcan_fixture());

/// A misbehaving cannelloni peer: bad handshake, then garbage after a good one. The client
/// reports typed errors, never panics, and reconnects to a good peer afterwards.
#[test]
fn cannelloni_garbage_from_peer_is_a_typed_error_then_reconnect_works() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let good = CanFrame::new_standard(0x181, &[0, 1, 2, 3, 4, 5]).unwrap();
    let peer = thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        s.write_all(b"CANNELLONIv2").unwrap();
        let (mut s2, _) = listener.accept().unwrap();
        s2.write_all(HANDSHAKE).unwrap();
        let mut x: u32 = 0x9E37_79B9;
        let soup: Vec<u8> = (0..4096)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            })
            .collect();
        s2.write_all(&[0, 0, 0, 1, 0x0C]).unwrap(); // classic length 12: fatal
        let _ = s2.write_all(&soup);
        let (mut s3, _) = listener.accept().unwrap();
        s3.write_all(HANDSHAKE).unwrap();
        s3.write_all(&[0, 0, 0x01, 0x81, 6, 0, 1, 2, 3, 4, 5])
            .unwrap();
        thread::sleep(Duration::from_millis(500));
        drop((s, s2, s3));
    });
    let mut bus = CannelloniBus::connect(CannelloniConfig::new(addr)).unwrap();
    let e = recv_within(&mut bus).unwrap_err();
    assert!(e.to_string().contains("handshake mismatch"), "{e}");
    assert!(!bus.is_connected());
    bus.reconnect().unwrap();
    let e = recv_within(&mut bus).unwrap_err();
    assert!(matches!(e, CanBusError::Protocol(_)), "{e}");
    bus.reconnect().unwrap();
    assert_eq!(recv_within(&mut bus).unwrap(), Some(good));
    assert!(bus.handshake_done());
    peer.join().unwrap();
}

#[test]
fn cannelloni_slow_peer_fills_the_bounded_buffer_instead_of_blocking() {
    // A peer that accepts but never reads: the kernel buffers fill, then ours. It holds the
    // connection until the test is done (a blocking send would hang until the backstop ends
    // it and then fail with a reset), so a loaded machine filling slowly does not fail it.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let peer = thread::spawn(move || {
        let (s, _) = listener.accept().unwrap();
        let _ = done_rx.recv_timeout(Duration::from_secs(60));
        drop(s);
    });
    let mut cfg = CannelloniConfig::new(addr);
    cfg.tx_buffer_bytes = 4096;
    let mut bus = CannelloniBus::connect(cfg).unwrap();
    let fr = CanFrame::new_standard(0x201, &[0; 8]).unwrap();
    let mut sent = 0u64;
    let mut slowest = Duration::ZERO;
    let err = loop {
        let t0 = Instant::now();
        let r = bus.send(&fr);
        slowest = slowest.max(t0.elapsed());
        match r {
            Ok(()) => sent += 1,
            Err(e) => break e,
        }
        assert!(sent < 10_000_000, "never filled");
    };
    assert!(matches!(err, CanBusError::TxBufferFull { .. }), "{err}");
    assert!(bus.is_connected(), "a full buffer keeps the link");
    assert!(bus.tx_queued() <= 4096);
    // Generous for a loaded 2-core machine; a send that waits for the peer would wait a minute.
    assert!(
        slowest < Duration::from_secs(5),
        "send must not block: {slowest:?}"
    );
    let _ = done_tx.send(());
    peer.join().unwrap();
}
