//! The HTTP port's connection table: what a connection holds from its accept to its close,
//! and which one a full table gives up (issue 28).
//!
//! Every accepted connection takes an entry, counted against its source (its IPv4 address or
//! IPv6 /64, [`Source`]). A connection that has not sent a complete request head yet is
//! *head-less*: it may be given up for a newcomer ([`vmp_protocol::sources::admit`]), the
//! first accepted first, within the newcomer's own source when that source holds
//! [`HttpConfig::max_connections_per_source`], else within the source holding the most when
//! the table holds [`HttpConfig::max_connections`]. A connection being answered or streaming
//! is never given up; a newcomer finding only those is refused (503). So connections that send
//! nothing never keep `/health` or `/metrics` out: a probe's connection is the newest, and is
//! read before the next accept (the accept loop yields after each one).
//!
//! Live streams are bounded in all ([`HttpConfig::max_streams`]) and per source
//! ([`HttpConfig::max_streams_per_source`]).

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, MutexGuard};

use tokio::sync::Notify;
use vmp_protocol::sources::{admit, Admission, Entry, Source};

use super::http::{HttpConfig, HttpStats};

/// Why a connection or a stream is refused.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Refused {
    /// Its source holds as many as one source may.
    Source,
    /// The whole server holds as many as it may.
    All,
}

struct Conn {
    id: u64,
    source: Source,
    headless: bool,
    stream: bool,
    /// Notified when the connection is given up for a newcomer.
    evict: Arc<Notify>,
}

#[derive(Default)]
struct Inner {
    next_id: u64,
    conns: Vec<Conn>,
}

/// The open connections of one HTTP server.
pub struct Table {
    inner: Mutex<Inner>,
    config: HttpConfig,
    stats: Arc<HttpStats>,
}

/// One admitted connection's entry; dropping it frees the entry.
pub struct Ticket {
    table: Arc<Table>,
    id: u64,
    source: Source,
    /// Notified when the connection is given up (while head-less) for a newcomer.
    pub evicted: Arc<Notify>,
}

impl Table {
    pub fn new(config: HttpConfig, stats: Arc<HttpStats>) -> Arc<Table> {
        Arc::new(Table {
            inner: Mutex::new(Inner::default()),
            config,
            stats,
        })
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // Nothing panics while holding it; a poisoned table is still consistent.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Take an entry for a connection from `source`, giving up a head-less one if the table
    /// or the source is full.
    pub fn admit(self: &Arc<Self>, source: Source) -> Result<Ticket, Refused> {
        let mut inner = self.lock();
        let entries = inner.conns.iter().map(|c| Entry {
            key: c.id,
            source: c.source,
            since: c.id,
            evictable: c.headless,
        });
        match admit(
            entries,
            source,
            self.config.max_connections_per_source,
            self.config.max_connections,
        ) {
            Admission::Room => {}
            Admission::Evict { key, .. } => {
                if let Some(i) = inner.conns.iter().position(|c| c.id == key) {
                    let c = inner.conns.swap_remove(i);
                    c.evict.notify_one();
                    HttpStats::inc(&self.stats.connections_evicted);
                }
            }
            Admission::Refuse { own_source } => {
                return Err(if own_source {
                    Refused::Source
                } else {
                    Refused::All
                })
            }
        }
        let id = inner.next_id;
        inner.next_id += 1;
        let evict = Arc::new(Notify::new());
        inner.conns.push(Conn {
            id,
            source,
            headless: true,
            stream: false,
            evict: evict.clone(),
        });
        self.stats
            .connections
            .store(inner.conns.len(), Ordering::Release);
        Ok(Ticket {
            table: self.clone(),
            id,
            source,
            evicted: evict,
        })
    }
}

impl Ticket {
    /// The connection sent its request head: from now on it is never given up. False when it
    /// was given up meanwhile (its task has not seen the notice yet).
    pub fn head_done(&self) -> bool {
        let mut inner = self.table.lock();
        match inner.conns.iter_mut().find(|c| c.id == self.id) {
            Some(c) => {
                c.headless = false;
                true
            }
            None => false,
        }
    }

    /// Make this connection a live stream, within both stream bounds.
    pub fn start_stream(&self) -> Result<(), Refused> {
        let cfg = &self.table.config;
        let mut inner = self.table.lock();
        let streams = inner.conns.iter().filter(|c| c.stream);
        let (all, mine) = streams.fold((0, 0), |(a, m), c| {
            (a + 1, m + usize::from(c.source == self.source))
        });
        if mine >= cfg.max_streams_per_source {
            return Err(Refused::Source);
        }
        if all >= cfg.max_streams {
            return Err(Refused::All);
        }
        let Some(c) = inner.conns.iter_mut().find(|c| c.id == self.id) else {
            return Err(Refused::All);
        };
        c.stream = true;
        self.table
            .stats
            .streams_active
            .store(all + 1, Ordering::Release);
        Ok(())
    }
}

impl Drop for Ticket {
    fn drop(&mut self) {
        let mut inner = self.table.lock();
        if let Some(i) = inner.conns.iter().position(|c| c.id == self.id) {
            inner.conns.swap_remove(i);
        }
        let stats = &self.table.stats;
        let streams = inner.conns.iter().filter(|c| c.stream).count();
        stats.streams_active.store(streams, Ordering::Release);
        stats
            .connections
            .store(inner.conns.len(), Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn src(s: &str) -> Source {
        Source::of(s.parse().expect("ip"))
    }

    fn table(
        max: usize,
        per_source: usize,
        streams: usize,
        per_source_streams: usize,
    ) -> Arc<Table> {
        let config = HttpConfig {
            max_connections: max,
            max_connections_per_source: per_source,
            max_streams: streams,
            max_streams_per_source: per_source_streams,
            ..HttpConfig::default()
        };
        Table::new(config, Arc::new(HttpStats::default()))
    }

    #[test]
    fn head_less_connections_are_given_up_first_accepted_first() {
        let t = table(3, 3, 8, 8);
        let a = t.admit(src("10.0.0.1")).expect("a");
        let b = t.admit(src("10.0.0.1")).expect("b");
        let c = t.admit(src("10.0.0.2")).expect("c");
        assert!(b.head_done(), "b sent its head");
        // Full: the oldest head-less one (a) makes room, b (answered) is kept.
        let d = t.admit(src("10.0.0.3")).expect("d");
        assert!(!a.head_done(), "a was given up");
        assert!(b.head_done() && c.head_done() && d.head_done());
        // Nothing head-less left: refused.
        assert!(matches!(t.admit(src("10.0.0.4")), Err(Refused::All)));
        assert_eq!(HttpStats::get(&t.stats.connections_evicted), 1);
        drop((a, b));
        assert_eq!(t.stats.connections.load(Ordering::Relaxed), 2);
        let _e = t.admit(src("10.0.0.4")).expect("a freed entry");
    }

    #[test]
    fn a_source_at_its_bound_gives_up_only_its_own() {
        let t = table(64, 2, 8, 8);
        let other = t.admit(src("10.0.0.9")).expect("other");
        let a = t.admit(src("10.0.0.1")).expect("a");
        let _b = t.admit(src("10.0.0.1")).expect("b");
        let _c = t.admit(src("10.0.0.1")).expect("c");
        assert!(!a.head_done(), "its own oldest was given up");
        assert!(other.head_done(), "never another source's");
    }

    #[test]
    fn streams_are_bounded_per_source_and_in_all() {
        let t = table(64, 64, 3, 2);
        let open = |ip: &str| {
            let k = t.admit(src(ip)).expect("admit");
            assert!(k.head_done());
            k
        };
        let (a1, a2, a3) = (open("10.0.0.1"), open("10.0.0.1"), open("10.0.0.1"));
        assert_eq!(a1.start_stream(), Ok(()));
        assert_eq!(a2.start_stream(), Ok(()));
        assert_eq!(a3.start_stream(), Err(Refused::Source));
        let b1 = open("10.0.0.2");
        let b2 = open("10.0.0.2");
        assert_eq!(b1.start_stream(), Ok(()));
        assert_eq!(b2.start_stream(), Err(Refused::All));
        assert_eq!(t.stats.streams_active.load(Ordering::Relaxed), 3);
        drop(a1);
        assert_eq!(t.stats.streams_active.load(Ordering::Relaxed), 2);
        assert_eq!(a3.start_stream(), Ok(()));
    }
}
