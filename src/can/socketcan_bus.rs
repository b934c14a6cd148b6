//! SocketCAN transport (Linux `AF_CAN` raw socket, non-blocking), via the `socketcan` crate.
//! The socket's error mask (`CAN_RAW_ERR_FILTER`) is `wire::can::error::RUNTIME_MASK`, so the
//! controller's state changes arrive as error frames among the data frames.

use super::{CanBus, CanBusError, CanFrame};
use filmcd_core::wire::can::error::RUNTIME_MASK;
use socketcan::{CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};
use std::io;

/// A raw CAN socket bound to one interface (e.g. `can0`, `vcan0`).
pub struct SocketCanBus {
    ifname: String,
    socket: Option<CanSocket>,
}

/// Whether the kernel offers CAN raw sockets at all (the `can` and `can-raw` modules).
pub fn af_can_available() -> Result<(), io::Error> {
    // SAFETY: plain socket(2)/close(2) on an fd we own; no memory is shared with the kernel.
    let fd = unsafe { libc::socket(libc::AF_CAN, libc::SOCK_RAW, libc::CAN_RAW) };
    if fd < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: `fd` was just returned by socket(2) and is closed exactly once.
    unsafe { libc::close(fd) };
    Ok(())
}

/// Opens a non-blocking socket, telling a missing `AF_CAN` / interface apart from other
/// failures so callers (and tests) can say clearly why SocketCAN is not usable here.
fn open_socket(ifname: &str) -> Result<CanSocket, CanBusError> {
    // The interface lookup runs before the socket is made, so probe AF_CAN first to report
    // a kernel without SocketCAN as such rather than as a missing interface.
    if let Err(e) = af_can_available() {
        return Err(CanBusError::Unavailable(format!(
            "kernel has no AF_CAN raw sockets (can/can-raw modules missing): {e}"
        )));
    }
    let socket = CanSocket::open(ifname).map_err(|e| match e.raw_os_error() {
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => CanBusError::Unavailable(
            format!("kernel has no AF_CAN raw sockets (can/can-raw modules missing): {e}"),
        ),
        Some(libc::ENODEV) | Some(libc::ENXIO) => {
            CanBusError::Unavailable(format!("no CAN interface named {ifname:?}: {e}"))
        }
        _ if e.kind() == io::ErrorKind::NotFound => {
            CanBusError::Unavailable(format!("no CAN interface named {ifname:?}: {e}"))
        }
        _ => CanBusError::Io {
            op: "opening the CAN socket",
            source: e,
        },
    })?;
    // The controller's state changes and bus errors come as error frames (bus-off,
    // error-passive, restarted …); the writer turns them into `can-bus-off`.
    socket
        .set_error_filter(RUNTIME_MASK)
        .map_err(|source| CanBusError::Io {
            op: "setting the CAN socket's error mask",
            source,
        })?;
    socket
        .set_nonblocking(true)
        .map_err(|source| CanBusError::Io {
            op: "setting the CAN socket non-blocking",
            source,
        })?;
    Ok(socket)
}

fn to_socketcan(frame: &CanFrame) -> socketcan::CanFrame {
    let mut raw = socketcan::frame::can_frame_default();
    raw.can_id = frame.id_word();
    raw.can_dlc = frame.len();
    raw.data[..frame.data().len()].copy_from_slice(frame.data());
    socketcan::CanFrame::from(raw)
}

fn from_socketcan(frame: &socketcan::CanFrame) -> Option<CanFrame> {
    let len = u8::try_from(frame.dlc()).ok()?;
    CanFrame::from_id_word(frame.id_word(), len, frame.data()).ok()
}

impl SocketCanBus {
    /// Opens `ifname`. Fails with [`CanBusError::Unavailable`] where the kernel has no
    /// SocketCAN or the interface does not exist.
    pub fn open(ifname: &str) -> Result<Self, CanBusError> {
        let socket = open_socket(ifname)?;
        Ok(Self {
            ifname: ifname.to_owned(),
            socket: Some(socket),
        })
    }

    pub fn ifname(&self) -> &str {
        &self.ifname
    }

    fn fail(&mut self, op: &'static str, source: io::Error) -> CanBusError {
        self.socket = None;
        CanBusError::Io { op, source }
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanBusError> {
        let socket = self.socket.as_ref().ok_or(CanBusError::Disconnected)?;
        match socket.write_frame(&to_socketcan(frame)) {
            Ok(()) => Ok(()),
            // ENOBUFS: the interface's transmit queue is full; the link itself is fine.
            Err(e)
                if e.kind() == io::ErrorKind::WouldBlock
                    || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                Err(CanBusError::TxBufferFull { queued: 0 })
            }
            Err(e) => Err(self.fail("writing a CAN frame", e)),
        }
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, CanBusError> {
        loop {
            let socket = self.socket.as_ref().ok_or(CanBusError::Disconnected)?;
            match socket.read_frame() {
                Ok(f) => match from_socketcan(&f) {
                    Some(frame) => return Ok(Some(frame)),
                    // The kernel only hands over classic frames on this socket; skip anything
                    // the conversion rejects rather than fail the bus.
                    None => continue,
                },
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.fail("reading a CAN frame", e)),
            }
        }
    }

    fn reconnect(&mut self) -> Result<(), CanBusError> {
        self.socket = None;
        self.socket = Some(open_socket(&self.ifname)?);
        Ok(())
    }

    fn is_connected(&self) -> bool {
        self.socket.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error mask on a real socket, where there is one: this kernel may have no vcan.
    #[test]
    fn the_error_mask_is_set_on_an_opened_socket() {
        match SocketCanBus::open("vcan0") {
            Ok(bus) => {
                let mask = bus.socket.as_ref().map(|s| s.error_filter());
                assert_eq!(mask.and_then(Result::ok), Some(RUNTIME_MASK));
            }
            Err(e) => println!("SKIPPED SocketCAN error mask: {e}"),
        }
    }

    #[test]
    fn frame_conversion_keeps_id_flags_and_payload() {
        let frames = [
            CanFrame::new_standard(0x123, &[1, 2, 3]).unwrap(),
            CanFrame::new_extended(0x1ABC_DEF0, &[0; 8]).unwrap(),
            CanFrame::new_standard(0x7FF, &[]).unwrap(),
            CanFrame::new_remote(0x701, false, 1).unwrap(),
            filmcd_core::wire::can::BusErrorFrame {
                classes: filmcd_core::wire::can::error::BUS_OFF,
                controller: 0,
                tx_errors: Some(255),
                rx_errors: Some(0),
            }
            .encode(),
        ];
        for f in frames {
            assert_eq!(from_socketcan(&to_socketcan(&f)), Some(f));
        }
    }
}
