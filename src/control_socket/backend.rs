//! What the control socket needs from the line: the newest payloads in, commands out. The
//! [`Backend`] trait keeps the protocol testable without shared memory; [`IpcBackend`] is the
//! real one over iceoryx2.

use crate::ipc::{Ipc, IpcError, Pub, Sub};
use crate::shm::{
    Command, FddStatus, GaugeBatch, LaneProfile, Setpoints, Stats, WriterStatus, topic,
};

/// The newest payload of each topic, `None` until the first arrives.
#[derive(Debug, Default, Clone)]
pub struct Snapshot {
    pub writer: Option<Box<WriterStatus>>,
    pub setpoints: Option<Box<Setpoints>>,
    pub profile: Option<Box<LaneProfile>>,
    pub stats: Option<Box<Stats>>,
    /// For its counters only (`stats`); its alarms reach the socket through the lane profile.
    pub gauge: Option<Box<GaugeBatch>>,
    /// The fault monitor's latest evaluation (a runtime with `[fdd] design_file`).
    pub fdd: Option<Box<FddStatus>>,
    /// Alarm bits of the payloads that arrived since the previous poll and were overtaken by a
    /// newer one: a condition shorter than the poll interval still reaches the alarm log.
    pub passing_alarms: u64,
}

impl Snapshot {
    /// OR of the alarm bits of the newest payloads and of those they overtook since the
    /// previous poll.
    pub fn alarm_bits(&self) -> u64 {
        self.passing_alarms
            | self.writer.as_ref().map_or(0, |w| w.stamp.alarms)
            | self.setpoints.as_ref().map_or(0, |s| s.stamp.alarms)
            | self.profile.as_ref().map_or(0, |p| p.stamp.alarms)
            | self.stats.as_ref().map_or(0, |s| s.stamp.alarms)
            | self.fdd.as_ref().map_or(0, |f| f.stamp.alarms)
    }

    /// Failed publishes per topic, as each producer counts them in its payload's stamp (`None`:
    /// no payload of that topic seen yet).
    pub fn publish_errors(&self) -> [(&'static str, Option<u64>); 5] {
        use crate::shm::topic;
        [
            (
                topic::GAUGE_BATCH,
                self.gauge.as_ref().map(|g| g.stamp.publish_errors),
            ),
            (
                topic::LANE_PROFILE,
                self.profile.as_ref().map(|p| p.stamp.publish_errors),
            ),
            (
                topic::SETPOINTS,
                self.setpoints.as_ref().map(|s| s.stamp.publish_errors),
            ),
            (
                topic::WRITER_STATUS,
                self.writer.as_ref().map(|w| w.stamp.publish_errors),
            ),
            (
                topic::STATS,
                self.stats.as_ref().map(|s| s.stamp.publish_errors),
            ),
        ]
    }

    /// The newest cycle any payload names.
    pub fn cycle(&self) -> u64 {
        let w = self.writer.as_ref().map_or(0, |w| w.stamp.cycle);
        let s = self
            .stats
            .as_ref()
            .map_or(0, |s| s.stamp.cycle.max(s.cycles));
        let p = self.setpoints.as_ref().map_or(0, |s| s.stamp.cycle);
        w.max(s).max(p)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{0}")]
    Other(String),
}

/// The line as the control socket sees it. Called only from the socket thread.
pub trait Backend {
    /// Reads whatever arrived since the last call into the snapshot.
    fn poll(&mut self) -> Result<(), BackendError>;
    fn snapshot(&self) -> &Snapshot;
    /// Publishes an operator command for the next cycle.
    fn send(&mut self, cmd: &Command) -> Result<(), BackendError>;
}

/// The iceoryx2 backend: its own node (role `control-socket`), created on the socket thread.
pub struct IpcBackend {
    _ipc: Ipc,
    writer: Sub<WriterStatus>,
    setpoints: Sub<Setpoints>,
    profile: Sub<LaneProfile>,
    stats: Sub<Stats>,
    gauge: Sub<GaugeBatch>,
    fdd: Sub<FddStatus>,
    commands: Pub<Command>,
    snap: Snapshot,
    scratch_writer: Box<WriterStatus>,
    scratch_setpoints: Box<Setpoints>,
    scratch_profile: Box<LaneProfile>,
    scratch_stats: Box<Stats>,
    scratch_gauge: Box<GaugeBatch>,
    scratch_fdd: Box<FddStatus>,
}

impl IpcBackend {
    pub fn open(line_id: &str) -> Result<Self, BackendError> {
        let ipc = Ipc::open(line_id, "control-socket")?;
        Ok(Self {
            writer: ipc.subscriber(topic::WRITER_STATUS)?,
            setpoints: ipc.subscriber(topic::SETPOINTS)?,
            profile: ipc.subscriber(topic::LANE_PROFILE)?,
            stats: ipc.subscriber(topic::STATS)?,
            gauge: ipc.subscriber(topic::GAUGE_BATCH)?,
            fdd: ipc.subscriber(topic::FDD)?,
            commands: ipc.publisher(topic::COMMANDS)?,
            _ipc: ipc,
            snap: Snapshot::default(),
            scratch_writer: Box::default(),
            scratch_setpoints: Box::default(),
            scratch_profile: Box::default(),
            scratch_stats: Box::default(),
            scratch_gauge: Box::default(),
            scratch_fdd: Box::default(),
        })
    }
}

/// Drains `sub` into `slot`, keeping the newest sample; returns the OR of the alarm bits of
/// every sample drained.
fn pull<T: Copy + core::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    sub: &Sub<T>,
    scratch: &mut T,
    slot: &mut Option<Box<T>>,
    alarms: fn(&T) -> u64,
) -> Result<u64, IpcError> {
    let mut seen = 0;
    let n = sub.each(|s| {
        seen |= alarms(s);
        *scratch = *s;
    })?;
    if n > 0 {
        match slot {
            Some(b) => **b = *scratch,
            None => *slot = Some(Box::new(*scratch)),
        }
    }
    Ok(seen)
}

impl Backend for IpcBackend {
    fn poll(&mut self) -> Result<(), BackendError> {
        let snap = &mut self.snap;
        let seen = pull(
            &self.writer,
            &mut self.scratch_writer,
            &mut snap.writer,
            |p| p.stamp.alarms,
        )? | pull(
            &self.setpoints,
            &mut self.scratch_setpoints,
            &mut snap.setpoints,
            |p| p.stamp.alarms,
        )? | pull(
            &self.profile,
            &mut self.scratch_profile,
            &mut snap.profile,
            |p| p.stamp.alarms,
        )? | pull(&self.stats, &mut self.scratch_stats, &mut snap.stats, |p| {
            p.stamp.alarms
        })? | pull(&self.fdd, &mut self.scratch_fdd, &mut snap.fdd, |p| {
            p.stamp.alarms
        })?;
        // The gauge's alarms reach the socket through the lane profile.
        pull(&self.gauge, &mut self.scratch_gauge, &mut snap.gauge, |_| 0)?;
        snap.passing_alarms = seen;
        Ok(())
    }

    fn snapshot(&self) -> &Snapshot {
        &self.snap
    }

    fn send(&mut self, cmd: &Command) -> Result<(), BackendError> {
        Ok(self.commands.publish(cmd)?)
    }
}
