//! What the driver counts: datagrams, stream chunks and bytes per direction, refusals, denials,
//! send and receive errors, host commands, demands, records the recorder had no room for.
//! Printed in the metrics line and the exit summary, returned in the [`super::ServeReport`];
//! the live view and `/metrics` show the traffic per transport too.

use crate::telemetry::TransportCounters;

/// The driver's own counters.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub datagrams_in: u64,
    pub datagrams_out: u64,
    pub stream_chunks_in: u64,
    pub stream_writes_out: u64,
    pub bytes_in: u64,
    pub bytes_out: u64,
    /// Replies that could not be sent (socket buffer full, peer gone, …).
    pub send_errors: u64,
    pub recv_errors: u64,
    /// ICMP errors for datagrams the daemon sent (the peer's port unreachable, …): each one
    /// stops what the dialect streams to that peer.
    pub unreachable: u64,
    /// Datagrams and connections from hosts outside the allow list.
    pub denied: u64,
    pub tcp_connections: u64,
    pub rejected: u64,
    pub host_commands: u64,
    pub state_changes: u64,
    pub faults: u64,
    pub demands: u64,
    /// Host records the recorder queue had no room for.
    pub record_dropped: u64,
    /// Serial (pty) transmits dropped whole: the host did not read its port.
    pub serial_dropped: u64,
    /// Times a host closed a serial port.
    pub serial_closes: u64,
    /// The same traffic per transport (the live view, `/metrics`).
    pub udp: TransportCounters,
    pub tcp: TransportCounters,
    pub serial: TransportCounters,
    /// Datagrams the kernel dropped at a full receive queue (its `SO_RXQ_OVFL` counter).
    pub receive_drops: u64,
    /// Datagrams from a peer that is not the commanding host beyond its budget
    /// (`udp_peer_rate_hz`): dropped before the dialect.
    pub rate_limited: u64,
    /// Rate-rule violations (`command_rate`, `declared_rate`) not charged to the host: the
    /// kernel had dropped datagrams just before (`super::driver::RATE_EXCUSE_MIN_NS`).
    pub rate_excused: u64,
    /// TCP connections closed to make room for a new one (the least recently active that did
    /// not command).
    pub tcp_evicted: u64,
    /// TCP connections turned away: every slot held a commanding host.
    pub tcp_refused: u64,
    /// TCP connections closed after `tcp_idle_timeout_s` of silence.
    pub tcp_idle_closed: u64,
    /// Datagrams whose source is not an IP address (not handed to the dialect).
    pub bad_sources: u64,
}
