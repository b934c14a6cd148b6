//! The ingest task's counters over cycles and datagrams: the malformed-frame rate behind
//! `gauge-malformed-frames`, and the gauge's `frame_seq`, whose gaps are lost datagrams.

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

/// What the gauge's datagram counter (`frame_seq`, +1 per datagram) says about the link.
/// A step forward within [`FrameSeq::GAP_MAX`] is a gap of lost datagrams; a step back within
/// [`FrameSeq::LATE_MAX`] a late (reordered) or repeated datagram, which fills a gap counted
/// before; anything else is the sender starting again (a gauge reboot) and counts as neither.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameSeq {
    last: Option<u32>,
    pub lost: u64,
    pub late: u64,
    pub restarts: u64,
}

impl FrameSeq {
    /// Largest gap taken as loss. Wider (at 52 samples a datagram, minutes of scanning) is not
    /// believable as loss on a live link.
    pub const GAP_MAX: u32 = 1 << 16;
    /// Furthest back a datagram is taken as reordered: a link reorders a few datagrams at
    /// most, while a rebooted gauge starts again far behind.
    pub const LATE_MAX: u32 = 64;

    pub fn on_frame(&mut self, seq: u32) {
        let Some(last) = self.last else {
            self.last = Some(seq);
            return;
        };
        let ahead = seq.wrapping_sub(last);
        let behind = last.wrapping_sub(seq);
        if ahead != 0 && ahead <= Self::GAP_MAX {
            self.lost += u64::from(ahead - 1);
            self.last = Some(seq);
        } else if behind <= Self::LATE_MAX {
            // A datagram that overtook this one was counted as a gap; it has arrived after all.
            if behind > 0 {
                self.lost = self.lost.saturating_sub(1);
            }
            self.late += 1;
        } else {
            self.restarts += 1;
            self.last = Some(seq);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{FrameSeq, MalformedRate};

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

    #[test]
    fn frame_seq_gaps_count_lost_datagrams_and_late_ones_fill_them() {
        let mut f = FrameSeq::default();
        for s in [7, 8, 11, 12] {
            f.on_frame(s);
        }
        assert_eq!((f.lost, f.late, f.restarts), (2, 0, 0));
        f.on_frame(9);
        assert_eq!((f.lost, f.late), (1, 1), "9 came late, not lost");
        f.on_frame(12);
        assert_eq!((f.lost, f.late), (1, 2), "a repeat is late, fills nothing");
        // Wrapping past u32::MAX is a step of one.
        let mut w = FrameSeq::default();
        w.on_frame(u32::MAX);
        w.on_frame(0);
        assert_eq!((w.lost, w.restarts), (0, 0));
    }

    #[test]
    fn frame_seq_restart_of_the_gauge_is_not_counted_as_lost() {
        let mut f = FrameSeq::default();
        f.on_frame(3000);
        f.on_frame(0);
        assert_eq!((f.lost, f.late, f.restarts), (0, 0, 1));
        f.on_frame(2);
        assert_eq!(f.lost, 1, "counting goes on from the new start");
        f.on_frame(3_000_000_000);
        assert_eq!(
            (f.lost, f.restarts),
            (1, 2),
            "a jump is a restart, not 3e9 lost"
        );
    }
}
