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
    malformed: MalformedRate,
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
            batch: Box::default(),
            datagram: [0; MAX_FRAME_LEN + 1],
            decoded: [GaugeSample::default(); MAX_SAMPLES_PER_FRAME],
            stale_after,
            malformed,
            last_sample_cycle: None,
            first_cycle: None,
        }
    }
}

/// `gauge-malformed-frames`: more than `limit` malformed frames within a window of cycles
/// (the current window or the last complete one), so one corrupt datagram is counted but a
/// link that keeps corrupting frames is alarmed. Counted in cycles: replay gives the same alarm.
#[derive(Debug, Clone)]
pub struct MalformedRate {
    limit: u64,
    window: u64,
    start: Option<u64>,
    in_window: u64,
    last_window: u64,
}

impl MalformedRate {
    pub fn new(limit: u64, window_cycles: u64) -> Self {
        Self {
            limit,
            window: window_cycles.max(1),
            start: None,
            in_window: 0,
            last_window: 0,
        }
    }

    /// Adds this cycle's malformed frames; true while the alarm stands.
    pub fn on_cycle(&mut self, cycle: u64, malformed: u64) -> bool {
        let start = *self.start.get_or_insert(cycle);
        let elapsed = cycle.saturating_sub(start);
        if elapsed >= self.window {
            // A gap of more than one window leaves nothing in the window before this one.
            self.last_window = if elapsed < 2 * self.window {
                self.in_window
            } else {
                0
            };
            self.in_window = 0;
            self.start = Some(start + elapsed / self.window * self.window);
        }
        self.in_window += malformed;
        self.in_window > self.limit || self.last_window > self.limit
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
        let malformed_before = b.malformed_frames;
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
        if self
            .malformed
            .on_cycle(cx.cycle, b.malformed_frames - malformed_before)
        {
            alarms |= alarm::GAUGE_MALFORMED_FRAMES.bit;
        }
        b.last_sample_cycle = self.last_sample_cycle.unwrap_or(0);
        b.stamp = Stamp {
            cycle: cx.cycle,
            alarms,
        };
        let _ = self.out.publish(b);
    }
}

#[cfg(test)]
mod tests {
    use super::MalformedRate;

    #[test]
    fn malformed_frames_alarm_past_the_rate_and_clear_after_a_quiet_window() {
        let mut r = MalformedRate::new(3, 10);
        // Three in a window is the limit, not past it.
        assert!(!r.on_cycle(0, 2));
        assert!(!r.on_cycle(5, 1));
        assert!(r.on_cycle(9, 1), "a fourth within the window raises");
        // The next window is quiet: the alarm stands while the last full window was bad.
        assert!(r.on_cycle(10, 0));
        assert!(r.on_cycle(19, 0));
        assert!(!r.on_cycle(20, 0), "cleared after a whole quiet window");
        // A burst after a long gap counts only in its own window.
        assert!(!r.on_cycle(100, 3));
        assert!(r.on_cycle(101, 1));
        assert!(!r.on_cycle(200, 0));
    }

    #[test]
    fn a_zero_limit_alarms_on_every_malformed_frame() {
        let mut r = MalformedRate::new(0, 5);
        assert!(!r.on_cycle(0, 0));
        assert!(r.on_cycle(1, 1));
    }
}
