//! Whole processes: `mss` as the macro (its coupling benchmark drives the pool with a
//! synthetic κ field and prints a hash of every σ(p) bit), spawned and hand-started
//! workers, a killed macro, and two runs at once.

use mss_tests::*;
use std::process::{Command, Stdio};

fn bench_args(cmd: &mut Command, model: &str, workers: &str, run_dir: &std::path::Path) {
    bench_args_steps(cmd, model, workers, run_dir, 15);
}

fn bench_args_steps(
    cmd: &mut Command,
    model: &str,
    workers: &str,
    run_dir: &std::path::Path,
    steps: u64,
) {
    cmd.args([
        "bench",
        "coupling",
        "--checksum",
        "--particles",
        "257",
        "--steps",
    ])
    .arg(steps.to_string())
    .args([
        "--warmup",
        "0",
        "--repeats",
        "1",
        "--model",
        model,
        "--workers",
        workers,
    ])
    .arg("--run-dir")
    .arg(run_dir);
}

fn hashes_of(out: &std::process::Output, what: &str) -> Vec<(String, String)> {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{what} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    sigma_hashes(&stdout)
}

fn assert_all_equal(h: &[(String, String)], expected: usize, what: &str) {
    assert_eq!(h.len(), expected, "{what}: {h:?}");
    assert!(
        h.iter().all(|(_, x)| *x == h[0].1),
        "{what}: σ differs between configurations: {h:?}"
    );
}

#[test]
fn cli_in_process_one_and_two_workers_give_identical_stress_for_a_stochastic_model() {
    watchdog("cli determinism", || {
        let prefix = unique_prefix("clidet");
        let dir = TempDir::new("clidet");
        let mut cmd = mss_cmd(&prefix);
        bench_args(&mut cmd, "hookean-dumbbell", "0,1,2", dir.path());
        let h = hashes_of(&run_watched(&mut cmd, "mss bench coupling"), "bench");
        assert_all_equal(&h, 3, "workers=0,1,2");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn hand_started_micro_workers_serve_a_run() {
    watchdog("external workers", || {
        let prefix = unique_prefix("ext");
        let dir = TempDir::new("ext");
        let mut cmd = mss_cmd(&prefix);
        bench_args(&mut cmd, "oldroyd-b", "0", dir.path());
        cmd.args(["--external-workers", "2"]);
        let mut macro_ = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Hand-started workers may come before run.json exists: they wait for it.
        let workers = hand_started_workers(dir.path(), 2);
        let status = wait_watched(&mut macro_, "mss bench with external workers");
        let mut stdout = String::new();
        std::io::Read::read_to_string(macro_.stdout.as_mut().unwrap(), &mut stdout).unwrap();
        let mut stderr = String::new();
        std::io::Read::read_to_string(macro_.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        assert!(status.success(), "{stdout}\n{stderr}");
        wait_workers_ok(workers);
        let h = sigma_hashes(&stdout);
        assert_all_equal(&h, 2, "in-process vs 2 external workers");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn two_runs_at_once_under_one_prefix_are_both_correct() {
    watchdog("two runs", || {
        // One prefix for both, as for all runs of a user: the run ids keep them apart.
        let prefix = unique_prefix("two");
        let dirs = [TempDir::new("two-a"), TempDir::new("two-b")];
        let children: Vec<_> = dirs
            .iter()
            .zip(["hookean-dumbbell", "oldroyd-b"])
            .map(|(d, model)| {
                let mut cmd = mss_cmd(&prefix);
                bench_args_steps(&mut cmd, model, "0,2", d.path(), 60);
                cmd.stdin(Stdio::null())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for (i, mut c) in children.into_iter().enumerate() {
            let status = wait_watched(&mut c, "one of two concurrent runs");
            let mut stdout = String::new();
            std::io::Read::read_to_string(c.stdout.as_mut().unwrap(), &mut stdout).unwrap();
            let mut stderr = String::new();
            std::io::Read::read_to_string(c.stderr.as_mut().unwrap(), &mut stderr).unwrap();
            assert!(status.success(), "run {i}: {stdout}\n{stderr}");
            assert_all_equal(
                &sigma_hashes(&stdout),
                2,
                &format!("run {i}: in-process vs 2 workers"),
            );
        }
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn workers_exit_by_themselves_when_the_macro_is_killed_and_leave_no_shared_memory() {
    watchdog("kill the macro", || {
        let prefix = unique_prefix("kmac");
        let dir = TempDir::new("kmac");
        let mut cmd = mss_cmd(&prefix);
        bench_args_steps(&mut cmd, "oldroyd-b", "2", dir.path(), 100_000_000);
        let mut macro_ = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let line = read_until(&mut macro_, "mss bench", |l| {
            l.starts_with("# iceoryx2 pool")
        });
        let pids = pids_in(&line);
        assert_eq!(pids.len(), 2, "{line}");
        kill9(macro_.id());
        let _ = macro_.wait();
        // No orphans: both workers notice the dead macro node and exit.
        wait_exited(&pids, "workers of a killed macro");
        // They reclaimed the dead macro's resources before leaving.
        let left = shm_data_files(&prefix);
        eprintln!("after the killed macro's workers left: {left:?}");
        if !left.is_empty() {
            // Whatever is left belongs to dead nodes; the next run's node reclaims it.
            let next = TempDir::new("kmac-next");
            let mut cmd = mss_cmd(&prefix);
            bench_args(&mut cmd, "oldroyd-b", "1", next.path());
            hashes_of(
                &run_watched(&mut cmd, "run after a killed macro"),
                "next run",
            );
            assert_eq!(
                shm_data_files(&prefix),
                Vec::<String>::new(),
                "left after the next run: {left:?}"
            );
        }
    })
}

/// The children of process `pid` (from /proc).
fn children_of(pid: u32) -> Vec<u32> {
    let mut v: Vec<u32> = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|p| {
            std::fs::read_to_string(format!("/proc/{p}/stat")).is_ok_and(|st| {
                // pid (comm) state ppid ...: comm may hold spaces, so split after ')'.
                st.rsplit_once(')')
                    .and_then(|(_, rest)| rest.split_whitespace().nth(1)?.parse::<u32>().ok())
                    == Some(pid)
            })
        })
        .collect();
    v.sort();
    v
}

/// Start the quickstart scene with an equilibration of hours under `prefix` in `dir`;
/// returns the macro and its two workers once both exist and are 3 s old.
fn start_long_equilibration(
    prefix: &str,
    dir: &std::path::Path,
) -> (std::process::Child, Vec<u32>) {
    let text = std::fs::read_to_string(root().join("configs/quickstart.toml"))
        .unwrap()
        .replace("time = 1500.0", "time = 1.0e7");
    assert!(text.contains("time = 1.0e7"));
    let cfg = dir.join("long-equilibration.toml");
    std::fs::write(&cfg, text).unwrap();
    let mut macro_ = mss_cmd(prefix)
        .args(["run", "--no-progress", "--workers", "2", "--out"])
        .arg(dir.join("run"))
        .arg(&cfg)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let mut kids = Vec::new();
    while kids.len() < 2 {
        if start.elapsed() > std::time::Duration::from_secs(60) {
            let _ = macro_.kill();
            panic!("the macro spawned {kids:?} in a minute");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        kids = children_of(macro_.id());
    }
    // Give them time to register and start building (the build takes hours).
    std::thread::sleep(std::time::Duration::from_secs(3));
    assert!(
        kids.iter().all(|p| !has_exited(*p)),
        "workers {kids:?} ended before the test acted"
    );
    (macro_, kids)
}

/// Wait up to 10 s for `pids` to exit; kill what is left and fail, naming `what`.
fn exit_within_10s(pids: &[u32], what: &str) -> std::time::Duration {
    let t0 = std::time::Instant::now();
    let bound = std::time::Duration::from_secs(10);
    while !pids.iter().all(|p| has_exited(*p)) && t0.elapsed() < bound {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let took = t0.elapsed();
    let orphans: Vec<u32> = pids.iter().copied().filter(|p| !has_exited(*p)).collect();
    orphans.iter().for_each(|p| kill9(*p));
    assert!(
        orphans.is_empty(),
        "{what}: {orphans:?} still ran after {took:?}"
    );
    took
}

#[test]
fn workers_still_building_their_model_exit_when_the_macro_is_killed() {
    watchdog("kill the macro during equilibration", || {
        let prefix = unique_prefix("kmeq");
        let dir = TempDir::new("kmeq");
        let (mut macro_, kids) = start_long_equilibration(&prefix, dir.path());
        kill9(macro_.id());
        let _ = macro_.wait();
        let took = exit_within_10s(
            &kids,
            "workers of a macro killed during their equilibration",
        );
        eprintln!(
            "workers exited {:.2} s after the macro was killed",
            took.as_secs_f64()
        );
        // They abandoned the build, released their nodes and the dead macro's.
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn a_worker_still_building_its_model_ends_on_sigterm() {
    watchdog("SIGTERM a worker during equilibration", || {
        let prefix = unique_prefix("tmeq");
        let dir = TempDir::new("tmeq");
        let (mut macro_, kids) = start_long_equilibration(&prefix, dir.path());
        signal(kids[0], libc::SIGTERM);
        let took = exit_within_10s(&kids[..1], "a worker sent SIGTERM during its equilibration");
        eprintln!(
            "the worker exited {:.2} s after SIGTERM",
            took.as_secs_f64()
        );
        // End the rest: the other worker (and any replacement the macro started) leaves
        // with its macro.
        let others: Vec<u32> = children_of(macro_.id())
            .into_iter()
            .filter(|p| *p != kids[0])
            .collect();
        kill9(macro_.id());
        let _ = macro_.wait();
        let _ = exit_within_10s(&others, "the other workers after their macro was killed");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn a_killed_hand_started_worker_stops_the_run_naming_worker_and_step() {
    watchdog("kill an external worker", || {
        let prefix = unique_prefix("killext");
        let dir = TempDir::new("killext");
        let mut cmd = mss_cmd(&prefix);
        bench_args_steps(&mut cmd, "oldroyd-b", "1", dir.path(), 100_000_000);
        cmd.args(["--external-workers", "2", "--channel-steps", "0"]);
        let mut macro_ = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut workers: Vec<_> = (0..2)
            .map(|_| {
                Command::new(bin("micro-worker"))
                    .arg("--run-dir")
                    .arg(dir.path())
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let line = read_until(&mut macro_, "mss bench", |l| {
            l.starts_with("# iceoryx2 pool")
        });
        let pids = pids_in(&line);
        assert_eq!(pids.len(), 2, "{line}");
        let victim = workers
            .iter()
            .position(|w| w.id() == pids[1])
            .expect("worker 1 is ours");
        workers[victim].kill().unwrap(); // SIGKILL
        workers[victim].wait().unwrap();
        let status = wait_watched(&mut macro_, "macro after a worker was killed");
        let mut err = String::new();
        std::io::Read::read_to_string(macro_.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert!(!status.success());
        assert!(err.contains(&format!("worker 1 (pid {}", pids[1])), "{err}");
        assert!(err.contains("died at step "), "{err}");
        // The surviving worker was told to shut down.
        let other = &mut workers[1 - victim];
        assert!(wait_watched(other, "surviving external worker").success());
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}
