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
}

impl Snapshot {
    /// OR of the alarm bits of every payload seen.
    pub fn alarm_bits(&self) -> u64 {
        self.writer.as_ref().map_or(0, |w| w.stamp.alarms)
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

fn pull<T: Copy + core::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
    sub: &Sub<T>,
    scratch: &mut T,
    slot: &mut Option<Box<T>>,
) -> Result<(), IpcError> {
    if sub.latest(scratch)? > 0 {
        match slot {
            Some(b) => **b = *scratch,
            None => *slot = Some(Box::new(*scratch)),
        }
    }
    Ok(())
}

impl Backend for IpcBackend {
    fn poll(&mut self) -> Result<(), BackendError> {
        pull(
            &self.writer,
            &mut self.scratch_writer,
            &mut self.snap.writer,
        )?;
        pull(
            &self.setpoints,
            &mut self.scratch_setpoints,
            &mut self.snap.setpoints,
        )?;
        pull(
            &self.profile,
            &mut self.scratch_profile,
            &mut self.snap.profile,
        )?;
        pull(&self.stats, &mut self.scratch_stats, &mut self.snap.stats)?;
        pull(&self.gauge, &mut self.scratch_gauge, &mut self.snap.gauge)?;
        pull(&self.fdd, &mut self.scratch_fdd, &mut self.snap.fdd)?;
        Ok(())
    }

    fn snapshot(&self) -> &Snapshot {
        &self.snap
    }

    fn send(&mut self, cmd: &Command) -> Result<(), BackendError> {
        Ok(self.commands.publish(cmd)?)
    }
}
