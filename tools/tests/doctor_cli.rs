//! `ocirl doctor` and the program's handling of bad flags, run as a user would.

use std::process::Command;

fn ocirl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(args)
        .output()
        .expect("ocirl runs")
}

#[test]
fn doctor_reports_libtorch_2_15_and_a_learning_probe() {
    let out = ocirl(&["doctor", "--json", "--steps", "50"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        report["libtorch_version"]
            .as_str()
            .unwrap()
            .starts_with("2.15.0"),
        "{report}"
    );
    assert!(
        report["rustc"].as_str().unwrap().starts_with("rustc "),
        "{report}"
    );
    assert!(report["threads"].as_i64().unwrap() >= 1);
    let (first, last) = (
        report["probe_loss_first"].as_f64().unwrap(),
        report["probe_loss_last"].as_f64().unwrap(),
    );
    assert!(last < first, "{report}");
}

#[test]
fn unknown_flags_are_rejected_with_usage() {
    let out = ocirl(&["doctor", "--no-such-flag"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--no-such-flag"));
}

#[test]
fn out_of_range_values_are_rejected() {
    let out = ocirl(&["doctor", "--steps", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--steps"));
}
