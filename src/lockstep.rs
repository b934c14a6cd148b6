//! Lockstep with the HIL plant: the runtime's side of the tick block
//! (`filmcd_core::wire::lockstep`, where the protocol is described).
//!
//! [`LockstepClock`] is the scheduler's clock: `sleep_until(D)` tells the plant the runtime has
//! finished every cycle before D and waits until the plant has stepped to D. The gauge source
//! and the CAN bus of the tasks are wrapped so that, within a cycle, they wait until they have
//! received every datagram and frame the plant says it sent. No wait is unbounded: past
//! [`WAIT_LIMIT`] of wall time the run stops and ends with [`Lockstep::failure`]. Wall time is
//! read only for those limits; nothing a task computes depends on it.

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use filmcd_core::wire::lockstep::{
    Counters, SideState, TickBlock, TickBlockError, WAIT_LIMIT, WaitTimeout,
};
use linux_futex::{AsFutex, Shared};
use memmap2::MmapMut;

use crate::can::{CanBus, CanBusError, CanFrame};
use crate::clock::{Clock, MonotonicClock, Nanos, UtcNanos};
use crate::tasks::ingest::GaugeSource;

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error("lockstep tick block {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("lockstep tick block {path}: {source}")]
    Block {
        path: PathBuf,
        source: TickBlockError,
    },
    #[error("lockstep tick block {path}: no running plant created it within {waited_ms} ms")]
    NotReady { path: PathBuf, waited_ms: u64 },
}

/// Sleeps on the block's futex word while it holds `seen` (cross-process: a shared futex).
fn park(word: &AtomicU32, seen: u32, d: Duration) {
    // Woken, timed out or the word moved on: the caller re-checks its condition either way.
    let _ = AsFutex::<Shared>::as_futex(word).wait_for(seen, d);
}

/// Sleeps briefly while data the block announces is still on its way through a socket.
fn nap(_: &AtomicU32, _: u32, d: Duration) {
    std::thread::sleep(d.min(Duration::from_micros(20)));
}

/// The mapped tick block and the runtime's counters, shared by the clock, the gauge source
/// and the CAN bus (all on the cycle thread) and the demo's observer.
pub struct Lockstep {
    map: MmapMut,
    path: PathBuf,
    can_sent: AtomicU64,
    can_received: AtomicU64,
    gauge_received: AtomicU64,
    /// The scheduler's stop handle: a failed or finished lockstep ends the run through it.
    stop: OnceLock<Arc<AtomicBool>>,
    failure: OnceLock<String>,
    limit: Duration,
}

impl Lockstep {
    /// Maps the block at `path`, waiting (at most [`WAIT_LIMIT`]) for the plant to create it.
    /// A block whose plant has already ended is a leftover: the wait goes on for a new one.
    pub fn attach(path: &Path) -> Result<Arc<Self>, LockstepError> {
        Self::attach_within(path, WAIT_LIMIT)
    }

    fn attach_within(path: &Path, limit: Duration) -> Result<Arc<Self>, LockstepError> {
        Self::attach_while(path, limit, || true)
    }

    /// As [`Lockstep::attach`], waiting up to `limit` while `starting` says the plant is still
    /// on its way (its process alive): a plant that builds a large line model first may take
    /// longer than [`WAIT_LIMIT`] on a loaded machine, one that has died is not waited for.
    pub fn attach_while(
        path: &Path,
        limit: Duration,
        mut starting: impl FnMut() -> bool,
    ) -> Result<Arc<Self>, LockstepError> {
        let start = Instant::now();
        loop {
            match Self::try_attach(path) {
                Ok(l) if !l.block().plant_state().is_over() => return Ok(Arc::new(l)),
                Ok(_) => {}
                // Not there or not initialised yet: the plant may still be starting.
                Err(LockstepError::Io { source, .. })
                    if source.kind() == std::io::ErrorKind::NotFound => {}
                Err(LockstepError::Block {
                    source: TickBlockError::Magic(_) | TickBlockError::TooShort { .. },
                    ..
                }) => {}
                Err(e) => return Err(e),
            }
            if start.elapsed() >= limit || !starting() {
                return Err(LockstepError::NotReady {
                    path: path.to_owned(),
                    waited_ms: start.elapsed().as_millis() as u64,
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn try_attach(path: &Path) -> Result<Self, LockstepError> {
        let io = |source| LockstepError::Io {
            path: path.to_owned(),
            source,
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(io)?;
        // SAFETY: the file is the plant's tick block, which it only ever accesses through
        // atomics; it is never truncated while mapped.
        let mut map = unsafe { MmapMut::map_mut(&file) }.map_err(io)?;
        // SAFETY: `map` is `map.len()` writable shared bytes, kept alive with the view in `Self`.
        unsafe { TickBlock::attach(map.as_mut_ptr(), map.len()) }.map_err(|source| {
            LockstepError::Block {
                path: path.to_owned(),
                source,
            }
        })?;
        Ok(Self {
            map,
            path: path.to_owned(),
            can_sent: AtomicU64::new(0),
            can_received: AtomicU64::new(0),
            gauge_received: AtomicU64::new(0),
            stop: OnceLock::new(),
            failure: OnceLock::new(),
            limit: WAIT_LIMIT,
        })
    }

    pub fn block(&self) -> &TickBlock {
        // SAFETY: checked by `TickBlock::attach` in `try_attach`; the mapping lives in `self`.
        unsafe { &*self.map.as_ptr().cast::<TickBlock>() }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Wakes whoever waits on the block (the plant, an observer).
    pub fn wake(&self) {
        AsFutex::<Shared>::as_futex(self.block().seq()).wake(i32::MAX);
    }

    /// Waits on the block's futex until `cond` gives a value, at most [`WAIT_LIMIT`].
    pub fn wait<T>(
        &self,
        what: &'static str,
        cond: impl FnMut() -> Option<T>,
    ) -> Result<T, WaitTimeout> {
        self.block().wait_until(what, self.limit, park, cond)
    }

    /// Ends the run through this handle (the scheduler's stop).
    pub fn set_stop(&self, stop: Arc<AtomicBool>) {
        let _ = self.stop.set(stop);
    }

    fn stopped(&self) -> bool {
        self.failure.get().is_some() || self.stop.get().is_some_and(|s| s.load(Ordering::Relaxed))
    }

    fn stop_run(&self) {
        if let Some(s) = self.stop.get() {
            s.store(true, Ordering::Relaxed);
        }
    }

    /// Records the first failure and stops the run.
    fn fail(&self, why: String) {
        tracing::error!(block = %self.path.display(), "lockstep: {why}");
        let _ = self.failure.set(why);
        self.stop_run();
    }

    /// Why the run ended early, if it did.
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
    }

    fn counters(&self) -> Counters {
        Counters {
            can_sent: self.can_sent.load(Ordering::Relaxed),
            can_received: self.can_received.load(Ordering::Relaxed),
            gauge: self.gauge_received.load(Ordering::Relaxed),
        }
    }

    /// Marks the runtime's run over (normally, or failed: `failed` or a lockstep failure), so
    /// the plant stops waiting for it.
    pub fn finish(&self, failed: bool) {
        let s = if failed || self.failure().is_some() {
            SideState::Failed
        } else {
            SideState::Ended
        };
        self.block().set_runtime_state(s);
        self.wake();
    }

    /// Waits, within a cycle, until `have` reaches what the plant says it sent, pulling with
    /// `pull` (`Some(true)`: one more arrived; `None`: the link broke, stop). Data on a socket
    /// is not announced on the futex, so this naps instead of sleeping on it.
    fn drain(
        &self,
        what: &'static str,
        sent: impl Fn(&Counters) -> u64,
        have: &AtomicU64,
        mut pull: impl FnMut() -> Option<bool>,
    ) -> bool {
        if self.stopped() {
            return false;
        }
        let r = self.block().wait_until(what, self.limit, nap, || {
            match pull() {
                Some(true) => {
                    have.fetch_add(1, Ordering::Relaxed);
                    return Some(true);
                }
                None => return Some(false),
                Some(false) => {}
            }
            (have.load(Ordering::Relaxed) >= sent(&self.block().plant().1)).then_some(false)
        });
        match r {
            Ok(got) => got,
            Err(e) => {
                let (want, had) = (sent(&self.block().plant().1), have.load(Ordering::Relaxed));
                self.fail(format!("{e}: {had} of {want} arrived"));
                false
            }
        }
    }
}

/// The scheduler's clock in lockstep: time is where the plant has stepped to.
pub struct LockstepClock {
    link: Arc<Lockstep>,
    now: AtomicU64,
    /// UTC at the run's start; the run's UTC advances with its own time, not the wall's.
    utc_start: UtcNanos,
}

impl LockstepClock {
    /// Announces the runtime to the plant.
    pub fn new(link: Arc<Lockstep>) -> Self {
        link.block().set_runtime_state(SideState::Running);
        link.wake();
        Self {
            link,
            now: AtomicU64::new(0),
            utc_start: MonotonicClock.utc(),
        }
    }
}

impl Clock for LockstepClock {
    fn now(&self) -> Nanos {
        self.now.load(Ordering::Relaxed)
    }

    fn utc(&self) -> UtcNanos {
        self.utc_start + self.now()
    }

    fn sleep_until(&self, deadline: Nanos) {
        let l = &self.link;
        if l.stopped() {
            return;
        }
        let b = l.block();
        b.publish_runtime(deadline, l.counters());
        l.wake();
        // The plant's time first: a cycle the plant has stepped to runs even if the plant has
        // ended since, so the last cycle of a run is the same in every run.
        let r = l.wait("the plant to step to the next cycle", || {
            if l.stopped() || (b.plant().0 >= deadline && b.gate_ns() >= deadline) {
                return Some(Ok(true));
            }
            match b.plant_state() {
                SideState::Failed => Some(Err("the plant failed".to_string())),
                SideState::Ended => Some(Ok(false)),
                _ => None,
            }
        });
        match r {
            Ok(Ok(true)) => {}
            Ok(Ok(false)) => l.stop_run(),
            Ok(Err(why)) => l.fail(why),
            Err(e) => l.fail(format!("{e} (at {deadline} ns)")),
        }
        self.now.fetch_max(deadline, Ordering::Relaxed);
    }
}

/// A gauge source that, in a cycle, waits for every datagram the plant has sent.
pub struct LockstepGauge {
    inner: Box<dyn GaugeSource>,
    link: Arc<Lockstep>,
}

impl LockstepGauge {
    pub fn new(inner: Box<dyn GaugeSource>, link: Arc<Lockstep>) -> Self {
        Self { inner, link }
    }
}

impl GaugeSource for LockstepGauge {
    fn recv(&mut self, cycle: u64, buf: &mut [u8]) -> Option<usize> {
        let mut n = None;
        let l = &self.link;
        let inner = &mut self.inner;
        l.drain(
            "the plant's gauge datagrams",
            |c| c.gauge,
            &l.gauge_received,
            || {
                n = inner.recv(cycle, buf);
                Some(n.is_some())
            },
        );
        n
    }

    fn foreign(&self) -> u64 {
        self.inner.foreign()
    }
}

/// A CAN bus that counts what it sends and, in a cycle, waits for every frame the plant sent.
/// Without a link it only passes the calls on.
pub struct LockstepBus<B: CanBus> {
    inner: B,
    link: Option<Arc<Lockstep>>,
}

impl<B: CanBus> LockstepBus<B> {
    pub fn new(inner: B, link: Option<Arc<Lockstep>>) -> Self {
        Self { inner, link }
    }
}

impl<B: CanBus> CanBus for LockstepBus<B> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        let r = self.inner.send(frame);
        if let Some(l) = &self.link {
            match &r {
                Ok(()) => {
                    l.can_sent.fetch_add(1, Ordering::Relaxed);
                }
                // A frame the plant never sees breaks the count the plant waits for.
                Err(e) => l.fail(format!("CAN send to the plant failed: {e}")),
            }
        }
        r
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, CanBusError> {
        let Some(l) = &self.link else {
            return self.inner.try_recv();
        };
        let mut out = Ok(None);
        let inner = &mut self.inner;
        l.drain(
            "the plant's CAN frames",
            |c| c.can_sent,
            &l.can_received,
            || {
                out = inner.try_recv();
                out.as_ref().ok().map(Option::is_some)
            },
        );
        if let Err(e) = &out {
            l.fail(format!("CAN link to the plant: {e}"));
        }
        out
    }

    fn reconnect(&mut self) -> Result<(), CanBusError> {
        self.inner.reconnect()
    }

    fn is_connected(&self) -> bool {
        self.inner.is_connected()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use filmcd_core::wire::lockstep::BLOCK_LEN;

    /// A tick block file initialised as the plant does, and the plant's view of it.
    struct FakePlant {
        path: PathBuf,
        map: MmapMut,
    }

    impl FakePlant {
        fn new(tag: &str) -> Self {
            let path = std::env::temp_dir()
                .join(format!("filmcd-lockstep-{tag}-{}.tick", std::process::id()));
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(true)
                .open(&path)
                .unwrap();
            file.set_len(BLOCK_LEN as u64).unwrap();
            // SAFETY: a test file of our own, accessed only through the block's atomics.
            let mut map = unsafe { MmapMut::map_mut(&file) }.unwrap();
            // SAFETY: `map` is BLOCK_LEN writable bytes and lives as long as the view's users.
            unsafe { TickBlock::init(map.as_mut_ptr(), map.len()) }.unwrap();
            Self { path, map }
        }
        fn block(&self) -> &TickBlock {
            // SAFETY: initialised in `new`; the mapping lives in `self`.
            unsafe { &*self.map.as_ptr().cast::<TickBlock>() }
        }
        fn link(&self, limit: Duration) -> (Arc<Lockstep>, Arc<AtomicBool>) {
            let mut l = Lockstep::try_attach(&self.path).unwrap();
            l.limit = limit;
            let l = Arc::new(l);
            let stop = Arc::new(AtomicBool::new(false));
            l.set_stop(stop.clone());
            (l, stop)
        }
    }

    impl Drop for FakePlant {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.path);
        }
    }

    /// Datagrams that show up only after a few empty polls, as from a socket.
    struct LateSource {
        left: u32,
        polls_each: u32,
        polls: u32,
    }

    impl GaugeSource for LateSource {
        fn recv(&mut self, _cycle: u64, buf: &mut [u8]) -> Option<usize> {
            if self.left == 0 {
                return None;
            }
            self.polls += 1;
            if self.polls < self.polls_each {
                return None;
            }
            self.polls = 0;
            self.left -= 1;
            buf[0] = 7;
            Some(1)
        }

        fn foreign(&self) -> u64 {
            0
        }
    }

    #[test]
    fn the_clock_returns_once_the_plant_has_stepped_to_the_deadline() {
        let plant = FakePlant::new("clock");
        let (link, stop) = plant.link(WAIT_LIMIT);
        link.can_sent.store(4, Ordering::Relaxed);
        let clock = LockstepClock::new(link.clone());
        assert_eq!(plant.block().runtime_state(), SideState::Running);
        // Taken before the plant's thread starts its 30 ms, so the wait is at least that.
        let t = Instant::now();
        std::thread::scope(|s| {
            s.spawn(|| {
                let b = plant.block();
                while b.runtime().0 < 10_000_000 {
                    std::thread::yield_now();
                }
                std::thread::sleep(Duration::from_millis(30));
                b.publish_plant(10_000_000, Counters::default());
                AsFutex::<Shared>::as_futex(b.seq()).wake(i32::MAX);
            });
            clock.sleep_until(10_000_000);
            assert!(t.elapsed() >= Duration::from_millis(30), "did not wait");
        });
        assert_eq!(clock.now(), 10_000_000);
        assert_eq!(plant.block().runtime(), (10_000_000, link.counters()));
        assert_eq!(plant.block().runtime().1.can_sent, 4);
        assert!(!stop.load(Ordering::Relaxed) && link.failure().is_none());
        link.finish(false);
        assert_eq!(plant.block().runtime_state(), SideState::Ended);
    }

    #[test]
    fn a_leftover_block_of_an_ended_plant_or_none_is_waited_for_then_refused() {
        let plant = FakePlant::new("leftover");
        plant.block().set_plant_state(SideState::Ended);
        let limit = Duration::from_millis(30);
        let e = Lockstep::attach_within(&plant.path, limit).err();
        assert!(matches!(e, Some(LockstepError::NotReady { .. })), "{e:?}");
        let none = plant.path.with_extension("none");
        let e = Lockstep::attach_within(&none, limit)
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|e| e.contains("no running plant")),
            "{e:?}"
        );
    }

    #[test]
    fn a_plant_that_ended_stops_the_run_without_a_failure() {
        let plant = FakePlant::new("ended");
        let (link, stop) = plant.link(WAIT_LIMIT);
        let clock = LockstepClock::new(link.clone());
        plant.block().set_plant_state(SideState::Ended);
        clock.sleep_until(10_000_000);
        assert!(stop.load(Ordering::Relaxed));
        assert_eq!(link.failure(), None);
    }

    #[test]
    fn the_gauge_source_waits_for_every_datagram_the_plant_sent_and_no_more() {
        let plant = FakePlant::new("gauge");
        let (link, _stop) = plant.link(WAIT_LIMIT);
        let announced = Counters {
            gauge: 2,
            ..Counters::default()
        };
        plant.block().publish_plant(10_000_000, announced);
        let late = LateSource {
            left: 3,
            polls_each: 50,
            polls: 0,
        };
        let mut g = LockstepGauge::new(Box::new(late), link.clone());
        let mut buf = [0u8; 8];
        assert_eq!(g.recv(1, &mut buf), Some(1));
        assert_eq!(g.recv(1, &mut buf), Some(1));
        // Both announced datagrams are in: the next call does not wait for a third.
        let t = Instant::now();
        assert_eq!(g.recv(1, &mut buf), None);
        assert!(t.elapsed() < Duration::from_millis(200));
        assert_eq!(link.gauge_received.load(Ordering::Relaxed), 2);
        assert_eq!(link.failure(), None);
    }

    #[test]
    fn a_datagram_that_never_arrives_fails_the_run_naming_it() {
        let plant = FakePlant::new("lost");
        let (link, stop) = plant.link(Duration::from_millis(50));
        let announced = Counters {
            gauge: 1,
            ..Counters::default()
        };
        plant.block().publish_plant(10_000_000, announced);
        let never = LateSource {
            left: 0,
            polls_each: 1,
            polls: 0,
        };
        let mut g = LockstepGauge::new(Box::new(never), link.clone());
        assert_eq!(g.recv(1, &mut [0u8; 8]), None);
        let why = link.failure().unwrap_or_default();
        assert!(
            why.contains("gauge datagrams") && why.contains("0 of 1"),
            "{why}"
        );
        assert!(stop.load(Ordering::Relaxed));
        link.finish(false);
        assert_eq!(plant.block().runtime_state(), SideState::Failed);
    }
}
