//! The iceoryx2 edge: one node per process, publish-subscribe services named per line, and
//! cleanup of what crashed processes left behind. Tasks see only [`Pub`] and [`Sub`] (and the
//! in-place handles of their zero-copy hops: [`Loan`], [`Received`], [`Latest`]).
//!
//! Every process of ours (runtime, `filmcd task …`, monitor, control socket, observers, tests
//! and benches) reaches iceoryx2 only through [`Ipc`], so all use one service type,
//! [`LineService`].

mod in_place;
mod pooled_rc;

use core::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::Service as ServiceKind;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;

use crate::shm::service_name;

pub use in_place::{Latest, Loan, Received};
pub use pooled_rc::{
    Fallbacks as PoolFallbacks, PooledRc, SLOT_BYTES, SLOTS_PER_THREAD,
    fallbacks as pool_fallbacks, slots_in_use as pool_slots_in_use,
};

/// Iceoryx2's `ipc::Service` with one change: process-local shared states are [`PooledRc`]
/// instead of `Rc`, so a loan does not allocate. Every associated type that shapes shared
/// memory, names or monitoring is `ipc::Service`'s own (projected, not restated), so the
/// layout, the resource names and the dead-node cleanup are exactly those of `ipc::Service`,
/// and a process using either type talks to the other (tests/shm_lifecycle.rs checks).
#[derive(Debug, Clone)]
pub struct LineService;

type Stock = ipc::Service;

impl ServiceKind for LineService {
    type StaticStorage = <Stock as ServiceKind>::StaticStorage;
    type ConfigSerializer = <Stock as ServiceKind>::ConfigSerializer;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        <Stock as ServiceKind>::PersistentDynamicStorage<T>;
    type Bag = <Stock as ServiceKind>::Bag;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        <Stock as ServiceKind>::DynamicStorage<T>;
    type ServiceNameHasher = <Stock as ServiceKind>::ServiceNameHasher;
    type SharedMemory = <Stock as ServiceKind>::SharedMemory;
    type ResizableSharedMemory = <Stock as ServiceKind>::ResizableSharedMemory;
    type Connection = <Stock as ServiceKind>::Connection;
    type Event = <Stock as ServiceKind>::Event;
    type Monitoring = <Stock as ServiceKind>::Monitoring;
    type Reactor = <Stock as ServiceKind>::Reactor;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = PooledRc<T>;
    type BlackboardMgmt<K: Send + Sync + Debug + ZeroCopySend + 'static> =
        <Stock as ServiceKind>::BlackboardMgmt<K>;
    type BlackboardPayload = <Stock as ServiceKind>::BlackboardPayload;
    type UniqueId = <Stock as ServiceKind>::UniqueId;
}

impl iceoryx2::service::internal::ServiceInternal<LineService> for LineService {}

/// Settings every process uses for every service, so open and create always agree.
const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 16;
const MAX_NODES: usize = 32;
const SUBSCRIBER_BUFFER: usize = 16;
const HISTORY: usize = 1;
/// Samples one subscriber may hold at once: the one a reader keeps in place across cycles
/// ([`Latest`]) and the newer one just received. iceoryx2's default, stated so the in-place
/// readers' need is explicit and every process asks for the same.
pub const MAX_BORROWED: usize = 2;

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2 node: {0}")]
    Node(String),
    #[error("service {service}: {reason}")]
    Service { service: String, reason: String },
    #[error("publish on {0}: {1}")]
    Publish(&'static str, String),
    #[error("receive on {0}: {1}")]
    Receive(&'static str, String),
}

/// This process's iceoryx2 node for one line.
pub struct Ipc {
    node: Node<LineService>,
    line_id: String,
}

impl Ipc {
    /// Creates the node, first removing the resources of dead nodes (crashed runs), so a
    /// runtime restarted after SIGKILL can take its services again.
    pub fn open(line_id: &str, role: &str) -> Result<Self, IpcError> {
        set_log_level(LogLevel::Error);
        let name = format!("filmcd-{line_id}-{role}");
        let node_name = NodeName::new(&name).map_err(|e| IpcError::Node(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<LineService>()
            .map_err(|e| IpcError::Node(format!("{e:?}")))?;
        let cleaned = node.blocking_cleanup_dead_nodes(Duration::from_millis(500));
        if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
            tracing::warn!(
                cleaned = cleaned.cleanups,
                failed = cleaned.failed_cleanups,
                "removed shared-memory resources left by dead processes"
            );
        }
        Ok(Self {
            node,
            line_id: line_id.to_string(),
        })
    }

    pub fn line_id(&self) -> &str {
        &self.line_id
    }

    fn service<T: Debug + ZeroCopySend + Copy>(
        &self,
        topic: &'static str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<LineService, T, ()>,
        IpcError,
    > {
        let service = service_name(&self.line_id, topic);
        let err = |reason: String| IpcError::Service {
            service: service.clone(),
            reason,
        };
        let name = ServiceName::new(&service).map_err(|e| err(format!("{e:?}")))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .history_size(HISTORY)
            .subscriber_max_borrowed_samples(MAX_BORROWED)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| err(format!("{e:?}")))
    }

    pub fn publisher<T: Debug + ZeroCopySend + Copy>(
        &self,
        topic: &'static str,
    ) -> Result<Pub<T>, IpcError> {
        let p = self
            .service::<T>(topic)?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Service {
                service: topic.into(),
                reason: format!("{e:?}"),
            })?;
        Ok(Pub {
            p,
            topic,
            failures: Default::default(),
        })
    }

    pub fn subscriber<T: Debug + ZeroCopySend + Copy>(
        &self,
        topic: &'static str,
    ) -> Result<Sub<T>, IpcError> {
        self.subscriber_with_buffer(topic, SUBSCRIBER_BUFFER)
    }

    /// A subscriber with its own buffer depth (observers that must not miss samples want more).
    pub fn subscriber_with_buffer<T: Debug + ZeroCopySend + Copy>(
        &self,
        topic: &'static str,
        buffer: usize,
    ) -> Result<Sub<T>, IpcError> {
        let s = self
            .service::<T>(topic)?
            .subscriber_builder()
            .buffer_size(buffer.min(SUBSCRIBER_BUFFER))
            .create()
            .map_err(|e| IpcError::Service {
                service: topic.into(),
                reason: format!("{e:?}"),
            })?;
        Ok(Sub { s, topic })
    }
}

/// A publisher of fixed-size payloads. Never blocks: with safe overflow a slow subscriber
/// loses its oldest samples, it does not hold up the cycle.
pub struct Pub<T: Debug + ZeroCopySend + Copy + 'static> {
    p: Publisher<LineService, T, ()>,
    topic: &'static str,
    /// Publishes that failed since start: every publisher counts its own, so no caller can
    /// lose an error silently; tasks carry it in their payload's [`crate::shm::Stamp`].
    failures: std::cell::Cell<u64>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Pub<T> {
    /// Publishes a copy of `value` (the payload is copied into the loaned chunk by value; the
    /// large payloads are written in place instead, see [`Pub::loan`]).
    pub fn publish(&self, value: &T) -> Result<(), IpcError> {
        let sent = match self.p.loan_uninit() {
            Ok(sample) => sample.write_payload(*value).send().map(|_| ()),
            Err(e) => Err(e.into()),
        };
        sent.map_err(|e| self.failed(format!("{e:?}")))
    }

    /// Counts a failed publish and describes it.
    fn failed(&self, reason: String) -> IpcError {
        self.failures.set(self.failures.get().saturating_add(1));
        IpcError::Publish(self.topic, reason)
    }

    /// Publishes that failed since this publisher was created.
    pub fn failures(&self) -> u64 {
        self.failures.get()
    }
}

pub struct Sub<T: Debug + ZeroCopySend + Copy + 'static> {
    s: Subscriber<LineService, T, ()>,
    topic: &'static str,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sub<T> {
    /// Drains the buffer into `out`, a copy of the newest sample; returns how many arrived
    /// ([`Sub::refresh`] keeps it in place instead).
    pub fn latest(&self, out: &mut T) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(sample) = self
            .s
            .receive()
            .map_err(|e| IpcError::Receive(self.topic, format!("{e:?}")))?
        {
            *out = *sample;
            n += 1;
        }
        Ok(n)
    }

    /// Takes the oldest buffered sample into `out`; false when none is waiting.
    pub fn latest_one(&self, out: &mut T) -> Result<bool, IpcError> {
        match self
            .s
            .receive()
            .map_err(|e| IpcError::Receive(self.topic, format!("{e:?}")))?
        {
            Some(sample) => {
                *out = *sample;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Calls `f` for every buffered sample in arrival order.
    pub fn each(&self, mut f: impl FnMut(&T)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(sample) = self
            .s
            .receive()
            .map_err(|e| IpcError::Receive(self.topic, format!("{e:?}")))?
        {
            f(&sample);
            n += 1;
        }
        Ok(n)
    }
}

/// Cycles over which [`PublishWatch`] counts failed publishes.
pub const PUBLISH_WATCH_CYCLES: u64 = 100;
/// Failed publishes within [`PUBLISH_WATCH_CYCLES`] that make a failure persistent.
pub const PUBLISH_WATCH_FAILURES: u64 = 3;

/// Decides whether a publisher's failures are persistent (the `publish-failed` alarm): at least
/// [`PUBLISH_WATCH_FAILURES`] within the current or the previous window of
/// [`PUBLISH_WATCH_CYCLES`]. A single lost sample is counted but not alarmed: the next one
/// carries the same state. Counted in cycles, so a replay gives the same alarm.
#[derive(Debug, Default, Clone)]
pub struct PublishWatch {
    window: Option<(u64, u64)>,
    previous_rise: u64,
}

impl PublishWatch {
    /// `failures`: the publisher's count ([`Pub::failures`]) at `cycle`.
    pub fn failing(&mut self, cycle: u64, failures: u64) -> bool {
        let (start, mut at_start) = *self.window.get_or_insert((cycle, failures));
        if cycle.saturating_sub(start) >= PUBLISH_WATCH_CYCLES {
            self.previous_rise = failures.saturating_sub(at_start);
            self.window = Some((cycle, failures));
            at_start = failures;
        }
        let rise = failures.saturating_sub(at_start);
        rise >= PUBLISH_WATCH_FAILURES || self.previous_rise >= PUBLISH_WATCH_FAILURES
    }
}

#[cfg(test)]
mod publish_watch_tests {
    use super::*;

    #[test]
    fn one_lost_sample_is_not_an_alarm_but_repeated_failures_are_until_they_stop() {
        let mut w = PublishWatch::default();
        assert!(!w.failing(0, 0));
        assert!(!w.failing(10, 1), "one failure");
        assert!(!w.failing(20, 2));
        assert!(w.failing(30, 3), "three within the window");
        assert!(w.failing(120, 3), "stands through the next window");
        assert!(!w.failing(220, 3), "a window without failures clears it");
    }
}
