//! `tools/setup.sh`: the states it detects and the messages it gives, checked on scratch
//! environments through `--check` (nothing is installed by these tests).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn setup_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("setup.sh")
}

fn run(venv: &Path, args: &[&str]) -> Output {
    Command::new("bash")
        .arg(setup_script())
        .args(args)
        .env("OCIRL_VENV", venv)
        .output()
        .expect("bash runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn fake_torch(venv: &Path, version: &str) {
    let torch = venv.join("lib/python3.11/site-packages/torch");
    std::fs::create_dir_all(torch.join("lib")).unwrap();
    std::fs::write(
        torch.join("version.py"),
        format!("__version__ = '{version}'\n"),
    )
    .unwrap();
    std::fs::write(torch.join("lib/libtorch_cpu.so"), b"").unwrap();
}

#[test]
fn missing_environment_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(&dir.path().join("venv"), &["--check"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("does not exist"), "{}", stderr(&out));
}

#[test]
fn interrupted_install_is_detected() {
    // An install that died before writing its completion marker.
    let dir = tempfile::tempdir().unwrap();
    let venv = dir.path().join("venv");
    fake_torch(&venv, "2.15.0+cu130");
    let out = run(&venv, &["--check"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("incomplete"), "{}", stderr(&out));
}

#[test]
fn wrong_torch_version_is_detected() {
    let dir = tempfile::tempdir().unwrap();
    let venv = dir.path().join("venv");
    fake_torch(&venv, "2.14.1+cu128");
    std::fs::write(venv.join(".ocirl-setup-complete"), "torch==2.15.0").unwrap();
    let out = run(&venv, &["--check"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("2.14.1") && err.contains("needs 2.15.0"),
        "{err}"
    );
}

#[test]
fn complete_install_needs_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let venv = dir.path().join("venv");
    fake_torch(&venv, "2.15.0+cu130");
    std::os::unix::fs::symlink(
        venv.join("lib/python3.11/site-packages/torch"),
        venv.join("libtorch"),
    )
    .unwrap();
    std::fs::write(venv.join(".ocirl-setup-complete"), "torch==2.15.0").unwrap();
    let out = run(&venv, &["--check"]);
    assert!(out.status.success(), "{}", stderr(&out));
    // Without --check, a complete install is left alone and says so.
    let out = run(&venv, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("nothing to do"), "{}", stderr(&out));
}

#[test]
fn unknown_flag_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(&dir.path().join("venv"), &["--frobnicate"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("unknown argument '--frobnicate'"),
        "{}",
        stderr(&out)
    );
}
