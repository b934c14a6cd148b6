//! The scheduler's per-cycle inputs: operator commands (live from the command service,
//! recorded; or from a recording) and the record of which cycles ran.

use crate::clock::UtcNanos;
use crate::ipc::Sub;
use crate::record::{Kind, SharedPlayer, Site};
use crate::scheduler::CycleInputs;
use crate::shm::Command;

/// Live commands, taken once per cycle at its boundary.
pub struct LiveInputs {
    sub: Sub<Command>,
    site: Option<Site>,
}

impl LiveInputs {
    pub fn new(sub: Sub<Command>, site: Option<Site>) -> Self {
        Self { sub, site }
    }
}

fn command_bytes(c: &Command) -> [u8; 32] {
    let mut b = [0u8; 32];
    b[..8].copy_from_slice(&c.id.to_le_bytes());
    b[8..12].copy_from_slice(&c.kind.to_le_bytes());
    b[12..16].copy_from_slice(&c.zone_first.to_le_bytes());
    b[16..20].copy_from_slice(&c.zone_last.to_le_bytes());
    b[24..32].copy_from_slice(&c.value.to_le_bytes());
    b
}

fn command_from(b: &[u8]) -> Option<Command> {
    let u64_at = |i: usize| {
        b.get(i..i + 8)
            .and_then(|s| s.try_into().ok())
            .map(u64::from_le_bytes)
    };
    let u32_at = |i: usize| {
        b.get(i..i + 4)
            .and_then(|s| s.try_into().ok())
            .map(u32::from_le_bytes)
    };
    Some(Command {
        id: u64_at(0)?,
        kind: u32_at(8)?,
        zone_first: u32_at(12)?,
        zone_last: u32_at(16)?,
        _pad: 0,
        value: f64::from_bits(u64_at(24)?),
    })
}

impl CycleInputs for LiveInputs {
    fn commands(&mut self, cycle: u64, out: &mut [Command]) -> usize {
        let mut n = 0;
        while n < out.len() {
            match self.sub.latest_one(&mut out[n]) {
                Ok(true) => {
                    if let Some(site) = &mut self.site {
                        site.record(cycle, Kind::Command, &command_bytes(&out[n]));
                    }
                    n += 1;
                }
                _ => break,
            }
        }
        n
    }

    fn cycle_begins(&mut self, cycle: u64, safe_state: bool) {
        if let Some(site) = &mut self.site {
            site.record(cycle, Kind::Cycle, &[safe_state as u8]);
        }
    }

    fn cycle_utc(&mut self, cycle: u64, clock_utc: UtcNanos) -> UtcNanos {
        if let Some(site) = &mut self.site {
            site.record(cycle, Kind::Utc, &clock_utc.to_le_bytes());
        }
        clock_utc
    }
}

/// Commands and safe-state flags from a recording.
pub struct ReplayInputs(pub SharedPlayer);

impl CycleInputs for ReplayInputs {
    fn commands(&mut self, cycle: u64, out: &mut [Command]) -> usize {
        let Ok(mut p) = self.0.lock() else { return 0 };
        let mut n = 0;
        while n < out.len() {
            let Some(rec) = p.next(Kind::Command, cycle) else {
                break;
            };
            if let Some(c) = command_from(&rec) {
                out[n] = c;
                n += 1;
            }
        }
        n
    }

    fn cycle_begins(&mut self, _cycle: u64, _safe_state: bool) {}

    fn recorded_safe_state(&mut self, cycle: u64) -> Option<bool> {
        let p = self.0.lock().ok()?;
        p.cycles()
            .binary_search_by_key(&cycle, |(c, _)| *c)
            .ok()
            .map(|i| p.cycles()[i].1)
    }

    fn cycle_utc(&mut self, cycle: u64, clock_utc: UtcNanos) -> UtcNanos {
        let Ok(mut p) = self.0.lock() else {
            return clock_utc;
        };
        p.next(Kind::Utc, cycle)
            .and_then(|b| b.get(..8).and_then(|b| b.try_into().ok()))
            .map_or(clock_utc, u64::from_le_bytes)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn command_bytes_round_trip() {
        let c = super::Command {
            id: 9,
            kind: 3,
            zone_first: 2,
            zone_last: 5,
            _pad: 0,
            value: 48.5,
        };
        assert_eq!(super::command_from(&super::command_bytes(&c)), Some(c));
        assert_eq!(super::command_from(&[1, 2, 3]), None);
    }

    #[test]
    fn replay_takes_each_cycles_recorded_utc() {
        use crate::record::{Kind, Player, Recorder};
        use crate::scheduler::CycleInputs;
        let f = std::env::temp_dir().join(format!("filmcd-utc-{}", std::process::id()));
        let mut rec = Recorder::new(&f);
        let mut site = rec.site(1 << 12);
        rec.start().unwrap();
        for k in [3u64, 4, 6] {
            site.record(k, Kind::Utc, &(1_700_000_000_000_000_000 + k).to_le_bytes());
        }
        rec.finish().unwrap();
        let player = Player::load(&f).unwrap();
        let mut r = super::ReplayInputs(std::sync::Arc::new(std::sync::Mutex::new(player)));
        assert_eq!(r.cycle_utc(3, 7), 1_700_000_000_000_000_003);
        assert_eq!(r.cycle_utc(4, 7), 1_700_000_000_000_000_004);
        assert_eq!(r.cycle_utc(5, 7), 7, "no record: the clock's reading");
        assert_eq!(r.cycle_utc(6, 7), 1_700_000_000_000_000_006);
        std::fs::remove_file(&f).ok();
    }
}
