//! One run per run directory: a second `mss run` into a live run's directory is refused
//! naming the live run's pid; a finished run's directory is refused unless `--force`,
//! which empties it, so no frame of the earlier run stays behind.

use mss_tests::*;
use std::path::Path;
use std::process::Stdio;

/// The fluid frames on disk and the frames fluid.pvd lists.
fn frames(dir: &Path) -> (usize, usize) {
    let on_disk = std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            let n = e.as_ref().unwrap().file_name().into_string().unwrap();
            n.starts_with("fluid_") && n.ends_with(".vtu")
        })
        .count();
    let pvd = std::fs::read_to_string(dir.join("fluid.pvd")).unwrap();
    (on_disk, pvd.matches("<DataSet ").count())
}

#[test]
fn a_live_run_directory_is_refused_and_a_finished_one_needs_force() {
    watchdog("run directory", || {
        let prefix = unique_prefix("rundir");
        let dir = TempDir::new("rundir");
        let named = |name: &str, end: f64| {
            let p = startup_scene(dir.path(), name, end, "");
            let text = std::fs::read_to_string(&p).unwrap();
            std::fs::write(
                &p,
                text.replace(
                    "name = \"startup-oldroyd-b\"",
                    &format!("name = \"{name}\""),
                ),
            )
            .unwrap();
            p
        };
        let long = named("long", 10.0);
        let short = named("short", 1.0);
        let out = dir.path().join("run");

        // A live run: a second run into its directory is refused and changes nothing.
        let mut first = mss_run(&prefix, &long, &out, &["--workers", "0"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_text(&out.join("status.json"), "\"running\"", &mut first);
        let o = run_watched(
            &mut mss_run(&prefix, &short, &out, &["--workers", "0", "--force"]),
            "a second run into a live run's directory",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{err}");
        assert!(
            err.contains(&format!(
                "a live run writes there (macro pid {})",
                first.id()
            )),
            "{err}"
        );
        let status = wait_watched(&mut first, "the first run");
        assert!(status.success(), "the first run was disturbed: {status}");
        let finished = summary(&out);
        assert_eq!(finished["scene"], "long");

        // A finished run: refused without --force, replaced with it.
        let o = run_watched(
            &mut mss_run(&prefix, &short, &out, &["--workers", "0"]),
            "a run into a finished run's directory",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{err}");
        assert!(
            err.contains("holds an earlier run (scene long, finished") && err.contains("--force"),
            "{err}"
        );
        assert_eq!(
            summary(&out)["scene"],
            "long",
            "a refused run changed the directory"
        );
        let (before, _) = frames(&out);
        mss_run_ok(&prefix, &short, &out, &["--workers", "0", "--force"]);
        assert_eq!(summary(&out)["scene"], "short");
        // The log opens with the build, the start time, the host and the command line.
        let log = std::fs::read_to_string(out.join("run.log")).unwrap();
        let first = log.lines().next().unwrap_or("");
        assert!(
            first.contains(&format!("mss {} (commit ", env!("CARGO_PKG_VERSION")))
                && first.contains(" UTC on ")
                && first.contains(" threads; command: ")
                && first.contains("--force"),
            "{first}"
        );
        let (on_disk, listed) = frames(&out);
        assert!(
            before > listed,
            "the test needs fewer frames in the second run"
        );
        assert_eq!(on_disk, listed, "frames of the earlier run stayed behind");
        // A finished run keeps no checkpoints (by default), logs a row of global
        // quantities at every output time and where the session's time went.
        assert!(
            !out.join("checkpoints").exists(),
            "a finished run kept checkpoints"
        );
        let rows = log.lines().filter(|l| l.contains("] output: t = ")).count();
        assert_eq!(rows, listed, "one output row per frame:\n{log}");
        assert!(log.contains("timing of this session: "), "{log}");
        let t = &summary(&out)["timing"];
        let part = |k: &str| t[k].as_f64().unwrap();
        let parts = [
            "sph_seconds",
            "micro_seconds",
            "output_seconds",
            "checkpoint_seconds",
        ];
        assert!(parts.iter().all(|k| part(k) >= 0.0), "{t}");
        let sum: f64 = parts.iter().map(|k| part(k)).sum::<f64>() + part("other_seconds");
        assert!((sum - part("session_seconds")).abs() < 1e-9, "{t}");
        assert!(part("other_seconds") < 0.5 * part("session_seconds"), "{t}");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}
