//! The nftables table that has the kernel forward the shadow's traffic: one `ip` table named
//! after the shadow's first listen port (`vmp_shadow_<port>`), installed with `nft -f -` (the
//! ruleset on stdin, in one transaction that first deletes a table of that name left by an
//! earlier run), deleted again by [`Table`]'s drop.

use std::io::Write as _;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::process::{Command, Stdio};

use super::packet::Proto;
use super::KernelError;

/// What the kernel forwards: each listen address of each transport to the real controller.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rules {
    pub listens: Vec<(Proto, SocketAddrV4)>,
    pub real: SocketAddrV4,
    /// The real controller is not on this machine: the forwarded packets leave with this
    /// machine's address (masquerade), so that the replies come back through it.
    pub masquerade: bool,
}

/// The table's name for a shadow whose first listen port is `port`.
pub fn table_name(port: u16) -> String {
    format!("vmp_shadow_{port}")
}

impl Rules {
    /// The ruleset for `nft -f -`: a transaction that deletes a stale table of the name (the
    /// empty `table` line makes sure there is one to delete) and installs the new one.
    pub fn ruleset(&self, name: &str) -> String {
        let r = self.real;
        let mut dnat = String::new();
        let mut masq = String::new();
        for (proto, l) in &self.listens {
            let p = proto.name();
            // 0.0.0.0: every address of this machine (and only those: a packet passing
            // through to another machine's port is not taken).
            let to = if l.ip().is_unspecified() {
                "fib daddr type local".to_string()
            } else {
                format!("ip daddr {}", l.ip())
            };
            dnat += &format!("    {to} {p} dport {} dnat to {r}\n", l.port());
            let line = format!(
                "    ip daddr {} {p} dport {} ct status dnat masquerade\n",
                r.ip(),
                r.port()
            );
            if !masq.contains(&line) {
                masq += &line;
            }
        }
        let mut s = format!("table ip {name} {{}}\ndelete table ip {name}\ntable ip {name} {{\n");
        s += "  chain out {\n    type nat hook output priority -100; policy accept;\n";
        s += &dnat;
        s += "  }\n  chain pre {\n    type nat hook prerouting priority -100; policy accept;\n";
        s += &dnat;
        s += "  }\n";
        if self.masquerade {
            s += "  chain post {\n    type nat hook postrouting priority 100; policy accept;\n";
            s += &masq;
            s += "  }\n";
        }
        s += "}\n";
        s
    }
}

/// Run `nft -f -` with `input` on stdin; its stderr in the error.
fn nft(input: &str) -> Result<(), KernelError> {
    let mut child = Command::new("nft")
        .args(["-f", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(KernelError::NoNft)?;
    if let Some(mut stdin) = child.stdin.take() {
        // A write error shows as nft's own complaint (or exit status) below.
        let _ = stdin.write_all(input.as_bytes());
    }
    let out = child.wait_with_output().map_err(KernelError::NoNft)?;
    if out.status.success() {
        return Ok(());
    }
    Err(KernelError::Nft {
        status: out.status.to_string(),
        stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
    })
}

/// An installed table; dropping it deletes it.
#[derive(Debug)]
pub struct Table {
    pub name: String,
}

impl Table {
    /// Install `rules` as table `name` (replacing a stale one of that name).
    pub fn install(name: &str, rules: &Rules) -> Result<Table, KernelError> {
        nft(&rules.ruleset(name))?;
        Ok(Table {
            name: name.to_string(),
        })
    }

    /// Delete the table now; why not if nft refused.
    pub fn delete(&mut self) -> Result<(), KernelError> {
        if self.name.is_empty() {
            return Ok(());
        }
        let r = nft(&format!("delete table ip {}\n", self.name));
        self.name.clear();
        r
    }
}

impl Drop for Table {
    fn drop(&mut self) {
        let name = self.name.clone();
        match self.delete() {
            Ok(()) => {
                if !name.is_empty() {
                    tracing::info!("shadow: nftables table ip {name} deleted");
                }
            }
            Err(e) => tracing::warn!(
                "shadow: the nftables table ip {name} could not be deleted ({e}): remove it \
                 with `nft delete table ip {name}`"
            ),
        }
    }
}

/// Whether `ip` is an address of this machine (a socket can be bound to it).
pub fn is_local(ip: Ipv4Addr) -> bool {
    ip.is_loopback()
        || ip.is_unspecified()
        || std::net::UdpSocket::bind(SocketAddrV4::new(ip, 0)).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ruleset_dnats_each_listen_address_and_masquerades_for_a_remote_real() {
        let rules = Rules {
            listens: vec![
                (Proto::Udp, "127.0.0.1:7501".parse().unwrap()),
                (Proto::Tcp, "0.0.0.0:7501".parse().unwrap()),
            ],
            real: "10.1.2.3:991".parse().unwrap(),
            masquerade: true,
        };
        let s = rules.ruleset(&table_name(7501));
        let expect = "table ip vmp_shadow_7501 {}\n\
            delete table ip vmp_shadow_7501\n\
            table ip vmp_shadow_7501 {\n\
            \x20 chain out {\n\
            \x20   type nat hook output priority -100; policy accept;\n\
            \x20   ip daddr 127.0.0.1 udp dport 7501 dnat to 10.1.2.3:991\n\
            \x20   fib daddr type local tcp dport 7501 dnat to 10.1.2.3:991\n\
            \x20 }\n\
            \x20 chain pre {\n\
            \x20   type nat hook prerouting priority -100; policy accept;\n\
            \x20   ip daddr 127.0.0.1 udp dport 7501 dnat to 10.1.2.3:991\n\
            \x20   fib daddr type local tcp dport 7501 dnat to 10.1.2.3:991\n\
            \x20 }\n\
            \x20 chain post {\n\
            \x20   type nat hook postrouting priority 100; policy accept;\n\
            \x20   ip daddr 10.1.2.3 udp dport 991 ct status dnat masquerade\n\
            \x20   ip daddr 10.1.2.3 tcp dport 991 ct status dnat masquerade\n\
            \x20 }\n\
            }\n";
        assert_eq!(s, expect);
        // A real controller on this machine: no masquerade.
        let local = Rules {
            masquerade: false,
            ..rules
        };
        assert!(!local.ruleset("t").contains("postrouting"));
    }
}
