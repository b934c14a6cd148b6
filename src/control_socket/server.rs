//! The accept loop and one connection: access check, bounded line reads (tokio-util's
//! `LinesCodec`) with an idle timeout, one response per request, and the event stream after
//! `subscribe`.

use std::rc::Rc;

use futures_util::StreamExt;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};
use tokio::net::UnixListener;
use tokio::net::UnixStream;
use tokio::sync::broadcast::error::RecvError;
use tokio_util::bytes::BytesMut;
use tokio_util::codec::{Decoder, FramedRead, LinesCodec, LinesCodecError};

use super::access;
use super::backend::Backend;
use super::handler::{self, Ctx};
use super::protocol::{self, ErrorCode, ProtoError, Request};
use crate::config::socket::SocketConfig;
use crate::identity::{self, Accounting};

/// One request line as read (without its newline).
#[derive(Debug, PartialEq)]
enum Line {
    Text(String),
    /// Not UTF-8, hence not JSON: answered `malformed-json` like any other bad line.
    NotUtf8,
}

/// [`LinesCodec`] (bounded to `max_request_bytes`) with its UTF-8 failure made an item: the
/// codec has consumed the bad line by then, and an error would end `FramedRead`'s stream,
/// closing a connection whose next line can still be read.
struct RequestCodec(LinesCodec);

impl RequestCodec {
    fn new(max: usize) -> Self {
        Self(LinesCodec::new_with_max_length(max))
    }
}

impl Decoder for RequestCodec {
    type Item = Line;
    type Error = LinesCodecError;

    fn decode(&mut self, buf: &mut BytesMut) -> Result<Option<Line>, LinesCodecError> {
        match self.0.decode(buf) {
            Ok(line) => Ok(line.map(Line::Text)),
            Err(LinesCodecError::Io(e)) if e.kind() == std::io::ErrorKind::InvalidData => {
                Ok(Some(Line::NotUtf8))
            }
            Err(e) => Err(e),
        }
    }

    /// A last line without its newline is dropped, not served: the client closed before
    /// finishing its request.
    fn decode_eof(&mut self, buf: &mut BytesMut) -> Result<Option<Line>, LinesCodecError> {
        self.decode(buf)
    }
}

pub async fn accept_loop<B: Backend + 'static>(
    listener: UnixListener,
    cfg: Rc<SocketConfig>,
    ctx: Rc<Ctx<B>>,
) {
    // Per-role accounting: viewers cannot take the slots kept for operators and engineers.
    let slots = Accounting::new(cfg.connections);
    loop {
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            Err(e) => {
                tracing::warn!(error = %e, "control socket: accept failed");
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
        };
        let (cfg, ctx, slots) = (cfg.clone(), ctx.clone(), slots.clone());
        tokio::task::spawn_local(async move {
            if let Err(e) = connection(stream, &cfg, &ctx, &slots).await {
                tracing::debug!(error = %e, "control socket: connection ended with an error");
            }
        });
    }
}

async fn refuse(mut s: UnixStream, e: ProtoError) {
    let _ = s.write_all(protocol::error_line(None, &e).as_bytes()).await;
    let _ = s.shutdown().await;
}

async fn connection<B: Backend + 'static>(
    stream: UnixStream,
    cfg: &SocketConfig,
    ctx: &Ctx<B>,
    slots: &Accounting,
) -> std::io::Result<()> {
    let who = access::identity_of(&stream)?;
    let Some(role) = cfg.roles.role_of(&who) else {
        identity::refused_connection(&who, "neither viewer, operator nor engineer");
        let e = ProtoError::new(
            ErrorCode::Unauthorised,
            format!("{who} may not use this socket"),
        );
        refuse(stream, e).await;
        return Ok(());
    };
    // Held until the connection ends: dropping it frees the slot.
    let _slot = match slots.admit(role) {
        Ok(slot) => slot,
        Err(full) => {
            identity::refused_connection(&who, &full.to_string());
            let e = ProtoError::new(ErrorCode::TooManyConnections, full.to_string());
            refuse(stream, e).await;
            return Ok(());
        }
    };
    let (rd, mut wr) = stream.into_split();
    let mut lines = FramedRead::new(rd, RequestCodec::new(cfg.max_request_bytes));
    loop {
        let read = match tokio::time::timeout(cfg.idle_timeout, lines.next()).await {
            Ok(r) => r,
            Err(_) => {
                let e = ProtoError::new(
                    ErrorCode::IdleTimeout,
                    "no request within the idle timeout; closing",
                );
                wr.write_all(protocol::error_line(None, &e).as_bytes())
                    .await?;
                return Ok(());
            }
        };
        let line = match read {
            None => return Ok(()),
            Some(Ok(line)) => line,
            Some(Err(LinesCodecError::MaxLineLengthExceeded)) => {
                // The rest of an oversized line cannot be told from the next request: close.
                let e = ProtoError::new(
                    ErrorCode::RequestTooLarge,
                    format!(
                        "requests are limited to {} bytes; closing",
                        cfg.max_request_bytes
                    ),
                );
                wr.write_all(protocol::error_line(None, &e).as_bytes())
                    .await?;
                return Ok(());
            }
            Some(Err(LinesCodecError::Io(e))) => return Err(e),
        };
        let text = match line {
            Line::Text(t) if t.bytes().all(|b| b.is_ascii_whitespace()) => continue,
            Line::Text(t) => t,
            Line::NotUtf8 => {
                let e = ProtoError::new(
                    ErrorCode::MalformedJson,
                    "not valid JSON: the line is not UTF-8",
                );
                wr.write_all(protocol::error_line(None, &e).as_bytes())
                    .await?;
                continue;
            }
        };
        let (id, parsed) = protocol::parse(text.as_bytes());
        let (reply, subscribe) = match parsed {
            Err(e) => (protocol::error_line(id, &e), false),
            Ok(req) => {
                let sub = matches!(req, Request::Subscribe);
                match handler::handle(ctx, &who, role, req).await {
                    Ok(v) => (protocol::ok_line(id, v), sub),
                    Err(e) => (protocol::error_line(id, &e), false),
                }
            }
        };
        if subscribe {
            // Subscribe to the stream before answering, so no event between the two is lost.
            let rx = ctx.line.borrow().events.subscribe();
            wr.write_all(reply.as_bytes()).await?;
            return stream_events(lines.into_inner(), wr, rx).await;
        }
        wr.write_all(reply.as_bytes()).await?;
    }
}

/// Sends events until the client closes; input after `subscribe` is read and dropped.
async fn stream_events<R: AsyncRead + Unpin, W: AsyncWriteExt + Unpin>(
    mut rd: R,
    mut wr: W,
    mut rx: tokio::sync::broadcast::Receiver<std::sync::Arc<str>>,
) -> std::io::Result<()> {
    let mut dropped = [0u8; 1024];
    loop {
        tokio::select! {
            ev = rx.recv() => match ev {
                Ok(line) => wr.write_all(line.as_bytes()).await?,
                Err(RecvError::Lagged(n)) => {
                    wr.write_all(format!("{{\"event\":\"lagged\",\"missed\":{n}}}\n").as_bytes()).await?
                }
                Err(RecvError::Closed) => return Ok(()),
            },
            got = rd.read(&mut dropped) => {
                if got? == 0 {
                    return Ok(());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(codec: &mut RequestCodec, bytes: &[u8]) -> Vec<Result<Line, String>> {
        let mut buf = BytesMut::from(bytes);
        let mut out = Vec::new();
        loop {
            match codec.decode(&mut buf) {
                Ok(Some(l)) => out.push(Ok(l)),
                Ok(None) => return out,
                Err(e) => {
                    out.push(Err(e.to_string()));
                    return out;
                }
            }
        }
    }

    #[test]
    fn a_line_that_is_not_utf8_leaves_the_next_line_readable() {
        let mut c = RequestCodec::new(64);
        let got = decode_all(&mut c, b"\xff\xfe\n{\"cmd\":\"status\"}\n");
        assert_eq!(
            got,
            vec![
                Ok(Line::NotUtf8),
                Ok(Line::Text("{\"cmd\":\"status\"}".into()))
            ]
        );
    }

    #[test]
    fn lines_up_to_the_limit_pass_and_longer_ones_fail() {
        let mut c = RequestCodec::new(4);
        assert_eq!(
            decode_all(&mut c, b"abcd\n"),
            vec![Ok(Line::Text("abcd".into()))]
        );
        let mut c = RequestCodec::new(4);
        let got = decode_all(&mut c, b"abcde\n");
        assert!(matches!(got.as_slice(), [Err(_)]), "{got:?}");
    }

    #[test]
    fn an_unterminated_last_line_is_not_served() {
        let mut c = RequestCodec::new(64);
        let mut buf = BytesMut::from(&b"{\"cmd\":\"status\"}"[..]);
        assert_eq!(c.decode_eof(&mut buf).unwrap(), None);
    }
}
