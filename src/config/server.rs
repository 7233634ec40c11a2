//! The `[server]` table of a platform file: what `vmp serve` listens on, which dialect it
//! speaks, who may command, the recorder and the pacing of the physics worker.
//!
//! Every key is optional (defaults in the named `default_*` functions, the same as the
//! embedded `config/server-default.toml`); unknown keys are errors that name the key and the
//! line.

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::Deserialize;
use vmp_protocol::moog::MoogSettings;
use vmp_protocol::output_string::OutputStringSettings;
use vmp_protocol::smc3::Smc3Settings;
use vmp_protocol::vmp::VmpSettings;
use vmp_protocol::AllowList;

use super::{ConfigError, Platform};

/// The embedded default platform file (`config/server-default.toml`: the T3R3 and the default
/// `[server]` table), served when `vmp serve` has no `--config`.
pub const DEFAULT_SERVER_TOML: &str = include_str!("../../config/server-default.toml");
/// How errors name the embedded default.
pub const DEFAULT_ORIGIN: &str = "built-in config/server-default.toml";

/// How log lines are written.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Deserialize)]
pub enum LogFormat {
    /// `vmp: <t> s <message>`, for a terminal.
    #[default]
    #[serde(rename = "human")]
    Human,
    /// One JSON object per line, for containers and log collectors.
    #[serde(rename = "json")]
    Json,
}

impl LogFormat {
    pub fn name(self) -> &'static str {
        match self {
            LogFormat::Human => "human",
            LogFormat::Json => "json",
        }
    }
}

/// Which wire dialect the daemon speaks.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Deserialize)]
pub enum DialectKind {
    /// vmp's own protocol (`protocol/vmp.md`), UDP and TCP.
    #[serde(rename = "vmp")]
    Vmp,
    /// The Moog 6DOF2000E real-time Ethernet interface (`protocol/moog-6dof2000e.md`), UDP.
    #[serde(rename = "moog-6dof2000e")]
    Moog6dof2000e,
    /// The SMC3 Arduino motor controller (`protocol/smc3.md`): raw bytes on pseudo-terminals
    /// (`serial`) and TCP (`socket://host:port`).
    #[serde(rename = "smc3")]
    Smc3,
    /// The generic controller of a motion program's output string (SimTools, FlyPT Mover,
    /// SimHub; `protocol/output-string.md`): pseudo-terminals, TCP and UDP.
    #[serde(rename = "output-string")]
    OutputString,
}

/// How the physics thread waits for its next tick.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default, Deserialize)]
pub enum Pacing {
    /// Sleep until `spin_us` before the deadline, then spin: the thread leaves its CPU free
    /// between ticks. The wake-up is as late as the OS (and, in a VM, the hypervisor waking an
    /// idle virtual CPU) makes it.
    #[default]
    #[serde(rename = "sleep")]
    Sleep,
    /// Spin through the whole period, never sleep: the thread holds one CPU at 100 %, and no
    /// wake-up latency reaches the tick. Under SCHED_FIFO the kernel's real-time throttling
    /// (`kernel.sched_rt_runtime_us`, 95 % by default) stops a thread that never sleeps for
    /// 50 ms every second: use it with `rt_priority = 0`, or set that sysctl to -1.
    #[serde(rename = "busy")]
    Busy,
}

impl Pacing {
    pub fn name(self) -> &'static str {
        match self {
            Pacing::Sleep => "sleep",
            Pacing::Busy => "busy",
        }
    }
}

impl DialectKind {
    pub fn name(self) -> &'static str {
        match self {
            DialectKind::Vmp => "vmp",
            DialectKind::Moog6dof2000e => "moog-6dof2000e",
            DialectKind::Smc3 => "smc3",
            DialectKind::OutputString => "output-string",
        }
    }
}

/// The daemon's settings (`[server]`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerSettings {
    /// The wire dialect: `"vmp"`, `"moog-6dof2000e"`, `"smc3"` or `"output-string"`. Default
    /// `"vmp"`.
    #[serde(default = "default_dialect")]
    pub dialect: DialectKind,
    /// UDP addresses to listen on (`"ip:port"`; port 0 picks a free one). Default
    /// `["127.0.0.1:7400"]` (the Moog base itself listens on 991); none for `smc3`.
    #[serde(default = "default_udp")]
    pub udp: Vec<SocketAddr>,
    /// TCP addresses to listen on (the dialect's own framing). Default `["127.0.0.1:7400"]`;
    /// `["127.0.0.1:7410"]` for `smc3` (raw SMC3 bytes, `socket://host:port` for pyserial).
    #[serde(default = "default_tcp")]
    pub tcp: Vec<SocketAddr>,
    /// Pseudo-terminals to serve the dialect's byte stream on, one per path: each path becomes
    /// a symlink to the pty's slave (`/dev/pts/N`), which a host opens as its serial port.
    /// An existing symlink there is replaced, anything else is refused; a path another daemon
    /// serves (its lock file `PATH.lock` is held) is refused, naming that daemon's pid.
    /// Default none. Stream
    /// dialects only (not `moog-6dof2000e`).
    #[serde(default)]
    pub serial: Vec<PathBuf>,
    /// Hosts allowed to talk to the daemon at all: IP addresses or CIDR blocks
    /// (`"10.0.0.0/8"`, `"::1"`; [`AllowList`], the same rule as the vmp dialect's list). Empty:
    /// everybody. Datagrams from others are dropped and counted (`denied`), TCP connections
    /// from others closed. Checked by the driver for every dialect (the dialect then decides
    /// which of the allowed hosts commands). A bad entry is an error naming the line.
    #[serde(default)]
    pub allow: AllowList,
    /// Receive buffer of each UDP socket (bytes; `SO_RCVBUF`, or `SO_RCVBUFFORCE` where the
    /// daemon has CAP_NET_ADMIN; the kernel accounts up to twice this, its overhead included).
    /// Sized for floods: it holds about 0.2 s of 85 000 datagrams/s of 0–1472 bytes, so the
    /// network thread losing its CPU for a while costs no good datagram (8 MiB still lost
    /// datagrams on a loaded 2-core machine, `vmp bench-serve --flood garbage`). Memory is
    /// taken only while datagrams wait. The kernel caps it at `net.core.rmem_max` without
    /// CAP_NET_ADMIN: the daemon then logs a warning with the size it got.
    /// 4096..=1073741824. Default 33554432 (32 MiB).
    #[serde(default = "default_udp_receive_buffer")]
    pub udp_receive_buffer: usize,
    /// Datagrams per second each UDP source that is not the commanding host may send (a token
    /// bucket holding a tenth of a second's worth, at least 16); beyond, they are dropped
    /// before the dialect and counted (`rate limited`). The commanding host has no limit.
    /// 0: no limit. Default 2000.
    #[serde(default = "default_udp_peer_rate_hz")]
    pub udp_peer_rate_hz: f64,
    /// Most TCP connections open at once (every listener together; lowered, with a warning, to
    /// what the descriptor limit `ulimit -n` leaves room for). When all are taken, the least
    /// recently active one that does not command, of the source holding the most, is closed
    /// to make room; when every one commands, the newcomer is turned away. Together with the serial ports at most 64 (the
    /// stream peers a dialect keeps). 1..=64. Default 32.
    #[serde(default = "default_tcp_max_connections")]
    pub tcp_max_connections: usize,
    /// Most TCP connections from one source address (an IPv4 address, an IPv6 /64) at once;
    /// a newcomer from a source that holds this many closes that source's least recently
    /// active connection that does not command (never another source's), so one host
    /// re-opening connections cannot push out the others. 1..=64. Default 8.
    #[serde(default = "default_tcp_max_per_source")]
    pub tcp_max_per_source: usize,
    /// A TCP connection that is not the commanding host and has been silent this long (s:
    /// nothing read from it, nothing written to it) is closed. Default 30.
    #[serde(default = "default_tcp_idle_timeout_s")]
    pub tcp_idle_timeout_s: f64,
    /// Reply bytes that may wait for one TCP connection's writer; a peer that lets more pile
    /// up does not read its replies and is disconnected. 4096..=67108864. Default 262144.
    #[serde(default = "default_tcp_peer_queue_bytes")]
    pub tcp_peer_queue_bytes: usize,
    /// Rate at which the driver hands the latest snapshot to the dialect when no input arrives
    /// (Hz; it is also handed over before every input). Default 250.
    #[serde(default = "default_plant_refresh_hz")]
    pub plant_refresh_hz: f64,
    /// Recorder file when `--record` is not given. Default none (no recording).
    #[serde(default)]
    pub record: Option<PathBuf>,
    /// Record every N-th controller tick. Default 1.
    #[serde(default = "default_record_every")]
    pub record_every: u64,
    /// Records the physics worker may queue ahead of the writer thread before it drops (and
    /// counts) them. Default 8192 (8 s at 1 kHz).
    #[serde(default = "default_record_queue")]
    pub record_queue: usize,
    /// How the physics thread waits for a tick: `"sleep"` (default) or `"busy"` ([`Pacing`]).
    #[serde(default)]
    pub pacing: Pacing,
    /// With `pacing = "sleep"`, the worker sleeps until this long before each tick's deadline,
    /// then spins (µs). Default 200.
    #[serde(default = "default_spin_us")]
    pub spin_us: u64,
    /// 1..=99: run the physics thread under SCHED_FIFO at this priority (Linux, needs
    /// CAP_SYS_NICE; falls back to normal scheduling with a warning). 0: off. Default 0.
    #[serde(default)]
    pub rt_priority: u8,
    /// The same for the network (tokio) thread; keep it below `rt_priority`. Default 0.
    #[serde(default)]
    pub net_rt_priority: u8,
    /// Lock the daemon's memory (`mlockall`), so no page fault — a page the guest handed back
    /// to a VM's host included — stalls the physics. Always on with `rt_priority` > 0; needs
    /// CAP_IPC_LOCK or a large enough `ulimit -l`. Default false.
    #[serde(default)]
    pub lock_memory: bool,
    /// Pin the physics thread to this CPU (Linux; 0-based, as in `taskset`). Pair it with
    /// `isolcpus`/`nohz_full` or a cgroup cpuset that keeps other work off that CPU. Default:
    /// not pinned.
    #[serde(default)]
    pub physics_cpu: Option<usize>,
    /// On SIGINT/SIGTERM, how long to wait for the dialect to park the platform (s).
    /// Default 30.
    #[serde(default = "default_shutdown_timeout_s")]
    pub shutdown_timeout_s: f64,
    /// The log's format on stderr: `"human"` (default; `vmp: <t> s <message>`) or `"json"`
    /// (one JSON object per line, for containers and log collectors). `vmp serve
    /// --log-format` overrides it.
    #[serde(default)]
    pub log_format: LogFormat,
    /// Interval of the metrics log line on stderr (s); 0 turns it off. Default 10.
    #[serde(default = "default_metrics_interval_s")]
    pub metrics_interval_s: f64,
    /// At most this many violations of each rule are listed with their bytes in the
    /// conformance report (all are counted, with the first and last time). Default 100.
    #[serde(default = "default_report_limit")]
    pub report_limit: usize,
    /// Where the live view (the page), `/metrics`, `/health` and the JSON API are served:
    /// `"ip:port"` (port 0 picks a free one) or `"off"`. Default `"127.0.0.1:7480"`
    /// ([`HTTP_PORT`], loopback only; `"0.0.0.0:7480"` for every interface, as in a
    /// container). Read-only: nothing served there commands the platform. An address that
    /// cannot be bound (the port is taken) is a warning, not an error: the daemon serves its
    /// controller without the page (`/health` is then unreachable too; see the daemon's
    /// `server::live`).
    #[serde(default = "default_http", deserialize_with = "http_address")]
    pub http: Option<SocketAddr>,
    /// Settings of the Moog dialect (`[server.moog]`).
    #[serde(default)]
    pub moog: MoogSettings,
    /// Settings of the vmp dialect (`[server.vmp]`; its own `allow` list applies on top of
    /// this table's, and the feedback stream rate is the host's `subscribe`, at most
    /// `stream_max_hz`).
    #[serde(default)]
    pub vmp: VmpSettings,
    /// Settings of the SMC3 dialect (`[server.smc3]`; see `protocol/smc3.md`, "Settings").
    /// The scale is checked against the platform when the daemon starts.
    #[serde(default)]
    pub smc3: Smc3Settings,
    /// Settings of the output-string dialect (`[server.output_string]`; see
    /// `protocol/output-string.md`, "Settings"), checked against the platform on loading.
    #[serde(default)]
    pub output_string: OutputStringSettings,
}

impl ServerSettings {
    /// Whether the daemon locks its memory: `lock_memory`, or real-time scheduling.
    pub fn locks_memory(&self) -> bool {
        self.lock_memory || self.rt_priority > 0
    }
}

pub fn default_dialect() -> DialectKind {
    DialectKind::Vmp
}
/// The default port of the vmp dialect (UDP and TCP).
pub const VMP_PORT: u16 = 7400;
pub fn default_udp() -> Vec<SocketAddr> {
    vec![SocketAddr::from(([127, 0, 0, 1], VMP_PORT))]
}
pub fn default_tcp() -> Vec<SocketAddr> {
    vec![SocketAddr::from(([127, 0, 0, 1], VMP_PORT))]
}
/// The default port of the output-string dialect (UDP and TCP).
pub const OUTPUT_STRING_PORT: u16 = 7420;
/// The default TCP port of the smc3 dialect (raw SMC3 bytes).
pub const SMC3_TCP_PORT: u16 = 7410;
/// The default port of the live view (`[server] http`).
pub const HTTP_PORT: u16 = 7480;
pub fn default_http() -> Option<SocketAddr> {
    Some(SocketAddr::from(([127, 0, 0, 1], HTTP_PORT)))
}

/// `http = "ip:port"` or `http = "off"`.
fn http_address<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<SocketAddr>, D::Error> {
    let text = String::deserialize(d)?;
    if text == "off" {
        return Ok(None);
    }
    text.parse().map(Some).map_err(|_| {
        serde::de::Error::custom(format!(
            "expected an \"ip:port\" address or \"off\", got {text:?}"
        ))
    })
}
pub fn default_udp_receive_buffer() -> usize {
    32 * 1024 * 1024
}
pub fn default_udp_peer_rate_hz() -> f64 {
    2000.0
}
pub fn default_tcp_max_connections() -> usize {
    32
}
pub fn default_tcp_max_per_source() -> usize {
    8
}
pub fn default_tcp_idle_timeout_s() -> f64 {
    30.0
}
pub fn default_tcp_peer_queue_bytes() -> usize {
    256 * 1024
}
pub fn default_plant_refresh_hz() -> f64 {
    250.0
}
pub fn default_record_every() -> u64 {
    1
}
pub fn default_record_queue() -> usize {
    8192
}
pub fn default_spin_us() -> u64 {
    200
}
pub fn default_shutdown_timeout_s() -> f64 {
    30.0
}
pub fn default_metrics_interval_s() -> f64 {
    10.0
}
pub fn default_report_limit() -> usize {
    100
}

impl Default for ServerSettings {
    fn default() -> Self {
        ServerSettings {
            dialect: default_dialect(),
            udp: default_udp(),
            tcp: default_tcp(),
            allow: AllowList::default(),
            udp_receive_buffer: default_udp_receive_buffer(),
            udp_peer_rate_hz: default_udp_peer_rate_hz(),
            tcp_max_connections: default_tcp_max_connections(),
            tcp_max_per_source: default_tcp_max_per_source(),
            tcp_idle_timeout_s: default_tcp_idle_timeout_s(),
            tcp_peer_queue_bytes: default_tcp_peer_queue_bytes(),
            plant_refresh_hz: default_plant_refresh_hz(),
            record: None,
            record_every: default_record_every(),
            record_queue: default_record_queue(),
            pacing: Pacing::default(),
            spin_us: default_spin_us(),
            rt_priority: 0,
            net_rt_priority: 0,
            lock_memory: false,
            physics_cpu: None,
            shutdown_timeout_s: default_shutdown_timeout_s(),
            log_format: LogFormat::default(),
            metrics_interval_s: default_metrics_interval_s(),
            report_limit: default_report_limit(),
            moog: MoogSettings::default(),
            vmp: VmpSettings::default(),
            smc3: Smc3Settings::default(),
            output_string: OutputStringSettings::default(),
            serial: Vec::new(),
            http: default_http(),
        }
    }
}

/// A `[server]` value that cannot be used: the key (below `server.`) and why. The loader
/// ([`super::parse`]) turns it into a [`ConfigError`] naming the file and the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`server.{key}`: {message}")]
pub struct InvalidSetting {
    pub key: String,
    pub message: String,
}

/// The error of a `[server]` check.
fn bad(key: &str, message: String) -> InvalidSetting {
    InvalidSetting {
        key: key.to_string(),
        message,
    }
}

/// Which listen keys a `[server]` table gives (the others take the dialect's defaults).
#[derive(Copy, Clone, Debug, Default)]
pub struct GivenKeys {
    pub udp: bool,
    pub tcp: bool,
}

impl ServerSettings {
    /// Only the `[server]` table of platform TOML text (absent: the defaults), read by the one
    /// loader ([`super::parse_server`]); errors name the file, the line and the key.
    pub fn from_platform_toml(text: &str, origin: &str) -> Result<ServerSettings, ConfigError> {
        super::parse_server(text, origin)
    }

    /// The embedded default (`config/server-default.toml`).
    pub fn embedded_default() -> Result<ServerSettings, ConfigError> {
        ServerSettings::from_platform_toml(DEFAULT_SERVER_TOML, DEFAULT_ORIGIN)
    }

    /// The settings of a `[server]` table as read (`None`: no table, the defaults), the
    /// listen addresses it does not give filled in for its dialect, checked.
    pub fn complete(
        read: Option<ServerSettings>,
        given: GivenKeys,
    ) -> Result<ServerSettings, InvalidSetting> {
        let mut s = read.unwrap_or_default();
        s.apply_dialect_defaults(given.udp, given.tcp);
        s.validate()?;
        Ok(s)
    }

    /// The listen addresses of the dialect when the file gives none: `smc3` is a byte stream
    /// (no UDP) on its own TCP port ([`SMC3_TCP_PORT`]); `output-string` listens on its own
    /// port ([`OUTPUT_STRING_PORT`], UDP and TCP); the others keep the named defaults.
    pub fn apply_dialect_defaults(&mut self, udp_given: bool, tcp_given: bool) {
        if self.dialect == DialectKind::Smc3 {
            if !udp_given {
                self.udp = Vec::new();
            }
            if !tcp_given {
                self.tcp = vec![SocketAddr::from(([127, 0, 0, 1], SMC3_TCP_PORT))];
            }
        }
        if self.dialect == DialectKind::OutputString {
            let own = SocketAddr::from(([127, 0, 0, 1], OUTPUT_STRING_PORT));
            if !udp_given {
                self.udp = vec![own];
            }
            if !tcp_given {
                self.tcp = vec![own];
            }
        }
    }

    /// Whether the dialect's settings fit the platform (the SMC3 scale: one entry per
    /// actuator, rotary actuators, 2 or 3 of them); what `vmp check`, `vmp run` and `vmp serve`
    /// all check when they load a file.
    pub fn check_fit(&self, platform: &Platform) -> Result<(), InvalidSetting> {
        if self.dialect == DialectKind::Smc3 {
            let info = super::platform_info(platform);
            self.smc3.resolve_scale(&info).map_err(|e| InvalidSetting {
                key: "smc3".into(),
                message: e.to_string(),
            })?;
        }
        if self.dialect == DialectKind::OutputString {
            let info = super::platform_info(platform);
            let bad = |message: String| InvalidSetting {
                key: "output_string".into(),
                message,
            };
            let r = self
                .output_string
                .resolve(&info)
                .map_err(|e| bad(e.to_string()))?;
            let streams = !self.tcp.is_empty() || !self.serial.is_empty();
            if streams && !r.frames_streams() {
                return Err(bad(
                    vmp_protocol::output_string::OutputStringSettingsError::Unframeable.to_string(),
                ));
            }
        }
        Ok(())
    }

    /// Check the numbers and the dialect's own settings.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        self.validate_endpoints()?;
        self.validate_network()?;
        self.validate_worker()?;
        self.validate_dialect()
    }

    /// What the daemon listens on: at least one endpoint, the transports the dialect has, the
    /// serial paths once each, the live view on a port of its own.
    fn validate_endpoints(&self) -> Result<(), InvalidSetting> {
        if self.udp.is_empty() && self.tcp.is_empty() && self.serial.is_empty() {
            return Err(bad(
                "udp",
                "expected at least one address to listen on (udp, tcp or serial)".into(),
            ));
        }
        if self.dialect == DialectKind::Moog6dof2000e && !self.serial.is_empty() {
            return Err(bad(
                "serial",
                "the moog-6dof2000e interface is UDP only: no serial ports".into(),
            ));
        }
        for (i, p) in self.serial.iter().enumerate() {
            if p.as_os_str().is_empty() {
                return Err(bad("serial", "an empty path".into()));
            }
            if self.serial[..i].contains(p) {
                return Err(bad("serial", format!("{} is given twice", p.display())));
            }
        }
        if self.dialect == DialectKind::Smc3 && !self.udp.is_empty() {
            return Err(bad(
                "udp",
                "the smc3 interface is a byte stream (serial, tcp): no UDP addresses".into(),
            ));
        }
        if self.dialect == DialectKind::Moog6dof2000e && self.udp.is_empty() {
            return Err(bad(
                "udp",
                "the moog-6dof2000e interface is UDP only: give a UDP address".into(),
            ));
        }
        if let Some(http) = self.http {
            if self.tcp.iter().any(|t| {
                t.port() == http.port()
                    && http.port() != 0
                    && (t.ip() == http.ip()
                        || t.ip().is_unspecified()
                        || http.ip().is_unspecified())
            }) {
                return Err(bad(
                    "http",
                    format!("{http} is also a tcp address: give the live view a port of its own"),
                ));
            }
        }
        Ok(())
    }

    /// The network's numbers: refresh rate, buffers, connection table, per-source rates.
    fn validate_network(&self) -> Result<(), InvalidSetting> {
        if !(self.plant_refresh_hz.is_finite() && (1.0..=10_000.0).contains(&self.plant_refresh_hz))
        {
            return Err(bad(
                "plant_refresh_hz",
                format!("expected 1..=10000 Hz, got {}", self.plant_refresh_hz),
            ));
        }
        for (key, v, range) in [
            (
                "udp_receive_buffer",
                self.udp_receive_buffer,
                4096..=1 << 30,
            ),
            ("tcp_max_connections", self.tcp_max_connections, 1..=64),
            ("tcp_max_per_source", self.tcp_max_per_source, 1..=64),
            (
                "tcp_peer_queue_bytes",
                self.tcp_peer_queue_bytes,
                4096..=1 << 26,
            ),
        ] {
            if !range.contains(&v) {
                let (lo, hi) = range.into_inner();
                return Err(bad(key, format!("expected {lo}..={hi}, got {v}")));
            }
        }
        if !(self.udp_peer_rate_hz.is_finite() && (0.0..=1e7).contains(&self.udp_peer_rate_hz)) {
            return Err(bad(
                "udp_peer_rate_hz",
                format!("expected 0..=10000000 Hz, got {}", self.udp_peer_rate_hz),
            ));
        }
        if self.tcp_max_connections + self.serial.len() > 64 {
            return Err(bad(
                "tcp_max_connections",
                format!(
                    "{} connections and {} serial ports: a dialect keeps at most 64 stream peers",
                    self.tcp_max_connections,
                    self.serial.len()
                ),
            ));
        }
        if !(self.tcp_idle_timeout_s.is_finite()
            && (0.1..=86_400.0).contains(&self.tcp_idle_timeout_s))
        {
            return Err(bad(
                "tcp_idle_timeout_s",
                format!("expected 0.1..=86400 s, got {}", self.tcp_idle_timeout_s),
            ));
        }
        Ok(())
    }

    /// The recorder, the physics worker's pacing and scheduling, shutdown and the log.
    fn validate_worker(&self) -> Result<(), InvalidSetting> {
        if self.record_every == 0 {
            return Err(bad("record_every", "expected at least 1".into()));
        }
        if !(16..=1_000_000).contains(&self.record_queue) {
            return Err(bad(
                "record_queue",
                format!("expected 16..=1000000, got {}", self.record_queue),
            ));
        }
        if self.spin_us > 10_000 {
            return Err(bad(
                "spin_us",
                format!("expected 0..=10000 µs, got {}", self.spin_us),
            ));
        }
        for (key, v) in [
            ("rt_priority", self.rt_priority),
            ("net_rt_priority", self.net_rt_priority),
        ] {
            if v > 99 {
                return Err(bad(key, format!("expected 0..=99, got {v}")));
            }
        }
        if let Some(cpu) = self.physics_cpu {
            if cpu >= 1024 {
                return Err(bad(
                    "physics_cpu",
                    format!("expected a CPU number 0..=1023, got {cpu}"),
                ));
            }
        }
        if !(self.shutdown_timeout_s.is_finite() && self.shutdown_timeout_s >= 0.0) {
            return Err(bad(
                "shutdown_timeout_s",
                format!(
                    "expected a finite number ≥ 0, got {}",
                    self.shutdown_timeout_s
                ),
            ));
        }
        if !(self.metrics_interval_s.is_finite() && self.metrics_interval_s >= 0.0) {
            return Err(bad(
                "metrics_interval_s",
                format!(
                    "expected a finite number ≥ 0, got {}",
                    self.metrics_interval_s
                ),
            ));
        }
        Ok(())
    }

    /// The settings of the dialect served (the SMC3 scale is checked against the platform).
    fn validate_dialect(&self) -> Result<(), InvalidSetting> {
        match self.dialect {
            DialectKind::Moog6dof2000e => self
                .moog
                .validate()
                .map_err(|e| bad("moog", e.to_string()))?,
            DialectKind::Vmp => self.vmp.validate().map_err(|e| bad("vmp", e.to_string()))?,
            // Checked against the platform by `check_fit` when the file is loaded.
            DialectKind::Smc3 | DialectKind::OutputString => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_default_equals_the_named_defaults() {
        let s = ServerSettings::embedded_default().expect("the embedded default parses");
        assert_eq!(s, ServerSettings::default());
    }

    #[test]
    fn embedded_default_platform_is_the_t3r3() {
        use crate::config::{self, builtin};
        let mut a = config::parse(DEFAULT_SERVER_TOML, DEFAULT_ORIGIN)
            .unwrap()
            .file;
        let mut b = config::parse(builtin::T3R3, "t3r3").unwrap().file;
        assert!(a.server.is_some());
        a.server = None;
        b.server = None;
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let text = "[geometry]\nx = 1\n[server]\ndialect = \"vmp\"\n\nlisten_on = 3\n";
        let e = ServerSettings::from_platform_toml(text, "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml:6: unknown field `listen_on`"), "{e}");
    }

    #[test]
    fn unknown_dialect_key_is_named() {
        let text = "[server.moog]\nwatchdog = 1\n";
        let e = ServerSettings::from_platform_toml(text, "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("watchdog"), "{e}");
    }

    #[test]
    fn bad_numbers_are_refused() {
        for (text, key) in [
            ("[server]\nrecord_every = 0\n", "record_every"),
            ("[server]\nplant_refresh_hz = -1.0\n", "plant_refresh_hz"),
            ("[server]\nallow = [\"10.0.0.0/33\"]\n", "allow"),
            ("[server]\nudp = []\ntcp = []\n", "udp"),
            ("[server]\ndialect = \"moog-6dof2000e\"\nudp = []\n", "udp"),
            ("[server.vmp]\nwatchdog_ms = 0\n", "vmp"),
            ("[server]\nphysics_cpu = 4096\n", "physics_cpu"),
            ("[server]\nudp_receive_buffer = 100\n", "udp_receive_buffer"),
            ("[server]\nudp_peer_rate_hz = -1.0\n", "udp_peer_rate_hz"),
            ("[server]\ntcp_max_connections = 0\n", "tcp_max_connections"),
            ("[server]\ntcp_max_per_source = 0\n", "tcp_max_per_source"),
            ("[server]\ntcp_idle_timeout_s = 0.0\n", "tcp_idle_timeout_s"),
            (
                "[server]\ntcp_peer_queue_bytes = 10\n",
                "tcp_peer_queue_bytes",
            ),
            ("[server]\npacing = \"fast\"\n", "fast"),
            (
                "[server]\ndialect = \"moog-6dof2000e\"\n[server.moog]\nwatchdog_s = 0.0\n",
                "moog",
            ),
        ] {
            let e = ServerSettings::from_platform_toml(text, "f.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        let e = ServerSettings::from_platform_toml("[server]\ndialect = \"smc9\"\n", "f")
            .unwrap_err()
            .to_string();
        assert!(e.contains("smc9"), "{e}");
    }

    #[test]
    fn the_http_address_is_read_turned_off_or_refused_by_line() {
        let d = ServerSettings::from_platform_toml("[server]\n", "f.toml").unwrap();
        assert_eq!(d.http, Some("127.0.0.1:7480".parse().unwrap()));
        let s =
            ServerSettings::from_platform_toml("[server]\nhttp = \"0.0.0.0:0\"\n", "f").unwrap();
        assert_eq!(s.http, Some("0.0.0.0:0".parse().unwrap()));
        let s = ServerSettings::from_platform_toml("[server]\nhttp = \"off\"\n", "f").unwrap();
        assert_eq!(s.http, None);
        for (text, want) in [
            (
                "[server]\ndialect = \"vmp\"\nhttp = \"localhost\"\n",
                "f.toml:3: ",
            ),
            ("[server]\nhttp = \"127.0.0.1:99999\"\n", "f.toml:2: "),
            ("[server]\nhttp = 7480\n", "f.toml:2: "),
            ("[server]\nhttp = \"\"\n", "\"off\""),
            (
                "[server]\ntcp = [\"127.0.0.1:7400\"]\nhttp = \"127.0.0.1:7400\"\n",
                "server.http",
            ),
            (
                "[server]\ntcp = [\"0.0.0.0:7480\"]\nhttp = \"127.0.0.1:7480\"\n",
                "also a tcp address",
            ),
        ] {
            let e = ServerSettings::from_platform_toml(text, "f.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains(want) && e.contains("http"), "{text}: {e}");
        }
        // Port 0 on both: two free ports, no clash.
        let s = ServerSettings::from_platform_toml(
            "[server]\ntcp = [\"127.0.0.1:0\"]\nhttp = \"127.0.0.1:0\"\n",
            "f",
        )
        .unwrap();
        assert!(s.http.is_some());
    }

    #[test]
    fn pacing_and_pinning_are_read() {
        let s = ServerSettings::from_platform_toml(
            "[server]\npacing = \"busy\"\nphysics_cpu = 1\nlock_memory = true\n",
            "f.toml",
        )
        .unwrap();
        assert_eq!(
            (s.pacing, s.physics_cpu, s.lock_memory),
            (Pacing::Busy, Some(1), true)
        );
        let d = ServerSettings::from_platform_toml("[server]\n", "f.toml").unwrap();
        assert_eq!(
            (d.pacing, d.physics_cpu, d.lock_memory),
            (Pacing::Sleep, None, false)
        );
    }

    #[test]
    fn a_bad_allow_entry_names_the_file_the_line_and_the_entry() {
        for text in [
            "[server]\ndialect = \"vmp\"\nallow = [\"10.0.0.1\", \"banana\"]\n",
            "[server]\ndialect = \"vmp\"\n[server.vmp]\nwatchdog_ms = 500\nallow = [\"banana\"]\n",
        ] {
            let e = ServerSettings::from_platform_toml(text, "f.toml")
                .unwrap_err()
                .to_string();
            let line = text.lines().position(|l| l.contains("banana")).unwrap() + 1;
            assert!(e.starts_with(&format!("f.toml:{line}: ")), "{e}");
            assert!(e.contains("allow entry `banana`"), "{e}");
        }
    }

    /// `[server] allow` (the driver's) and `[server.vmp] allow` (the dialect's) had two parsers
    /// that disagreed: `::ffff:10.0.0.1` admitted 10.0.0.1 in the dialect and nobody in the
    /// driver. Both are one type now, with one rule: a mapped address is its IPv4 address.
    mod allow_list_ipv4_mapped_entry_disagreed {
        use super::*;

        #[test]
        fn the_driver_and_the_dialect_admit_the_same_hosts() {
            let text = "[server]\nallow = [\"::ffff:10.0.0.1\"]\n\
                        [server.vmp]\nallow = [\"::ffff:10.0.0.1\"]\n";
            let s = ServerSettings::from_platform_toml(text, "f.toml").unwrap();
            assert_eq!(s.allow, s.vmp.allow);
            for (host, admitted) in [
                ("10.0.0.1", true),
                ("::ffff:10.0.0.1", true),
                ("10.0.0.2", false),
                ("::1", false),
            ] {
                let ip = host.parse().unwrap();
                assert_eq!(s.allow.admits(ip), admitted, "driver, {host}");
                assert_eq!(s.vmp.allow.admits(ip), admitted, "dialect, {host}");
            }
        }
    }
}
