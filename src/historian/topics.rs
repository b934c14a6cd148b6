//! The `historian-topics` thread: its own iceoryx2 node (role `historian`), reading the cycle's
//! topics every few milliseconds. Every buffered lane profile is looked at, so a traverse is
//! seen even when several complete between two reads; one that fell out of the subscriber's
//! buffer shows as a gap in the profile sequence and is counted as missed.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::{Journal, Row, TraverseRow};
use crate::ipc::{Ipc, IpcError};
use crate::shm::{LaneProfile, Setpoints, Stats, WriterStatus, topic};

const POLL: Duration = Duration::from_millis(5);

pub fn run(line_id: &str, run_id: u64, journal: &Journal, stop: &AtomicBool) {
    if let Err(e) = read(line_id, journal, stop) {
        tracing::error!(error = %e, run_id, "historian: reading the line's topics stopped");
        journal.health().broken.store(true, Ordering::Relaxed);
    }
}

fn read(line_id: &str, journal: &Journal, stop: &AtomicBool) -> Result<(), IpcError> {
    let ipc = Ipc::open(line_id, "historian")?;
    let profiles = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE)?;
    let writer = ipc.subscriber::<WriterStatus>(topic::WRITER_STATUS)?;
    let setpoints = ipc.subscriber::<Setpoints>(topic::SETPOINTS)?;
    let stats = ipc.subscriber::<Stats>(topic::STATS)?;
    let (mut w, mut s, mut st) = (
        Box::<WriterStatus>::default(),
        Box::<Setpoints>::default(),
        Box::<Stats>::default(),
    );
    let (mut have_w, mut have_s) = (false, false);
    let mut last_seq = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // The writer and controller first: a traverse is kept with the newest of both.
        have_w |= writer.latest(&mut w)? > 0;
        have_s |= setpoints.latest(&mut s)? > 0;
        stats.latest(&mut st)?;
        let other_bits = if have_w { w.stamp.alarms } else { 0 }
            | if have_s { s.stamp.alarms } else { 0 }
            | st.stamp.alarms;
        profiles.each(|p| {
            if p.profiles == 0 || p.profiles == last_seq {
                return;
            }
            if p.profiles > last_seq + 1 && last_seq > 0 {
                let gap = p.profiles - last_seq - 1;
                journal.health().missed.fetch_add(gap, Ordering::Relaxed);
                journal.health().trouble();
            }
            // A smaller sequence is a runtime that restarted under the same node name; keep
            // following it.
            last_seq = p.profiles;
            let row = TraverseRow::from_payloads(
                p,
                have_w.then_some(&*w),
                have_s.then_some(&*s),
                other_bits,
            );
            journal.offer(Row::Traverse(Box::new(row)));
        })?;
        std::thread::sleep(POLL);
    }
    Ok(())
}
