//! The accept loop and one connection: access check, bounded line reads with an idle timeout,
//! one response per request, and the event stream after `subscribe`.

use std::cell::Cell;
use std::rc::Rc;

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixListener;
use tokio::net::UnixStream;
use tokio::sync::broadcast::error::RecvError;

use super::access::{self, Peer};
use super::backend::Backend;
use super::handler::{self, Ctx};
use super::protocol::{self, ErrorCode, ProtoError, Request};
use crate::config::socket::SocketConfig;

enum Read {
    Line,
    TooLarge,
    Eof,
}

/// Reads one line (without its newline) into `buf`, refusing more than `max` bytes.
async fn read_line<R: AsyncBufReadExt + Unpin>(
    r: &mut R,
    buf: &mut Vec<u8>,
    max: usize,
) -> std::io::Result<Read> {
    buf.clear();
    loop {
        let avail = r.fill_buf().await?;
        if avail.is_empty() {
            return Ok(Read::Eof);
        }
        if let Some(i) = avail.iter().position(|&b| b == b'\n') {
            let fits = buf.len() + i <= max;
            if fits {
                buf.extend_from_slice(&avail[..i]);
            }
            r.consume(i + 1);
            return Ok(if fits { Read::Line } else { Read::TooLarge });
        }
        let n = avail.len();
        if buf.len() + n > max {
            return Ok(Read::TooLarge);
        }
        buf.extend_from_slice(avail);
        r.consume(n);
    }
}

pub async fn accept_loop<B: Backend + 'static>(
    listener: UnixListener,
    cfg: Rc<SocketConfig>,
    ctx: Rc<Ctx<B>>,
) {
    let open = Rc::new(Cell::new(0usize));
    loop {
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            Err(e) => {
                tracing::warn!(error = %e, "control socket: accept failed");
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
        };
        if open.get() >= cfg.max_connections {
            let e = ProtoError::new(
                ErrorCode::TooManyConnections,
                format!("at most {} connections", cfg.max_connections),
            );
            tokio::task::spawn_local(refuse(stream, e));
            continue;
        }
        open.set(open.get() + 1);
        let (cfg, ctx, open) = (cfg.clone(), ctx.clone(), open.clone());
        tokio::task::spawn_local(async move {
            if let Err(e) = connection(stream, &cfg, &ctx).await {
                tracing::debug!(error = %e, "control socket: connection ended with an error");
            }
            open.set(open.get() - 1);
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
) -> std::io::Result<()> {
    let peer = Peer::from_stream(&stream)?;
    let Some(role) = access::role(cfg, &peer) else {
        tracing::warn!(target: "filmcd::audit", peer_uid = peer.uid, peer_gid = peer.gid, peer_pid = peer.pid,
            "control socket: connection refused, peer is neither viewer nor operator");
        let e = ProtoError::new(
            ErrorCode::Unauthorised,
            format!("uid {} may not use this socket", peer.uid),
        );
        refuse(stream, e).await;
        return Ok(());
    };
    let (rd, mut wr) = stream.into_split();
    let mut rd = BufReader::new(rd);
    let mut buf = Vec::with_capacity(1024);
    loop {
        let read = match tokio::time::timeout(
            cfg.idle_timeout,
            read_line(&mut rd, &mut buf, cfg.max_request_bytes),
        )
        .await
        {
            Ok(r) => r?,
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
        match read {
            Read::Eof => return Ok(()),
            Read::TooLarge => {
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
            Read::Line => {}
        }
        if buf.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let (id, parsed) = protocol::parse(&buf);
        let (reply, subscribe) = match parsed {
            Err(e) => (protocol::error_line(id, &e), false),
            Ok(req) => {
                let sub = matches!(req, Request::Subscribe);
                match handler::handle(ctx, &peer, role, req).await {
                    Ok(v) => (protocol::ok_line(id, v), sub),
                    Err(e) => (protocol::error_line(id, &e), false),
                }
            }
        };
        if subscribe {
            // Subscribe to the stream before answering, so no event between the two is lost.
            let rx = ctx.line.borrow().events.subscribe();
            wr.write_all(reply.as_bytes()).await?;
            return stream_events(rd, wr, rx).await;
        }
        wr.write_all(reply.as_bytes()).await?;
    }
}

/// Sends events until the client closes; input after `subscribe` is read and dropped.
async fn stream_events<R: AsyncBufReadExt + Unpin, W: AsyncWriteExt + Unpin>(
    mut rd: R,
    mut wr: W,
    mut rx: tokio::sync::broadcast::Receiver<std::sync::Arc<str>>,
) -> std::io::Result<()> {
    loop {
        tokio::select! {
            ev = rx.recv() => match ev {
                Ok(line) => wr.write_all(line.as_bytes()).await?,
                Err(RecvError::Lagged(n)) => {
                    wr.write_all(format!("{{\"event\":\"lagged\",\"missed\":{n}}}\n").as_bytes()).await?
                }
                Err(RecvError::Closed) => return Ok(()),
            },
            got = rd.fill_buf() => {
                let n = got?.len();
                if n == 0 {
                    return Ok(());
                }
                rd.consume(n);
            }
        }
    }
}
