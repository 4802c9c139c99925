//! Checkpoints, `mss resume`, crash recovery and pool resizes through the real binary:
//! every interrupted, killed, crashed or resized run ends with CSV and VTK
//! files byte-identical to those of an unbroken run of the same scene.

use macro_solver::coupling::LostHow;
use macro_solver::run::events::Event;
use mss_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

fn scene(dir: &Path, name: &str, end: f64, every: u64, extra: &str) -> PathBuf {
    startup_scene(
        dir,
        name,
        end,
        &format!("[checkpoint]\nevery-steps = {every}\n{extra}"),
    )
}

fn spawn(mut c: Command) -> Child {
    c.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(mut child: Child, what: &str) -> Output {
    let status = wait_watched(&mut child, what);
    let mut out = Vec::new();
    let mut err = Vec::new();
    std::io::Read::read_to_end(child.stdout.as_mut().unwrap(), &mut out).unwrap();
    std::io::Read::read_to_end(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    Output {
        status,
        stdout: out,
        stderr: err,
    }
}

fn ok(o: &Output, what: &str) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{what} failed ({}):\n{err}", o.status);
    err
}

fn reference(prefix: &str, config: &Path, out: &Path) {
    ok(
        &run_watched(
            &mut mss_run(prefix, config, out, &["--workers", "0"]),
            "reference",
        ),
        "the reference run",
    );
}

fn status_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("status.json")).unwrap()).unwrap()
}

fn resume(prefix: &str, dir: &Path, extra: &[&str]) -> Output {
    let mut c = mss_cmd(prefix);
    c.arg("resume")
        .arg(dir)
        .arg("--no-progress")
        .args(extra)
        .current_dir(root());
    run_watched(&mut c, "mss resume")
}

/// SIGINT: a clean stop with a final checkpoint (exit status 130, `mss status` says
/// how to go on); the newest checkpoint is then corrupted, so `mss resume` refuses it
/// with a clear message, takes the previous one and completes the run bit-identically.
#[test]
fn sigint_stops_with_a_checkpoint_and_resume_skips_a_corrupt_one() {
    watchdog("sigint and resume", || {
        let prefix = unique_prefix("rsigint");
        let dir = TempDir::new("rsigint");
        let config = scene(dir.path(), "q", 12.0, 400, "");
        let refd = dir.path().join("ref");
        reference(&prefix, &config, &refd);
        let out = dir.path().join("run");
        let mut child = spawn(mss_run(&prefix, &config, &out, &["--workers", "0"]));
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 800",
            &mut child,
        );
        // A few steps past it, so the final checkpoint is a new one.
        std::thread::sleep(std::time::Duration::from_millis(100));
        signal(child.id(), libc::SIGINT);
        let o = finish(child, "interrupted run");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(130), "{err}");
        assert!(
            err.contains("interrupted by SIGINT at step") && err.contains("mss resume"),
            "{err}"
        );
        let st = status_json(&out);
        assert_eq!(st["state"], "interrupted");
        let step = st["step"].as_u64().unwrap();
        assert!(step > 800 && step < 2308, "stopped at step {step}");
        assert_eq!(st["last_checkpoint"]["step"].as_u64(), Some(step));
        let report = run_watched(mss_cmd(&prefix).arg("status").arg(&out), "mss status");
        let text = String::from_utf8_lossy(&report.stdout);
        assert!(
            text.contains("interrupted") && text.contains(&format!("step {step}/2308")),
            "{text}"
        );
        assert!(!out.join("summary.json").exists());
        // Corrupt the final checkpoint: a flipped byte in its micro state.
        let newest = out
            .join("checkpoints")
            .join(protocol::state_dir_name(step, 0));
        let micro = newest.join(protocol::micro_file_name(0));
        let mut bytes = std::fs::read(&micro).unwrap();
        let k = bytes.len() - 100;
        bytes[k] ^= 0x40;
        std::fs::write(&micro, bytes).unwrap();
        let o = resume(&prefix, &out, &[]);
        let err = ok(&o, "mss resume");
        assert!(
            err.contains("checksum mismatch") && err.contains("using an older one"),
            "{err}"
        );
        let resumed: Vec<u64> = events(&out)
            .iter()
            .filter(|r| matches!(r.event, Event::Started { resumed: true, .. }))
            .map(|r| r.step)
            .collect();
        assert_eq!(resumed, vec![800]);
        assert_same_outputs(&refd, &out, "SIGINT + resume past a corrupt checkpoint");
        assert_eq!(status_json(&out)["state"], "finished");
        // A finished run has nothing to resume.
        let o = resume(&prefix, &out, &[]);
        assert!(!o.status.success());
        assert!(String::from_utf8_lossy(&o.stderr).contains("is finished"));
    })
}

/// A macro killed with SIGKILL: its workers exit by themselves, `mss resume` with
/// another worker count completes the run bit-identically; a checkpoint of another
/// scene planted in the directory is refused as not belonging to the run.
#[test]
fn killed_macro_resumes_with_another_pool_size() {
    watchdog("kill the macro and resume", || {
        let prefix = unique_prefix("rkill");
        let dir = TempDir::new("rkill");
        let config = scene(dir.path(), "q", 12.0, 500, "");
        let refd = dir.path().join("ref");
        reference(&prefix, &config, &refd);
        let out = dir.path().join("run");
        let mut child = spawn(mss_run(&prefix, &config, &out, &["--workers", "2"]));
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 1000",
            &mut child,
        );
        let workers: Vec<u32> = status_json(&out)["workers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w["pid"].as_u64().unwrap() as u32)
            .collect();
        assert_eq!(workers.len(), 2);
        kill9(child.id());
        let _ = child.wait();
        wait_exited(&workers, "workers of the killed macro");
        let report = run_watched(mss_cmd(&prefix).arg("status").arg(&out), "mss status");
        let text = String::from_utf8_lossy(&report.stdout);
        assert!(
            text.contains("the macro") && text.contains("is gone"),
            "{text}"
        );
        // A newer checkpoint that belongs to another scene.
        let other = dir.path().join("other");
        let cfg2 = scene(dir.path(), "other", 0.5, 10_000, "");
        let text2 = std::fs::read_to_string(&cfg2)
            .unwrap()
            .replace("seed = 1", "seed = 2");
        std::fs::write(&cfg2, text2).unwrap();
        ok(
            &run_watched(
                &mut mss_run(
                    &prefix,
                    &cfg2,
                    &other,
                    &[
                        "--workers",
                        "0",
                        "--set",
                        "checkpoint.keep-after-finish=true",
                    ],
                ),
                "other",
            ),
            "the other run",
        );
        let planted = out
            .join("checkpoints")
            .join(protocol::state_dir_name(999_999, 0));
        std::fs::rename(
            other
                .join("checkpoints")
                .join(protocol::state_dir_name(0, 0)),
            &planted,
        )
        .unwrap();
        let o = resume(&prefix, &out, &["--workers", "1"]);
        let err = ok(&o, "mss resume --workers 1");
        assert!(err.contains("belongs to another run"), "{err}");
        let micro = micro_events(&out);
        assert_eq!(
            micro.last(),
            Some(&("iceoryx2".to_string(), "oldroyd-b".to_string(), 1)),
            "{micro:?}"
        );
        assert_same_outputs(&refd, &out, "killed macro + resume with 1 worker");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// A worker killed with SIGKILL mid-run is replaced, the run rolls back to its last
/// checkpoint and ends with the outputs of an unkilled run.
#[test]
fn a_killed_worker_is_recovered_bit_identically() {
    watchdog("worker crash recovery", || {
        let prefix = unique_prefix("rcrash");
        let dir = TempDir::new("rcrash");
        let config = scene(dir.path(), "q", 12.0, 500, "[faults]\nbackoff = 0.1\n");
        let refd = dir.path().join("ref");
        reference(&prefix, &config, &refd);
        let out = dir.path().join("run");
        let mut child = spawn(mss_run(&prefix, &config, &out, &["--workers", "2"]));
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 500",
            &mut child,
        );
        let victim = status_json(&out)["workers"][1]["pid"].as_u64().unwrap() as u32;
        kill9(victim);
        let o = finish(child, "run with a killed worker");
        ok(&o, "the run with a killed worker");
        let ev = events(&out);
        let lost: Vec<_> = ev
            .iter()
            .filter_map(|r| match &r.event {
                Event::WorkerLost {
                    how,
                    workers,
                    from_step,
                    ..
                } => Some((how.clone(), workers.clone(), *from_step)),
                _ => None,
            })
            .collect();
        assert_eq!(lost, vec![(LostHow::Signal(9), vec![(1, victim)], 500)]);
        let back: Vec<u64> = ev
            .iter()
            .filter(|r| r.event == Event::RolledBack)
            .map(|r| r.step)
            .collect();
        assert_eq!(back, vec![500]);
        assert_eq!(status_json(&out)["recoveries"], 1);
        assert_same_outputs(&refd, &out, "a killed worker, recovered");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// A worker that dies again after every restart: the run backs off (0.05, 0.1 s) and
/// gives up after `faults.max-recoveries`, naming the count and the last error; with
/// `on-worker-death = "fail"` it stops at the first death as before.
#[test]
fn repeated_crashes_back_off_then_fail_and_fail_policy_stops_at_once() {
    watchdog("repeated crashes", || {
        let prefix = unique_prefix("rrepeat");
        let dir = TempDir::new("rrepeat");
        let config = scene(
            dir.path(),
            "q",
            3.0,
            100,
            "[faults]\nmax-recoveries = 2\nbackoff = 0.05\n",
        );
        let out = dir.path().join("run");
        let mut c = mss_run(&prefix, &config, &out, &["--workers", "2"]);
        c.env("MSS_TEST_KILL_WORKER", "1:150:always");
        let o = run_watched(&mut c, "a run whose worker always crashes");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(
            err.contains("a worker died 3 times in a row since the checkpoint at step 100")
                && err.contains("faults.max-recoveries = 2")
                && err.contains("giving up")
                && err.contains("step 150"),
            "{err}"
        );
        let restarts: Vec<(u32, u32, f64)> = events(&out)
            .into_iter()
            .filter_map(|r| match r.event {
                Event::WorkerLost {
                    restart,
                    max,
                    wait_s,
                    ..
                } => Some((restart, max, wait_s)),
                _ => None,
            })
            .collect();
        assert_eq!(restarts, vec![(1, 2, 0.05), (2, 2, 0.1)]);
        assert_eq!(status_json(&out)["state"], "failed");
        assert!(!out.join("summary.json").exists());

        let config = scene(
            dir.path(),
            "f",
            3.0,
            100,
            "[faults]\non-worker-death = \"fail\"\n",
        );
        let out = dir.path().join("fail");
        let mut c = mss_run(&prefix, &config, &out, &["--workers", "2"]);
        c.env("MSS_TEST_KILL_WORKER", "0:150");
        let o = run_watched(&mut c, "a run with on-worker-death = fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(
            err.contains("worker 0 (pid ")
                && err.contains("was killed by signal 9 (SIGKILL) at step 150")
                && err.contains("the last checkpoint is step 100")
                && err.contains("mss resume"),
            "{err}"
        );
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// `mss workers` and `mss swap` (to the same model: native state) on a running run,
/// and `mss status` while it runs: the outputs equal those of an unperturbed run.
#[test]
fn commands_resize_and_swap_a_running_run_without_changing_its_results() {
    watchdog("commands", || {
        let prefix = unique_prefix("rcmd");
        let dir = TempDir::new("rcmd");
        let config = scene(dir.path(), "q", 20.0, 1000, "");
        let refd = dir.path().join("ref");
        reference(&prefix, &config, &refd);
        let out = dir.path().join("run");
        let mut child = spawn(mss_run(&prefix, &config, &out, &["--workers", "2"]));
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 1000",
            &mut child,
        );
        let cmd = |args: &[&str]| -> String {
            let o = run_watched(mss_cmd(&prefix).args(args).current_dir(root()), "command");
            let text = String::from_utf8_lossy(&o.stdout).into_owned();
            assert!(
                o.status.success(),
                "mss {args:?}: {text}{}",
                String::from_utf8_lossy(&o.stderr)
            );
            text
        };
        let dir_s = out.to_str().unwrap();
        let st = cmd(&["status", dir_s]);
        assert!(
            st.contains("running (macro pid") && st.contains("2 workers"),
            "{st}"
        );
        assert!(st.contains("worker 1 pid"), "{st}");
        let r = cmd(&["workers", dir_s, "3"]);
        assert!(r.contains("3 workers from step"), "{r}");
        let params = dir.path().join("ob.toml");
        std::fs::write(&params, "lambda = 4.0\n").unwrap();
        let r = cmd(&[
            "swap",
            dir_s,
            "--model",
            "oldroyd-b",
            "--params",
            params.to_str().unwrap(),
        ]);
        assert!(
            r.contains("swapped to oldroyd-b") && r.contains("epoch 1"),
            "{r}"
        );
        let r = cmd(&["workers", dir_s, "0"]);
        assert!(r.contains("0 workers from step"), "{r}");
        // A refused command leaves the run as it is.
        let o = run_watched(
            mss_cmd(&prefix)
                .args(["swap", dir_s, "--model", "ucm"])
                .current_dir(root()),
            "bad swap",
        );
        assert!(!o.status.success());
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("missing field `lambda`"),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        ok(&finish(child, "commanded run"), "the commanded run");
        assert_eq!(swap_events(&out), vec![native_swap()]);
        let summary = summary(&out);
        assert_eq!(summary["epochs"].as_array().unwrap().len(), 2);
        assert_same_outputs(&refd, &out, "resized and swapped by commands");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// Multi-rate coupling (`[coupling] micro-every = 4`): checkpoints fall inside micro
/// windows (every 501 steps, and wherever SIGINT lands), and carry the window's κ sum
/// and held σ(p), so the resumed run still matches the unbroken one bit for bit.
#[test]
fn multi_rate_windows_survive_an_interrupt_and_resume() {
    watchdog("multi-rate resume", || {
        let prefix = unique_prefix("rmulti");
        let dir = TempDir::new("rmulti");
        let config = scene(
            dir.path(),
            "q",
            12.0,
            501,
            "[coupling]\nmicro-every = 4\nmicro-substeps = 2\n",
        );
        let refd = dir.path().join("ref");
        reference(&prefix, &config, &refd);
        let out = dir.path().join("run");
        let mut child = spawn(mss_run(&prefix, &config, &out, &["--workers", "0"]));
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 1002",
            &mut child,
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
        signal(child.id(), libc::SIGINT);
        let o = finish(child, "interrupted multi-rate run");
        assert_eq!(o.status.code(), Some(130));
        ok(&resume(&prefix, &out, &["--workers", "2"]), "mss resume");
        assert_same_outputs(&refd, &out, "multi-rate, interrupted and resumed");
    })
}

/// A frame the checkpoint lists, deleted while the run was stopped, makes `mss resume`
/// refuse, naming the file (as a truncated CSV does), instead of going on with a hole in
/// the series.
#[test]
fn resume_refuses_when_a_listed_frame_was_deleted() {
    watchdog("deleted frame", || {
        let prefix = unique_prefix("rframe");
        let dir = TempDir::new("rframe");
        let config = scene(dir.path(), "q", 12.0, 500, "");
        let out = dir.path().join("run");
        let mut child = spawn(mss_run(&prefix, &config, &out, &["--workers", "0"]));
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 1000",
            &mut child,
        );
        signal(child.id(), libc::SIGINT);
        let o = finish(child, "interrupted run");
        assert_eq!(o.status.code(), Some(130));
        std::fs::remove_file(out.join("fluid_00001.vtu")).unwrap();
        let o = resume(&prefix, &out, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{err}");
        assert!(
            err.contains("fluid_00001.vtu: the frame at t = ")
                && err.contains("that the checkpoint lists is missing"),
            "{err}"
        );
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}
