//! Signals that are not a request to stop (SIGSTOP/SIGCONT from a job-control shell or a
//! scheduler, SIGCHLD, SIGWINCH) interrupt iceoryx2 waits; a run must go on through
//! them. (A run stopped and continued once died here with `InterruptSignal`.)

use mss_tests::{TempDir, mss_cmd, root, summary, unique_prefix, wait_watched, watchdog};
use std::process::Stdio;
use std::time::{Duration, Instant};

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on processes this test started; no memory is touched.
    let r = unsafe { libc::kill(pid as libc::pid_t, sig) };
    assert_eq!(r, 0, "kill({pid}, {sig}) failed");
}

#[test]
fn a_stopped_and_continued_run_completes() {
    watchdog("stop and continue", || {
        let prefix = unique_prefix("sigcont");
        let dir = TempDir::new("sigcont");
        let text = std::fs::read_to_string(root().join("configs/startup-oldroyd-b.toml")).unwrap();
        let model_at = text.find("[model]").unwrap();
        let mut text = text[..model_at].replace("end = 30.0", "end = 8.0");
        text.push_str("[model]\nname = \"hookean-dumbbell\"\nlambda = 4.0\nchains = 64\n");
        let cfg = dir.path().join("c.toml");
        std::fs::write(&cfg, text).unwrap();
        let out = dir.path().join("run");
        let mut child = mss_cmd(&prefix)
            .args([
                "run",
                cfg.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--no-progress",
                "--workers",
                "2",
            ])
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Wait until the workers run, then stop and continue every process of the run.
        let start = Instant::now();
        let mut pids: Vec<u32> = loop {
            let ev = macro_solver::run::events::read(&out).unwrap_or_default();
            let started = ev
                .iter()
                .any(|r| matches!(r.event, macro_solver::run::events::Event::Checkpoint { .. }));
            let workers = ev.iter().find_map(|r| match &r.event {
                macro_solver::run::events::Event::Micro { workers, .. } => Some(workers.clone()),
                _ => None,
            });
            if let (true, Some(w)) = (started, workers) {
                break w.iter().map(|&(_, pid)| pid).collect();
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "the run did not start: {ev:?}"
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        assert_eq!(pids.len(), 2, "{pids:?}");
        pids.push(child.id());
        for p in &pids {
            signal(*p, libc::SIGSTOP);
        }
        std::thread::sleep(Duration::from_millis(500));
        for p in &pids {
            signal(*p, libc::SIGCONT);
        }
        let status = wait_watched(&mut child, "mss run after SIGSTOP/SIGCONT");
        let log = std::fs::read_to_string(out.join("run.log")).unwrap_or_default();
        assert!(status.success(), "the run died after SIGCONT:\n{log}");
        assert!(summary(&out)["steps"].as_u64().unwrap() > 0);
    })
}
