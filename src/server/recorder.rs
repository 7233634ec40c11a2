//! The recorder of `vmp serve --record FILE.csv`: a writer thread fed by a bounded channel.
//!
//! `FILE.csv` has the columns of `vmp run` ([`crate::recording::header`]) for every N-th tick,
//! then what the host sent, all numeric:
//!
//! - `host_kind`: the code of the last host command accepted since the previous row (0: none),
//!   as the dialect labels it ([`vmp_protocol::Event::HostCommand`]`::code`: Moog the motion
//!   command word, 130 NEW POSITION, 180 ENGAGE, …; vmp the message type; SMC3 a hash of the
//!   command's name).
//! - `host_count`: how many host commands were accepted since the previous row.
//! - `host_nonfinite`: bit i set when value i+1 of that command was NaN or infinite (written
//!   as 0: `vmp compare` takes finite numbers only).
//! - `host_v1..host_v6`: the values of that last command as the host sent them (its frame and
//!   units; 0 where a command has fewer values or the value was not finite).
//!
//! Next to it, `FILE.replay.csv` (`t,m1..mN`) holds the actuator targets in force, one row per
//! change, at the tick it took effect: `vmp run --input FILE.replay.csv` replays the session
//! tick for tick (the physics is deterministic), and `vmp compare` compares the two. Drive
//! fractions (a Moog FAULT 3 turns the drives off) are not replayed.
//!
//! The physics worker only ever `try_send`s: a full queue drops the record (counted).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

use crate::recording::{header, write_row};
use crate::sim::Snapshot;

use super::worker::Record;

/// The path of the replay input next to a recording.
pub fn replay_path(record: &Path) -> PathBuf {
    let stem = record
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "record".into());
    record.with_file_name(format!("{stem}.replay.csv"))
}

/// What the writer did.
#[derive(Clone, Debug, Default)]
pub struct RecorderReport {
    pub rows: u64,
    pub replay_rows: u64,
    pub error: Option<String>,
}

/// A running recorder.
pub struct Recorder {
    pub tx: SyncSender<Record>,
    thread: JoinHandle<RecorderReport>,
}

impl Recorder {
    /// Create both files and start the writer thread.
    pub fn start(
        path: &Path,
        n: usize,
        rate: f64,
        every: u64,
        queue: usize,
    ) -> std::io::Result<Recorder> {
        let main = BufWriter::with_capacity(1 << 16, File::create(path)?);
        let replay = BufWriter::new(File::create(replay_path(path))?);
        let (tx, rx) = sync_channel(queue);
        let thread = std::thread::Builder::new()
            .name("vmp-recorder".into())
            .spawn(move || write_loop(rx, main, replay, n, rate, every.max(1)))?;
        Ok(Recorder { tx, thread })
    }

    /// Wait for the writer to drain the queue (every sender must be gone) and flush.
    pub fn finish(self) -> RecorderReport {
        drop(self.tx);
        self.thread.join().unwrap_or_else(|_| RecorderReport {
            error: Some("the recorder thread panicked".into()),
            ..RecorderReport::default()
        })
    }
}

struct Host {
    code: f64,
    count: u64,
    values: [f64; 6],
}

fn write_loop(
    rx: Receiver<Record>,
    mut main: BufWriter<File>,
    mut replay: BufWriter<File>,
    n: usize,
    rate: f64,
    every: u64,
) -> RecorderReport {
    let mut report = RecorderReport::default();
    let mut host = Host {
        code: 0.0,
        count: 0,
        values: [0.0; 6],
    };
    let mut last_targets: Option<Vec<f64>> = None;
    let mut run = || -> std::io::Result<()> {
        let mut h = header(n);
        h.push_str(",host_kind,host_count,host_nonfinite");
        for i in 1..=6 {
            h.push_str(&format!(",host_v{i}"));
        }
        writeln!(main, "{h}")?;
        let targets: Vec<String> = (1..=n).map(|i| format!("m{i}")).collect();
        writeln!(replay, "t,{}", targets.join(","))?;
        for r in rx.iter() {
            match r {
                Record::Host { code, values, .. } => {
                    host.code = code;
                    host.count += 1;
                    host.values = values;
                }
                Record::Tick(s) => {
                    write_replay(&mut replay, &s, rate, &mut last_targets, &mut report)?;
                    if s.tick % every == 0 {
                        write_tick(&mut main, &s, rate, &host)?;
                        report.rows += 1;
                        host.code = 0.0;
                        host.count = 0;
                        host.values = [0.0; 6];
                    }
                }
            }
        }
        main.flush()?;
        replay.flush()
    };
    if let Err(e) = run() {
        report.error = Some(e.to_string());
    }
    report
}

fn write_tick<W: Write>(w: &mut W, s: &Snapshot, rate: f64, host: &Host) -> std::io::Result<()> {
    // `write_row` ends the row with a newline: write it to a buffer and append our columns.
    let mut row = Vec::with_capacity(512);
    write_row(&mut row, s, rate)?;
    if row.last() == Some(&b'\n') {
        row.pop();
    }
    w.write_all(&row)?;
    let mut nonfinite = 0u32;
    for (i, v) in host.values.iter().enumerate() {
        if !v.is_finite() {
            nonfinite |= 1 << i;
        }
    }
    write!(w, ",{},{},{nonfinite}", host.code, host.count)?;
    for v in host.values {
        write!(w, ",{}", if v.is_finite() { v } else { 0.0 })?;
    }
    writeln!(w)
}

fn write_replay<W: Write>(
    w: &mut W,
    s: &Snapshot,
    rate: f64,
    last: &mut Option<Vec<f64>>,
    report: &mut RecorderReport,
) -> std::io::Result<()> {
    let t = s.target();
    if last.as_deref() == Some(t) {
        return Ok(());
    }
    write!(w, "{}", s.tick as f64 / rate)?;
    for x in t {
        write!(w, ",{x}")?;
    }
    writeln!(w)?;
    report.replay_rows += 1;
    *last = Some(t.to_vec());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap(tick: u64, target: f64) -> Snapshot {
        let mut s = Snapshot::blank(tick, 2, tick as f64 * 1e-3);
        s.theta = [0.1 * tick as f64; 6];
        s.target = [target; 6];
        s
    }

    #[test]
    fn every_nth_row_carries_the_host_commands_since_the_last_row_and_replay_has_changes() {
        let dir = std::env::temp_dir().join(format!("vmp-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.csv");
        let rec = Recorder::start(&path, 2, 1000.0, 2, 64).unwrap();
        let tx = rec.tx.clone();
        tx.send(Record::Tick(Box::new(snap(0, 0.0)))).unwrap();
        let host = |code: f64, v: f64| Record::Host {
            at_ns: 0,
            code,
            values: [v, f64::NAN, 0.0, 0.0, 0.0, 0.0],
        };
        tx.send(host(130.0, 1.5)).unwrap();
        tx.send(Record::Tick(Box::new(snap(1, 0.0)))).unwrap();
        tx.send(host(180.0, 2.5)).unwrap();
        tx.send(Record::Tick(Box::new(snap(2, 0.25)))).unwrap();
        tx.send(Record::Tick(Box::new(snap(3, 0.25)))).unwrap();
        tx.send(Record::Tick(Box::new(snap(4, 0.5)))).unwrap();
        drop(tx);
        let r = rec.finish();
        assert!(r.error.is_none(), "{r:?}");
        assert_eq!((r.rows, r.replay_rows), (3, 3));
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("t,theta1,theta2,"));
        assert!(lines[0].ends_with(
            ",rod_err,accel_x,accel_y,accel_z,gyro_x,gyro_y,gyro_z,accel_raw_x,accel_raw_y,accel_raw_z,gyro_raw_x,gyro_raw_y,gyro_raw_z,host_kind,host_count,host_nonfinite,host_v1,host_v2,host_v3,host_v4,host_v5,host_v6"
        ));
        assert_eq!(lines.len(), 4);
        let cells = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
        let row0 = cells(lines[1]);
        let row2 = cells(lines[2]);
        let row4 = cells(lines[3]);
        let host_at = row0.len() - 9;
        assert_eq!(&row0[host_at..host_at + 4], &["0", "0", "0", "0"]);
        // Tick 2 carries both commands since tick 0: the last one's code and values, count 2.
        assert_eq!(row2[0], "0.002");
        assert_eq!(&row2[host_at..host_at + 5], &["180", "2", "2", "2.5", "0"]);
        assert_eq!(&row4[host_at..host_at + 2], &["0", "0"]);
        let replay = std::fs::read_to_string(replay_path(&path)).unwrap();
        assert_eq!(replay, "t,m1,m2\n0,0,0\n0.002,0.25,0.25\n0.004,0.5,0.5\n");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn replay_path_is_next_to_the_recording() {
        assert_eq!(
            replay_path(Path::new("/tmp/x/session.csv")),
            PathBuf::from("/tmp/x/session.replay.csv")
        );
    }
}
