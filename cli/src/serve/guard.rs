//! The HTTP guard: everything a request passes before an API handler sees it.
//!
//! - **The front** ([`Front`]): the public TCP port is ours. tiny_http 0.12 sets no socket
//!   timeouts and accepts its connections itself, so it listens on a private Unix socket instead
//!   and each TCP connection is relayed to it. The relay gives every connection a write timeout
//!   and a deadline per request: the head (at most [`MAX_HEAD`] bytes) and the body (at most
//!   [`MAX_BODY`], by `Content-Length`) must arrive whole within [`ServeConfig::timeout`], else
//!   the client gets 408 and the connection is closed. Only complete requests reach tiny_http,
//!   so its worker threads never wait for a client: a stalled or trickling upload holds its own
//!   connection only, and at most [`MAX_CONNECTIONS`] are open at once (then 503).
//! - **The checks** ([`check`]): exactly one `Host` header, naming our address; an `Origin`, if
//!   any, ours; no `Sec-Fetch-Site` other than `same-origin` / `none` (DNS rebinding and
//!   cross-site requests get 403).
//! - **The body** ([`body`]): JSON only (415), at most [`MAX_BODY`] (413).
//! - **The answer** ([`answer`]): each request runs under `catch_unwind`, so that a bug or a
//!   damaged file answers that one request with an error instead of stopping the server, and
//!   every answer carries the security headers.

use super::{ApiError, ApiResult, MAX_BODY, Reply, State, err};
use serde_json::{Value, json};
use std::io::{Cursor, ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The largest request head (request line and headers).
pub const MAX_HEAD: usize = 64 << 10;
/// The most connections open at once.
pub const MAX_CONNECTIONS: usize = 64;

/// The public listener relaying complete requests to tiny_http's Unix socket.
pub(super) struct Front {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Front {
    /// Accept connections on `listener` (in a thread) and relay them to `backend`.
    pub(super) fn start(
        listener: TcpListener,
        backend: PathBuf,
        timeout: Duration,
    ) -> std::io::Result<Self> {
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let open = Arc::new(AtomicUsize::new(0));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("fluidrec-serve-accept".into())
            .spawn(move || {
                for client in listener.incoming() {
                    if flag.load(Ordering::SeqCst) {
                        break;
                    }
                    let Ok(client) = client else { continue };
                    let _ = client.set_write_timeout(Some(timeout));
                    if open.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                        open.fetch_sub(1, Ordering::SeqCst);
                        reject(&client, 503, "too many connections; try again");
                        continue;
                    }
                    let (count, backend) = (open.clone(), backend.clone());
                    let spawned = std::thread::Builder::new()
                        .name("fluidrec-serve-conn".into())
                        .spawn(move || {
                            relay(client, &backend, timeout);
                            count.fetch_sub(1, Ordering::SeqCst);
                        });
                    if spawned.is_err() {
                        // The connection was closed with the closure.
                        open.fetch_sub(1, Ordering::SeqCst);
                    }
                }
            })?;
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
        })
    }

    /// Stop accepting (open connections end at their deadline).
    pub(super) fn stop(&mut self) {
        if self.thread.is_none() {
            return;
        }
        self.stop.store(true, Ordering::SeqCst);
        // Wake the blocking accept.
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_secs(1));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Front {
    fn drop(&mut self) {
        self.stop();
    }
}

/// How reading the next request ended.
enum Next {
    /// A complete request of this many bytes is at the start of the buffer.
    Request(usize),
    /// The client closed the connection (or went idle) between requests.
    Closed,
    /// Refuse with this status and message, then close.
    Refuse(u16, String),
}

/// Relay one client connection: complete requests to tiny_http, its answers back.
fn relay(client: TcpStream, backend: &std::path::Path, timeout: Duration) {
    let Ok(up) = UnixStream::connect(backend) else {
        reject(&client, 503, "the server is shutting down");
        return;
    };
    let (Ok(mut answers), Ok(mut back)) = (up.try_clone(), client.try_clone()) else {
        return;
    };
    let pump = std::thread::Builder::new()
        .name("fluidrec-serve-answers".into())
        .spawn(move || {
            // Each write to the client is bounded by its write timeout.
            let _ = std::io::copy(&mut answers, &mut back);
            let _ = back.shutdown(Shutdown::Both);
            let _ = answers.shutdown(Shutdown::Both);
        });
    let mut buf = Vec::new();
    loop {
        match next_request(&client, &mut buf, timeout) {
            Next::Request(n) => {
                if (&up).write_all(&buf[..n]).is_err() {
                    break;
                }
                buf.drain(..n);
            }
            Next::Closed => {
                // Let tiny_http finish the answers it has; it then closes its side.
                let _ = up.shutdown(Shutdown::Write);
                if let Ok(pump) = pump {
                    let _ = pump.join();
                }
                return;
            }
            Next::Refuse(status, message) => {
                reject(&client, status, &message);
                break;
            }
        }
    }
    let _ = up.shutdown(Shutdown::Both);
    let _ = client.shutdown(Shutdown::Both);
    if let Ok(pump) = pump {
        let _ = pump.join();
    }
}

/// Read until `buf` starts with one complete request, within `timeout`.
fn next_request(client: &TcpStream, buf: &mut Vec<u8>, timeout: Duration) -> Next {
    let deadline = Instant::now() + timeout;
    let timed_out = |buf: &[u8]| {
        if buf.is_empty() {
            Next::Closed
        } else {
            Next::Refuse(
                408,
                format!(
                    "the request did not arrive within {} s",
                    timeout.as_secs_f64()
                ),
            )
        }
    };
    let head = loop {
        if let Some(k) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break k + 4;
        }
        if buf.len() > MAX_HEAD {
            return Next::Refuse(
                431,
                format!("the request head is larger than {MAX_HEAD} bytes"),
            );
        }
        match read_more(client, buf, deadline) {
            Ok(0) => return Next::Closed,
            Ok(_) => {}
            Err(e) if is_timeout(&e) => return timed_out(buf),
            Err(_) => return Next::Closed,
        }
    };
    let (length, expect) = match framing(&buf[..head]) {
        Ok(f) => f,
        Err((status, message)) => return Next::Refuse(status, message),
    };
    if expect && length > 0 && buf.len() == head {
        let _ = (&*client).write_all(b"HTTP/1.1 100 Continue\r\n\r\n");
    }
    // A body over the limit is read (a bounded amount, within the deadline) so that the client
    // gets the answer instead of a reset.
    let (want, refuse) = if length > MAX_BODY {
        (head + length.min(4 * MAX_BODY), true)
    } else {
        (head + length, false)
    };
    while buf.len() < want {
        match read_more(client, buf, deadline) {
            Ok(0) => return Next::Closed,
            Ok(_) => {}
            Err(e) if is_timeout(&e) => return timed_out(buf),
            Err(_) => return Next::Closed,
        }
    }
    if refuse {
        return Next::Refuse(413, format!("the body is larger than {MAX_BODY} bytes"));
    }
    Next::Request(want)
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

/// One read into `buf`, waiting at most until `deadline`.
fn read_more(client: &TcpStream, buf: &mut Vec<u8>, deadline: Instant) -> std::io::Result<usize> {
    let left = deadline.saturating_duration_since(Instant::now());
    if left.is_zero() {
        return Err(ErrorKind::TimedOut.into());
    }
    client.set_read_timeout(Some(left))?;
    let mut chunk = [0u8; 16 << 10];
    let n = (&*client).read(&mut chunk)?;
    buf.extend_from_slice(&chunk[..n]);
    Ok(n)
}

/// The body length of a request head, and whether it asks for `100 Continue`.
fn framing(head: &[u8]) -> Result<(usize, bool), (u16, String)> {
    let text = String::from_utf8_lossy(head);
    let (mut length, mut expect) = (None, false);
    for line in text.split("\r\n").skip(1) {
        let Some((name, value)) = line.split_once(':') else {
            continue;
        };
        let (name, value) = (name.trim(), value.trim());
        if name.eq_ignore_ascii_case("transfer-encoding") {
            return Err((
                411,
                "send the body with a Content-Length (no Transfer-Encoding)".into(),
            ));
        } else if name.eq_ignore_ascii_case("content-length") {
            let n: usize = value
                .parse()
                .ok()
                .filter(|_| value.bytes().all(|b| b.is_ascii_digit()))
                .ok_or_else(|| (400, format!("bad Content-Length `{value}`")))?;
            if length.is_some_and(|l| l != n) {
                return Err((400, "conflicting Content-Length headers".into()));
            }
            length = Some(n);
        } else if name.eq_ignore_ascii_case("expect") {
            expect = value.eq_ignore_ascii_case("100-continue");
        }
    }
    Ok((length.unwrap_or(0), expect))
}

/// Answer `status` with a JSON error and close.
fn reject(client: &TcpStream, status: u16, message: &str) {
    let body = json!({ "error": message, "status": status }).to_string();
    let reason = match status {
        408 => "Request Timeout",
        411 => "Length Required",
        413 => "Content Too Large",
        431 => "Request Header Fields Too Large",
        503 => "Service Unavailable",
        _ => "Bad Request",
    };
    let head = format!(
        "HTTP/1.1 {status} {reason}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = (&*client).write_all(head.as_bytes());
    let _ = (&*client).write_all(body.as_bytes());
    let _ = client.shutdown(Shutdown::Write);
}

/// A request header (the first of that name).
pub(super) fn header<'a>(request: &'a tiny_http::Request, name: &str) -> Option<&'a str> {
    request
        .headers()
        .iter()
        .find(|h| h.field.as_str().as_str().eq_ignore_ascii_case(name))
        .map(|h| h.value.as_str())
}

/// DNS rebinding and cross-site requests: the Host must be ours (and given once), an Origin
/// (browsers send one with every POST and cross-origin fetch) must be ours, and a browser must
/// not mark the request as coming from another site.
pub(super) fn check(state: &State, request: &tiny_http::Request) -> Result<(), ApiError> {
    let hosts = request
        .headers()
        .iter()
        .filter(|h| h.field.equiv("Host"))
        .count();
    if hosts > 1 {
        return Err(err(400, format!("{hosts} Host headers: send exactly one")));
    }
    let host = header(request, "Host").ok_or_else(|| err(403, "missing Host header"))?;
    if !state.hosts.iter().any(|h| h.eq_ignore_ascii_case(host)) {
        return Err(err(
            403,
            format!(
                "foreign Host `{host}`: this server answers only to {}",
                state.hosts[0]
            ),
        ));
    }
    if let Some(origin) = header(request, "Origin")
        && !state.origins.iter().any(|o| o.eq_ignore_ascii_case(origin))
    {
        return Err(err(403, format!("foreign Origin `{origin}`")));
    }
    if let Some(site) = header(request, "Sec-Fetch-Site")
        && !(site.eq_ignore_ascii_case("same-origin") || site.eq_ignore_ascii_case("none"))
    {
        return Err(err(
            403,
            format!("cross-origin request (Sec-Fetch-Site: {site})"),
        ));
    }
    Ok(())
}

/// The JSON body of a POST (the front already holds it whole and within [`MAX_BODY`]).
pub(super) fn body(request: &mut tiny_http::Request) -> Result<Value, ApiError> {
    let ct = header(request, "Content-Type").unwrap_or("");
    let mime = ct.split(';').next().unwrap_or("").trim();
    if !mime.eq_ignore_ascii_case("application/json") {
        return Err(err(
            415,
            format!("the body must be application/json (got `{ct}`)"),
        ));
    }
    if request.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(err(
            413,
            format!("the body is larger than {MAX_BODY} bytes"),
        ));
    }
    let mut bytes = Vec::new();
    request
        .as_reader()
        .take(MAX_BODY as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(400, format!("cannot read the body: {e}")))?;
    if bytes.len() > MAX_BODY {
        return Err(err(
            413,
            format!("the body is larger than {MAX_BODY} bytes"),
        ));
    }
    serde_json::from_slice(&bytes).map_err(|e| err(400, format!("the body is not JSON: {e}")))
}

/// The handler behind the guard: the request (checked by nothing yet) and the frame whose id
/// buffer to render after the answer.
pub(super) type Handler =
    fn(&State, &mut tiny_http::Request, &mut Option<(usize, usize)>) -> ApiResult;

/// Answer one request: hand it to `route` (a panic becomes a 500 for this request only) and
/// send the answer with the security headers.
pub(super) fn answer(state: &State, mut request: tiny_http::Request, route: Handler) {
    let mut warm = None;
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        route(state, &mut request, &mut warm)
    }))
    .unwrap_or_else(|_| Err(err(500, "internal error (a bug: the handler panicked)")));
    let is_html = matches!(&outcome, Ok(Reply::Bytes(t, _)) if t.starts_with("text/html"));
    let (status, content_type, body) = match outcome {
        Ok(Reply::Json(v)) => (200, "application/json", v.to_string().into_bytes()),
        Ok(Reply::Created(v)) => (201, "application/json", v.to_string().into_bytes()),
        Ok(Reply::Bytes(t, b)) => (200, t, b),
        Err(e) => (
            e.status,
            "application/json",
            json!({ "error": e.message, "status": e.status })
                .to_string()
                .into_bytes(),
        ),
    };
    let len = body.len();
    let mut response = tiny_http::Response::new(
        tiny_http::StatusCode(status),
        vec![],
        Cursor::new(body),
        Some(len),
        None,
    )
    .with_chunked_threshold(usize::MAX);
    let mut headers = vec![
        ("Content-Type", content_type),
        ("Cache-Control", "no-store"),
        ("X-Content-Type-Options", "nosniff"),
        ("X-Frame-Options", "DENY"),
        ("Referrer-Policy", "no-referrer"),
        ("Cross-Origin-Resource-Policy", "same-origin"),
    ];
    if is_html {
        headers.push((
            "Content-Security-Policy",
            "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; \
             connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
        ));
    }
    if status == 405 {
        headers.push(("Allow", "GET, POST"));
    }
    for (k, v) in headers {
        if let Ok(h) = tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()) {
            response.add_header(h);
        }
    }
    let _ = request.respond(response);
    // A page that fetched a frame will click on it next: render its id buffer now, so that
    // the first click is as fast as the others.
    if let Some((s, f)) = warm {
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| state.id_buffer(s, f)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_reads_the_length_and_refuses_ambiguity() {
        let f = |h: &str| framing(h.as_bytes());
        assert_eq!(f("GET / HTTP/1.1\r\nHost: a\r\n\r\n"), Ok((0, false)));
        assert_eq!(
            f("POST / HTTP/1.1\r\ncontent-length: 12\r\nExpect: 100-continue\r\n\r\n"),
            Ok((12, true))
        );
        assert_eq!(
            f("POST / HTTP/1.1\r\nContent-Length: 3\r\nContent-Length: 3\r\n\r\n"),
            Ok((3, false))
        );
        for bad in [
            "POST / HTTP/1.1\r\nContent-Length: 3\r\nContent-Length: 4\r\n\r\n",
            "POST / HTTP/1.1\r\nContent-Length: +3\r\n\r\n",
            "POST / HTTP/1.1\r\nContent-Length: 99999999999999999999999\r\n\r\n",
        ] {
            assert_eq!(f(bad).unwrap_err().0, 400, "{bad}");
        }
        let chunked = "POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n";
        assert_eq!(f(chunked).unwrap_err().0, 411);
    }
}
