//! `vmp shadow`'s arguments: how to forward ([`Forward`]), the settings the command line
//! makes ([`ShadowSettings`]), the real controller ([`Real`]) and what to listen on, each
//! checked before anything starts.

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

use super::{relay, ShadowError};
use crate::config::{DialectKind, ServerSettings};
use crate::sys::sched;

/// Who forwards the traffic between the host and the real controller.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum Forward {
    /// The shadow's own relay threads, in user space (every transport).
    #[default]
    Relay,
    /// The kernel (an nftables DNAT table), the shadow watching through a packet tap: no
    /// user-space hop on the path (Linux, UDP and TCP, CAP_NET_ADMIN + CAP_NET_RAW).
    Kernel,
}

impl Forward {
    pub fn name(self) -> &'static str {
        match self {
            Forward::Relay => "relay",
            Forward::Kernel => "kernel",
        }
    }
}

/// `vmp shadow`: its settings, one per flag of `vmp shadow --help` (which says what each does).
#[derive(Debug, Clone)]
pub struct ShadowSettings {
    /// The platform file (`[server]`: the dialect and the addresses to listen on).
    pub config: PathBuf,
    /// The real controller: HOST:PORT, or the path of a serial device.
    pub real: String,
    /// ADDR:PORTs (or a pty path) to listen on instead of the `[server]` addresses.
    pub listen: Vec<String>,
    /// Both sides recorded here and beside it (`R.model.csv`).
    pub record: Option<PathBuf>,
    /// The final report as JSON.
    pub report: Option<PathBuf>,
    /// The sliding window of the per-second line, s.
    pub window: f64,
    /// Capacity of the queue from the relay to the model, events.
    pub queue: usize,
    /// No per-second line.
    pub quiet: bool,
    /// How long the real controller had been running when the shadow started, s.
    pub model_boot: Option<f64>,
    /// UDP: how long the relay polls for a reply after forwarding, µs.
    pub spin_us: u64,
    /// The relay threads' SCHED_FIFO priority (0: normal scheduling).
    pub rt_priority: u8,
    /// The CPU the relay threads are pinned to (the model and tap kept off it).
    pub cpu: Option<usize>,
    /// UDP: poll the sockets in a loop, never sleeping.
    pub busy_poll: bool,
    /// Who forwards the traffic.
    pub forward: Forward,
}

impl ShadowSettings {
    /// The kernel path has no relay threads to tune: the first relay option given (`--cpu`
    /// keeps its meaning there: the CPU the traffic is on, the shadow's threads kept off it).
    pub(super) fn relay_option_given(&self) -> Option<&'static str> {
        if self.rt_priority != 0 {
            Some("--rt-priority")
        } else if self.busy_poll {
            Some("--busy-poll")
        } else if self.spin_us != 0 {
            Some("--spin-us")
        } else {
            None
        }
    }

    /// The relay threads' scheduling.
    pub fn tuning(&self) -> relay::Tuning {
        relay::Tuning {
            rt_priority: self.rt_priority,
            cpu: self.cpu,
            busy_poll: self.busy_poll,
        }
    }
}

/// Check the relay's tuning before anything starts; the CPUs the model thread may use (every
/// CPU the process may run on but the relay's), when the relay is pinned.
pub(super) fn check_tuning(t: &relay::Tuning) -> Result<Option<Vec<usize>>, ShadowError> {
    if t.rt_priority > relay::MAX_RT_PRIORITY {
        return Err(ShadowError::RtPriority(t.rt_priority));
    }
    let Some(cpu) = t.cpu else {
        return Ok(None);
    };
    let allowed = sched::allowed_cpus().unwrap_or_default();
    if !allowed.contains(&cpu) {
        let list: Vec<String> = allowed.iter().map(|c| c.to_string()).collect();
        return Err(ShadowError::Cpu {
            cpu,
            allowed: if list.is_empty() {
                "(unknown)".into()
            } else {
                list.join(",")
            },
        });
    }
    let others: Vec<usize> = allowed.into_iter().filter(|&c| c != cpu).collect();
    // One CPU only: the model shares it (it is niced).
    Ok((!others.is_empty()).then_some(others))
}

/// The real controller.
#[derive(Clone, Debug, PartialEq)]
pub enum Real {
    Addr(SocketAddr),
    Device(PathBuf),
}

impl Real {
    /// A path (starts with `/` or `.`) is a device; anything else is resolved as HOST:PORT.
    pub fn parse(s: &str) -> Result<Real, ShadowError> {
        if s.starts_with('/') || s.starts_with('.') {
            return Ok(Real::Device(PathBuf::from(s)));
        }
        let mut it = s
            .to_socket_addrs()
            .map_err(|e| ShadowError::Resolve(s.to_string(), e))?;
        it.next()
            .map(Real::Addr)
            .ok_or_else(|| ShadowError::NoAddress(s.to_string()))
    }
}

/// What to listen on.
pub(super) struct Listen {
    pub(super) udp: Vec<SocketAddr>,
    pub(super) tcp: Vec<SocketAddr>,
    pub(super) serial: Vec<PathBuf>,
}

pub(super) fn listen_for(
    real: &Real,
    settings: &ServerSettings,
    args: &ShadowSettings,
    origin: &str,
) -> Result<Listen, ShadowError> {
    let kind = settings.dialect;
    match real {
        Real::Device(p) => {
            if kind != DialectKind::Smc3 {
                return Err(ShadowError::SerialNotSpoken {
                    path: p.display().to_string(),
                    dialect: kind.name(),
                });
            }
            let serial: Vec<PathBuf> = if args.listen.is_empty() {
                settings.serial.clone()
            } else {
                args.listen.iter().map(PathBuf::from).collect()
            };
            if serial.is_empty() {
                return Err(ShadowError::NothingToListen(origin.into(), "serial path"));
            }
            Ok(Listen {
                udp: vec![],
                tcp: vec![],
                serial,
            })
        }
        Real::Addr(_) => {
            let (mut udp, mut tcp) = (settings.udp.clone(), settings.tcp.clone());
            if !args.listen.is_empty() {
                let addrs = args
                    .listen
                    .iter()
                    .map(|s| s.parse().map_err(|_| ShadowError::BadListen(s.clone())))
                    .collect::<Result<Vec<SocketAddr>, _>>()?;
                udp = if kind == DialectKind::Smc3 {
                    vec![]
                } else {
                    addrs.clone()
                };
                tcp = if kind == DialectKind::Moog6dof2000e {
                    vec![]
                } else {
                    addrs
                };
            }
            if udp.is_empty() && tcp.is_empty() {
                return Err(ShadowError::NothingToListen(
                    origin.into(),
                    "udp or tcp address",
                ));
            }
            Ok(Listen {
                udp,
                tcp,
                serial: vec![],
            })
        }
    }
}
