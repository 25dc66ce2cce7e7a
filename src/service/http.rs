//! HTTP plumbing that keeps every answer in the documented error format
//! (`{"error": {"field", "message"}}`), including the rejections of axum and hyper:
//! * extractors ([`JsonBody`], [`IdPath`], [`QueryParams`]) whose rejections are [`ApiError`]s
//!   (413 for a body over the limit, 415 for a non-JSON `Content-Type`, 400 for a path or query
//!   string that is not valid UTF-8 or percent-encoding);
//! * [`JsonErrorListener`], a listener whose connections turn hyper's own body-less answers to
//!   unparseable requests (400 bad request line, 414 URI over 65,534 bytes, 431 head too large)
//!   into the same JSON;
//! * [`serve_connections`], the server loop: HTTP/1.1 connections with a header read timeout
//!   (slow-loris clients and idle keep-alive connections are cut off), an idle timeout for
//!   stalled transfers ([`IdleTimeout`]), a cap on open connections, and graceful shutdown;
//!   [`HttpLimits`] holds these settings and the body read timeout that [`JsonBody`] applies.

use std::collections::HashMap;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

use super::api::ApiError;

/// A request body of JSON (`Content-Type` absent, `application/json` or `application/*+json`),
/// at most the router's body limit.
pub struct JsonBody(pub Bytes);

impl<S: Send + Sync> FromRequest<S> for JsonBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<JsonBody, ApiError> {
        if let Some(ct) = req.headers().get(header::CONTENT_TYPE) {
            let ct = ct.to_str().unwrap_or("");
            if !is_json(ct) {
                return Err(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    Some("Content-Type"),
                    format!(
                        "the body must be JSON (Content-Type: application/json), got \"{}\"",
                        ct.chars().take(100).collect::<String>()
                    ),
                ));
            }
        }
        let timeout = req
            .extensions()
            .get::<HttpLimits>()
            .map_or(DEFAULT_BODY_READ_TIMEOUT, |l| l.body_read_timeout);
        let Ok(read) = tokio::time::timeout(timeout, Bytes::from_request(req, state)).await else {
            return Err(ApiError::new(
                StatusCode::REQUEST_TIMEOUT,
                Some("body"),
                format!(
                    "the body was not received within body_read_timeout_seconds ({} s)",
                    timeout.as_secs_f64()
                ),
            ));
        };
        match read {
            Ok(b) => Ok(JsonBody(b)),
            Err(e) if e.status() == StatusCode::PAYLOAD_TOO_LARGE => Err(ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                Some("body"),
                "the body is larger than max_body_bytes (config/README.md)",
            )),
            Err(e) => Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                Some("body"),
                format!("the body could not be read: {}", e.body_text()),
            )),
        }
    }
}

/// The body read timeout when the router was built without [`HttpLimits`] (tests).
const DEFAULT_BODY_READ_TIMEOUT: Duration = Duration::from_secs(30);

/// `application/json`, `application/<anything>+json`, with or without parameters.
fn is_json(content_type: &str) -> bool {
    let essence = content_type
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || essence
            .strip_prefix("application/")
            .is_some_and(|s| s.ends_with("+json"))
}

/// The `{id}` of a route.
pub struct IdPath(pub String);

impl<S: Send + Sync> FromRequestParts<S> for IdPath {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<IdPath, ApiError> {
        Path::<String>::from_request_parts(parts, state)
            .await
            .map(|Path(id)| IdPath(id))
            .map_err(|_| {
                ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Some("id"),
                    "the id in the path is not valid UTF-8 after percent-decoding",
                )
            })
    }
}

/// The query parameters of a request (each name once; the routes say which they take).
pub struct QueryParams(pub HashMap<String, String>);

impl<S: Send + Sync> FromRequestParts<S> for QueryParams {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<QueryParams, ApiError> {
        let pairs = Query::<Vec<(String, String)>>::from_request_parts(parts, state)
            .await
            .map_err(|_| {
                ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Some("query"),
                    "the query string is not valid percent-encoded UTF-8",
                )
            })?;
        let mut out = HashMap::new();
        for (k, v) in pairs.0 {
            if out.contains_key(&k) {
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    Some(&k),
                    format!("the query parameter {k} is given twice"),
                ));
            }
            out.insert(k, v);
        }
        Ok(QueryParams(out))
    }
}

/// The HTTP server's timeouts and limits (settings in config/default.toml). The router
/// carries them as a request extension ([`JsonBody`] reads the body timeout there).
#[derive(Debug, Clone, PartialEq)]
pub struct HttpLimits {
    /// From a connection's start, or the end of its previous response, to the end of the
    /// next request head.
    pub header_read_timeout: Duration,
    /// To receive a request body in full.
    pub body_read_timeout: Duration,
    /// With no request being handled, how long nothing may move on a connection.
    pub idle_timeout: Duration,
    pub max_connections: usize,
    pub max_in_flight_queries: usize,
    pub max_in_flight_changes: usize,
    pub max_body_bytes: usize,
    pub cors_allowed_origins: Vec<String>,
}

impl Default for HttpLimits {
    /// The defaults of config/default.toml.
    fn default() -> HttpLimits {
        HttpLimits {
            header_read_timeout: Duration::from_secs(10),
            body_read_timeout: DEFAULT_BODY_READ_TIMEOUT,
            idle_timeout: Duration::from_secs(60),
            max_connections: 1024,
            max_in_flight_queries: 256,
            max_in_flight_changes: 32,
            max_body_bytes: 4 << 20,
            cors_allowed_origins: Vec::new(),
        }
    }
}

/// Serves `app` on `listener` until `shutdown` completes, then lets open connections finish
/// their requests (idle ones close at once) and returns when all have closed. Each connection
/// is HTTP/1.1 with keep-alive, the header read timeout of `limits`, [`JsonErrors`] and
/// [`IdleTimeout`]; beyond `limits.max_connections` open connections, a new one is answered
/// 503 in the JSON error format and closed.
pub async fn serve_connections(
    listener: tokio::net::TcpListener,
    app: axum::Router,
    limits: HttpLimits,
    shutdown: impl Future<Output = ()>,
) {
    let slots = Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            () = &mut shutdown => break,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            // Out of file descriptors and the like: the listener stays; wait a little.
            Err(e) => {
                tracing::warn!(error = %e, "accepting a connection failed");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        match Arc::clone(&slots).try_acquire_owned() {
            Ok(slot) => {
                let (app, limits, stop) = (app.clone(), limits.clone(), stop_rx.clone());
                tokio::spawn(async move {
                    serve_connection(stream, app, &limits, stop).await;
                    drop(slot);
                });
            }
            Err(_) => {
                tokio::spawn(refuse_connection(stream));
            }
        }
    }
    drop(listener);
    let _ = stop_tx.send(true);
    let all = u32::try_from(limits.max_connections).unwrap_or(u32::MAX);
    let _ = slots.acquire_many(all).await;
}

/// One connection until it closes (or, after `stop` turns true, until its request in flight
/// is answered).
async fn serve_connection(
    stream: tokio::net::TcpStream,
    app: axum::Router,
    limits: &HttpLimits,
    mut stop: tokio::sync::watch::Receiver<bool>,
) {
    let in_flight = Arc::new(AtomicUsize::new(0));
    let io = IdleTimeout::new(
        JsonErrors {
            inner: stream,
            pending: Vec::new(),
        },
        limits.idle_timeout,
        Arc::clone(&in_flight),
    );
    let service =
        hyper::service::service_fn(move |req: axum::http::Request<hyper::body::Incoming>| {
            let app = app.clone();
            let guard = InFlight::enter(Arc::clone(&in_flight));
            async move {
                let response =
                    tower::ServiceExt::oneshot(app, req.map(axum::body::Body::new)).await;
                drop(guard);
                response
            }
        });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(limits.header_read_timeout)
        .keep_alive(true);
    let conn = builder.serve_connection(hyper_util::rt::TokioIo::new(io), service);
    let mut conn = std::pin::pin!(conn.with_upgrades());
    // Until the stop, wait for the connection or the stop; after it, for the connection only
    // (its request in flight is answered, then it closes).
    let mut stopping = *stop.borrow();
    if stopping {
        conn.as_mut().graceful_shutdown();
    }
    let result = loop {
        if stopping {
            break conn.as_mut().await;
        }
        tokio::select! {
            result = conn.as_mut() => break result,
            changed = stop.changed() => {
                stopping = changed.is_err() || *stop.borrow();
                if stopping {
                    conn.as_mut().graceful_shutdown();
                }
            }
        }
    };
    if let Err(e) = result {
        tracing::debug!(error = %e, "connection ended with an error");
    }
}

/// Counts a request being handled on a connection (disarms its [`IdleTimeout`]).
struct InFlight(Arc<AtomicUsize>);

impl InFlight {
    fn enter(count: Arc<AtomicUsize>) -> InFlight {
        count.fetch_add(1, Ordering::SeqCst);
        InFlight(count)
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The answer to a connection over `max_connections`: 503 in the JSON error format, then
/// close (after reading what the client sent for up to a second, so that it sees the answer
/// rather than a reset).
async fn refuse_connection(mut stream: tokio::net::TcpStream) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let body = serde_json::json!({"error": {"field": null, "message":
        "the server has max_connections open connections; retry shortly"}})
    .to_string();
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\nretry-after: 1\r\n\
         content-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        let _ = stream.write_all(answer.as_bytes()).await;
        let _ = stream.shutdown().await;
        let mut sink = [0u8; 4096];
        while matches!(stream.read(&mut sink).await, Ok(n) if n > 0) {}
    })
    .await;
}

/// A connection closed when nothing moves in either direction for `timeout` while no request
/// is being handled on it (`in_flight` is zero): a client that stops reading a response, or
/// one that neither sends nor closes. (Waiting for a request head is bounded by the header
/// read timeout, a request body by the body read timeout.)
pub struct IdleTimeout<T> {
    inner: T,
    timeout: Duration,
    in_flight: Arc<AtomicUsize>,
    deadline: Pin<Box<tokio::time::Sleep>>,
}

impl<T> IdleTimeout<T> {
    pub fn new(inner: T, timeout: Duration, in_flight: Arc<AtomicUsize>) -> IdleTimeout<T> {
        IdleTimeout {
            inner,
            timeout,
            in_flight,
            deadline: Box::pin(tokio::time::sleep(timeout)),
        }
    }

    fn moved(&mut self) {
        let at = tokio::time::Instant::now() + self.timeout;
        self.deadline.as_mut().reset(at);
    }

    /// After the inner stream answered `Pending`: an error once the deadline has passed with
    /// no request in flight.
    fn poll_idle(&mut self, cx: &mut Context<'_>) -> Poll<io::Error> {
        if self.in_flight.load(Ordering::SeqCst) > 0 {
            self.moved();
            return Poll::Pending;
        }
        match self.deadline.as_mut().poll(cx) {
            Poll::Ready(()) => Poll::Ready(io::Error::new(
                io::ErrorKind::TimedOut,
                "idle_timeout_seconds passed with nothing sent or received",
            )),
            Poll::Pending => Poll::Pending,
        }
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for IdleTimeout<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        match Pin::new(&mut self.inner).poll_read(cx, buf) {
            Poll::Ready(r) => {
                if buf.filled().len() > before {
                    self.moved();
                }
                Poll::Ready(r)
            }
            Poll::Pending => self.poll_idle(cx).map(Err),
        }
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for IdleTimeout<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        match Pin::new(&mut self.inner).poll_write(cx, buf) {
            Poll::Ready(r) => {
                if matches!(r, Ok(n) if n > 0) {
                    self.moved();
                }
                Poll::Ready(r)
            }
            Poll::Pending => self.poll_idle(cx).map(Err),
        }
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match Pin::new(&mut self.inner).poll_flush(cx) {
            Poll::Pending => self.poll_idle(cx).map(Err),
            ready => ready,
        }
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// A connection that rewrites the body-less response hyper writes for a request it cannot
/// parse (its head starts a write and carries `content-length: 0`; the connection closes after
/// it) into a JSON error. The service's own error responses always have a body, so nothing else
/// matches.
pub struct JsonErrors<T> {
    inner: T,
    /// Replacement bytes not yet written.
    pending: Vec<u8>,
}

/// The JSON response replacing hyper's automatic answer of `status`, if it is one.
fn replacement(head: &[u8]) -> Option<Vec<u8>> {
    let text = std::str::from_utf8(head).ok()?;
    let lower = text.to_ascii_lowercase();
    if !lower.contains("\r\ncontent-length: 0\r\n") || !text.ends_with("\r\n\r\n") {
        return None;
    }
    let (status, message) = match text.get(..13)? {
        "HTTP/1.1 400 " | "HTTP/1.0 400 " => (
            400,
            "the request could not be parsed (request line or headers are not valid HTTP/1.1)",
        ),
        "HTTP/1.1 414 " | "HTTP/1.0 414 " => (
            414,
            "the request URI is longer than 65,534 bytes; send large inputs in a POST body",
        ),
        "HTTP/1.1 431 " | "HTTP/1.0 431 " => {
            (431, "the request line and headers are too large together")
        }
        _ => return None,
    };
    let reason = StatusCode::from_u16(status)
        .ok()?
        .canonical_reason()
        .unwrap_or("");
    let body = serde_json::json!({"error": {"field": null, "message": message}}).to_string();
    Some(
        format!(
            "HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
            body.len()
        )
        .into_bytes(),
    )
}

impl<T: AsyncWrite + Unpin> JsonErrors<T> {
    /// Writes what is pending; ready when nothing is.
    fn poll_pending(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        while !self.pending.is_empty() {
            let n = std::task::ready!(Pin::new(&mut self.inner).poll_write(cx, &self.pending))?;
            if n == 0 {
                return Poll::Ready(Err(io::ErrorKind::WriteZero.into()));
            }
            self.pending.drain(..n);
        }
        Poll::Ready(Ok(()))
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for JsonErrors<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for JsonErrors<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        std::task::ready!(self.poll_pending(cx))?;
        // Hyper's automatic answers are a head of about 100 bytes written at once.
        if buf.len() < 512
            && buf.starts_with(b"HTTP/1.")
            && let Some(r) = replacement(buf)
        {
            self.pending = r;
            // The replacement is written before anything else (flush and shutdown drain it).
            let _ = self.poll_pending(cx)?;
            return Poll::Ready(Ok(buf.len()));
        }
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        std::task::ready!(self.poll_pending(cx))?;
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        std::task::ready!(self.poll_pending(cx))?;
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    // Not vectored: hyper then flattens each response head into one buffer, which is what
    // `poll_write` inspects.
    fn is_write_vectored(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_content_types() {
        for ok in [
            "application/json",
            "application/json; charset=utf-8",
            "Application/JSON",
            "application/problem+json",
        ] {
            assert!(is_json(ok), "{ok}");
        }
        for bad in [
            "text/plain",
            "application/x-www-form-urlencoded",
            "multipart/form-data; boundary=x",
            "",
            "application/jsonx",
        ] {
            assert!(!is_json(bad), "{bad}");
        }
    }

    #[test]
    fn only_hyper_automatic_answers_are_replaced() {
        let head = b"HTTP/1.1 414 URI Too Long\r\ncontent-length: 0\r\ndate: Sun, 20 Dec 2026 15:00:00 GMT\r\n\r\n";
        let r = String::from_utf8(replacement(head).unwrap()).unwrap();
        assert!(r.starts_with("HTTP/1.1 414 URI Too Long\r\n"), "{r}");
        let body = r.split("\r\n\r\n").nth(1).unwrap();
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert!(v["error"]["message"].as_str().unwrap().contains("65,534"));
        assert!(r.contains(&format!("content-length: {}\r\n", body.len())));
        // A response of the service (with a body) and other statuses stay as they are.
        assert!(replacement(b"HTTP/1.1 400 Bad Request\r\ncontent-length: 80\r\n\r\n").is_none());
        assert!(replacement(b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n").is_none());
        assert!(
            replacement(
                b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\n\r\n"
            )
            .is_some()
        );
    }
}
