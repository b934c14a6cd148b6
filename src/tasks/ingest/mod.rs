//! The gauge-ingest task: drains the gauge's datagrams without blocking, decodes them, and
//! hands the samples on. Datagrams from another sender than the gauge and malformed ones are
//! counted and dropped; gaps in the gauge's datagram counter are counted as lost; a gauge
//! silent past its timeout raises `gauge-stale` until samples return.

mod counters;

use std::net::{IpAddr, SocketAddr, UdpSocket};

use filmcd_core::wire::gauge::{
    GaugeSample, MAX_FRAME_LEN, MAX_SAMPLES_PER_FRAME, decode_frame_info,
};

pub use counters::{FrameSeq, MalformedRate};

use crate::alarm;
use crate::ids::TaskId;
use crate::ipc::Pub;
use crate::record::{Kind, SharedPlayer, Site};
use crate::scheduler::{CycleContext, Task};
use crate::shm::{GaugeBatch, MAX_GAUGE_SAMPLES, ShmGaugeSample, Stamp, ZeroValid};

/// Where datagrams come from. `recv` never blocks and hands on only the gauge's datagrams;
/// `foreign` counts those it dropped for coming from another sender.
pub trait GaugeSource {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize>;
    fn foreign(&self) -> u64;
}

/// The one sender taken: an address, and a port unless any port will do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AllowedSender {
    pub ip: IpAddr,
    pub port: Option<u16>,
}

impl AllowedSender {
    fn accepts(&self, from: SocketAddr) -> bool {
        from.ip() == self.ip && self.port.is_none_or(|p| p == from.port())
    }
}

/// Foreign datagrams skipped in one `recv` at most, so a flood of them cannot hold the cycle;
/// the rest wait in the socket.
const FOREIGN_PER_RECV: usize = 64;

/// The live gauge: a non-blocking UDP socket, optionally recorded.
pub struct UdpGauge {
    socket: UdpSocket,
    allowed: AllowedSender,
    foreign: u64,
    site: Option<Site>,
}

impl UdpGauge {
    pub fn bind(
        addr: SocketAddr,
        allowed: AllowedSender,
        site: Option<Site>,
    ) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            allowed,
            foreign: 0,
            site,
        })
    }
}

impl GaugeSource for UdpGauge {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize> {
        for _ in 0..FOREIGN_PER_RECV {
            // WouldBlock and transient errors alike mean "nothing this cycle".
            let (n, from) = self.socket.recv_from(buf).ok()?;
            let accepted = self.allowed.accepts(from);
            if let Some(site) = &mut self.site {
                // A foreign datagram is recorded without its bytes: replay counts it alike.
                match accepted {
                    true => site.record(cycle, Kind::GaugeDatagram, &buf[..n]),
                    false => site.record(cycle, Kind::GaugeForeign, &[]),
                }
            }
            if accepted {
                return Some(n);
            }
            self.foreign += 1;
        }
        None
    }

    fn foreign(&self) -> u64 {
        self.foreign
    }
}

/// Datagrams from a recording.
pub struct ReplayGauge {
    player: SharedPlayer,
    foreign: u64,
}

impl ReplayGauge {
    pub fn new(player: SharedPlayer) -> Self {
        Self { player, foreign: 0 }
    }
}

impl GaugeSource for ReplayGauge {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize> {
        let mut p = self.player.lock().ok()?;
        // Only their count matters, so the foreign datagrams of a cycle are taken first.
        while p.next(Kind::GaugeForeign, cycle).is_some() {
            self.foreign += 1;
        }
        let rec = p.next(Kind::GaugeDatagram, cycle)?;
        let n = rec.len().min(buf.len());
        buf[..n].copy_from_slice(&rec[..n]);
        Some(n)
    }

    fn foreign(&self) -> u64 {
        self.foreign
    }
}

pub struct IngestTask {
    source: Box<dyn GaugeSource>,
    out: Pub<GaugeBatch>,
    /// Raises `publish-failed` while this task's publishes keep failing.
    publish_watch: crate::ipc::PublishWatch,
    /// Where the batch is assembled when no chunk can be loaned: the source is drained and the
    /// counters advance as in any cycle, and the batch is lost as a failed publish's is.
    spare: Box<GaugeBatch>,
    /// Frames accepted and refused since start (the batch's `frames`, `malformed_frames`).
    frames: u64,
    malformed_frames: u64,
    datagram: [u8; MAX_FRAME_LEN + 1],
    decoded: [GaugeSample; MAX_SAMPLES_PER_FRAME],
    stale_after: u64,
    malformed: MalformedRate,
    frame_seq: FrameSeq,
    last_sample_cycle: Option<u64>,
    first_cycle: Option<u64>,
}

impl IngestTask {
    /// `stale_after`: cycles without a sample before `gauge-stale`.
    pub fn new(
        source: Box<dyn GaugeSource>,
        out: Pub<GaugeBatch>,
        stale_after: u64,
        malformed: MalformedRate,
    ) -> Self {
        Self {
            source,
            out,
            publish_watch: Default::default(),
            spare: GaugeBatch::boxed_zeroed(),
            frames: 0,
            malformed_frames: 0,
            datagram: [0; MAX_FRAME_LEN + 1],
            decoded: [GaugeSample::default(); MAX_SAMPLES_PER_FRAME],
            stale_after,
            malformed,
            frame_seq: FrameSeq::default(),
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
        // Before the loan: a loan that fails is counted, and, like a failed publish, shows in
        // the alarm and the stamp from the next cycle on.
        let failures = self.out.failures();
        // The batch is decoded straight into the loaned chunk.
        let mut loan = self.out.loan().ok();
        let b: &mut GaugeBatch = match loan.as_deref_mut() {
            Some(b) => b,
            None => &mut self.spare,
        };
        b.count = 0;
        let malformed_before = self.malformed_frames;
        // Stop while a full frame might not fit; the rest waits in the socket for next cycle.
        while b.count as usize + MAX_SAMPLES_PER_FRAME <= MAX_GAUGE_SAMPLES {
            let Some(n) = self.source.recv(cx.cycle, &mut self.datagram) else {
                break;
            };
            match decode_frame_info(&self.datagram[..n], &mut self.decoded) {
                Ok(info) => {
                    let k = info.count;
                    self.frames += 1;
                    self.frame_seq.on_frame(info.frame_seq);
                    for s in &self.decoded[..k] {
                        b.samples[b.count as usize] = to_shm(s);
                        b.count += 1;
                    }
                    if k > 0 {
                        self.last_sample_cycle = Some(cx.cycle);
                    }
                }
                Err(_) => self.malformed_frames += 1,
            }
        }
        let since = self.last_sample_cycle.unwrap_or(first);
        let mut alarms = 0;
        if cx.cycle.saturating_sub(since) > self.stale_after {
            alarms |= alarm::GAUGE_STALE.bit;
        }
        if self
            .malformed
            .on_cycle(cx.cycle, self.malformed_frames - malformed_before)
        {
            alarms |= alarm::GAUGE_MALFORMED_FRAMES.bit;
        }
        b.frames = self.frames;
        b.malformed_frames = self.malformed_frames;
        b.last_sample_cycle = self.last_sample_cycle.unwrap_or(0);
        b.lost_frames = self.frame_seq.lost;
        b.late_frames = self.frame_seq.late;
        b.frame_seq_restarts = self.frame_seq.restarts;
        b.foreign_frames = self.source.foreign();
        if self.publish_watch.failing(cx.cycle, failures) {
            alarms |= alarm::PUBLISH_FAILED.bit;
        }
        b.stamp = Stamp {
            cycle: cx.cycle,
            alarms,
            publish_errors: failures,
        };
        // Counted by the publisher; the next batch carries the count (its samples are lost).
        if let Some(loan) = loan {
            let _ = loan.send();
        }
    }
}
