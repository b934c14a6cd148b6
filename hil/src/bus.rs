//! The plant's CAN bus: a cannelloni TCP hub server (protocol in
//! `filmcd_core::wire::cannelloni`).
//!
//! Every frame one client sends reaches every other client and the plant's local endpoint
//! (the heater nodes); frames the plant sends reach every client. So the runtime, the plant
//! and any observer (e.g. python-can with a cannelloni backend) share one bus. Clients may
//! come and go. A client that cannot take its frames within the write timeout is dropped
//! rather than allowed to stall the bus for the others.

use filmcd_core::wire::can::CanFrame;
use filmcd_core::wire::cannelloni::{
    FrameDecoder, HANDSHAKE, HandshakeCheck, MAX_ENCODED_LEN, encode_frame,
};
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::Duration;
use thiserror::Error;

#[derive(Debug, Clone)]
pub struct HubConfig {
    pub bind: SocketAddr,
    /// A client whose socket does not take a frame within this time is dropped.
    pub client_write_timeout: Duration,
    /// Frames from clients buffered for the local endpoint; beyond it they are dropped
    /// (and counted), never queued without bound.
    pub local_queue_frames: usize,
}

impl HubConfig {
    pub fn new(bind: SocketAddr) -> Self {
        Self {
            bind,
            client_write_timeout: Duration::from_millis(200),
            local_queue_frames: 65_536,
        }
    }
}

#[derive(Debug, Error)]
pub enum HubError {
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        #[source]
        source: io::Error,
    },
}

/// Hub counters.
#[derive(Debug, Default)]
pub struct HubStats {
    pub clients_accepted: AtomicU64,
    pub clients_dropped: AtomicU64,
    pub frames_from_clients: AtomicU64,
    pub local_frames_dropped: AtomicU64,
    pub protocol_errors: AtomicU64,
}

struct Client {
    id: u64,
    stream: TcpStream,
}

struct Shared {
    clients: Mutex<Vec<Client>>,
    stop: AtomicBool,
    stats: HubStats,
    cfg: HubConfig,
}

fn lock(m: &Mutex<Vec<Client>>) -> MutexGuard<'_, Vec<Client>> {
    // Each critical section leaves the list valid, so a poisoned lock is still usable.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Shared {
    /// Writes `frame` to every client except `from`, dropping clients that fail.
    fn broadcast(&self, frame: &CanFrame, from: Option<u64>) {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let n = encode_frame(frame, &mut buf);
        let mut clients = lock(&self.clients);
        let before = clients.len();
        clients.retain_mut(|c| {
            if Some(c.id) == from || c.stream.write_all(&buf[..n]).is_ok() {
                return true;
            }
            // Half a frame may be on the wire: this client's stream is out of step for good.
            let _ = c.stream.shutdown(std::net::Shutdown::Both);
            false
        });
        let dropped = before - clients.len();
        self.stats
            .clients_dropped
            .fetch_add(dropped as u64, Ordering::Relaxed);
    }

    fn remove(&self, id: u64) {
        let mut clients = lock(&self.clients);
        if let Some(k) = clients.iter().position(|c| c.id == id) {
            let c = clients.swap_remove(k);
            let _ = c.stream.shutdown(std::net::Shutdown::Both);
            self.stats.clients_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A running hub. Dropping it stops the accept loop and disconnects every client.
pub struct CanHub {
    shared: Arc<Shared>,
    // Behind a mutex so the hub is Sync and can be shared with observer threads.
    local_rx: Mutex<Receiver<CanFrame>>,
    local_addr: SocketAddr,
    accept: Option<JoinHandle<()>>,
}

impl CanHub {
    /// Binds and starts accepting clients in a background thread.
    pub fn start(cfg: HubConfig) -> Result<Self, HubError> {
        let bind = cfg.bind;
        let fail = |source| HubError::Bind { addr: bind, source };
        let listener = TcpListener::bind(bind).map_err(fail)?;
        let local_addr = listener.local_addr().map_err(fail)?;
        listener.set_nonblocking(true).map_err(fail)?;
        let (tx, local_rx) = sync_channel(cfg.local_queue_frames.max(1));
        let shared = Arc::new(Shared {
            clients: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            stats: HubStats::default(),
            cfg,
        });
        let s = Arc::clone(&shared);
        let accept = thread::Builder::new()
            .name("can-hub-accept".into())
            .spawn(move || accept_loop(listener, s, tx))
            .map_err(fail)?;
        Ok(Self {
            shared,
            local_rx: Mutex::new(local_rx),
            local_addr,
            accept: Some(accept),
        })
    }

    fn local_rx(&self) -> MutexGuard<'_, Receiver<CanFrame>> {
        self.local_rx.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    pub fn stats(&self) -> &HubStats {
        &self.shared.stats
    }

    pub fn client_count(&self) -> usize {
        lock(&self.shared.clients).len()
    }

    /// Sends a frame from the plant to every client.
    pub fn send(&self, frame: &CanFrame) {
        self.shared.broadcast(frame, None);
    }

    /// The next frame a client sent, if any.
    pub fn try_recv(&self) -> Option<CanFrame> {
        self.local_rx().try_recv().ok()
    }

    /// Waits up to `timeout` for a frame from a client.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<CanFrame> {
        self.local_rx().recv_timeout(timeout).ok()
    }

    /// Disconnects every client (they may reconnect), e.g. to exercise the runtime's
    /// reconnect path.
    pub fn disconnect_all(&self) {
        let mut clients = lock(&self.shared.clients);
        for c in clients.drain(..) {
            let _ = c.stream.shutdown(std::net::Shutdown::Both);
            self.shared
                .stats
                .clients_dropped
                .fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Drop for CanHub {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.disconnect_all();
        if let Some(h) = self.accept.take() {
            let _ = h.join();
        }
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>, local: SyncSender<CanFrame>) {
    let mut next_id = 0u64;
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, _)) => {
                next_id += 1;
                let id = next_id;
                let s = Arc::clone(&shared);
                let tx = local.clone();
                // A client whose thread cannot start is simply not served.
                let _ = thread::Builder::new()
                    .name(format!("can-hub-client-{id}"))
                    .spawn(move || serve_client(id, stream, s, tx));
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                thread::sleep(Duration::from_millis(2));
            }
            Err(_) => thread::sleep(Duration::from_millis(20)),
        }
    }
}

fn serve_client(id: u64, stream: TcpStream, shared: Arc<Shared>, local: SyncSender<CanFrame>) {
    let setup = (|| -> io::Result<TcpStream> {
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        stream.set_write_timeout(Some(shared.cfg.client_write_timeout))?;
        stream.set_read_timeout(Some(Duration::from_millis(50)))?;
        let mut writer = stream.try_clone()?;
        writer.write_all(HANDSHAKE)?;
        Ok(writer)
    })();
    let Ok(writer) = setup else { return };
    let mut reader = stream;
    let mut handshake = HandshakeCheck::new();
    let mut decoder = FrameDecoder::new();
    let mut buf = [0u8; 4096];
    let mut registered = false;
    while !shared.stop.load(Ordering::SeqCst) {
        let n = match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(_) => break,
        };
        let mut input = &buf[..n];
        if !handshake.is_complete() {
            match handshake.feed(input) {
                Ok(used) => input = &input[used..],
                Err(_) => {
                    shared.stats.protocol_errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
            if !handshake.is_complete() {
                continue;
            }
            // Only a client that spoke the protocol receives the bus traffic.
            let Ok(w) = writer.try_clone() else { break };
            lock(&shared.clients).push(Client { id, stream: w });
            registered = true;
            shared
                .stats
                .clients_accepted
                .fetch_add(1, Ordering::Relaxed);
        }
        if !pump_frames(id, &mut input, &mut decoder, &shared, &local) {
            break;
        }
        if registered && !lock(&shared.clients).iter().any(|c| c.id == id) {
            break; // dropped by a failed write or disconnect_all
        }
    }
    if registered {
        shared.remove(id);
    }
    let _ = reader.shutdown(std::net::Shutdown::Both);
}

/// Decodes all complete frames in `input` and forwards them; false on a fatal protocol
/// error (the client is then dropped).
fn pump_frames(
    id: u64,
    input: &mut &[u8],
    decoder: &mut FrameDecoder,
    shared: &Shared,
    local: &SyncSender<CanFrame>,
) -> bool {
    loop {
        match decoder.next_frame(input) {
            Ok(Some(frame)) => {
                shared
                    .stats
                    .frames_from_clients
                    .fetch_add(1, Ordering::Relaxed);
                shared.broadcast(&frame, Some(id));
                match local.try_send(frame) {
                    Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                    Err(TrySendError::Full(_)) => {
                        shared
                            .stats
                            .local_frames_dropped
                            .fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Ok(None) => return true,
            Err(e) => {
                shared.stats.protocol_errors.fetch_add(1, Ordering::Relaxed);
                if e.is_fatal() {
                    return false;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hub() -> CanHub {
        CanHub::start(HubConfig::new("127.0.0.1:0".parse().unwrap())).unwrap()
    }

    /// A bare protocol client: handshake both ways, then raw frame bytes.
    fn client(hub: &CanHub) -> TcpStream {
        let mut s = TcpStream::connect(hub.local_addr()).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        s.write_all(HANDSHAKE).unwrap();
        let mut hs = [0u8; 12];
        s.read_exact(&mut hs).unwrap();
        assert_eq!(&hs, HANDSHAKE);
        s
    }

    fn wait_clients(hub: &CanHub, n: usize) {
        for _ in 0..500 {
            if hub.client_count() == n {
                return;
            }
            thread::sleep(Duration::from_millis(2));
        }
        panic!("expected {n} clients, have {}", hub.client_count());
    }

    fn send(s: &mut TcpStream, f: &CanFrame) {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let n = encode_frame(f, &mut buf);
        s.write_all(&buf[..n]).unwrap();
    }

    fn recv(s: &mut TcpStream) -> CanFrame {
        let mut d = FrameDecoder::new();
        let mut byte = [0u8; 1];
        loop {
            s.read_exact(&mut byte).unwrap();
            let mut input = &byte[..];
            if let Some(f) = d.next_frame(&mut input).unwrap() {
                return f;
            }
        }
    }

    #[test]
    fn frame_from_one_client_reaches_other_clients_and_local_not_sender() {
        let hub = hub();
        let mut a = client(&hub);
        let mut b = client(&hub);
        let mut c = client(&hub);
        wait_clients(&hub, 3);
        let f = CanFrame::new_standard(0x201, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        send(&mut a, &f);
        assert_eq!(recv(&mut b), f);
        assert_eq!(recv(&mut c), f);
        assert_eq!(hub.recv_timeout(Duration::from_secs(2)), Some(f));
        // The sender gets nothing back: the next thing it sees is the plant's own frame.
        let g = CanFrame::new_extended(0x1234, &[]).unwrap();
        hub.send(&g);
        assert_eq!(recv(&mut a), g);
        assert_eq!(recv(&mut b), g);
    }

    #[test]
    fn bad_handshake_or_garbage_drops_only_that_client() {
        let hub = hub();
        let mut good = client(&hub);
        let mut bad = TcpStream::connect(hub.local_addr()).unwrap();
        bad.write_all(b"HELLOWORLD!!").unwrap();
        let mut garbage = client(&hub);
        wait_clients(&hub, 2);
        garbage.write_all(&[0, 0, 1, 0x23, 0x0F, 0, 0, 0]).unwrap(); // len 15: fatal
        wait_clients(&hub, 1);
        // The bad handshake may be read after the garbage client is gone: wait for both
        // refusals rather than race the hub's threads on a loaded machine.
        let t0 = std::time::Instant::now();
        while hub.stats().protocol_errors.load(Ordering::Relaxed) < 2
            && t0.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(hub.stats().protocol_errors.load(Ordering::Relaxed) >= 2);
        let f = CanFrame::new_standard(0x181, &[0; 6]).unwrap();
        hub.send(&f);
        assert_eq!(recv(&mut good), f);
    }

    #[test]
    fn clients_can_disconnect_and_reconnect() {
        let hub = hub();
        let a = client(&hub);
        wait_clients(&hub, 1);
        drop(a);
        wait_clients(&hub, 0);
        let mut a = client(&hub);
        let mut b = client(&hub);
        wait_clients(&hub, 2);
        let f = CanFrame::new_standard(0x705, &[5]).unwrap();
        send(&mut b, &f);
        assert_eq!(recv(&mut a), f);
        hub.disconnect_all();
        let mut byte = [0u8; 1];
        assert!(
            matches!(a.read(&mut byte), Ok(0) | Err(_)),
            "kicked client sees EOF"
        );
    }
}
