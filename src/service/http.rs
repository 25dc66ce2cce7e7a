//! HTTP plumbing that keeps every answer in the documented error format
//! (`{"error": {"field", "message"}}`), including the rejections of axum and hyper:
//! * extractors ([`JsonBody`], [`IdPath`], [`QueryParams`]) whose rejections are [`ApiError`]s
//!   (413 for a body over the limit, 415 for a non-JSON `Content-Type`, 400 for a path or query
//!   string that is not valid UTF-8 or percent-encoding);
//! * [`JsonErrorListener`], a listener whose connections turn hyper's own body-less answers to
//!   unparseable requests (400 bad request line, 414 URI over 65,534 bytes, 431 head too large)
//!   into the same JSON.

use std::collections::HashMap;
use std::io;
use std::pin::Pin;
use std::task::{Context, Poll};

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
        match Bytes::from_request(req, state).await {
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

/// A TCP listener whose connections answer hyper's parse errors with the JSON error format
/// (see [`JsonErrors`]).
pub struct JsonErrorListener(pub tokio::net::TcpListener);

impl axum::serve::Listener for JsonErrorListener {
    type Io = JsonErrors<tokio::net::TcpStream>;
    type Addr = std::net::SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        let (io, addr) = axum::serve::Listener::accept(&mut self.0).await;
        (
            JsonErrors {
                inner: io,
                pending: Vec::new(),
            },
            addr,
        )
    }

    fn local_addr(&self) -> io::Result<Self::Addr> {
        self.0.local_addr()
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
