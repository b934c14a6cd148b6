//! A classic CAN 2.0 frame, transport-neutral, and the SocketCAN error frames ([`error`],
//! [`BusErrorFrame`]).
//!
//! The identifier is kept as the Linux `can_id` word (SocketCAN `<linux/can.h>`): the 11- or
//! 29-bit identifier in the low bits and the EFF/RTR/ERR flags in bits 31/30/29. Both
//! SocketCAN and cannelloni carry exactly this word, so no transport has to re-pack it.

use thiserror::Error;

/// Extended frame format flag (29-bit identifier).
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// Remote transmission request flag.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// Error message frame flag.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Mask of a standard (11-bit) identifier.
pub const CAN_SFF_MASK: u32 = 0x0000_07FF;
/// Mask of an extended (29-bit) identifier.
pub const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
/// Largest payload of a classic CAN frame.
pub const CAN_MAX_DLEN: usize = 8;

/// Why a frame could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CanFrameError {
    #[error("standard CAN id must be at most 0x7FF, got {0:#X}")]
    StandardIdTooLarge(u32),
    #[error("extended CAN id must be at most 0x1FFFFFFF, got {0:#X}")]
    ExtendedIdTooLarge(u32),
    #[error("classic CAN payload is at most 8 bytes, got {0}")]
    PayloadTooLong(usize),
    #[error("frame length field says {len} bytes but {payload} payload bytes were given")]
    LengthMismatch { len: u8, payload: usize },
}

/// One classic CAN frame: `can_id` word, length (DLC 0..=8) and payload.
///
/// For a remote frame `len` is the requested DLC and the payload bytes are all zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id_word: u32,
    len: u8,
    data: [u8; CAN_MAX_DLEN],
}

impl CanFrame {
    /// A data frame with an 11-bit identifier.
    pub fn new_standard(id: u32, payload: &[u8]) -> Result<Self, CanFrameError> {
        if id > CAN_SFF_MASK {
            return Err(CanFrameError::StandardIdTooLarge(id));
        }
        Self::with_word(id, payload)
    }

    /// A data frame with a 29-bit identifier.
    pub fn new_extended(id: u32, payload: &[u8]) -> Result<Self, CanFrameError> {
        if id > CAN_EFF_MASK {
            return Err(CanFrameError::ExtendedIdTooLarge(id));
        }
        Self::with_word(id | CAN_EFF_FLAG, payload)
    }

    /// A remote frame requesting `dlc` bytes.
    pub fn new_remote(id: u32, extended: bool, dlc: u8) -> Result<Self, CanFrameError> {
        let (mask, flag) = if extended {
            (CAN_EFF_MASK, CAN_EFF_FLAG)
        } else {
            (CAN_SFF_MASK, 0)
        };
        if id > mask {
            return Err(if extended {
                CanFrameError::ExtendedIdTooLarge(id)
            } else {
                CanFrameError::StandardIdTooLarge(id)
            });
        }
        if usize::from(dlc) > CAN_MAX_DLEN {
            return Err(CanFrameError::PayloadTooLong(usize::from(dlc)));
        }
        Ok(Self {
            id_word: id | flag | CAN_RTR_FLAG,
            len: dlc,
            data: [0; CAN_MAX_DLEN],
        })
    }

    /// A frame from a raw Linux `can_id` word (flags included) and payload. Identifier bits
    /// outside the mask of the frame format are cleared, as the kernel ignores them too.
    /// For a remote frame the payload is ignored and `len` is the DLC.
    pub fn from_id_word(id_word: u32, len: u8, payload: &[u8]) -> Result<Self, CanFrameError> {
        if usize::from(len) > CAN_MAX_DLEN {
            return Err(CanFrameError::PayloadTooLong(usize::from(len)));
        }
        let mask = if id_word & CAN_EFF_FLAG != 0 {
            CAN_EFF_MASK
        } else {
            CAN_SFF_MASK
        };
        let word = (id_word & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) | (id_word & mask);
        if word & CAN_RTR_FLAG != 0 {
            return Ok(Self {
                id_word: word,
                len,
                data: [0; CAN_MAX_DLEN],
            });
        }
        if payload.len() != usize::from(len) {
            return Err(CanFrameError::LengthMismatch {
                len,
                payload: payload.len(),
            });
        }
        Self::with_word(word, payload)
    }

    fn with_word(id_word: u32, payload: &[u8]) -> Result<Self, CanFrameError> {
        if payload.len() > CAN_MAX_DLEN {
            return Err(CanFrameError::PayloadTooLong(payload.len()));
        }
        let mut data = [0; CAN_MAX_DLEN];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Self {
            id_word,
            // Cannot truncate: checked against CAN_MAX_DLEN above.
            len: payload.len() as u8,
            data,
        })
    }

    /// The identifier without flag bits.
    pub fn id(&self) -> u32 {
        if self.is_extended() {
            self.id_word & CAN_EFF_MASK
        } else {
            self.id_word & CAN_SFF_MASK
        }
    }

    /// The Linux `can_id` word, flags included.
    pub fn id_word(&self) -> u32 {
        self.id_word
    }

    pub fn is_extended(&self) -> bool {
        self.id_word & CAN_EFF_FLAG != 0
    }

    pub fn is_remote(&self) -> bool {
        self.id_word & CAN_RTR_FLAG != 0
    }

    pub fn is_error(&self) -> bool {
        self.id_word & CAN_ERR_FLAG != 0
    }

    /// DLC: payload length, or the requested length of a remote frame.
    pub fn len(&self) -> u8 {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The payload; empty for a remote frame.
    pub fn data(&self) -> &[u8] {
        if self.is_remote() {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

/// SocketCAN error frames (`<linux/can/error.h>`): with [`CAN_ERR_FLAG`] set, the identifier
/// bits name the error classes and the payload (always 8 bytes) the details. The kernel sends
/// them only for the classes of the socket's error mask (`CAN_RAW_ERR_FILTER`).
pub mod error {
    pub const TX_TIMEOUT: u32 = 0x001;
    pub const LOST_ARBITRATION: u32 = 0x002;
    /// Controller problems: details in byte 1 ([`CRTL_RX_WARNING`] …).
    pub const CONTROLLER: u32 = 0x004;
    pub const PROTOCOL: u32 = 0x008;
    pub const TRANSCEIVER: u32 = 0x010;
    pub const NO_ACK: u32 = 0x020;
    pub const BUS_OFF: u32 = 0x040;
    pub const BUS_ERROR: u32 = 0x080;
    /// The controller restarted after bus-off (`restart-ms` or `ip link … restart`).
    pub const RESTARTED: u32 = 0x100;
    /// Bytes 6 and 7 carry the TX and RX error counters.
    pub const COUNTERS: u32 = 0x200;

    /// Byte 1 of a [`CONTROLLER`] error frame.
    pub const CRTL_RX_OVERFLOW: u8 = 0x01;
    pub const CRTL_TX_OVERFLOW: u8 = 0x02;
    pub const CRTL_RX_WARNING: u8 = 0x04;
    pub const CRTL_TX_WARNING: u8 = 0x08;
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    /// Back to error-active.
    pub const CRTL_ACTIVE: u8 = 0x40;

    /// The classes the runtime subscribes to: every state change of the controller and every
    /// error that says the bus is unwell. Lost arbitration is normal bus traffic and left out.
    pub const RUNTIME_MASK: u32 = TX_TIMEOUT
        | CONTROLLER
        | PROTOCOL
        | TRANSCEIVER
        | NO_ACK
        | BUS_OFF
        | BUS_ERROR
        | RESTARTED
        | COUNTERS;
}

/// The fault-confinement state of the local CAN controller (ISO 11898-1): error-active,
/// error-warning (an error counter above 96), error-passive (above 127: it may still send, but
/// only passive error flags) and bus-off (above 255: it takes no part in the bus).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum ControllerState {
    #[default]
    Active,
    Warning,
    Passive,
    BusOff,
}

impl ControllerState {
    /// Stable code in shared memory (`WriterStatus.bus_state`): 1..=4; 0 is "not known yet".
    pub fn code(self) -> u8 {
        match self {
            Self::Active => 1,
            Self::Warning => 2,
            Self::Passive => 3,
            Self::BusOff => 4,
        }
    }

    pub fn from_code(c: u8) -> Option<Self> {
        [Self::Active, Self::Warning, Self::Passive, Self::BusOff]
            .into_iter()
            .find(|s| s.code() == c)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Active => "error-active",
            Self::Warning => "error-warning",
            Self::Passive => "error-passive",
            Self::BusOff => "bus-off",
        }
    }
}

/// A decoded SocketCAN error frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusErrorFrame {
    /// Error classes ([`error`]), the identifier bits.
    pub classes: u32,
    /// Byte 1: the controller's detail when [`error::CONTROLLER`] is set.
    pub controller: u8,
    /// Bytes 6 and 7 when [`error::COUNTERS`] is set.
    pub tx_errors: Option<u8>,
    pub rx_errors: Option<u8>,
}

impl BusErrorFrame {
    /// The error frame in `frame`, or `None` for a data or remote frame.
    pub fn decode(frame: &CanFrame) -> Option<Self> {
        if !frame.is_error() {
            return None;
        }
        let mut d = [0u8; CAN_MAX_DLEN];
        d[..frame.data().len()].copy_from_slice(frame.data());
        let classes = frame.id_word() & CAN_SFF_MASK;
        let counted = classes & error::COUNTERS != 0;
        Some(Self {
            classes,
            controller: d[1],
            tx_errors: counted.then_some(d[6]),
            rx_errors: counted.then_some(d[7]),
        })
    }

    /// The frame as the kernel delivers it (DLC 8), for transports and tests that carry error
    /// frames.
    pub fn encode(&self) -> CanFrame {
        let mut d = [0u8; CAN_MAX_DLEN];
        d[1] = self.controller;
        d[6] = self.tx_errors.unwrap_or(0);
        d[7] = self.rx_errors.unwrap_or(0);
        let counted = self.tx_errors.is_some() || self.rx_errors.is_some();
        let classes = (self.classes & CAN_SFF_MASK) | if counted { error::COUNTERS } else { 0 };
        Self::frame(classes, d)
    }

    fn frame(classes: u32, data: [u8; CAN_MAX_DLEN]) -> CanFrame {
        CanFrame {
            id_word: CAN_ERR_FLAG | classes,
            len: CAN_MAX_DLEN as u8,
            data,
        }
    }

    /// The controller state this frame reports, if it reports one: bus-off, a restart (back to
    /// error-active), or a controller problem's passive / warning / active detail. Without one
    /// (a protocol error, a missing acknowledgement, …) the state is the error counters':
    /// above 255 bus-off, above 127 passive, above 96 warning.
    pub fn state(&self) -> Option<ControllerState> {
        if self.classes & error::BUS_OFF != 0 {
            return Some(ControllerState::BusOff);
        }
        if self.classes & error::RESTARTED != 0 {
            return Some(ControllerState::Active);
        }
        if self.classes & error::CONTROLLER != 0 {
            let c = self.controller;
            if c & (error::CRTL_RX_PASSIVE | error::CRTL_TX_PASSIVE) != 0 {
                return Some(ControllerState::Passive);
            }
            if c & (error::CRTL_RX_WARNING | error::CRTL_TX_WARNING) != 0 {
                return Some(ControllerState::Warning);
            }
            if c & error::CRTL_ACTIVE != 0 {
                return Some(ControllerState::Active);
            }
        }
        let worst = self.tx_errors.max(self.rx_errors)?;
        Some(match worst {
            128..=255 => ControllerState::Passive,
            97..=127 => ControllerState::Warning,
            _ => ControllerState::Active,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_id_above_11_bits_is_rejected() {
        assert_eq!(
            CanFrame::new_standard(0x800, &[]),
            Err(CanFrameError::StandardIdTooLarge(0x800))
        );
        assert!(CanFrame::new_standard(0x7FF, &[1]).is_ok());
    }

    #[test]
    fn payload_longer_than_8_is_rejected() {
        assert_eq!(
            CanFrame::new_extended(1, &[0; 9]),
            Err(CanFrameError::PayloadTooLong(9))
        );
    }

    #[test]
    fn id_word_carries_linux_flags() {
        let f = CanFrame::new_extended(0x1234_5678, &[1, 2]).unwrap();
        assert_eq!(f.id_word(), 0x9234_5678);
        assert_eq!(f.id(), 0x1234_5678);
        let r = CanFrame::new_remote(0x123, false, 3).unwrap();
        assert_eq!(r.id_word(), 0x4000_0123);
        assert_eq!(r.len(), 3);
        assert!(r.data().is_empty());
    }

    #[test]
    fn error_frames_decode_to_the_controller_state_they_report() {
        let off = BusErrorFrame {
            classes: error::BUS_OFF,
            controller: 0,
            tx_errors: None,
            rx_errors: None,
        };
        let f = off.encode();
        assert!(f.is_error() && f.len() == 8);
        assert_eq!(f.id_word(), CAN_ERR_FLAG | 0x40);
        assert_eq!(BusErrorFrame::decode(&f), Some(off));
        assert_eq!(off.state(), Some(ControllerState::BusOff));
        let passive = BusErrorFrame {
            classes: error::CONTROLLER,
            controller: error::CRTL_TX_PASSIVE,
            tx_errors: Some(130),
            rx_errors: Some(3),
        };
        let f = passive.encode();
        assert_eq!(
            f.id_word() & CAN_SFF_MASK,
            error::CONTROLLER | error::COUNTERS
        );
        assert_eq!(
            BusErrorFrame::decode(&f).and_then(|e| e.state()),
            Some(ControllerState::Passive)
        );
        // A protocol error alone says nothing of the state; with counters, they do.
        let prot = BusErrorFrame {
            classes: error::PROTOCOL,
            controller: 0,
            tx_errors: None,
            rx_errors: None,
        };
        assert_eq!(prot.state(), None);
        let counted = BusErrorFrame {
            tx_errors: Some(100),
            rx_errors: Some(0),
            ..prot
        };
        assert_eq!(counted.state(), Some(ControllerState::Warning));
        let restarted = BusErrorFrame {
            classes: error::RESTARTED,
            ..prot
        };
        assert_eq!(restarted.state(), Some(ControllerState::Active));
        assert_eq!(
            BusErrorFrame::decode(&CanFrame::new_standard(0x40, &[]).unwrap()),
            None
        );
        for s in [
            ControllerState::Active,
            ControllerState::Warning,
            ControllerState::Passive,
            ControllerState::BusOff,
        ] {
            assert_eq!(ControllerState::from_code(s.code()), Some(s));
        }
    }

    #[test]
    fn from_id_word_round_trips_and_checks_length() {
        let f = CanFrame::new_standard(0x181, &[9, 8, 7]).unwrap();
        let g = CanFrame::from_id_word(f.id_word(), f.len(), f.data()).unwrap();
        assert_eq!(f, g);
        assert!(CanFrame::from_id_word(0x181, 3, &[1]).is_err());
        assert!(CanFrame::from_id_word(0x181, 9, &[0; 9]).is_err());
    }
}
