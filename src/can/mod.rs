//! CAN transports and the die-bolt writer logic.
//!
//! [`CanBus`] is the one non-blocking interface the writer talks to; the transports are
//! SocketCAN ([`socketcan_bus`]), a cannelloni TCP client ([`cannelloni`]) and an in-process
//! hub for tests and replays ([`memory`]). [`writer::BoltWriter`] turns per-cycle targets into
//! rate-limited setpoint frames and tracks what the heater nodes report.

pub mod cannelloni;
pub mod memory;
pub mod socketcan_bus;
pub mod writer;

pub use filmcd_core::wire::can::CanFrame;

use filmcd_core::wire::cannelloni::CannelloniError;
use thiserror::Error;

/// Why a bus operation failed. After an error, [`CanBus::is_connected`] tells whether the bus
/// is still usable (a full transmit buffer or a receive overrun lose frames but keep the
/// link) or must be [reconnected](CanBus::reconnect).
#[derive(Debug, Error)]
pub enum CanBusError {
    #[error("CAN bus is not connected")]
    Disconnected,
    #[error("the peer closed the connection")]
    PeerClosed,
    #[error("transmit buffer full ({queued} bytes queued): the peer is not keeping up")]
    TxBufferFull { queued: usize },
    #[error("receive queue overran: {lost} frames lost")]
    RxOverrun { lost: u64 },
    #[error("protocol error from the peer: {0}")]
    Protocol(#[from] CannelloniError),
    #[error("CAN interface unavailable: {0}")]
    Unavailable(String),
    #[error("I/O error while {op}: {source}")]
    Io {
        op: &'static str,
        #[source]
        source: std::io::Error,
    },
}

/// A non-blocking CAN endpoint. No method waits for the bus (except `reconnect`, which may
/// wait up to the transport's connect timeout).
pub trait CanBus {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError>;
    /// The next received frame, or `None` when nothing is waiting.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, CanBusError>;
    /// Drops any current connection and opens a new one.
    fn reconnect(&mut self) -> Result<(), CanBusError>;
    /// Whether the last operation left the bus usable.
    fn is_connected(&self) -> bool;
}
