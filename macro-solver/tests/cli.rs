//! The `mss` binary starts and knows its subcommands. (Its presence also makes
//! `cargo test --workspace` build target/<profile>/mss for the process tests in tests/.)

use std::process::Command;

#[test]
fn mss_lists_its_subcommands() {
    let out = Command::new(env!("CARGO_BIN_EXE_mss"))
        .arg("--help")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    for cmd in ["worker", "bench", "services"] {
        assert!(text.contains(cmd), "{cmd} missing from:\n{text}");
    }
}

#[test]
fn a_worker_without_a_run_fails_with_a_clear_message() {
    let dir = std::env::temp_dir().join(format!("mss-no-run-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_mss"))
        .args(["worker", "--attach-timeout", "0", "--run-dir"])
        .arg(&dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        text.contains("cannot attach to the run in") && text.contains("run.json"),
        "{text}"
    );
}
