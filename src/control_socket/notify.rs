//! systemd notification (sd_notify protocol, through the `sd-notify` crate): `READY=1` once the
//! first cycle is good and `WATCHDOG=1` only while cycles advance. Every call is a no-op without
//! `NOTIFY_SOCKET`, so the runtime behaves the same outside systemd. The crate sends to socket
//! paths only; an abstract `NOTIFY_SOCKET` (`@name`) is reported once by [`watchdog_thread`].

use std::time::Duration;

use sd_notify::NotifyState;

/// Tells systemd the service is up.
pub fn ready() -> std::io::Result<()> {
    sd_notify::notify(&[NotifyState::Ready])
}

/// Feeds the watchdog.
pub fn watchdog() -> std::io::Result<()> {
    sd_notify::notify(&[NotifyState::Watchdog])
}

pub fn stopping() -> std::io::Result<()> {
    sd_notify::notify(&[NotifyState::Stopping])
}

/// `WatchdogSec` as systemd passed it (`WATCHDOG_USEC`, for this pid if `WATCHDOG_PID` is set);
/// `None` when it is absent or zero.
pub fn watchdog_interval() -> Option<Duration> {
    sd_notify::watchdog_enabled().filter(|d| !d.is_zero())
}

/// Decides when to notify from the scheduler's cycle count: ready once cycles have started
/// and the runtime is not in its safe state; a watchdog ping only if the count moved since
/// the last ping, so a stuck cycle thread lets systemd restart the service.
#[derive(Debug, Default)]
pub struct WatchdogGate {
    ready_sent: bool,
    last_pinged_cycles: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Notify {
    pub ready: bool,
    pub watchdog: bool,
}

impl WatchdogGate {
    pub fn observe(&mut self, cycles: u64, safe_state: bool) -> Notify {
        let mut n = Notify::default();
        if !self.ready_sent && cycles > 0 && !safe_state {
            self.ready_sent = true;
            n.ready = true;
        }
        if self.ready_sent && self.last_pinged_cycles.is_none_or(|c| cycles > c) {
            self.last_pinged_cycles = Some(cycles);
            n.watchdog = true;
        }
        n
    }
}

/// Runs on a thread of its own until `stop` is set: watches `Stats.cycles` over iceoryx2 and
/// sends READY=1 / WATCHDOG=1 as [`WatchdogGate`] says. Pings at half the watchdog interval
/// (every second without one).
pub fn watchdog_thread(
    line_id: &str,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(), crate::ipc::IpcError> {
    use std::sync::atomic::Ordering;
    let ipc = crate::ipc::Ipc::open(line_id, "watchdog")?;
    let stats = ipc.subscriber::<crate::shm::Stats>(crate::shm::topic::STATS)?;
    let every = watchdog_interval().map_or(Duration::from_secs(1), |d| d / 2);
    if std::env::var_os("NOTIFY_SOCKET").is_some_and(|p| p.as_encoded_bytes().starts_with(b"@")) {
        tracing::warn!(
            "NOTIFY_SOCKET names an abstract socket, which is not supported; READY and WATCHDOG will fail"
        );
    }
    let mut gate = WatchdogGate::default();
    let mut latest = crate::shm::Stats::default();
    let mut seen = false;
    while !stop.load(Ordering::Relaxed) {
        if stats.latest(&mut latest)? > 0 {
            seen = true;
        }
        if seen {
            let n = gate.observe(latest.cycles, latest.safe_state == 1);
            if n.ready
                && let Err(e) = ready()
            {
                tracing::warn!(error = %e, "sd_notify READY failed");
            }
            if n.watchdog
                && let Err(e) = watchdog()
            {
                tracing::warn!(error = %e, "sd_notify WATCHDOG failed");
            }
        }
        std::thread::sleep(every.min(Duration::from_millis(500)));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_pings_only_while_cycles_advance() {
        let mut g = WatchdogGate::default();
        assert_eq!(g.observe(0, false), Notify::default());
        assert_eq!(
            g.observe(100, true),
            Notify::default(),
            "not ready in safe state"
        );
        assert_eq!(
            g.observe(200, false),
            Notify {
                ready: true,
                watchdog: true
            }
        );
        assert_eq!(
            g.observe(200, false),
            Notify::default(),
            "stuck cycles: no ping"
        );
        assert_eq!(
            g.observe(300, false),
            Notify {
                ready: false,
                watchdog: true
            }
        );
    }
}
