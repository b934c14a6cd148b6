//! The gauge-ingest task: drains the gauge's datagrams without blocking, decodes them, and
//! hands the samples on. Malformed datagrams are counted and dropped; a gauge silent past its
//! timeout raises `gauge-stale` until samples return.

use std::net::UdpSocket;

use filmcd_core::wire::gauge::{GaugeSample, MAX_FRAME_LEN, MAX_SAMPLES_PER_FRAME, decode_frame};

use crate::alarm;
use crate::ids::TaskId;
use crate::ipc::Pub;
use crate::record::{Kind, SharedPlayer, Site};
use crate::scheduler::{CycleContext, Task};
use crate::shm::{GaugeBatch, MAX_GAUGE_SAMPLES, ShmGaugeSample, Stamp};

/// Where datagrams come from. `recv` never blocks.
pub trait GaugeSource {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize>;
}

/// The live gauge: a non-blocking UDP socket, optionally recorded.
pub struct UdpGauge {
    socket: UdpSocket,
    site: Option<Site>,
}

impl UdpGauge {
    pub fn bind(addr: std::net::SocketAddr, site: Option<Site>) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket, site })
    }
}

impl GaugeSource for UdpGauge {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize> {
        // WouldBlock and transient errors alike mean "nothing this cycle".
        let n = self.socket.recv(buf).ok()?;
        if let Some(site) = &mut self.site {
            site.record(cycle, Kind::GaugeDatagram, &buf[..n]);
        }
        Some(n)
    }
}

/// Datagrams from a recording.
pub struct ReplayGauge(pub SharedPlayer);

impl GaugeSource for ReplayGauge {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize> {
        let rec = self.0.lock().ok()?.next(Kind::GaugeDatagram, cycle)?;
        let n = rec.len().min(buf.len());
        buf[..n].copy_from_slice(&rec[..n]);
        Some(n)
    }
}

pub struct IngestTask {
    source: Box<dyn GaugeSource>,
    out: Pub<GaugeBatch>,
    batch: Box<GaugeBatch>,
    datagram: [u8; MAX_FRAME_LEN + 1],
    decoded: [GaugeSample; MAX_SAMPLES_PER_FRAME],
    stale_after: u64,
    last_sample_cycle: Option<u64>,
    first_cycle: Option<u64>,
}

impl IngestTask {
    /// `stale_after`: cycles without a sample before `gauge-stale`.
    pub fn new(source: Box<dyn GaugeSource>, out: Pub<GaugeBatch>, stale_after: u64) -> Self {
        Self {
            source,
            out,
            batch: Box::default(),
            datagram: [0; MAX_FRAME_LEN + 1],
            decoded: [GaugeSample::default(); MAX_SAMPLES_PER_FRAME],
            stale_after,
            last_sample_cycle: None,
            first_cycle: None,
        }
    }
}

fn to_shm(s: &GaugeSample) -> ShmGaugeSample {
    ShmGaugeSample {
        t_us: s.timestamp_us,
        traverse: s.traverse,
        seq: s.seq,
        cd_mm: s.cd_mm,
        value_um: s.value_um,
        flags: s.flags.bits() as u16,
        direction: (s.direction.sign() < 0.0) as u8,
        _pad: [0; 5],
    }
}

impl Task for IngestTask {
    fn id(&self) -> TaskId {
        TaskId::GaugeIngest
    }

    fn run(&mut self, cx: &CycleContext) {
        let first = *self.first_cycle.get_or_insert(cx.cycle);
        let b = &mut *self.batch;
        b.count = 0;
        // Stop while a full frame might not fit; the rest waits in the socket for next cycle.
        while b.count as usize + MAX_SAMPLES_PER_FRAME <= MAX_GAUGE_SAMPLES {
            let Some(n) = self.source.recv(cx.cycle, &mut self.datagram) else {
                break;
            };
            match decode_frame(&self.datagram[..n], &mut self.decoded) {
                Ok(k) => {
                    b.frames += 1;
                    for s in &self.decoded[..k] {
                        b.samples[b.count as usize] = to_shm(s);
                        b.count += 1;
                    }
                    if k > 0 {
                        self.last_sample_cycle = Some(cx.cycle);
                    }
                }
                Err(_) => b.malformed_frames += 1,
            }
        }
        let since = self.last_sample_cycle.unwrap_or(first);
        let mut alarms = 0;
        if cx.cycle.saturating_sub(since) > self.stale_after {
            alarms |= alarm::GAUGE_STALE.bit;
        }
        b.last_sample_cycle = self.last_sample_cycle.unwrap_or(0);
        b.stamp = Stamp {
            cycle: cx.cycle,
            alarms,
        };
        let _ = self.out.publish(b);
    }
}
