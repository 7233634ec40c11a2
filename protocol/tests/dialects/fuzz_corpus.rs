//! Shared by the vector and `*_fuzz_replay.rs` tests: the vector files of a dialect, the seeds
//! of a fuzz target from them, and a fuzz target run over whatever `fuzz/` holds for it.

use std::path::Path;

/// Run `f` over every file of `fuzz/corpus/<target>/` and `fuzz/artifacts/<target>/` (missing
/// directories are skipped), in name order; returns how many files it ran.
pub fn replay_dir(target: &str, f: fn(&[u8])) -> usize {
    let mut n = 0;
    for sub in ["corpus", "artifacts"] {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fuzz")
            .join(sub)
            .join(target);
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut files: Vec<_> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        for p in files.into_iter().filter(|p| p.is_file()) {
            eprintln!("replay {}", p.display());
            f(&std::fs::read(&p).expect("corpus file"));
            n += 1;
        }
    }
    n
}

/// The `.vec` files of `protocol/vectors/<dialect>/`, in name order.
pub fn vector_files(dialect: &str) -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("vectors")
        .join(dialect);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "vec"))
        .collect();
    paths.sort();
    paths
}

/// The names of the vector files of `dialect` that `listed` leaves out (a new file without a
/// test would silently not run).
pub fn unlisted_vectors(dialect: &str, listed: &[&str]) -> Vec<String> {
    vector_files(dialect)
        .iter()
        .filter_map(|p| p.file_stem().and_then(|s| s.to_str()).map(str::to_string))
        .filter(|stem| !listed.contains(&stem.as_str()))
        .collect()
}

/// The seed of every vector file of `dialect` that has one (`seed`: the target's seeder).
pub fn vector_seeds(
    dialect: &str,
    seed: fn(&str) -> Result<Option<Vec<u8>>, String>,
) -> Vec<Vec<u8>> {
    vector_files(dialect)
        .iter()
        .filter_map(|p| {
            let text = std::fs::read_to_string(p).expect("vector text");
            seed(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        })
        .collect()
}
