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

/// A printing command whose reader has gone (`mss check CONFIG | head -1`) ends quietly,
/// killed by SIGPIPE as any filter is, instead of panicking in `println!`.
#[test]
fn check_into_a_closed_pipe_ends_without_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mss"))
        .arg("check")
        .arg(root.join("configs/condition-ii.toml"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end before the command has loaded its config and printed.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}: {err}",
        out.status
    );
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

/// `--set KEY=VALUE` overrides a config key before validation, and `--threads` sets the
/// threads of the macro process: the run ends at the overridden time, and a bad override
/// is refused naming the file, the override, the key and its range.
#[test]
fn set_overrides_config_keys_and_threads_sets_the_pool() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let config = root.join("configs/poiseuille-newtonian.toml");
    let dir = std::env::temp_dir().join(format!("mss-set-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_mss"))
        .arg("run")
        .arg(&config)
        .args(["--set", "time.end=0.2", "--set", "time.output-interval=0.1"])
        .args(["--threads", "1", "--no-progress", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    // The run ends at the first step at or past the overridden end.
    let (t, dt) = (
        summary["time"].as_f64().unwrap(),
        summary["dt"].as_f64().unwrap(),
    );
    assert!(t >= 0.2 - 1e-9 && t < 0.2 + dt, "{summary}");
    let resolved = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(resolved.contains("end = 0.2"), "{resolved}");
    std::fs::remove_dir_all(&dir).unwrap();

    let out = Command::new(env!("CARGO_BIN_EXE_mss"))
        .arg("check")
        .arg(&config)
        .args(["--set", "physics.c2=2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("poiseuille-newtonian.toml with --set physics.c2=2")
            && err.contains("`physics.c2` = 2: must lie in [0, 1]"),
        "{err}"
    );
}

/// Errors say each thing once and in words: the OS error of a missing config once, the
/// run directory once, a negative count as not a count.
#[test]
fn errors_name_each_thing_once() {
    let mss = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_mss"))
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let e = mss(&["run", "/nonexistent/scene.toml"]);
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
    assert!(e.contains("/nonexistent/scene.toml: cannot read"), "{e}");
    let file = std::env::temp_dir().join(format!("mss-a-file-{}", std::process::id()));
    std::fs::write(&file, "").unwrap();
    let out = file.join("run");
    let e = mss(&["run", "--out", out.to_str().unwrap()]);
    std::fs::remove_file(&file).unwrap();
    assert_eq!(e.matches(out.to_str().unwrap()).count(), 1, "{e}");
    for args in [
        &["run", "--workers", "-1"][..],
        &["rheo", "shear", "--chains", "-5"],
    ] {
        let e = mss(args);
        assert!(
            e.contains("is not a count: expected a whole number ≥ 0"),
            "{e}"
        );
    }
}

const QUICK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/quickstart.toml");

/// A scene too large for the machine or the wire, or with too many steps, is refused
/// before anything is made, with the numbers; `mss check` prints the memory estimate.
#[test]
fn oversized_scenes_are_refused_with_their_numbers() {
    let mss = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_mss"))
            .args(args)
            .output()
            .unwrap()
    };
    let err = |args: &[&str]| {
        let o = mss(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let e = err(&["check", QUICK, "--set", "geometry.length=1e8"]);
    assert!(
        e.contains("5.600e9 fluid particles; at most 2147483648"),
        "{e}"
    );
    let out = std::env::temp_dir().join(format!("mss-huge-{}", std::process::id()));
    // 5.6e7 particles of 50 chains: about 2.3 TB.
    let e = err(&[
        "run",
        "--set",
        "geometry.length=1e6",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        e.contains("the scene needs about 2") && e.contains("GiB (5.600e7 fluid"),
        "{e}"
    );
    assert!(e.contains("and this machine has"), "{e}");
    assert!(!out.exists(), "a refused run made its directory");
    let e = err(&["check", QUICK, "--set", "time.dt=1e-12"]);
    assert!(
        e.contains(
            "`time.end` = 60: needs 6.000e13 steps of Δt = 1.0000e-12 τe; a run takes at most 1e9"
        ),
        "{e}"
    );
    let e = err(&["check", QUICK, "--set", "time.end=1e300"]);
    assert!(
        e.contains("`time.end` = 1e300: needs 2.000e302 steps"),
        "{e}"
    );
    let o = mss(&["check", QUICK]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("memory: about 164 MB estimated"), "{text}");
}

/// A type error or an unknown key inside `[model]` (read as one tagged enum, whose errors
/// the parser places on the table header) is shown on its own line, caret on the value or
/// the key.
#[test]
fn config_errors_inside_the_model_table_point_at_the_key() {
    let text = std::fs::read_to_string(QUICK).unwrap();
    let dir = std::env::temp_dir().join(format!("mss-caret-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (from, to, line, caret) in [
        (
            "chains = 50 ",
            "chains = \"many\" ",
            "chains = \"many\"",
            "         ^^^^^^",
        ),
        ("z0 = 7.0 ", "zz0 = 7.0 ", "zz0 = 7.0", "^^^"),
    ] {
        let path = dir.join("bad.toml");
        std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_mss"))
            .args(["check", path.to_str().unwrap()])
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{e}");
        assert!(e.contains("of [model]") && !e.contains("| [model]"), "{e}");
        let shown: Vec<&str> = e.lines().collect();
        let k = shown.iter().position(|l| l.contains(line)).expect(&e);
        assert!(shown[k + 1].ends_with(&format!("| {caret}")), "{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A scene with `[units]` also writes its summary and centreline in SI units: each SI
/// number is the reduced one times its factor, and an unknown melt is refused by name.
#[test]
fn a_scene_with_units_writes_si_outputs() {
    let cfg = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/poiseuille-newtonian.toml"
    );
    let out = std::env::temp_dir().join(format!("mss-si-{}", std::process::id()));
    let o = Command::new(env!("CARGO_BIN_EXE_mss"))
        .args(["run", cfg, "--no-progress", "--force", "--out"])
        .arg(&out)
        .args([
            "--set",
            "time.end=0.5",
            "--set",
            "units.preset=polystyrene-paper",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |f: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(f)).unwrap()).unwrap()
    };
    let (s, si) = (read("summary.json"), read("summary_si.json"));
    let f = &si["factors"];
    let v = |x: &serde_json::Value| x.as_f64().unwrap();
    assert!(
        (v(&f["velocity_m_per_s"]) - 1e-2 / 56.0 / 1.6e-5).abs() < 1e-9,
        "{f}"
    );
    let q = v(&s["flow_rate"]) * v(&f["flow_rate_m2_per_s"]);
    assert!(
        (v(&si["flow_rate_m2_per_s"]) - q).abs() <= 1e-12 * q.abs(),
        "{si}"
    );
    assert!(
        (v(&si["time_s"]) - v(&s["time"]) * 1.6e-5).abs() < 1e-15,
        "{si}"
    );
    let csv = std::fs::read_to_string(out.join("centreline_si.csv")).unwrap();
    assert!(
        csv.starts_with("time[s],vx[m/s],flow_rate[m^2/s]\n"),
        "{csv}"
    );
    std::fs::remove_dir_all(&out).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_mss"))
        .args(["check", cfg, "--set", "units.preset=pe"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("`units.preset` = \"pe\": must be one of polystyrene-paper"),
        "{e}"
    );
}
