//! `mss run` through the iceoryx2 workers: the outputs (CSV and VTK) are bit-identical
//! to the in-process run for 0, 1 and 2 workers and for hand-started workers, on the
//! Oldroyd-B start-up scene (configs/startup-oldroyd-b.toml) and on a stochastic model (Hookean dumbbells).

use mss_tests::*;
use std::path::{Path, PathBuf};
use std::process::Stdio;

/// The quickstart scene shortened to `end` τe (same physics, fewer steps).
fn short_scene(dir: &Path, model: &str, end: f64) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/startup-oldroyd-b.toml")).unwrap();
    let mut text = text.replace("end = 30.0", &format!("end = {end}"));
    if model == "hookean-dumbbell" {
        let model_at = text.find("[model]").unwrap();
        text.truncate(model_at);
        text.push_str("[model]\nname = \"hookean-dumbbell\"\nlambda = 4.0\nchains = 16\n");
    }
    let p = dir.join(format!("{model}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn identical_for_worker_counts(model: &'static str, end: f64) {
    watchdog(model, move || {
        let prefix = unique_prefix(&format!("run{model}"));
        let dir = TempDir::new("run");
        let config = short_scene(dir.path(), model, end);
        let reference = dir.path().join("w0");
        mss_run_ok(&prefix, &config, &reference, &["--workers", "0"]);
        assert_eq!(micro_events(&reference)[0].0, "in-process");
        for n in [1, 2] {
            let out = dir.path().join(format!("w{n}"));
            mss_run_ok(&prefix, &config, &out, &["--workers", &n.to_string()]);
            let m = &micro_events(&out)[0];
            assert_eq!((m.0.as_str(), m.2), ("iceoryx2", n), "{m:?}");
            assert_same_outputs(
                &reference,
                &out,
                &format!("{model}: --workers {n} vs --workers 0"),
            );
        }
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn quickstart_outputs_identical_in_process_one_and_two_workers() {
    identical_for_worker_counts("oldroyd-b", 3.0);
}

#[test]
fn stochastic_model_outputs_identical_in_process_one_and_two_workers() {
    identical_for_worker_counts("hookean-dumbbell", 1.0);
}

#[test]
fn run_with_hand_started_workers_matches_the_in_process_run() {
    watchdog("external run", || {
        let prefix = unique_prefix("runexternal");
        let dir = TempDir::new("runext");
        let config = short_scene(dir.path(), "oldroyd-b", 1.0);
        let reference = dir.path().join("ref");
        mss_run_ok(&prefix, &config, &reference, &["--workers", "0"]);
        let out = dir.path().join("ext");
        let mut cmd = mss_cmd(&prefix);
        cmd.arg("run").arg(&config).arg("--out").arg(&out).args([
            "--no-progress",
            "--external-workers",
            "2",
        ]);
        let mut macro_ = cmd
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let workers = hand_started_workers(&out, 2);
        let status = wait_watched(&mut macro_, "mss run --external-workers 2");
        let mut err = String::new();
        std::io::Read::read_to_string(macro_.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert!(status.success(), "{err}");
        wait_workers_ok(workers);
        assert_same_outputs(&reference, &out, "--external-workers 2 vs in-process");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn a_newtonian_scene_starts_no_workers() {
    watchdog("newtonian", || {
        let prefix = unique_prefix("runnewtonian");
        let dir = TempDir::new("runnewt");
        let text =
            std::fs::read_to_string(root().join("configs/poiseuille-newtonian.toml")).unwrap();
        let config = dir.path().join("n.toml");
        std::fs::write(&config, text.replace("end = 3.0", "end = 0.2")).unwrap();
        mss_run_ok(
            &prefix,
            &config,
            &dir.path().join("out"),
            &["--workers", "2"],
        );
        let m = micro_events(&dir.path().join("out"));
        assert_eq!(m, vec![("in-process".into(), "newtonian".into(), 0)]);
        assert!(!dir.path().join("out/run.json").exists());
    })
}
