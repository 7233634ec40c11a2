//! A small HTTP/1.1 server for the page, the API, `/metrics` and `/health`.
//!
//! Hand-written on tokio (already the daemon's) rather than a framework: the server answers a
//! handful of GET routes and one server-sent-events stream, so a request head parser, a
//! response writer and a stream loop are all it needs, and it adds no crate to the build.
//!
//! - Its own OS thread and current-thread runtime: nothing it does runs on the daemon's
//!   network thread, and it reads the daemon only through [`LiveSource`], whose calls return
//!   copies at once. It never commands the platform: every route is a GET (or HEAD).
//! - One request per connection (`Connection: close`); the head must arrive within
//!   [`HttpConfig::request_timeout`] and fit in [`MAX_HEAD`] bytes (408, 431 otherwise).
//! - At most [`HttpConfig::max_connections`] connections at once, and
//!   [`HttpConfig::max_connections_per_source`] from one source address; a newcomer past
//!   either bound takes the place of the oldest connection that has not sent its request head
//!   yet (of its own source first), so idle or slow connections never keep `/health` out
//!   (`super::table`); when there is none, a 503 with `Retry-After` is written without
//!   waiting, and the connection closed. At most [`HttpConfig::max_streams`] live streams, and
//!   [`HttpConfig::max_streams_per_source`] from one source (503 with `Retry-After` and a line
//!   saying why).
//! - `GET /api/stream?hz=N`: server-sent events, one `data:` line of JSON ([`LiveMessage`])
//!   per period when the frame or the events changed, a `: keep-alive` comment every second
//!   otherwise. Each write must complete within [`HttpConfig::write_timeout`]: a client that
//!   stops reading (its window and the small send buffer, [`STREAM_SNDBUF`], full) or vanished
//!   is dropped, and nothing queues for it: every message is the latest sample.
//! - `GET /api/history`: the frames the daemon sampled before now (10 Hz, the last 60 s), which
//!   a page just opened draws at once before its stream adds to them.

use std::borrow::Cow;
use std::io;
use std::io::Write;
use std::net::{SocketAddr, TcpListener as StdListener};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Notify;

use vmp_protocol::sources::Source;

use super::table::{Refused, Table, Ticket};
use super::{page, LiveMessage, Recording};
use crate::telemetry::metrics::{Exposition, Kind, CONTENT_TYPE as METRICS_TYPE};
use crate::telemetry::{Health, LiveSource};

/// Largest request head (request line and headers), bytes.
pub const MAX_HEAD: usize = 8192;
/// Kernel send buffer of a stream connection, bytes: what a stalled client can hold.
pub const STREAM_SNDBUF: i32 = 32 * 1024;
/// Events sent at most per stream message (the newest; the rest are counted as skipped).
pub const MAX_EVENTS_PER_MESSAGE: usize = 64;

/// Limits and timeouts of the HTTP side.
#[derive(Clone, Debug, PartialEq)]
pub struct HttpConfig {
    /// Live streams (pages) at once.
    pub max_streams: usize,
    /// Live streams from one source address (an IPv4 address, an IPv6 /64).
    pub max_streams_per_source: usize,
    /// Connections at once, streams included.
    pub max_connections: usize,
    /// Connections from one source address, streams included.
    pub max_connections_per_source: usize,
    /// Time for a client to send its request head.
    pub request_timeout: Duration,
    /// Time for one write to a client to complete.
    pub write_timeout: Duration,
    /// Highest stream rate a page may ask for, Hz.
    pub max_rate_hz: f64,
}

impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            max_streams: 8,
            max_streams_per_source: 4,
            max_connections: 64,
            max_connections_per_source: 16,
            request_timeout: Duration::from_secs(5),
            write_timeout: Duration::from_secs(2),
            max_rate_hz: 100.0,
        }
    }
}

/// What the server serves.
#[derive(Clone)]
pub enum Content {
    /// A running daemon.
    Live(Arc<dyn LiveSource>),
    /// A recording (`vmp view`).
    Replay(Arc<Recording>),
}

/// The HTTP side's own counters (also in `/metrics` as `vmp_http_*`).
#[derive(Debug, Default)]
pub struct HttpStats {
    pub requests: AtomicU64,
    pub not_found: AtomicU64,
    pub bad_requests: AtomicU64,
    pub connections_refused: AtomicU64,
    /// Connections without a request head closed to make room for a newcomer.
    pub connections_evicted: AtomicU64,
    pub streams_refused: AtomicU64,
    pub streams_active: AtomicUsize,
    pub streams_started: AtomicU64,
    /// Streams ended because a write failed or timed out (a slow or vanished client).
    pub streams_dropped: AtomicU64,
    pub stream_messages: AtomicU64,
    pub events_skipped: AtomicU64,
    pub accept_errors: AtomicU64,
    /// Connections open now.
    pub connections: AtomicUsize,
}

impl HttpStats {
    pub(crate) fn inc(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }
    pub fn get(c: &AtomicU64) -> u64 {
        c.load(Ordering::Relaxed)
    }
    /// Append the `vmp_http_*` metrics.
    pub fn write_metrics(&self, e: &mut Exposition) {
        let counters: [(&str, &str, &AtomicU64); 11] = [
            (
                "vmp_http_requests_total",
                "HTTP requests read.",
                &self.requests,
            ),
            (
                "vmp_http_not_found_total",
                "Requests for an unknown path.",
                &self.not_found,
            ),
            (
                "vmp_http_bad_requests_total",
                "Malformed, oversized or timed-out requests and refused methods.",
                &self.bad_requests,
            ),
            (
                "vmp_http_connections_refused_total",
                "Connections refused with 503: too many at once, in all or from one source.",
                &self.connections_refused,
            ),
            (
                "vmp_http_connections_evicted_total",
                "Connections that sent no request head, closed to make room for a newcomer.",
                &self.connections_evicted,
            ),
            (
                "vmp_http_streams_refused_total",
                "Live streams refused with 503: too many live clients, in all or from one source.",
                &self.streams_refused,
            ),
            (
                "vmp_http_streams_total",
                "Live streams started.",
                &self.streams_started,
            ),
            (
                "vmp_http_streams_dropped_total",
                "Live streams dropped: a write failed or did not complete in time.",
                &self.streams_dropped,
            ),
            (
                "vmp_http_stream_messages_total",
                "Live stream messages sent.",
                &self.stream_messages,
            ),
            (
                "vmp_http_events_skipped_total",
                "Events not sent: more than a stream message holds arrived in one period.",
                &self.events_skipped,
            ),
            (
                "vmp_http_accept_errors_total",
                "Failed accepts (out of descriptors, a reset before accept).",
                &self.accept_errors,
            ),
        ];
        for (name, help, c) in counters {
            e.single(name, help, Kind::Counter, Self::get(c) as f64);
        }
        e.single(
            "vmp_http_streams_active",
            "Live streams open now.",
            Kind::Gauge,
            self.streams_active.load(Ordering::Relaxed) as f64,
        );
        e.single(
            "vmp_http_connections_open",
            "HTTP connections open now.",
            Kind::Gauge,
            self.connections.load(Ordering::Relaxed) as f64,
        );
    }
}

struct Ctx {
    content: Content,
    describe: String,
    config: HttpConfig,
    stats: Arc<HttpStats>,
    table: Arc<Table>,
}

/// A running HTTP server; [`HttpServer::stop`] ends it (dropping it does too).
pub struct HttpServer {
    addr: SocketAddr,
    stats: Arc<HttpStats>,
    stop: Arc<Notify>,
    thread: Option<JoinHandle<()>>,
}

/// Bind the HTTP address (an error names it).
pub fn bind(addr: SocketAddr) -> io::Result<StdListener> {
    let l = StdListener::bind(addr)
        .map_err(|e| io::Error::new(e.kind(), format!("cannot bind http {addr}: {e}")))?;
    l.set_nonblocking(true)?;
    Ok(l)
}

/// Connections the kernel holds for the accept loop (`listen`'s backlog; the standard
/// library's is 128, capped by `net.core.somaxconn`, 4096 by default). A source re-opening
/// connections as fast as the server closes them keeps up to as many waiting as it has
/// connections: past the backlog, the kernel drops a newcomer's SYN and its client retries only
/// after a second, which is what a `/health` probe behind a flood of 150 connections saw.
pub const BACKLOG: u32 = 1024;

/// `listener` as tokio's, its backlog raised to [`BACKLOG`] (Linux takes a second `listen` on
/// a listening socket as a new backlog). Through [`tokio::net::TcpSocket`], which takes a
/// descriptor only as a stream's: no `unsafe`.
fn listen_deep(listener: StdListener) -> io::Result<TcpListener> {
    let fd = std::os::fd::OwnedFd::from(listener);
    tokio::net::TcpSocket::from_std_stream(std::net::TcpStream::from(fd)).listen(BACKLOG)
}

impl HttpServer {
    /// Serve `content` on `listener` (bound, non-blocking) from a thread of its own.
    pub fn start(
        listener: StdListener,
        content: Content,
        config: HttpConfig,
    ) -> io::Result<HttpServer> {
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let stats = Arc::new(HttpStats::default());
        let describe = match &content {
            Content::Live(src) => src.scene().to_json(),
            Content::Replay(rec) => rec.scene.to_json(),
        };
        let table = Table::new(config.clone(), stats.clone());
        let ctx = Arc::new(Ctx {
            content,
            describe,
            config,
            stats: stats.clone(),
            table,
        });
        let stop = Arc::new(Notify::new());
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        let stop2 = stop.clone();
        let thread = std::thread::Builder::new()
            .name("vmp-http".into())
            .spawn(move || {
                rt.block_on(async move {
                    let listener = match listen_deep(listener) {
                        Ok(l) => l,
                        Err(e) => {
                            tracing::error!("http: {e}");
                            return;
                        }
                    };
                    tokio::select! {
                        _ = accept_loop(listener, ctx) => {}
                        _ = stop2.notified() => {}
                    }
                });
                // Dropping the runtime cancels every connection task.
                drop(rt);
            })?;
        Ok(HttpServer {
            addr,
            stats,
            stop,
            thread: Some(thread),
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn stats(&self) -> &Arc<HttpStats> {
        &self.stats
    }

    /// Close the listener and every connection, and wait for the thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for HttpServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

async fn accept_loop(listener: TcpListener, ctx: Arc<Ctx>) {
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(s) => s,
            Err(_) => {
                // Out of descriptors or a connection reset before accept: wait a little.
                HttpStats::inc(&ctx.stats.accept_errors);
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            }
        };
        match ctx.table.admit(Source::of(peer.ip())) {
            Ok(ticket) => {
                let ctx = ctx.clone();
                tokio::spawn(async move { connection(stream, &ctx, ticket).await });
            }
            Err(why) => {
                HttpStats::inc(&ctx.stats.connections_refused);
                let body = match why {
                    Refused::Source => format!(
                        "too many connections from {}: at most {} at once from one address\n",
                        Source::of(peer.ip()),
                        ctx.config.max_connections_per_source
                    ),
                    Refused::All => format!(
                        "too many connections: {} are being answered\n",
                        ctx.config.max_connections
                    ),
                };
                tell_and_close(stream, &busy(body, "1"));
            }
        }
        // Let the connections whose head has arrived be read before the next accept: under a
        // flood of connections, the newest head-less one (a probe's) is given up only after
        // the connections accepted after it, and they come one at a time.
        tokio::task::yield_now().await;
    }
}

/// A 503 with `Retry-After: retry` (s) and `body`.
fn busy(body: String, retry: &str) -> Vec<u8> {
    let mut bytes = head_bytes(
        503,
        "text/plain; charset=utf-8",
        body.len(),
        &[("Retry-After", retry.to_string())],
    );
    bytes.extend_from_slice(body.as_bytes());
    bytes
}

/// One non-blocking write of `bytes` (a fresh socket has room for them; never a wait), then
/// the close. On the standard socket: tokio's would wait for the runtime to have seen it
/// writable.
fn tell_and_close(stream: TcpStream, bytes: &[u8]) {
    if let Ok(mut s) = stream.into_std() {
        let _ = s.write(bytes);
    }
}

/// A parsed request line.
#[derive(Debug, PartialEq, Eq)]
pub struct Request<'a> {
    pub method: &'a str,
    pub path: &'a str,
    pub query: &'a str,
}

/// Why a request head is not one.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    #[error("request head larger than {MAX_HEAD} bytes")]
    TooLarge,
    #[error("malformed request line")]
    Malformed,
    #[error("HTTP version not supported")]
    Version,
}

/// Parse the request line of a complete head (`\r\n\r\n` included).
pub fn parse_request(head: &[u8]) -> Result<Request<'_>, RequestError> {
    let end = head
        .windows(2)
        .position(|w| w == b"\r\n")
        .ok_or(RequestError::Malformed)?;
    let line = std::str::from_utf8(&head[..end]).map_err(|_| RequestError::Malformed)?;
    let mut parts = line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(RequestError::Malformed);
    };
    if method.is_empty() || !method.bytes().all(|b| b.is_ascii_uppercase()) {
        return Err(RequestError::Malformed);
    }
    if !target.starts_with('/') {
        return Err(RequestError::Malformed);
    }
    if version != "HTTP/1.1" && version != "HTTP/1.0" {
        return Err(RequestError::Version);
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    Ok(Request {
        method,
        path,
        query,
    })
}

/// Read until the end of the head; `Ok(None)` when the client closed first.
async fn read_head(stream: &mut TcpStream) -> Result<Option<Vec<u8>>, RequestError> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        let n = match stream.read(&mut chunk).await {
            Ok(0) | Err(_) => return Ok(None),
            Ok(n) => n,
        };
        let from = buf.len().saturating_sub(3);
        buf.extend_from_slice(&chunk[..n]);
        if buf[from..].windows(4).any(|w| w == b"\r\n\r\n") {
            return Ok(Some(buf));
        }
        if buf.len() > MAX_HEAD {
            return Err(RequestError::TooLarge);
        }
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        431 => "Request Header Fields Too Large",
        503 => "Service Unavailable",
        505 => "HTTP Version Not Supported",
        _ => "Error",
    }
}

/// The page may load only what this server serves.
const CSP: &str = "default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'; connect-src 'self'; frame-ancestors 'none'";

fn head_bytes(status: u16, ctype: &str, len: usize, extra: &[(&str, String)]) -> Vec<u8> {
    let mut h = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: {ctype}\r\nContent-Length: {len}\r\nConnection: close\r\nCache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nContent-Security-Policy: {CSP}\r\n",
        reason(status)
    );
    for (k, v) in extra {
        h.push_str(k);
        h.push_str(": ");
        h.push_str(v);
        h.push_str("\r\n");
    }
    h.push_str("\r\n");
    h.into_bytes()
}

struct Response {
    status: u16,
    ctype: &'static str,
    body: Cow<'static, [u8]>,
    extra: Vec<(&'static str, String)>,
}

impl Response {
    fn new(status: u16, ctype: &'static str, body: impl Into<Cow<'static, [u8]>>) -> Response {
        Response {
            status,
            ctype,
            body: body.into(),
            extra: Vec::new(),
        }
    }
    fn text(status: u16, body: String) -> Response {
        Response::new(status, "text/plain; charset=utf-8", body.into_bytes())
    }
    fn json(body: String) -> Response {
        Response::new(200, "application/json", body.into_bytes())
    }
}

/// Write with the write timeout; false when the client is too slow or gone.
async fn write_timed(stream: &mut TcpStream, bytes: &[u8], t: Duration) -> bool {
    matches!(
        tokio::time::timeout(t, stream.write_all(bytes)).await,
        Ok(Ok(()))
    )
}

async fn send(stream: &mut TcpStream, r: Response, head_only: bool, t: Duration) {
    let head = head_bytes(r.status, r.ctype, r.body.len(), &r.extra);
    if !write_timed(stream, &head, t).await || head_only {
        return;
    }
    for chunk in r.body.chunks(64 * 1024) {
        if !write_timed(stream, chunk, t).await {
            return;
        }
    }
    let _ = stream.shutdown().await;
}

async fn connection(mut stream: TcpStream, ctx: &Ctx, ticket: Ticket) {
    let t = ctx.config.write_timeout;
    let read = tokio::time::timeout(ctx.config.request_timeout, read_head(&mut stream));
    let head = tokio::select! {
        r = read => r,
        _ = ticket.evicted.notified() => {
            let body = "closed to make room: no complete request head came\n".to_string();
            return tell_and_close(stream, &busy(body, "1"));
        }
    };
    if !ticket.head_done() {
        // Given up just as its head came: answered as if the notice had come first.
        let body = "closed to make room: no complete request head came\n".to_string();
        return tell_and_close(stream, &busy(body, "1"));
    }
    let head = match head {
        Err(_) => {
            HttpStats::inc(&ctx.stats.bad_requests);
            let r = Response::text(408, "no complete request in time\n".into());
            return send(&mut stream, r, false, t).await;
        }
        Ok(Ok(None)) => return,
        Ok(Ok(Some(h))) => h,
        Ok(Err(e)) => {
            HttpStats::inc(&ctx.stats.bad_requests);
            let r = Response::text(431, format!("{e}\n"));
            return send(&mut stream, r, false, t).await;
        }
    };
    HttpStats::inc(&ctx.stats.requests);
    let req = match parse_request(&head) {
        Ok(r) => r,
        Err(e) => {
            HttpStats::inc(&ctx.stats.bad_requests);
            let status = if e == RequestError::Version { 505 } else { 400 };
            return send(
                &mut stream,
                Response::text(status, format!("{e}\n")),
                false,
                t,
            )
            .await;
        }
    };
    let head_only = req.method == "HEAD";
    if req.method != "GET" && !head_only {
        HttpStats::inc(&ctx.stats.bad_requests);
        let mut r = Response::text(
            405,
            format!(
                "{} is not served here: the HTTP side only reads (GET)\n",
                req.method
            ),
        );
        r.extra.push(("Allow", "GET, HEAD".into()));
        return send(&mut stream, r, head_only, t).await;
    }
    if req.path == "/api/stream" {
        if let Content::Live(src) = &ctx.content {
            return stream_route(stream, ctx, &ticket, src.as_ref(), req.query, head_only).await;
        }
    }
    let r = route(ctx, &req);
    if r.status == 404 {
        HttpStats::inc(&ctx.stats.not_found);
    }
    send(&mut stream, r, head_only, t).await;
}

fn route(ctx: &Ctx, req: &Request) -> Response {
    if let Some(script) = page::script(req.path) {
        return Response::new(200, "text/javascript; charset=utf-8", script);
    }
    match (req.path, &ctx.content) {
        ("/" | "/index.html", _) => Response::new(200, "text/html; charset=utf-8", page::INDEX),
        ("/view.css", _) => Response::new(200, "text/css; charset=utf-8", page::STYLE),
        ("/favicon.svg" | "/favicon.ico", _) => Response::new(200, "image/svg+xml", page::ICON),
        ("/api/describe", _) => Response::json(ctx.describe.clone()),
        ("/api/snapshot", Content::Live(src)) => {
            let frame = src.frame();
            let status = src.status();
            let events = src.events_after(0, MAX_EVENTS_PER_MESSAGE);
            let msg = LiveMessage {
                frame: frame.as_ref(),
                status: &status,
                events: &events,
            };
            Response::json(serde_json::to_string(&msg).unwrap_or_default())
        }
        ("/api/history", Content::Live(src)) => {
            Response::json(serde_json::to_string(&src.history()).unwrap_or_default())
        }
        ("/api/recording", Content::Replay(rec)) => Response::json(rec.to_json()),
        ("/metrics", content) => {
            let mut e = Exposition::new();
            if let Content::Live(src) = content {
                src.metrics(&mut e);
            }
            ctx.stats.write_metrics(&mut e);
            e.process_memory();
            Response::new(200, METRICS_TYPE, e.into_string().into_bytes())
        }
        ("/health", Content::Live(src)) => match src.health() {
            Health::Ok => Response::text(200, "ok\n".into()),
            Health::Unavailable(why) => Response::text(503, format!("unavailable: {why}\n")),
        },
        ("/health", Content::Replay(_)) => Response::text(200, "ok\n".into()),
        (path, _) => Response::text(404, format!("no such page: {path}\n")),
    }
}

/// A `hz=` the stream does not take.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("hz must be a number from 1 to {max}, got {value:?}")]
pub struct BadRate {
    max: f64,
    value: String,
}

/// `hz=N` of a query string (default 30), within 1..=max.
pub fn stream_rate(query: &str, max: f64) -> Result<f64, BadRate> {
    let mut hz = 30.0f64.min(max);
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        if k == "hz" {
            hz = v
                .parse::<f64>()
                .ok()
                .filter(|h| h.is_finite() && (1.0..=max).contains(h))
                .ok_or_else(|| BadRate {
                    max,
                    value: v.to_string(),
                })?;
        }
    }
    Ok(hz)
}

fn set_send_buffer(stream: &TcpStream, bytes: i32) {
    use std::os::fd::AsFd;
    // Best effort: the kernel's default buffer serves too, only with more in flight.
    let _ = crate::sys::socket::set_send_buffer(stream.as_fd(), bytes);
}

async fn stream_route(
    mut stream: TcpStream,
    ctx: &Ctx,
    ticket: &Ticket,
    src: &dyn LiveSource,
    query: &str,
    head_only: bool,
) {
    let t = ctx.config.write_timeout;
    let hz = match stream_rate(query, ctx.config.max_rate_hz) {
        Ok(hz) => hz,
        Err(e) => {
            HttpStats::inc(&ctx.stats.bad_requests);
            return send(
                &mut stream,
                Response::text(400, format!("{e}\n")),
                head_only,
                t,
            )
            .await;
        }
    };
    if let Err(why) = ticket.start_stream() {
        HttpStats::inc(&ctx.stats.streams_refused);
        let c = &ctx.config;
        let text = match why {
            Refused::All => format!(
                "too many live clients: {} pages are open (at most {}); close one and reload\n",
                c.max_streams, c.max_streams
            ),
            Refused::Source => format!(
                "too many live clients from this address: at most {} pages from one address \
                 (of {} in all); close one and reload\n",
                c.max_streams_per_source, c.max_streams
            ),
        };
        let mut r = Response::text(503, text);
        r.extra.push(("Retry-After", "5".into()));
        return send(&mut stream, r, head_only, t).await;
    }
    HttpStats::inc(&ctx.stats.streams_started);
    let _ = stream.set_nodelay(true);
    set_send_buffer(&stream, STREAM_SNDBUF);
    let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\nConnection: close\r\nX-Content-Type-Options: nosniff\r\n\r\nretry: 2000\n\n";
    if !write_timed(&mut stream, head.as_bytes(), t).await || head_only {
        return;
    }
    let mut interval = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_tick = None;
    let mut last_seq = 0u64;
    let mut last_write = tokio::time::Instant::now();
    let mut buf = String::new();
    loop {
        interval.tick().await;
        let frame = src.frame();
        // One more than we send: to know whether some were skipped.
        let mut events = src.events_after(last_seq, MAX_EVENTS_PER_MESSAGE + 1);
        if events.len() > MAX_EVENTS_PER_MESSAGE {
            let skip = events.len() - MAX_EVENTS_PER_MESSAGE;
            ctx.stats
                .events_skipped
                .fetch_add(skip as u64, Ordering::Relaxed);
            events.drain(..skip);
        }
        let tick = frame.as_ref().map(|f| f.tick);
        buf.clear();
        if tick != last_tick || !events.is_empty() {
            let status = src.status();
            let msg = LiveMessage {
                frame: frame.as_ref(),
                status: &status,
                events: &events,
            };
            buf.push_str("data: ");
            if serde_json::to_writer(StringWriter(&mut buf), &msg).is_err() {
                return;
            }
            buf.push_str("\n\n");
            last_tick = tick;
            if let Some(e) = events.last() {
                last_seq = e.seq;
            }
        } else if last_write.elapsed() >= Duration::from_secs(1) {
            buf.push_str(": keep-alive\n\n");
        } else {
            continue;
        }
        if !write_timed(&mut stream, buf.as_bytes(), t).await {
            HttpStats::inc(&ctx.stats.streams_dropped);
            return;
        }
        HttpStats::inc(&ctx.stats.stream_messages);
        last_write = tokio::time::Instant::now();
    }
}

/// `io::Write` into a `String` (serde_json writes valid UTF-8).
struct StringWriter<'a>(&'a mut String);

impl io::Write for StringWriter<'_> {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        let s =
            std::str::from_utf8(b).map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
        self.0.push_str(s);
        Ok(b.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_lines_are_parsed_and_bad_ones_refused() {
        let r = parse_request(b"GET /api/stream?hz=30 HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        assert_eq!(
            r,
            Request {
                method: "GET",
                path: "/api/stream",
                query: "hz=30"
            }
        );
        for bad in [
            &b"GET /\r\n\r\n"[..],
            b"GET  / HTTP/1.1\r\n\r\n",
            b"get / HTTP/1.1\r\n\r\n",
            b"GET x HTTP/1.1\r\n\r\n",
            b"GET / HTTP/1.1 extra\r\n\r\n",
            b"\xff / HTTP/1.1\r\n\r\n",
        ] {
            assert_eq!(parse_request(bad), Err(RequestError::Malformed), "{bad:?}");
        }
        assert_eq!(
            parse_request(b"GET / HTTP/2.0\r\n\r\n"),
            Err(RequestError::Version)
        );
    }

    #[test]
    fn the_stream_rate_is_checked() {
        assert_eq!(stream_rate("", 100.0), Ok(30.0));
        assert_eq!(stream_rate("hz=60", 100.0), Ok(60.0));
        assert_eq!(stream_rate("x=1&hz=2.5", 100.0), Ok(2.5));
        for bad in ["hz=0", "hz=101", "hz=NaN", "hz=inf", "hz=", "hz=abc"] {
            let e = stream_rate(bad, 100.0).unwrap_err().to_string();
            assert!(e.contains("from 1 to 100"), "{bad}: {e}");
        }
    }
}
