//! The accept loop and one connection: access check, bounded line reads (tokio-util's
//! `LinesCodec`) with an idle timeout, one response per request, every write bounded by the
//! write timeout, and the event stream after `subscribe`.

use std::rc::Rc;
use std::time::Duration;

use futures_util::StreamExt;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::UnixListener;
use tokio::net::UnixStream;
use tokio::sync::broadcast::error::RecvError;
use tokio_util::bytes::BytesMut;
use tokio_util::codec::{Decoder, FramedRead, LinesCodec, LinesCodecError};

use super::access;
use super::backend::Backend;
use super::counters::{SocketCounters, bump};
use super::handler::{self, Ctx};
use super::protocol::{self, ErrorCode, ProtoError, Request};
use crate::config::socket::SocketConfig;
use crate::identity;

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
    loop {
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            Err(e) => {
                tracing::warn!(error = %e, "control socket: accept failed");
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
        };
        bump(&ctx.counters.accepted);
        let (cfg, ctx) = (cfg.clone(), ctx.clone());
        tokio::task::spawn_local(async move {
            if let Err(e) = connection(stream, &cfg, &ctx).await {
                tracing::debug!(error = %e, "control socket: connection ended with an error");
            }
        });
    }
}

/// Whether a line reached the client in time.
#[derive(Debug, PartialEq)]
enum Sent {
    Done,
    /// Not written within the write timeout: the client stopped reading.
    TimedOut,
}

/// Writes `bytes` unless that takes longer than `limit`: a client that does not read fills its
/// socket buffer, and without a limit its task would wait for it forever, holding its slot.
async fn send<W: AsyncWrite + Unpin>(
    wr: &mut W,
    bytes: &[u8],
    limit: Duration,
) -> std::io::Result<Sent> {
    match tokio::time::timeout(limit, wr.write_all(bytes)).await {
        Ok(r) => r.map(|()| Sent::Done),
        Err(_) => Ok(Sent::TimedOut),
    }
}

async fn refuse(mut s: UnixStream, e: ProtoError, limit: Duration) {
    let _ = send(&mut s, protocol::error_line(None, &e).as_bytes(), limit).await;
    let _ = s.shutdown().await;
}

/// Sends one answer on a request connection; `false` when the connection is to end because the
/// client stopped reading (counted, logged).
async fn answer<W: AsyncWrite + Unpin, B: Backend>(
    wr: &mut W,
    line: &str,
    cfg: &SocketConfig,
    ctx: &Ctx<B>,
) -> std::io::Result<bool> {
    match send(wr, line.as_bytes(), cfg.write_timeout).await? {
        Sent::Done => Ok(true),
        Sent::TimedOut => {
            bump(&ctx.counters.write_timeouts);
            tracing::info!("control socket: a client stopped reading its answers; closed");
            Ok(false)
        }
    }
}

async fn connection<B: Backend + 'static>(
    stream: UnixStream,
    cfg: &SocketConfig,
    ctx: &Ctx<B>,
) -> std::io::Result<()> {
    let who = access::identity_of(&stream)?;
    let Some(role) = cfg.roles.role_of(&who) else {
        identity::refused_connection(&who, "neither viewer, operator nor engineer");
        bump(&ctx.counters.refused_unauthorised);
        let e = ProtoError::new(
            ErrorCode::Unauthorised,
            format!("{who} may not use this socket"),
        );
        refuse(stream, e, cfg.write_timeout).await;
        return Ok(());
    };
    // Per-role accounting: viewers cannot take the slots kept for operators and engineers.
    // Held until the connection ends: dropping it frees the slot.
    let _slot = match ctx.slots.admit(role) {
        Ok(slot) => slot,
        Err(full) => {
            identity::refused_connection(&who, &full.to_string());
            bump(&ctx.counters.refused_no_slot);
            let e = ProtoError::new(ErrorCode::TooManyConnections, full.to_string());
            refuse(stream, e, cfg.write_timeout).await;
            return Ok(());
        }
    };
    let (rd, mut wr) = stream.into_split();
    let mut lines = FramedRead::new(rd, RequestCodec::new(cfg.max_request_bytes));
    loop {
        let read = match tokio::time::timeout(cfg.idle_timeout, lines.next()).await {
            Ok(r) => r,
            Err(_) => {
                bump(&ctx.counters.idle_timeouts);
                let e = ProtoError::new(
                    ErrorCode::IdleTimeout,
                    "no request within the idle timeout; closing",
                );
                answer(&mut wr, &protocol::error_line(None, &e), cfg, ctx).await?;
                return Ok(());
            }
        };
        let line = match read {
            None => return Ok(()),
            Some(Ok(line)) => line,
            Some(Err(LinesCodecError::MaxLineLengthExceeded)) => {
                // The rest of an oversized line cannot be told from the next request: close.
                bump(&ctx.counters.oversized_requests);
                let e = ProtoError::new(
                    ErrorCode::RequestTooLarge,
                    format!(
                        "requests are limited to {} bytes; closing",
                        cfg.max_request_bytes
                    ),
                );
                answer(&mut wr, &protocol::error_line(None, &e), cfg, ctx).await?;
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
                if !answer(&mut wr, &protocol::error_line(None, &e), cfg, ctx).await? {
                    return Ok(());
                }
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
            if !answer(&mut wr, &reply, cfg, ctx).await? {
                return Ok(());
            }
            return stream_events(lines.into_inner(), wr, rx, cfg.write_timeout, &ctx.counters)
                .await;
        }
        if !answer(&mut wr, &reply, cfg, ctx).await? {
            return Ok(());
        }
    }
}

/// Sends events until the client closes; input after `subscribe` is read and dropped.
///
/// Each subscriber has its own bounded queue: its place in the event channel, which holds the
/// last [`EVENT_QUEUE`](super::line::EVENT_QUEUE) events; one that falls further behind is told
/// how many it `lagged`. A subscriber that does not read at all fills its socket buffer, and the
/// next event not written within `write_timeout` drops it (counted): it holds neither its task
/// nor its slot, and the others' events never wait for it.
async fn stream_events<R: AsyncRead + Unpin, W: AsyncWrite + Unpin>(
    mut rd: R,
    mut wr: W,
    mut rx: tokio::sync::broadcast::Receiver<std::sync::Arc<str>>,
    write_timeout: Duration,
    counters: &SocketCounters,
) -> std::io::Result<()> {
    let mut dropped = [0u8; 1024];
    loop {
        let line = tokio::select! {
            ev = rx.recv() => match ev {
                Ok(line) => line,
                Err(RecvError::Lagged(n)) => {
                    counters.events_lagged.set(counters.events_lagged.get().saturating_add(n));
                    std::sync::Arc::from(format!("{{\"event\":\"lagged\",\"missed\":{n}}}\n"))
                }
                Err(RecvError::Closed) => return Ok(()),
            },
            got = rd.read(&mut dropped) => {
                if got? == 0 {
                    return Ok(());
                }
                continue;
            }
        };
        if send(&mut wr, line.as_bytes(), write_timeout).await? == Sent::TimedOut {
            bump(&counters.subscribers_dropped);
            tracing::info!("control socket: a subscriber stopped reading its events; dropped");
            return Ok(());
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
