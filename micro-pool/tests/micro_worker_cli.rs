//! The hand-start `micro-worker` binary parses its arguments. (Its presence also makes
//! `cargo test --workspace` build target/<profile>/micro-worker for the tests in tests/.)

use std::process::Command;

#[test]
fn micro_worker_help_names_the_run_dir() {
    let out = Command::new(env!("CARGO_BIN_EXE_micro-worker"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("--run-dir"));
}
