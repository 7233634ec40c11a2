//! Conformance vectors of the vmp dialect: one test per file in `protocol/vectors/vmp/`
//! (format: `protocol/vectors/vmp/README.md`, generator: `gen.py` there).

use vmp_protocol::vmp::testkit::VectorRun;

macro_rules! vectors {
    ($($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                let text = include_str!(concat!("../../vectors/vmp/", stringify!($name), ".vec"));
                if let Err(e) = VectorRun::run(text) {
                    panic!("vector {}: {e}", stringify!($name));
                }
            }
        )*
        const LISTED: &[&str] = &[$(stringify!($name)),*];
    };
}

vectors!(
    address_validation,
    allow_list,
    challenged_message_resent,
    command_before_engage,
    declared_rate,
    declared_rate_hold,
    describe,
    engage_ramp,
    engage_while_engaged,
    engage_while_parking,
    malformed,
    not_finite,
    out_of_reach,
    park,
    poll_feedback,
    pose_accepted,
    pose_step_limit,
    reset_during_fault_ramp,
    revalidate_unprompted,
    revision_notice,
    sequence,
    shutdown,
    shutdown_parked,
    single_commander,
    step_too_large,
    stream_after_revalidation,
    stream_needs_proof,
    subscribe_stream,
    subscription_lapses,
    targets_accepted,
    tcp_commander_disconnect,
    tcp_frame_too_long,
    tcp_framing,
    validate_is_not_heard,
    watchdog,
);

/// Every vector file has its test (a new file without one would silently not run).
#[test]
fn every_vector_file_is_listed() {
    let missing = crate::fuzz_corpus::unlisted_vectors("vmp", LISTED);
    assert!(
        missing.is_empty(),
        "vector files without a test: {missing:?}"
    );
}
