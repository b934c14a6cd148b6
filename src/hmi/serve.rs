//! The accept loop: our own, on hyper, so that the connection cap and the header read timeout
//! are ours (a client that connects and says nothing is dropped, and a flood of such clients
//! cannot take more than `max_connections`), with TLS in front when configured.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::ConnectInfo;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_rustls::TlsAcceptor;
use tokio_rustls::rustls;
use tower::ServiceExt;

use crate::config::hmi::TlsFiles;

#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("{file}: {reason}")]
    File { file: String, reason: String },
    #[error("TLS configuration: {0}")]
    Config(String),
}

fn file_err(p: &Path, e: impl std::fmt::Display) -> TlsError {
    TlsError::File {
        file: p.display().to_string(),
        reason: e.to_string(),
    }
}

/// The TLS acceptor for the configured certificate chain and key (PEM files).
pub fn acceptor(files: &TlsFiles) -> Result<TlsAcceptor, TlsError> {
    use rustls_pki_types::pem::PemObject;
    use rustls_pki_types::{CertificateDer, PrivateKeyDer};
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(&files.cert)
        .map_err(|e| file_err(&files.cert, e))?
        .collect::<Result<_, _>>()
        .map_err(|e| file_err(&files.cert, e))?;
    if certs.is_empty() {
        return Err(file_err(&files.cert, "no certificate in the file"));
    }
    let key = PrivateKeyDer::from_pem_file(&files.key).map_err(|e| file_err(&files.key, e))?;
    // ring, not aws-lc-rs: no cmake/C++ toolchain on the line host. rustls marks ring's provider
    // deprecated for lacking post-quantum key exchange, which a plant-network HMI can live
    // without today; revisit when aws-lc-rs builds are acceptable here.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let cfg = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| TlsError::Config(e.to_string()))?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| TlsError::Config(e.to_string()))?;
    Ok(TlsAcceptor::from(Arc::new(cfg)))
}

pub struct Limits {
    pub max_connections: usize,
    pub header_timeout: Duration,
}

/// Serves `app` on `listener` until the task is dropped.
pub async fn accept_loop(
    listener: TcpListener,
    app: Router,
    tls: Option<TlsAcceptor>,
    limits: Limits,
) {
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    loop {
        let (stream, remote) = match listener.accept().await {
            Ok(x) => x,
            Err(e) => {
                tracing::warn!(error = %e, "hmi: accept failed");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        // Over the cap the connection is closed at once: it never waits for a slot.
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            tracing::debug!(%remote, "hmi: connection limit reached; closing");
            drop(stream);
            continue;
        };
        let _ = stream.set_nodelay(true);
        let (app, tls) = (app.clone(), tls.clone());
        let timeout = limits.header_timeout;
        tokio::spawn(async move {
            let _slot = slot;
            match tls {
                None => connection(TokioIo::new(stream), app, remote, timeout).await,
                Some(acc) => match tokio::time::timeout(timeout, acc.accept(stream)).await {
                    Ok(Ok(s)) => connection(TokioIo::new(s), app, remote, timeout).await,
                    Ok(Err(e)) => tracing::debug!(%remote, error = %e, "hmi: TLS handshake failed"),
                    Err(_) => tracing::debug!(%remote, "hmi: TLS handshake timed out"),
                },
            }
        });
    }
}

async fn connection<I>(io: I, app: Router, remote: SocketAddr, header_timeout: Duration)
where
    I: hyper::rt::Read + hyper::rt::Write + Unpin + Send + 'static,
{
    let svc = hyper::service::service_fn(move |mut req: hyper::Request<Incoming>| {
        req.extensions_mut().insert(ConnectInfo(remote));
        let app = app.clone();
        async move { Ok::<_, Infallible>(app.oneshot(req).await.never_fails()) }
    });
    let conn = hyper::server::conn::http1::Builder::new()
        .timer(TokioTimer::new())
        .header_read_timeout(header_timeout)
        .serve_connection(io, svc);
    if let Err(e) = conn.await {
        tracing::debug!(%remote, error = %e, "hmi: connection ended with an error");
    }
}

/// `Result<T, Infallible>` → `T`.
trait IntoOk<T> {
    fn never_fails(self) -> T;
}

impl<T> IntoOk<T> for Result<T, Infallible> {
    fn never_fails(self) -> T {
        match self {
            Ok(t) => t,
            Err(never) => match never {},
        }
    }
}
