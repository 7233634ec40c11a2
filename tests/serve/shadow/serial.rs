//! SMC3 through a pseudo-terminal: the shadow publishes a pty in front of a "real" serial
//! device (here a `vmp serve` smc3 daemon's pty).

use std::path::{Path, PathBuf};

use crate::serve_common::root;

/// config/smc3-2dof.toml with its pty link in `dir` (named `link`), TCP on port 0, no live
/// view.
pub fn smc3_config(dir: &Path, name: &str, link: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/smc3-2dof.toml")).expect("smc3");
    let serial = "serial = [\"/tmp/vmp-smc3\"]";
    let tcp = "tcp = [\"127.0.0.1:7410\"]";
    let http = "http = \"127.0.0.1:7480\"";
    assert!(text.contains(serial) && text.contains(tcp) && text.contains(http));
    let text = text
        .replace(
            serial,
            &format!("serial = [\"{}\"]", dir.join(link).display()),
        )
        .replace(tcp, "tcp = [\"127.0.0.1:0\"]\nmetrics_interval_s = 0.0")
        .replace(http, "http = \"off\"");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write config");
    path
}
