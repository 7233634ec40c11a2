//! `vmp sweep --find-min P --where "saturated < 1"` (a typo of `saturated_pct`) ran all 34
//! variants and only then said "`saturated` is not a column of the summary", without naming the
//! columns there are. The query is now checked against the summary's columns before any run.

use crate::common::*;

#[test]
fn a_where_column_that_does_not_exist_is_refused_before_any_run_with_the_columns() {
    let out_path = tmp("where_typo.summary.csv");
    let _ = std::fs::remove_file(&out_path);
    let out = vmp()
        .args([
            "sweep",
            root()
                .join("examples/t1r2_torque.sweep.toml")
                .to_str()
                .unwrap(),
            "--output",
            out_path.to_str().unwrap(),
            "--quiet",
            "--find-min",
            "actuators.torque_peak",
            "--where",
            "saturated < 1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("`saturated` is not a column of the summary; its columns are: variant, actuators.torque_peak, input, status,"),
        "{err}"
    );
    assert!(
        err.contains("saturated_pct"),
        "the valid column is listed: {err}"
    );
    assert!(!out_path.exists(), "nothing ran, so nothing was written");
}
