//! The plant's side of the lockstep tick block (`filmcd_core::wire::lockstep`, where the
//! protocol is described): the plant creates the block, steps only while the runtime has
//! finished its cycles through the plant's time, takes in every CAN frame the runtime says it
//! sent before each step, and publishes its time and what it sent after each.

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::Duration;

use filmcd_core::wire::can::CanFrame;
use filmcd_core::wire::lockstep::{BLOCK_LEN, Counters, SideState, TickBlock, WAIT_LIMIT};
use linux_futex::{AsFutex, Shared};
use memmap2::MmapMut;

use crate::bus::CanHub;

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error("lockstep tick block {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("lockstep tick block {path}: {reason}")]
    Block { path: PathBuf, reason: String },
    #[error("lockstep: {0}")]
    Wait(String),
}

fn park(word: &AtomicU32, seen: u32, d: Duration) {
    // Woken, timed out or the word moved on: the caller re-checks its condition either way.
    let _ = AsFutex::<Shared>::as_futex(word).wait_for(seen, d);
}

/// The block as the plant drives it.
pub struct PlantLockstep {
    map: MmapMut,
    path: PathBuf,
    tick_ns: u64,
    time_ns: u64,
    sent: Counters,
}

impl PlantLockstep {
    /// Creates a fresh block at `path` (an old file there is replaced) for steps of `tick`.
    pub fn create(path: &Path, tick: Duration) -> Result<Self, LockstepError> {
        let io = |source| LockstepError::Io {
            path: path.to_owned(),
            source,
        };
        match std::fs::remove_file(path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io(e)),
            _ => {}
        }
        // A new file: a runtime still mapping an old block never sees this one change under it.
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io)?;
        file.set_len(BLOCK_LEN as u64).map_err(io)?;
        // SAFETY: a file of our own, only ever accessed through the block's atomics, and never
        // truncated while mapped.
        let mut map = unsafe { MmapMut::map_mut(&file) }.map_err(io)?;
        // SAFETY: `map` is `map.len()` writable shared bytes, kept alive with the view in `Self`.
        unsafe { TickBlock::init(map.as_mut_ptr(), map.len()) }.map_err(|e| {
            LockstepError::Block {
                path: path.to_owned(),
                reason: e.to_string(),
            }
        })?;
        let tick_ns = tick.as_nanos() as u64;
        if tick_ns == 0 {
            return Err(LockstepError::Block {
                path: path.to_owned(),
                reason: "the plant tick must be at least 1 ns".into(),
            });
        }
        let me = Self {
            map,
            path: path.to_owned(),
            tick_ns,
            time_ns: 0,
            sent: Counters::default(),
        };
        me.block().set_plant_state(SideState::Running);
        me.wake();
        Ok(me)
    }

    fn block(&self) -> &TickBlock {
        // SAFETY: initialised by `TickBlock::init` in `create`; the mapping lives in `self`.
        unsafe { &*self.map.as_ptr().cast::<TickBlock>() }
    }

    fn wake(&self) {
        AsFutex::<Shared>::as_futex(self.block().seq()).wake(i32::MAX);
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Waits until the plant may take its next step: the runtime has finished its cycles
    /// through the plant's time, and every CAN frame it sent until then is handed to
    /// `on_frame`. Before the first step, waits for the runtime's CAN client, so the heaters'
    /// first frames reach it. `Ok(false)`: the runtime has ended, or `stop` was set.
    pub fn before_step(
        &mut self,
        hub: &CanHub,
        stop: &AtomicBool,
        mut on_frame: impl FnMut(&CanFrame),
    ) -> Result<bool, LockstepError> {
        let t = self.time_ns;
        let first = t == 0;
        let b = self.block();
        let go = b
            .wait_until("the runtime's cycles", WAIT_LIMIT, park, || {
                if stop.load(Ordering::Relaxed) || b.runtime_state().is_over() {
                    return Some(false);
                }
                (b.runtime().0 > t && (!first || hub.client_count() > 0)).then_some(true)
            })
            .map_err(|e| LockstepError::Wait(e.to_string()))?;
        if !go {
            return Ok(false);
        }
        let want = b.runtime().1.can_sent;
        let mut got = self.sent.can_received;
        // Frames come through the hub's client thread: a short blocking receive, bounded.
        let start = std::time::Instant::now();
        while got < want {
            match hub.recv_timeout(Duration::from_millis(1)) {
                Some(f) => {
                    on_frame(&f);
                    got += 1;
                }
                None if start.elapsed() >= WAIT_LIMIT => {
                    return Err(LockstepError::Wait(format!(
                        "{got} of the runtime's {want} CAN frames arrived within {} s",
                        WAIT_LIMIT.as_secs()
                    )));
                }
                None => {}
            }
        }
        self.sent.can_received = got;
        Ok(true)
    }

    /// Counts frames and datagrams the step sent.
    pub fn sent_can(&mut self, n: usize) {
        self.sent.can_sent += n as u64;
    }
    pub fn sent_gauge(&mut self) {
        self.sent.gauge += 1;
    }

    /// The step is done: publishes the new time and what was sent.
    pub fn after_step(&mut self) {
        self.time_ns += self.tick_ns;
        self.block().publish_plant(self.time_ns, self.sent);
        self.wake();
    }

    /// The plant's run has ended: waits (bounded) until the runtime has finished its cycles
    /// through the plant's time, so the last cycle still finds the hub and the gauge up, then
    /// marks the plant ended.
    pub fn end(&self) {
        let b = self.block();
        let t = self.time_ns;
        let caught_up = b.wait_until("the runtime's last cycles", WAIT_LIMIT, park, || {
            (b.runtime_state().is_over() || b.runtime().0 > t).then_some(())
        });
        if let Err(e) = caught_up {
            tracing::warn!(error = %e, "lockstep: ending without the runtime's last cycles");
        }
        self.finish(false);
    }

    /// The run is over: the runtime stops waiting for the plant (also on drop, as ended).
    pub fn finish(&self, failed: bool) {
        let s = if failed {
            SideState::Failed
        } else {
            SideState::Ended
        };
        self.block().set_plant_state(s);
        self.wake();
    }
}

impl Drop for PlantLockstep {
    fn drop(&mut self) {
        if !self.block().plant_state().is_over() {
            self.finish(false);
        }
        // A runtime still mapping the block keeps reading it; the name goes, so no later
        // runtime attaches to a finished run.
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::HubConfig;
    use filmcd_core::wire::cannelloni::{HANDSHAKE, MAX_ENCODED_LEN, encode_frame};
    use std::io::Write;

    #[test]
    fn the_plant_steps_only_after_the_runtime_and_takes_every_frame_it_sent() {
        let path =
            std::env::temp_dir().join(format!("filmcd-plant-ls-{}.tick", std::process::id()));
        let hub = CanHub::start(HubConfig::new("127.0.0.1:0".parse().unwrap())).unwrap();
        let mut ls = PlantLockstep::create(&path, Duration::from_millis(2)).unwrap();
        // The runtime's view: a second mapping of the same file.
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
            .unwrap();
        // SAFETY: the test's own block file, accessed only through atomics.
        let mut map = unsafe { MmapMut::map_mut(&file) }.unwrap();
        // SAFETY: `map` is the block's bytes and outlives `rt`.
        let rt = unsafe { TickBlock::attach(map.as_mut_ptr(), map.len()) }.unwrap();
        assert_eq!(rt.plant_state(), SideState::Running);

        let mut client = std::net::TcpStream::connect(hub.local_addr()).unwrap();
        client.write_all(HANDSHAKE).unwrap();
        let mut buf = [0u8; MAX_ENCODED_LEN];
        for id in [0x201, 0x202] {
            let n = encode_frame(&CanFrame::new_standard(id, &[1, 2]).unwrap(), &mut buf);
            client.write_all(&buf[..n]).unwrap();
        }
        let stop = AtomicBool::new(false);
        let mut ids = Vec::new();
        std::thread::scope(|s| {
            s.spawn(|| {
                std::thread::sleep(Duration::from_millis(30));
                rt.publish_runtime(
                    10_000_000,
                    Counters {
                        can_sent: 2,
                        ..Counters::default()
                    },
                );
                AsFutex::<Shared>::as_futex(rt.seq()).wake(i32::MAX);
            });
            let t = std::time::Instant::now();
            let go = ls.before_step(&hub, &stop, |f| ids.push(f.id())).unwrap();
            assert!(go && t.elapsed() >= Duration::from_millis(30));
        });
        assert_eq!(ids, [0x201, 0x202]);
        ls.sent_can(3);
        ls.sent_gauge();
        ls.after_step();
        let (t, c) = rt.plant();
        assert_eq!(
            (t, c.can_sent, c.gauge, c.can_received),
            (2_000_000, 3, 1, 2)
        );

        rt.set_runtime_state(SideState::Ended);
        assert!(!ls.before_step(&hub, &stop, |_| {}).unwrap());
        ls.end();
        drop(ls);
        assert_eq!(rt.plant_state(), SideState::Ended);
        assert!(!path.exists(), "the block's name outlived the plant");
    }
}
