//! The driver's UDP side: batches of datagrams in (the allow list, the per-source budgets,
//! the kernel's drop counter), receive errors and the ICMP errors of what it sent.

use super::*;

impl Driver {
    /// One `recvmmsg` batch of socket `socket`: the kernel's drop counter first, then the
    /// commanding host's datagrams, then the others' (each within its budget), in arrival
    /// order within each.
    pub fn on_udp_batch(&mut self, socket: usize, batch: &crate::sys::socket::Batch, n: usize) {
        let now = self.now();
        let drops = (0..n).filter_map(|i| batch.get(i)?.drops).max();
        if let Some(d) = drops {
            self.note_kernel_drops(now, socket, d);
        }
        self.refresh_plant(now);
        // Which datagrams came from the commanding host (as the dialect has it before the
        // batch): served first, then the others in arrival order.
        let mut first = [false; crate::sys::socket::RECV_BATCH];
        for (i, f) in first.iter_mut().enumerate().take(n) {
            *f = batch
                .get(i)
                .is_some_and(|d| self.is_commander(&Peer::Udp(d.from)));
        }
        for pass in [true, false] {
            for (i, f) in first.iter().enumerate().take(n) {
                if *f != pass {
                    continue;
                }
                match batch.get(i) {
                    Some(d) => self.on_datagram(now, socket, d.from, d.data, pass),
                    None => self.counters.bad_sources += 1,
                }
            }
        }
    }

    /// Read what waits in every UDP socket now (at most [`PENDING_BATCHES`] batches each),
    /// without waiting for the receiving tasks.
    pub(super) fn read_pending_udp(&mut self) {
        let mut batch = self.pending_batch.take().unwrap_or_default();
        for (i, fd) in self.udp.fds().into_iter().enumerate() {
            for _ in 0..PENDING_BATCHES {
                match batch.recv(fd) {
                    Ok(n) => self.on_udp_batch(i, &batch, n),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(e) => {
                        self.on_udp_recv_error(&e);
                        break;
                    }
                }
            }
        }
        self.pending_batch = Some(batch);
    }

    /// The socket's drop counter (cumulative, since it was bound) as a datagram carried it.
    pub(super) fn note_kernel_drops(&mut self, now: Instant, socket: usize, counter: u32) {
        if self.udp_drops.len() <= socket {
            self.udp_drops.resize(socket + 1, 0);
        }
        let new = counter.wrapping_sub(self.udp_drops[socket]);
        if new == 0 {
            return;
        }
        self.udp_drops[socket] = counter;
        self.counters.receive_drops += u64::from(new);
        self.last_drop_at = Some(now);
        let total = self.counters.receive_drops;
        self.log.flood.log(now, "flood", Level::WARN, || {
            format!(
                "udp: the kernel dropped {new} datagram(s) at the full receive queue ({total} in all):                  rate rules are not charged to hosts meanwhile"
            )
        });
    }

    /// One datagram; `commander`: it came from the commanding host (no budget).
    pub(super) fn on_datagram(
        &mut self,
        now: Instant,
        socket: usize,
        from: SocketAddr,
        data: &[u8],
        commander: bool,
    ) {
        let peer = Peer::Udp(from);
        if !self.allowed(&from) {
            self.deny(now, peer);
            return;
        }
        self.counters.datagrams_in += 1;
        self.counters.bytes_in += data.len() as u64;
        self.counters.udp.count_in(data.len());
        if !commander && !self.budgets.admit(now, from) {
            self.counters.rate_limited += 1;
            let total = self.counters.rate_limited;
            self.log.flood.log(now, "flood", Level::WARN, || {
                format!(
                    "{peer} is over its budget of datagrams (it does not command): dropped ({total} in all)"
                )
            });
            return;
        }
        self.udp.note_source(socket, from);
        self.dialect.handle_datagram(now, peer, data);
        self.drain(now);
    }

    /// A UDP socket's receive failed. An ICMP error it reports (a peer's port unreachable…) is
    /// read from the error queues ([`Driver::on_unreachable`]); any other error is logged.
    pub fn on_udp_recv_error(&mut self, e: &std::io::Error) {
        if !is_icmp_report(e) {
            self.on_recv_error("udp receive", e);
        }
        self.read_unreachable();
    }

    /// Hand every queued ICMP error to [`Driver::on_unreachable`].
    pub(super) fn read_unreachable(&mut self) {
        let now = self.now();
        for u in self.udp.unreachable() {
            self.on_unreachable(now, u);
        }
        self.drain(now);
    }

    /// The network said `u.to` does not receive: counted, logged, and the dialect stops
    /// sending to it ([`Dialect::handle_unreachable`]: its stream ends, its proof is gone).
    pub(super) fn on_unreachable(&mut self, now: Instant, u: Unreachable) {
        self.counters.unreachable += 1;
        self.log
            .unreachable
            .log(now, "unreachable", Level::WARN, || {
                format!(
                    "udp:{}: unreachable (ICMP: {}): no more datagrams to it unless it asks again",
                    u.to,
                    u.reason()
                )
            });
        self.dialect.handle_unreachable(now, Peer::Udp(u.to));
    }
}
