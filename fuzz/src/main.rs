//! Stable companion of the fuzz targets (no nightly, no libFuzzer):
//!
//! - `fuzz-tool seed` writes the seed corpus `corpus/<target>/vec-<vector>` from the
//!   conformance vectors in `../protocol/vectors/*/`.
//! - `fuzz-tool replay [TARGET]` runs every file of `corpus/<target>/` and `artifacts/<target>/`
//!   (and the seeds, computed afresh) through the same target functions the fuzzer calls; a
//!   panic fails the run. Usable in CI.
//!
//! A new target: add its function to `vmp_protocol` (like `moog::fuzzing::moog_datagram`), a
//! file in `fuzz_targets/`, a `[[bin]]` in Cargo.toml and a line in `TARGETS` below.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use vmp_protocol::moog::fuzzing as moog;
use vmp_protocol::output_string::fuzzing as output_string;
use vmp_protocol::smc3::fuzzing as smc3;
use vmp_protocol::vmp::fuzzing as vmp;
use vmp_protocol::vmp::testkit::vector_inputs;

type Target = fn(&[u8]);
/// Seeds of one vector file: (name suffix, bytes); an empty suffix names the seed after the
/// file alone.
type Seeder = fn(&str) -> Result<Vec<(String, Vec<u8>)>, String>;

fn one(seed: Option<Vec<u8>>) -> Vec<(String, Vec<u8>)> {
    seed.map(|b| vec![(String::new(), b)]).unwrap_or_default()
}

fn seed_vmp_datagram(text: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    let r = vmp::encode_records(&vector_inputs(text)?);
    Ok(one((!r.is_empty()).then_some(r)))
}

fn seed_vmp_stream(text: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    Ok(one(vmp::stream_seed(&vector_inputs(text)?)))
}

fn seed_moog_datagram(text: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    Ok(moog::datagram_seeds(&moog::parse_vector(text)?))
}

fn seed_moog_packet(text: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    Ok(moog::packet_seeds(&moog::parse_vector(text)?))
}

fn seed_smc3_stream(text: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    Ok(one(smc3::stream_seed(text)?))
}

fn seed_output_string_stream(text: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    Ok(one(output_string::stream_seed(text)?))
}

/// (name, function, vector directory, seeder)
const TARGETS: &[(&str, Target, &str, Seeder)] = &[
    ("vmp_datagram", vmp::vmp_datagram, "vmp", seed_vmp_datagram),
    ("vmp_stream", vmp::vmp_stream, "vmp", seed_vmp_stream),
    (
        "moog_datagram",
        moog::moog_datagram,
        "moog-6dof2000e",
        seed_moog_datagram,
    ),
    (
        "moog_packet",
        moog::moog_packet,
        "moog-6dof2000e",
        seed_moog_packet,
    ),
    ("smc3_stream", smc3::smc3_stream, "smc3", seed_smc3_stream),
    (
        "output_string_stream",
        output_string::output_string_stream,
        "output-string",
        seed_output_string_stream,
    ),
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
        for (suffix, bytes) in seeder(&text).map_err(|e| format!("{}: {e}", path.display()))? {
            let name = if suffix.is_empty() {
                format!("vec-{stem}")
            } else {
                format!("vec-{stem}-{suffix}")
            };
            out.push((name, bytes));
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
        for (seed, bytes) in seeds(vec_dir, *seeder)? {
            if std::panic::catch_unwind(|| f(&bytes)).is_err() {
                return Err(format!("{name}: seed {seed} fails"));
            }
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
