//! Recording of the runtime's external inputs, and their replay.
//!
//! Everything that enters the task graph from outside — gauge datagrams, what the CAN bus
//! answered, operator commands, which cycle numbers ran (with the safe-state flag) and the UTC
//! each cycle ran at — is
//! recorded with the cycle that consumed it. Replaying a recording through the same tasks gives
//! bit-identical outputs, because tasks take time only from the cycle number.
//!
//! Live, each recording site pushes into its own lock-free ring (no allocation, no blocking: a
//! full ring drops the record and marks the recording incomplete); a recorder thread drains
//! the rings into the file. File layout (little-endian), version [`RECORDING_VERSION`]:
//! `b"FILMCDRC"`, u32 version, then records `u64 cycle | u8 kind | u16 len | len bytes`.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// 2: a UTC record per cycle. 3: gauge datagrams from a foreign sender (2 is still read: it
/// is 3 without them).
pub const RECORDING_VERSION: u32 = 3;
const OLDEST_READ: u32 = 2;
const MAGIC: &[u8; 8] = b"FILMCDRC";
const HEADER: usize = 8 + 1 + 2;
/// Largest payload of one record.
pub const MAX_RECORD: usize = 2048;

/// What a record holds; one kind per recording site, so per-site order is all that matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Kind {
    /// A cycle ran; payload: one byte, the safe-state flag.
    Cycle = 1,
    GaugeDatagram = 2,
    /// One CAN bus call result, see [`crate::tasks::busrec`].
    Can = 3,
    /// One operator command, the bytes of [`crate::shm::Command`].
    Command = 4,
    /// The recorder lost records (a ring was full); payload: u64 count.
    Lost = 5,
    /// The UTC a cycle ran at; payload: u64 ns since the Unix epoch.
    Utc = 6,
    /// A gauge datagram from a sender other than the configured gauge, dropped; no payload.
    GaugeForeign = 7,
}

impl Kind {
    fn from_u8(v: u8) -> Option<Kind> {
        Some(match v {
            1 => Kind::Cycle,
            2 => Kind::GaugeDatagram,
            3 => Kind::Can,
            4 => Kind::Command,
            5 => Kind::Lost,
            6 => Kind::Utc,
            7 => Kind::GaugeForeign,
            _ => return None,
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{file}: {reason}")]
    Invalid { file: PathBuf, reason: String },
    #[error("{file}: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
}

/// The cycle-side end of one recording site. `record` never blocks and never allocates.
pub struct Site {
    tx: rtrb::Producer<u8>,
    lost: Arc<AtomicU64>,
}

impl Site {
    pub fn record(&mut self, cycle: u64, kind: Kind, payload: &[u8]) {
        let len = payload.len().min(MAX_RECORD);
        let need = HEADER + len;
        let Ok(chunk) = self.tx.write_chunk_uninit(need) else {
            self.lost.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let mut header = [0u8; HEADER];
        header[..8].copy_from_slice(&cycle.to_le_bytes());
        header[8] = kind as u8;
        header[9..].copy_from_slice(&(len as u16).to_le_bytes());
        let bytes = header.iter().chain(payload[..len].iter()).copied();
        // fill_from_iter commits what it wrote: the whole record, as the chunk has room for it.
        let n = chunk.fill_from_iter(bytes);
        debug_assert_eq!(n, need);
    }
}

/// The recorder thread and the rings it drains.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    lost: Arc<AtomicU64>,
    rings: Vec<rtrb::Consumer<u8>>,
    path: PathBuf,
    thread: Option<JoinHandle<Result<(), RecordingError>>>,
}

impl Recorder {
    pub fn new(path: &Path) -> Self {
        Self {
            stop: Arc::new(AtomicBool::new(false)),
            lost: Arc::new(AtomicU64::new(0)),
            rings: Vec::new(),
            path: path.to_path_buf(),
            thread: None,
        }
    }

    /// A new site with a ring of `capacity` bytes (allocated now, not on the cycle path).
    pub fn site(&mut self, capacity: usize) -> Site {
        let (tx, rx) = rtrb::RingBuffer::new(capacity);
        self.rings.push(rx);
        Site {
            tx,
            lost: self.lost.clone(),
        }
    }

    /// Starts draining into the file; sites created later are not drained.
    pub fn start(&mut self) -> Result<(), RecordingError> {
        let io = |source| RecordingError::Io {
            file: self.path.clone(),
            source,
        };
        let mut out = BufWriter::new(File::create(&self.path).map_err(io)?);
        out.write_all(MAGIC)
            .and_then(|_| out.write_all(&RECORDING_VERSION.to_le_bytes()))
            .map_err(io)?;
        let mut rings = std::mem::take(&mut self.rings);
        let stop = self.stop.clone();
        let lost = self.lost.clone();
        let path = self.path.clone();
        self.thread = Some(std::thread::spawn(move || {
            let io = |source| RecordingError::Io {
                file: path.clone(),
                source,
            };
            loop {
                let stopping = stop.load(Ordering::Acquire);
                for r in &mut rings {
                    drain(r, &mut out).map_err(io)?;
                }
                if stopping {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            let n = lost.load(Ordering::Relaxed);
            if n > 0 {
                let mut rec = Vec::with_capacity(HEADER + 8);
                rec.extend_from_slice(&u64::MAX.to_le_bytes());
                rec.push(Kind::Lost as u8);
                rec.extend_from_slice(&8u16.to_le_bytes());
                rec.extend_from_slice(&n.to_le_bytes());
                out.write_all(&rec).map_err(io)?;
            }
            out.flush().map_err(io)
        }));
        Ok(())
    }

    /// Records that could not be recorded because a ring was full.
    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }

    /// Drains what is left and closes the file.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take() {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(RecordingError::Invalid {
                    file: self.path.clone(),
                    reason: "recorder thread panicked".into(),
                })
            }),
            None => Ok(()),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn drain(r: &mut rtrb::Consumer<u8>, out: &mut impl Write) -> std::io::Result<()> {
    let n = r.slots();
    if n == 0 {
        return Ok(());
    }
    // Records are committed whole, so whatever is readable ends on a record boundary.
    if let Ok(chunk) = r.read_chunk(n) {
        let (a, b) = chunk.as_slices();
        out.write_all(a)?;
        out.write_all(b)?;
        chunk.commit_all();
    }
    Ok(())
}

/// A recording loaded for replay: per kind, the records in the order they were made.
#[derive(Debug, Default)]
pub struct Player {
    cycles: Vec<(u64, bool)>,
    queues: [VecDeque<(u64, Vec<u8>)>; 8],
    lost: u64,
}

impl Player {
    pub fn load(path: &Path) -> Result<Self, RecordingError> {
        let invalid = |reason: String| RecordingError::Invalid {
            file: path.to_path_buf(),
            reason,
        };
        let mut bytes = Vec::new();
        File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|source| RecordingError::Io {
                file: path.to_path_buf(),
                source,
            })?;
        if bytes.len() < 12 || &bytes[..8] != MAGIC {
            return Err(invalid("not a filmcd recording (bad magic)".into()));
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if !(OLDEST_READ..=RECORDING_VERSION).contains(&version) {
            return Err(invalid(format!(
                "recording version {version}, this build reads {OLDEST_READ} to {RECORDING_VERSION}"
            )));
        }
        let mut p = Player::default();
        let mut at = 12;
        while at < bytes.len() {
            if bytes.len() - at < HEADER {
                return Err(invalid(format!("truncated record header at byte {at}")));
            }
            let mut c = [0u8; 8];
            c.copy_from_slice(&bytes[at..at + 8]);
            let cycle = u64::from_le_bytes(c);
            let kind = Kind::from_u8(bytes[at + 8])
                .ok_or_else(|| invalid(format!("unknown record kind at byte {at}")))?;
            let len = u16::from_le_bytes([bytes[at + 9], bytes[at + 10]]) as usize;
            let body = bytes
                .get(at + HEADER..at + HEADER + len)
                .ok_or_else(|| invalid(format!("truncated record at byte {at}")))?;
            match kind {
                Kind::Cycle => p
                    .cycles
                    .push((cycle, body.first().copied().unwrap_or(0) != 0)),
                Kind::Lost => {
                    let mut n = [0u8; 8];
                    n.copy_from_slice(
                        body.get(..8)
                            .ok_or_else(|| invalid("short lost record".into()))?,
                    );
                    p.lost += u64::from_le_bytes(n);
                }
                k => p.queues[k as usize].push_back((cycle, body.to_vec())),
            }
            at += HEADER + len;
        }
        Ok(p)
    }

    /// The recorded cycles, in the order they ran, with their safe-state flags.
    pub fn cycles(&self) -> &[(u64, bool)] {
        &self.cycles
    }

    /// Records lost while recording; a replay of an incomplete recording is not exact.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// The next record of `kind` if it belongs to `cycle` (records of earlier cycles are
    /// skipped: they were consumed by a cycle that is not being replayed).
    pub fn next(&mut self, kind: Kind, cycle: u64) -> Option<Vec<u8>> {
        let q = &mut self.queues[kind as usize];
        while q.front().is_some_and(|(c, _)| *c < cycle) {
            q.pop_front();
        }
        if q.front().is_some_and(|(c, _)| *c == cycle) {
            q.pop_front().map(|(_, b)| b)
        } else {
            None
        }
    }

    /// Peeks whether the next record of `kind` for `cycle` satisfies `f`.
    pub fn peek(&mut self, kind: Kind, cycle: u64) -> Option<&[u8]> {
        let q = &mut self.queues[kind as usize];
        while q.front().is_some_and(|(c, _)| *c < cycle) {
            q.pop_front();
        }
        q.front()
            .filter(|(c, _)| *c == cycle)
            .map(|(_, b)| b.as_slice())
    }
}

/// Shared handle to a player for the replay sites (all on the one replay thread).
pub type SharedPlayer = Arc<std::sync::Mutex<Player>>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_per_kind_in_order() {
        let dir = std::env::temp_dir().join(format!("filmcd-rec-{}", std::process::id()));
        let mut rec = Recorder::new(&dir);
        let mut a = rec.site(1 << 16);
        let mut b = rec.site(1 << 16);
        rec.start().unwrap();
        for k in 0..100u64 {
            a.record(k, Kind::Cycle, &[0]);
            b.record(k, Kind::GaugeDatagram, &k.to_le_bytes());
            if k % 10 == 0 {
                b.record(k, Kind::GaugeDatagram, b"second");
            }
        }
        rec.finish().unwrap();
        let mut p = Player::load(&dir).unwrap();
        assert_eq!(p.cycles().len(), 100);
        assert_eq!(p.next(Kind::GaugeDatagram, 0).unwrap(), 0u64.to_le_bytes());
        assert_eq!(p.next(Kind::GaugeDatagram, 0).unwrap(), b"second");
        assert!(p.next(Kind::GaugeDatagram, 0).is_none());
        assert_eq!(p.next(Kind::GaugeDatagram, 5).unwrap(), 5u64.to_le_bytes());
        std::fs::remove_file(&dir).ok();
    }

    #[test]
    fn truncated_recording_is_refused_with_the_reason() {
        let f = std::env::temp_dir().join(format!("filmcd-rec-trunc-{}", std::process::id()));
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&RECORDING_VERSION.to_le_bytes());
        bytes.extend_from_slice(&[1, 2, 3]);
        std::fs::write(&f, &bytes).unwrap();
        let e = Player::load(&f).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        std::fs::remove_file(&f).ok();
    }
}
