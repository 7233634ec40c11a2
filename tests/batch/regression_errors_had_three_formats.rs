//! Regression: one refused file, three formats. `vmp view` and `vmp compare` printed the OS
//! error twice (`cannot read: No such file or directory (os error 2): No such file or
//! directory (os error 2)`), `vmp run` said "cannot read FILE", a NaN was "FILE: line 3,
//! column 2 (`a`)" in `vmp compare` and "FILE:3: column `a`" in `vmp run`, and an empty cell
//! was shown as two backticks. Now every command says `FILE: cannot read: <os error>` (the OS
//! error once) and `FILE:LINE: column `NAME`: CELL is not a finite number`, CELL being the cell
//! in backticks or "an empty cell".

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common;
use common::*;

/// The commands that read a CSV file, each with the header it wants and its first data column.
const COMMANDS: [(&str, &str, &str); 4] = [
    ("run", "t,m1,m2,m3", "m1"),
    ("compare", FIT_HEADER, "thetam1"),
    ("fit", FIT_HEADER, "thetam1"),
    ("view", FIT_HEADER, "thetam1"),
];
const FIT_HEADER: &str = "t,thetam1,thetam2,thetam3,target1,target2,target3";

/// 20 rows under `header`, the second data column of line 3 replaced by `cell` when given.
fn file(header: &str, cell: Option<&str>) -> String {
    let cols = header.split(',').count();
    let mut s = format!("{header}\n");
    for k in 0..20usize {
        let mut row: Vec<String> = vec![format!("{}", k as f64 / 100.0)];
        row.extend((1..cols).map(|c| format!("{}", (k * c) as f64 * 1e-3)));
        if let (1, Some(cell)) = (k, cell) {
            row[1] = cell.to_string();
        }
        s += &(row.join(",") + "\n");
    }
    s
}

/// `vmp COMMAND` on `path` (`good` the other side of a compare): its exit code and stderr.
/// A `vmp view` that did not exit within a minute (it serves a file it accepted) is killed.
fn refuse(command: &str, path: &Path, good: &Path) -> (Option<i32>, String) {
    let config = root().join("config/t1r2.toml");
    let mut cmd = vmp();
    cmd.arg(command);
    match command {
        "run" => cmd
            .arg("--config")
            .arg(&config)
            .arg("--input")
            .arg(path)
            .arg("--output")
            .arg(tmp("regression_three_formats_never.csv")),
        "compare" => cmd.arg(path).arg(good),
        "fit" => cmd
            .arg("--config")
            .arg(&config)
            .arg("--recording")
            .arg(path)
            .args(["--free", "plate.mass"]),
        _ => cmd
            .arg(path)
            .arg("--config")
            .arg(&config)
            .args(["--http", "127.0.0.1:0"]),
    };
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the vmp binary runs");
    wait(child, command)
}

fn wait(mut child: std::process::Child, command: &str) -> (Option<i32>, String) {
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("vmp {command} did not refuse the file within a minute");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("stderr");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_command_refuses_a_file_in_one_format() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = dir.path();
    for (command, header, column) in COMMANDS {
        let good = d.join(format!("{command}_good.csv"));
        std::fs::write(&good, file(header, None)).expect("write");

        // A file that cannot be read: the OS error, once.
        let missing = d.join(format!("{command}_missing.csv"));
        let (code, err) = refuse(command, &missing, &good);
        assert_eq!(code, Some(2), "vmp {command}: {err}");
        let want = format!(
            "{}: cannot read: No such file or directory (os error 2)",
            missing.display()
        );
        assert!(
            err.contains(&want),
            "vmp {command}: expected `{want}` in: {err}"
        );
        assert_eq!(
            err.matches("No such file or directory").count(),
            1,
            "vmp {command}: the OS error once: {err}"
        );

        // A NaN and an empty cell at line 3, column `column`.
        for (cell, shown, name) in [("NaN", "`NaN`", "nan"), ("", "an empty cell", "empty")] {
            let path = d.join(format!("{command}_{name}.csv"));
            std::fs::write(&path, file(header, Some(cell))).expect("write");
            let (code, err) = refuse(command, &path, &good);
            assert_eq!(code, Some(2), "vmp {command} {name}: {err}");
            let want = format!(
                "{}:3: column `{column}`: {shown} is not a finite number",
                path.display()
            );
            assert!(
                err.contains(&want),
                "vmp {command} {name}: expected `{want}` in: {err}"
            );
            assert!(!err.contains("``"), "vmp {command} {name}: {err}");
            assert!(!err.contains("line 3"), "vmp {command} {name}: {err}");
        }
    }
}
