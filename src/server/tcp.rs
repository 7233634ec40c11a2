//! The TCP transport: listeners bound before anything starts, an accepting task, and per
//! connection a reading task and a writing task.
//!
//! The allow list is checked on accept ([`Driver::tcp_allowed`]), then the connection table
//! ([`Driver::tcp_admit`]): at most `tcp_max_connections` are open (below the descriptor
//! limit); when the table is full the least recently active connection that does not command
//! is closed to make room (never the commanding host), and when every open one commands the
//! newcomer is turned away. A connection that does not command and has been silent (nothing
//! read from it, nothing written to it) for `tcp_idle_timeout_s` is closed. A peer turned away,
//! evicted or timed out is told where the dialect can ([`Dialect::farewell`]), then closed.
//!
//! Bytes read go to [`Driver::on_stream`]; replies go through a queue bounded in bytes
//! (`tcp_peer_queue_bytes`) to the connection's writer ([`TcpOut`]), so the driver never waits
//! on a socket. A peer that does not read its replies fills that queue: cutting bytes out of a
//! stream would break its framing, so the driver closes the connection instead
//! ([`TcpSend::Stalled`]). A closing connection's writer gets [`CLOSE_LINGER`] to hand over
//! what is queued (the farewell included), then the socket is closed whatever the peer does.
//!
//! [`Dialect::farewell`]: vmp_protocol::Dialect

use std::cell::Cell;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::rc::Rc;
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio::sync::Notify;
use tokio::sync::{mpsc, watch};

use super::driver::Shared;
use super::ServeError;

const READ_BUF: usize = 16_384;
/// How long a closing connection's writer may take to hand over what is queued.
pub const CLOSE_LINGER: Duration = Duration::from_secs(1);
/// Descriptors kept free for everything but TCP connections (sockets, the pty, the recorder,
/// the log…) when the connection limit is checked against `RLIMIT_NOFILE`.
pub const RESERVED_FDS: u64 = 48;
/// Sockets of closed connections that may still be handing over their last bytes
/// ([`CLOSE_LINGER`]) on top of the open ones; while that many are, accepting waits (the
/// kernel's backlog holds the newcomers).
pub const CLOSING_SLACK: usize = 16;

/// The most connections the descriptor limit leaves room for (`RLIMIT_NOFILE`'s soft limit
/// less [`RESERVED_FDS`] and [`CLOSING_SLACK`]); `None` when the limit cannot be read.
pub fn fd_room() -> Option<usize> {
    let room = crate::sys::resource::open_files_limit()?
        .saturating_sub(RESERVED_FDS + CLOSING_SLACK as u64)
        .max(1);
    Some(usize::try_from(room).unwrap_or(usize::MAX))
}

/// Bind every configured address, non-blocking (a busy port is an error before anything
/// starts).
pub fn bind_all(addrs: &[SocketAddr]) -> Result<Vec<std::net::TcpListener>, ServeError> {
    addrs
        .iter()
        .map(|a| {
            let s = std::net::TcpListener::bind(a).map_err(|source| ServeError::Bind {
                proto: "tcp",
                addr: *a,
                source,
            })?;
            s.set_nonblocking(true)?;
            Ok(s)
        })
        .collect()
}

/// What became of one reply.
#[derive(Debug, PartialEq, Eq)]
pub enum TcpSend {
    /// Queued for the writer.
    Sent,
    /// No such connection (it closed).
    NoConnection,
    /// The writer's queue is full or gone: the peer does not keep up.
    Stalled,
}

/// What the tasks of one connection share with the driver.
#[derive(Debug)]
pub struct ConnState {
    /// The last time bytes were read from the peer or written to it.
    pub active: Cell<Instant>,
    /// Reply bytes queued for the writer.
    pub queued: Cell<usize>,
}

/// One open connection, as the driver holds it.
struct Conn {
    tx: mpsc::UnboundedSender<Vec<u8>>,
    state: Rc<ConnState>,
    /// Set to true to close: the reader stops, the writer hands over what is queued.
    close: watch::Sender<bool>,
}

/// The sending half: one writer queue per open connection.
#[derive(Default)]
pub struct TcpOut {
    conns: HashMap<SocketAddr, Conn>,
    /// `tcp_peer_queue_bytes`.
    max_queued: usize,
}

/// What the tasks of a new connection get.
pub struct ConnTasks {
    rx: mpsc::UnboundedReceiver<Vec<u8>>,
    state: Rc<ConnState>,
    close: watch::Receiver<bool>,
}

impl TcpOut {
    pub fn new(max_queued: usize) -> TcpOut {
        TcpOut {
            conns: HashMap::new(),
            max_queued,
        }
    }

    /// Register a connection; what its tasks need.
    pub fn insert(&mut self, from: SocketAddr) -> ConnTasks {
        let (tx, rx) = mpsc::unbounded_channel();
        let (close, close_rx) = watch::channel(false);
        let state = Rc::new(ConnState {
            active: Cell::new(Instant::now()),
            queued: Cell::new(0),
        });
        if let Some(old) = self.conns.insert(
            from,
            Conn {
                tx,
                state: state.clone(),
                close,
            },
        ) {
            let _ = old.close.send(true);
        }
        ConnTasks {
            rx,
            state,
            close: close_rx,
        }
    }

    /// Forget a connection and close it (what is queued still goes, for [`CLOSE_LINGER`]);
    /// true when it was open.
    pub fn remove(&mut self, from: &SocketAddr) -> bool {
        match self.conns.remove(from) {
            Some(c) => {
                let _ = c.close.send(true);
                true
            }
            None => false,
        }
    }

    pub fn is_open(&self, from: &SocketAddr) -> bool {
        self.conns.contains_key(from)
    }

    pub fn len(&self) -> usize {
        self.conns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.conns.is_empty()
    }

    /// The open connections with the last time each was active.
    pub fn activity(&self) -> impl Iterator<Item = (SocketAddr, Instant)> + '_ {
        self.conns.iter().map(|(a, c)| (*a, c.state.active.get()))
    }

    /// Queue one reply for the connection's writer.
    pub fn send(&self, to: &SocketAddr, payload: Vec<u8>) -> TcpSend {
        match self.conns.get(to) {
            None => TcpSend::NoConnection,
            Some(c) => {
                let queued = c.state.queued.get() + payload.len();
                if queued > self.max_queued {
                    return TcpSend::Stalled;
                }
                c.state.queued.set(queued);
                match c.tx.send(payload) {
                    Ok(()) => TcpSend::Sent,
                    Err(_) => TcpSend::Stalled,
                }
            }
        }
    }
}

/// Start the accepting task of every listener; returns the bound addresses.
pub fn spawn_all(
    driver: &Shared,
    listeners: Vec<std::net::TcpListener>,
    wake: &Rc<Notify>,
) -> Result<Vec<SocketAddr>, ServeError> {
    let mut bound = Vec::new();
    let live = Rc::new(Cell::new(0));
    for l in listeners {
        let l = TcpListener::from_std(l)?;
        bound.push(l.local_addr()?);
        tokio::task::spawn_local(accept(driver.clone(), l, wake.clone(), live.clone()));
    }
    Ok(bound)
}

/// One accepted socket, counted until both its tasks are done with it.
struct Live(Rc<Cell<usize>>);

impl Live {
    fn new(count: &Rc<Cell<usize>>) -> Rc<Live> {
        count.set(count.get() + 1);
        Rc::new(Live(count.clone()))
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.0.set(self.0.get().saturating_sub(1));
    }
}

/// Accept connections for ever; while the sockets open or closing (`live`, every listener's)
/// reach `tcp_max_connections` + [`CLOSING_SLACK`], wait for some to close first.
async fn accept(driver: Shared, listener: TcpListener, wake: Rc<Notify>, live: Rc<Cell<usize>>) {
    let most = driver.borrow().tcp_max_connections() + CLOSING_SLACK;
    loop {
        while live.get() >= most {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        match listener.accept().await {
            Ok((stream, from)) => {
                let guard = Live::new(&live);
                if !driver.borrow_mut().tcp_allowed(from) {
                    drop(stream);
                    continue;
                }
                let _ = stream.set_nodelay(true);
                let (rd, wr) = stream.into_split();
                let (tasks, admitted) = driver.borrow_mut().tcp_admit(from);
                tokio::task::spawn_local(write(
                    wr,
                    tasks.rx,
                    tasks.state.clone(),
                    tasks.close.clone(),
                    guard.clone(),
                ));
                if admitted {
                    tokio::task::spawn_local(read(
                        driver.clone(),
                        rd,
                        from,
                        tasks.state,
                        tasks.close,
                        wake.clone(),
                        guard,
                    ));
                }
                wake.notify_one();
                // The connection closed to make room closes now, not after the whole backlog.
                tokio::task::yield_now().await;
            }
            Err(e) => {
                driver.borrow_mut().on_recv_error("tcp accept", &e);
                tokio::time::sleep(std::time::Duration::from_millis(10)).await;
            }
        }
    }
}

/// Write what the driver queued, until the connection closes or the peer goes; when it is
/// closed, what is still queued gets [`CLOSE_LINGER`], then the write half shuts down.
async fn write(
    mut wr: tokio::net::tcp::OwnedWriteHalf,
    mut rx: mpsc::UnboundedReceiver<Vec<u8>>,
    state: Rc<ConnState>,
    mut close: watch::Receiver<bool>,
    _live: Rc<Live>,
) {
    let put = |bytes: &[u8]| {
        state
            .queued
            .set(state.queued.get().saturating_sub(bytes.len()));
    };
    loop {
        if *close.borrow() {
            break;
        }
        tokio::select! {
            m = rx.recv() => match m {
                Some(bytes) => {
                    put(&bytes);
                    if wr.write_all(&bytes).await.is_err() {
                        return;
                    }
                    state.active.set(Instant::now());
                }
                None => break,
            },
            r = close.changed() => if r.is_err() { break },
        }
    }
    let _ = tokio::time::timeout(CLOSE_LINGER, async {
        while let Ok(bytes) = rx.try_recv() {
            put(&bytes);
            if wr.write_all(&bytes).await.is_err() {
                return;
            }
        }
        let _ = wr.shutdown().await;
    })
    .await;
}

/// Read one connection until it closes (or the driver closed it), then tell the driver.
async fn read(
    driver: Shared,
    mut rd: tokio::net::tcp::OwnedReadHalf,
    from: SocketAddr,
    state: Rc<ConnState>,
    mut close: watch::Receiver<bool>,
    wake: Rc<Notify>,
    _live: Rc<Live>,
) {
    let mut buf = vec![0u8; READ_BUF];
    loop {
        if *close.borrow() {
            break;
        }
        tokio::select! {
            r = rd.read(&mut buf) => match r {
                Ok(0) => break,
                Ok(n) => {
                    if !driver.borrow().tcp.is_open(&from) {
                        break;
                    }
                    state.active.set(Instant::now());
                    driver.borrow_mut().on_stream(from, &buf[..n]);
                    wake.notify_one();
                }
                Err(e) => {
                    driver.borrow_mut().on_recv_error("tcp receive", &e);
                    break;
                }
            },
            r = close.changed() => if r.is_err() { break },
        }
    }
    driver.borrow_mut().on_disconnect(from);
    wake.notify_one();
}
