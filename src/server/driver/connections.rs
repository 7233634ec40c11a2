//! The driver's TCP side: which connections are admitted, evicted or closed when idle, and
//! the stream chunks they bring.

use super::*;

impl Driver {
    pub fn tcp_allowed(&mut self, from: SocketAddr) -> bool {
        if self.allowed(&from) {
            true
        } else {
            let now = self.now();
            self.deny(now, Peer::Tcp(from));
            false
        }
    }

    /// A new TCP connection (allowed): its tasks, and whether it is admitted (if not, it was
    /// told and is closed once the writer has handed that over). A source holding
    /// `tcp_max_per_source` makes room by closing its own least recently active connection
    /// that does not command, a full table by closing that of the source holding the most
    /// ([`sources::admit`]).
    pub fn tcp_admit(&mut self, from: SocketAddr) -> (ConnTasks, bool) {
        let now = self.now();
        self.counters.tcp_connections += 1;
        let entries: Vec<_> = self
            .tcp
            .activity()
            .map(|(a, t)| sources::Entry {
                key: a,
                source: Source::of(a.ip()),
                since: (t, a),
                evictable: !self.is_commander(&Peer::Tcp(a)),
            })
            .collect();
        let limits = &self.limits;
        match sources::admit(
            entries,
            Source::of(from.ip()),
            limits.tcp_max_per_source,
            limits.tcp_max_connections,
        ) {
            Admission::Room => {}
            Admission::Evict { key, .. } => self.close_tcp(now, key, TcpClose::Evicted),
            Admission::Refuse { .. } => {
                let tasks = self.tcp.insert(from);
                self.close_tcp(now, from, TcpClose::Full);
                return (tasks, false);
            }
        }
        (self.tcp.insert(from), true)
    }

    /// `tcp_max_connections`, as the descriptor limit left it.
    pub fn tcp_max_connections(&self) -> usize {
        self.limits.tcp_max_connections
    }

    /// Whether `peer` commands the platform (served first, no budget, never evicted or timed
    /// out), as the dialect says ([`Dialect::peer_class`]).
    pub(super) fn is_commander(&self, peer: &Peer) -> bool {
        self.dialect.peer_class(peer) == PeerClass::Commander
    }

    /// Close a TCP connection the driver gives up on: the dialect forgets it, the writer hands
    /// over what is queued, the socket closes.
    pub(super) fn close_tcp(&mut self, now: Instant, addr: SocketAddr, why: TcpClose) {
        match why {
            TcpClose::Evicted => self.counters.tcp_evicted += 1,
            TcpClose::Full => self.counters.tcp_refused += 1,
            TcpClose::Idle => self.counters.tcp_idle_closed += 1,
        }
        let open = self.tcp.len();
        self.log.tcp.log(now, "tcp", Level::INFO, || {
            format!("tcp:{addr} {} ({open} open)", why.describe())
        });
        let peer = Peer::Tcp(addr);
        let farewell = match why {
            TcpClose::Evicted => Farewell::Evicted,
            TcpClose::Full => Farewell::TurnedAway,
            TcpClose::Idle => Farewell::Idle,
        };
        // Told first (the writer hands it over before the close), then forgotten.
        self.dialect.farewell(now, peer, farewell);
        self.drain(now);
        if self.tcp.remove(&addr) {
            self.dialect.handle_disconnect(now, peer);
            self.drain(now);
        }
    }

    /// Close the connections that have been silent too long and do not command.
    pub(super) fn sweep_tcp(&mut self, now: Instant) {
        if now < self.next_tcp_sweep {
            return;
        }
        self.next_tcp_sweep = now.add_nanos(TCP_SWEEP_NS);
        let limit = self.limits.tcp_idle_timeout;
        let idle: Vec<SocketAddr> = self
            .tcp
            .activity()
            .filter(|(a, t)| t.elapsed() >= limit && !self.is_commander(&Peer::Tcp(*a)))
            .map(|(a, _)| a)
            .collect();
        for a in idle {
            self.close_tcp(now, a, TcpClose::Idle);
        }
    }

    pub fn on_stream(&mut self, from: SocketAddr, data: &[u8]) {
        let now = self.now();
        self.counters.stream_chunks_in += 1;
        self.counters.bytes_in += data.len() as u64;
        self.counters.tcp.count_in(data.len());
        self.refresh_plant(now);
        self.dialect.handle_stream(now, Peer::Tcp(from), data);
        self.drain(now);
    }

    pub fn on_disconnect(&mut self, from: SocketAddr) {
        let now = self.now();
        if self.tcp.remove(&from) {
            self.dialect.handle_disconnect(now, Peer::Tcp(from));
            self.drain(now);
        }
    }
}
