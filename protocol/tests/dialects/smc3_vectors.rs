//! The SMC3 conformance vectors: one test per file in `protocol/vectors/smc3/` (format in the
//! README there), and a check that no file is left out.

use crate::smc3_fixture as fixture;

macro_rules! vectors {
    ($($name:ident),* $(,)?) => {
        const LISTED: &[&str] = &[$(stringify!($name)),*];
        $(
            #[test]
            fn $name() {
                fixture::Runner::run(
                    concat!(stringify!($name), ".vec"),
                    include_str!(concat!("../../vectors/smc3/", stringify!($name), ".vec")),
                );
            }
        )*
    };
}

vectors!(
    version,
    read_defaults,
    write_params,
    pid_divider,
    targets,
    targets_two_motors,
    reach_refused,
    feedback,
    cutoff,
    watchdog,
    watchdog_cut,
    no_host,
    unknown,
    monitoring,
    monitoring_peers,
    loop_count,
    resync,
    flood,
    multi_host,
    save,
    shutdown,
    shutdown_limp,
);

#[test]
fn every_vector_file_has_a_test() {
    let missing = crate::fuzz_corpus::unlisted_vectors("smc3", LISTED);
    assert!(
        missing.is_empty(),
        "vector files without a test: {missing:?}"
    );
}
