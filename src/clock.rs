//! The injected clock. The cycle path reads time only through [`Clock`], so a test or a replay
//! can run the same scheduler on virtual time, and the live runtime sleeps to absolute deadlines
//! on CLOCK_MONOTONIC (no drift: cycle k starts at t0 + k·T however long cycle k−1 took).

use std::sync::atomic::{AtomicU64, Ordering};

/// Monotonic nanoseconds since an arbitrary origin.
pub type Nanos = u64;
/// UTC: nanoseconds since the Unix epoch (1970-01-01T00:00:00Z), leap seconds not counted.
pub type UtcNanos = u64;

pub trait Clock: Send {
    fn now(&self) -> Nanos;
    /// The wall-clock time, for time stamps only: it may jump (NTP, an operator), so nothing is
    /// timed with it.
    fn utc(&self) -> UtcNanos;
    /// Sleeps until `deadline` (absolute); returns at once if it has passed.
    fn sleep_until(&self, deadline: Nanos);
}

/// CLOCK_MONOTONIC with absolute `clock_nanosleep`.
#[derive(Debug, Default, Clone, Copy)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&self) -> Nanos {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }

    fn utc(&self) -> UtcNanos {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: valid pointer to a timespec; CLOCK_REALTIME always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
        // A clock set before 1970 reads as the epoch rather than wrapping.
        (ts.tv_sec.max(0) as u64) * 1_000_000_000 + ts.tv_nsec as u64
    }

    fn sleep_until(&self, deadline: Nanos) {
        let ts = libc::timespec {
            tv_sec: (deadline / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

/// Virtual time: `sleep_until` jumps straight to the deadline. Used by replay and tests; the
/// optional per-call `work` lets a test model how long cycles take. Its UTC is `utc_start` at
/// `start` and advances with it.
#[derive(Debug, Default)]
pub struct VirtualClock {
    now: AtomicU64,
    start: Nanos,
    utc_start: UtcNanos,
}

impl VirtualClock {
    /// UTC starts at the epoch.
    pub fn new(start: Nanos) -> Self {
        Self::with_utc(start, 0)
    }
    pub fn with_utc(start: Nanos, utc_start: UtcNanos) -> Self {
        Self {
            now: AtomicU64::new(start),
            start,
            utc_start,
        }
    }
    /// Moves time forward, as if work had taken `dt`.
    pub fn advance(&self, dt: Nanos) {
        self.now.fetch_add(dt, Ordering::SeqCst);
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Nanos {
        self.now.load(Ordering::SeqCst)
    }
    fn utc(&self) -> UtcNanos {
        self.utc_start + self.now().saturating_sub(self.start)
    }
    fn sleep_until(&self, deadline: Nanos) {
        self.now.fetch_max(deadline, Ordering::SeqCst);
    }
}

impl<C: Clock + Sync> Clock for std::sync::Arc<C> {
    fn now(&self) -> Nanos {
        (**self).now()
    }
    fn utc(&self) -> UtcNanos {
        (**self).utc()
    }
    fn sleep_until(&self, deadline: Nanos) {
        (**self).sleep_until(deadline)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_utc_advances_with_virtual_time_and_live_utc_is_recent() {
        let c = VirtualClock::with_utc(5_000, 1_700_000_000_000_000_000);
        c.advance(250);
        c.sleep_until(10_000);
        assert_eq!(c.utc(), 1_700_000_000_000_000_000 + 5_000);
        // 2020-01-01 as a floor: the live reading is CLOCK_REALTIME, not the monotonic clock.
        assert!(MonotonicClock.utc() > 1_577_836_800_000_000_000);
    }
}
