//! The lockstep tick block, version 1: the few atomics through which the HIL plant and the
//! runtime advance on one shared time, as fast as the CPU allows, instead of the wall clock.
//!
//! The block is a small file (in /dev/shm, say) that both processes map. The plant creates and
//! initialises it ([`TickBlock::init`]); the runtime attaches ([`TickBlock::attach`]) and checks
//! the magic and the version. Every field has one writer. Times are nanoseconds of the
//! runtime's clock from the start of the run (the plant's process time is `time.scale` × that).
//!
//! The protocol, for a runtime cycle due at time D:
//! 1. the runtime stores its frame counters, then `runtime_next_ns = D`: it has finished every
//!    cycle before D;
//! 2. the plant steps while `plant_time_ns < runtime_next_ns`; before each step it has taken in
//!    `runtime_can_sent` frames; after it, it stores its counters, then `plant_time_ns`;
//! 3. the runtime runs cycle D once `plant_time_ns >= D`, and its tasks wait until they have
//!    received the `plant_can_sent` CAN frames and `plant_gauge_sent` datagrams.
//!
//! A counter is stored before the time that covers it (release) and read after that time
//! (acquire), so a side that has seen a time sees every count up to it. After every store a
//! side bumps [`TickBlock::seq`] and wakes the futex on it; waiters sleep on that word.
//! An optional gate (`gate_ns`) lets an observer hold the runtime before a cycle: the demo
//! reads each cycle's outputs and posts its commands before the next one runs.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use thiserror::Error;

/// `b"FCDLOCK1"` read as a little-endian u64.
pub const MAGIC: u64 = u64::from_le_bytes(*b"FCDLOCK1");
/// Layout version written by [`TickBlock::init`] and the only one [`TickBlock::attach`] accepts.
pub const VERSION: u32 = 1;
/// Bytes of the block (the file is at least this long).
pub const BLOCK_LEN: usize = std::mem::size_of::<TickBlock>();
/// `gate_ns` when no observer holds the runtime.
pub const NO_GATE: u64 = u64::MAX;
/// The longest either side waits for the other before it ends the run with an error.
pub const WAIT_LIMIT: Duration = Duration::from_secs(30);

/// Where a side is in its run (`plant_state`, `runtime_state`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SideState {
    NotStarted = 0,
    Running = 1,
    /// Ended normally (the plant's duration, a stop signal).
    Ended = 2,
    /// Ended on an error (a wait past [`WAIT_LIMIT`]).
    Failed = 3,
}

impl SideState {
    fn from_u32(v: u32) -> Self {
        match v {
            1 => Self::Running,
            2 => Self::Ended,
            3 => Self::Failed,
            _ => Self::NotStarted,
        }
    }
    /// Ended, normally or not: the other side must not wait for it any more.
    pub fn is_over(self) -> bool {
        matches!(self, Self::Ended | Self::Failed)
    }
}

/// The shared block. `#[repr(C)]`, 8-byte aligned, 128 bytes; every field is an atomic.
#[repr(C)]
#[derive(Debug)]
pub struct TickBlock {
    magic: AtomicU64,
    version: AtomicU32,
    /// Bumped after every store of either side; the futex word both sides wait on.
    seq: AtomicU32,
    plant_state: AtomicU32,
    runtime_state: AtomicU32,
    /// The plant has stepped up to this time.
    plant_time_ns: AtomicU64,
    plant_can_sent: AtomicU64,
    plant_gauge_sent: AtomicU64,
    plant_can_received: AtomicU64,
    /// The runtime has finished every cycle before this time.
    runtime_next_ns: AtomicU64,
    runtime_can_sent: AtomicU64,
    runtime_can_received: AtomicU64,
    runtime_gauge_received: AtomicU64,
    /// The runtime runs no cycle due after this time ([`NO_GATE`]: no hold).
    gate_ns: AtomicU64,
    _reserved: [AtomicU64; 4],
}

const _: () = assert!(BLOCK_LEN == 128);

#[derive(Debug, Error, PartialEq, Eq)]
pub enum TickBlockError {
    #[error("the tick block is {len} bytes; version {VERSION} needs {BLOCK_LEN}")]
    TooShort { len: usize },
    #[error("the tick block is not 8-byte aligned")]
    Misaligned,
    #[error("not a filmcd tick block (magic {0:#018x}), or not initialised yet")]
    Magic(u64),
    #[error("tick block version {0}; this build speaks version {VERSION}")]
    Version(u32),
}

/// What one side has sent and where it is: stored together by [`TickBlock::publish_plant`] and
/// [`TickBlock::publish_runtime`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub can_sent: u64,
    pub can_received: u64,
    /// The plant: datagrams sent; the runtime: datagrams received.
    pub gauge: u64,
}

impl TickBlock {
    fn view<'a>(ptr: *const u8, len: usize) -> Result<&'a Self, TickBlockError> {
        if len < BLOCK_LEN {
            return Err(TickBlockError::TooShort { len });
        }
        if !(ptr as usize).is_multiple_of(std::mem::align_of::<Self>()) {
            return Err(TickBlockError::Misaligned);
        }
        // SAFETY: the caller of `init`/`attach` vouches for `len` readable and writable bytes
        // that outlive 'a; alignment and size are checked above; every field is an atomic (or
        // an array of them), for which any bit pattern is valid and shared mutation is allowed.
        Ok(unsafe { &*ptr.cast::<Self>() })
    }

    /// Initialises a fresh block in the mapping at `ptr` and returns it (the plant's side).
    ///
    /// # Safety
    /// `ptr` must point to `len` bytes of shared, writable memory that stay mapped for `'a`.
    pub unsafe fn init<'a>(ptr: *mut u8, len: usize) -> Result<&'a Self, TickBlockError> {
        let b = Self::view(ptr, len)?;
        for a in [
            &b.plant_time_ns,
            &b.plant_can_sent,
            &b.plant_gauge_sent,
            &b.plant_can_received,
            &b.runtime_next_ns,
            &b.runtime_can_sent,
            &b.runtime_can_received,
            &b.runtime_gauge_received,
        ] {
            a.store(0, Ordering::Relaxed);
        }
        b.gate_ns.store(NO_GATE, Ordering::Relaxed);
        b.plant_state
            .store(SideState::NotStarted as u32, Ordering::Relaxed);
        b.runtime_state
            .store(SideState::NotStarted as u32, Ordering::Relaxed);
        b.version.store(VERSION, Ordering::Relaxed);
        // The magic last: a block with the magic is complete.
        b.magic.store(MAGIC, Ordering::Release);
        Ok(b)
    }

    /// Checks and returns the block the plant initialised (the runtime's and observers' side).
    ///
    /// # Safety
    /// As for [`TickBlock::init`].
    pub unsafe fn attach<'a>(ptr: *const u8, len: usize) -> Result<&'a Self, TickBlockError> {
        let b = Self::view(ptr, len)?;
        let magic = b.magic.load(Ordering::Acquire);
        if magic != MAGIC {
            return Err(TickBlockError::Magic(magic));
        }
        match b.version.load(Ordering::Relaxed) {
            VERSION => Ok(b),
            v => Err(TickBlockError::Version(v)),
        }
    }

    /// The futex word: load it before checking a condition, wait on that value, so a store
    /// between the check and the wait wakes the waiter.
    pub fn seq(&self) -> &AtomicU32 {
        &self.seq
    }

    fn bump(&self) {
        self.seq.fetch_add(1, Ordering::AcqRel);
    }

    pub fn plant_state(&self) -> SideState {
        SideState::from_u32(self.plant_state.load(Ordering::Acquire))
    }
    pub fn runtime_state(&self) -> SideState {
        SideState::from_u32(self.runtime_state.load(Ordering::Acquire))
    }
    /// Sets the plant's state; the caller wakes the futex.
    pub fn set_plant_state(&self, s: SideState) {
        self.plant_state.store(s as u32, Ordering::Release);
        self.bump();
    }
    /// Sets the runtime's state; the caller wakes the futex.
    pub fn set_runtime_state(&self, s: SideState) {
        self.runtime_state.store(s as u32, Ordering::Release);
        self.bump();
    }

    /// The plant has stepped to `time_ns` having sent and taken `c` in all.
    pub fn publish_plant(&self, time_ns: u64, c: Counters) {
        self.plant_can_sent.store(c.can_sent, Ordering::Relaxed);
        self.plant_can_received
            .store(c.can_received, Ordering::Relaxed);
        self.plant_gauge_sent.store(c.gauge, Ordering::Relaxed);
        self.plant_time_ns.store(time_ns, Ordering::Release);
        self.bump();
    }

    /// The runtime has finished every cycle before `next_ns` having sent and taken `c` in all.
    pub fn publish_runtime(&self, next_ns: u64, c: Counters) {
        self.runtime_can_sent.store(c.can_sent, Ordering::Relaxed);
        self.runtime_can_received
            .store(c.can_received, Ordering::Relaxed);
        self.runtime_gauge_received
            .store(c.gauge, Ordering::Relaxed);
        self.runtime_next_ns.store(next_ns, Ordering::Release);
        self.bump();
    }

    /// The plant's time and, read after it, its counters.
    pub fn plant(&self) -> (u64, Counters) {
        let t = self.plant_time_ns.load(Ordering::Acquire);
        let c = Counters {
            can_sent: self.plant_can_sent.load(Ordering::Relaxed),
            can_received: self.plant_can_received.load(Ordering::Relaxed),
            gauge: self.plant_gauge_sent.load(Ordering::Relaxed),
        };
        (t, c)
    }

    /// The runtime's next cycle time and, read after it, its counters.
    pub fn runtime(&self) -> (u64, Counters) {
        let t = self.runtime_next_ns.load(Ordering::Acquire);
        let c = Counters {
            can_sent: self.runtime_can_sent.load(Ordering::Relaxed),
            can_received: self.runtime_can_received.load(Ordering::Relaxed),
            gauge: self.runtime_gauge_received.load(Ordering::Relaxed),
        };
        (t, c)
    }

    pub fn gate_ns(&self) -> u64 {
        self.gate_ns.load(Ordering::Acquire)
    }
    /// Lets the runtime run cycles due up to `gate_ns`; the caller wakes the futex.
    pub fn set_gate_ns(&self, gate_ns: u64) {
        self.gate_ns.store(gate_ns, Ordering::Release);
        self.bump();
    }
}

/// A wait that passed [`WAIT_LIMIT`] (or the caller's limit) without its condition holding.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("waited {waited_ms} ms for {what}")]
pub struct WaitTimeout {
    pub what: &'static str,
    pub waited_ms: u64,
}

/// Longest single sleep of [`TickBlock::wait_until`]: a condition may also hang on things the
/// futex does not announce (a stop flag, bytes on a socket).
pub const MAX_PARK: Duration = Duration::from_millis(5);

impl TickBlock {
    /// Waits until `cond` gives a value, at most `limit` of wall time. `park(word, seen, d)`
    /// sleeps while `word` still holds `seen`, at most `d` (a shared futex wait); the word is
    /// read before `cond`, so a store after the check ends the sleep at once.
    pub fn wait_until<T>(
        &self,
        what: &'static str,
        limit: Duration,
        mut park: impl FnMut(&AtomicU32, u32, Duration),
        mut cond: impl FnMut() -> Option<T>,
    ) -> Result<T, WaitTimeout> {
        let start = std::time::Instant::now();
        loop {
            let seen = self.seq.load(Ordering::Acquire);
            if let Some(v) = cond() {
                return Ok(v);
            }
            let waited = start.elapsed();
            if waited >= limit {
                return Err(WaitTimeout {
                    what,
                    waited_ms: waited.as_millis() as u64,
                });
            }
            park(&self.seq, seen, (limit - waited).min(MAX_PARK));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An 8-byte-aligned buffer standing in for the mapping.
    fn buffer() -> Vec<u64> {
        vec![0; BLOCK_LEN / 8]
    }

    #[test]
    fn attach_refuses_an_uninitialised_short_misaligned_or_other_version_block() {
        let mut buf = buffer();
        let p = buf.as_mut_ptr().cast::<u8>();
        // SAFETY (all calls): `buf` is BLOCK_LEN writable bytes that outlive the views.
        assert_eq!(
            unsafe { TickBlock::attach(p, BLOCK_LEN) }.err(),
            Some(TickBlockError::Magic(0))
        );
        assert_eq!(
            unsafe { TickBlock::init(p, BLOCK_LEN - 1) }.err(),
            Some(TickBlockError::TooShort { len: BLOCK_LEN - 1 })
        );
        assert_eq!(
            unsafe { TickBlock::attach(p.wrapping_add(4), BLOCK_LEN - 8) }.err(),
            Some(TickBlockError::TooShort { len: BLOCK_LEN - 8 })
        );
        let mut big = vec![0u64; BLOCK_LEN / 8 + 1];
        let q = big.as_mut_ptr().cast::<u8>();
        assert_eq!(
            unsafe { TickBlock::init(q.wrapping_add(4), BLOCK_LEN) }.err(),
            Some(TickBlockError::Misaligned)
        );
        let b = unsafe { TickBlock::init(p, BLOCK_LEN) }.unwrap();
        b.version.store(VERSION + 1, Ordering::Relaxed);
        assert_eq!(
            unsafe { TickBlock::attach(p, BLOCK_LEN) }.err(),
            Some(TickBlockError::Version(VERSION + 1))
        );
    }

    #[test]
    fn each_side_sees_the_other_sides_time_and_counters_and_every_store_bumps_seq() {
        let mut buf = buffer();
        let p = buf.as_mut_ptr().cast::<u8>();
        // SAFETY: as above.
        let plant = unsafe { TickBlock::init(p, BLOCK_LEN) }.unwrap();
        let runtime = unsafe { TickBlock::attach(p, BLOCK_LEN) }.unwrap();
        assert_eq!(runtime.gate_ns(), NO_GATE);
        assert_eq!(runtime.plant_state(), SideState::NotStarted);
        let s0 = plant.seq().load(Ordering::Relaxed);
        let rc = Counters {
            can_sent: 3,
            can_received: 1,
            gauge: 2,
        };
        runtime.publish_runtime(10_000_000, rc);
        assert_eq!(plant.runtime(), (10_000_000, rc));
        let pc = Counters {
            can_sent: 7,
            can_received: 3,
            gauge: 5,
        };
        plant.publish_plant(10_000_000, pc);
        assert_eq!(runtime.plant(), (10_000_000, pc));
        plant.set_plant_state(SideState::Ended);
        assert!(runtime.plant_state().is_over());
        runtime.set_gate_ns(20_000_000);
        assert_eq!(plant.gate_ns(), 20_000_000);
        assert_eq!(plant.seq().load(Ordering::Relaxed), s0 + 4);
    }

    #[test]
    fn wait_until_returns_the_value_or_times_out_naming_the_wait() {
        let mut buf = buffer();
        // SAFETY: as above.
        let b = unsafe { TickBlock::init(buf.as_mut_ptr().cast(), BLOCK_LEN) }.unwrap();
        let mut parks = 0;
        let mut n = 0;
        let v = b.wait_until(
            "three polls",
            WAIT_LIMIT,
            |_, _, _| parks += 1,
            || {
                n += 1;
                (n == 3).then_some(n)
            },
        );
        assert_eq!((v, parks), (Ok(3), 2));
        let e = b
            .wait_until(
                "never",
                Duration::from_millis(20),
                |_, _, d| std::thread::sleep(d),
                || None::<()>,
            )
            .unwrap_err();
        assert_eq!(e.what, "never");
        assert!(e.waited_ms >= 20, "{e}");
    }
}
