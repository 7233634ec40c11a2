//! Stable companion of the fuzz targets (no nightly, no libFuzzer):
//!
//! - `fuzz-tool seed` writes the seed corpus `corpus/<target>/vec-<vector>` from the
//!   conformance vectors in `../protocol/vectors/*/`.
//! - `fuzz-tool replay [TARGET]` runs every file of `corpus/<target>/` and `artifacts/<target>/`
//!   (and the seeds, computed afresh) through the same target functions the fuzzer calls; a
//!   panic fails the run. Usable in CI.
//!
//! A new target: add its function to `vmp_protocol` (like `vmp::fuzzing::vmp_datagram`), a
//! file in `fuzz_targets/`, a `[[bin]]` in Cargo.toml and a line in `TARGETS` below.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use vmp_protocol::vmp::fuzzing;
use vmp_protocol::vmp::testkit::vector_inputs;

type Target = fn(&[u8]);
type Seeder = fn(&str) -> Option<Vec<u8>>;

fn seed_datagram(text: &str) -> Option<Vec<u8>> {
    let inputs = vector_inputs(text).ok()?;
    let r = fuzzing::encode_records(&inputs);
    (!r.is_empty()).then_some(r)
}

fn seed_stream(text: &str) -> Option<Vec<u8>> {
    fuzzing::stream_seed(&vector_inputs(text).ok()?)
}

/// (name, function, vector directory, seeder)
const TARGETS: &[(&str, Target, &str, Seeder)] = &[
    ("vmp_datagram", fuzzing::vmp_datagram, "vmp", seed_datagram),
    ("vmp_stream", fuzzing::vmp_stream, "vmp", seed_stream),
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn files(dir: &Path, ext: Option<&str>) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .filter(|p| ext.is_none_or(|x| p.extension().is_some_and(|e| e == x)))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

/// (seed name, bytes) of a target, from its vectors.
fn seeds(vec_dir: &str, seeder: Seeder) -> Result<Vec<(String, Vec<u8>)>, String> {
    let dir = root().join("../protocol/vectors").join(vec_dir);
    let mut out = Vec::new();
    for path in files(&dir, Some("vec")) {
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("vector");
        if let Some(bytes) = seeder(&text) {
            out.push((format!("vec-{stem}"), bytes));
        }
    }
    if out.is_empty() {
        return Err(format!("no seeds from {}", dir.display()));
    }
    Ok(out)
}

fn seed() -> Result<(), String> {
    for (name, _, vec_dir, seeder) in TARGETS {
        let dir = root().join("corpus").join(name);
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let s = seeds(vec_dir, *seeder)?;
        for (file, bytes) in &s {
            std::fs::write(dir.join(file), bytes).map_err(|e| format!("{file}: {e}"))?;
        }
        println!("{name}: {} seeds in {}", s.len(), dir.display());
    }
    Ok(())
}

fn replay(only: Option<&str>) -> Result<(), String> {
    let mut any = false;
    for (name, f, vec_dir, seeder) in TARGETS {
        if only.is_some_and(|o| o != *name) {
            continue;
        }
        any = true;
        let mut n = 0usize;
        for (_, bytes) in seeds(vec_dir, *seeder)? {
            f(&bytes);
            n += 1;
        }
        for sub in ["corpus", "artifacts"] {
            for path in files(&root().join(sub).join(name), None) {
                let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                if std::panic::catch_unwind(|| f(&bytes)).is_err() {
                    return Err(format!("{name}: {} fails", path.display()));
                }
                n += 1;
            }
        }
        println!("{name}: {n} inputs replayed, no failure");
    }
    if !any {
        return Err(format!("unknown target {only:?}"));
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let r = match args.first().map(String::as_str) {
        Some("seed") => seed(),
        Some("replay") => replay(args.get(1).map(String::as_str)),
        Some("list") => {
            for (name, ..) in TARGETS {
                println!("{name}");
            }
            Ok(())
        }
        _ => Err("usage: fuzz-tool seed | replay [TARGET] | list".into()),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fuzz-tool: {e}");
            ExitCode::FAILURE
        }
    }
}
