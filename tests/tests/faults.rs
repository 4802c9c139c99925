//! Bad input and faults, each with a clear error and no completed step
//! lost: malformed commands to a running run, κ with a NaN, a worker of another protocol
//! version, shared memory that cannot be had (too many workers, segments larger than
//! /dev/shm, more hand-started workers than the services hold), a run directory that
//! cannot be written. (SIGINT: tests/recovery.rs.)

use macro_solver::coupling::synthetic::{bench_params, synthetic_kappa};
use macro_solver::coupling::{Coupling, IceoryxPool, InProcess, PoolOptions, WorkerSource};
use micro_pool::math::{Mat3, Real};
use micro_pool::{ModelParams, StepCtx};
use mss_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

fn options(prefix: &str, run_dir: &Path, count: usize) -> PoolOptions {
    let mut o = PoolOptions::spawn(count, run_dir);
    o.workers = WorkerSource::Spawn {
        count,
        exe: Some(bin("mss")),
        threads: Some(1),
    };
    o.prefix = Some(prefix.to_string());
    o
}

fn scene(dir: &Path, end: f64, extra: &str) -> PathBuf {
    startup_scene(dir, "q", end, extra)
}

fn ctx(step: u64) -> StepCtx {
    StepCtx {
        step,
        time: step as Real * 1e-3,
        dt: 1e-3,
        seed: 4,
    }
}

fn kappa(n: usize, step: u64) -> Vec<Mat3> {
    (0..n)
        .map(|i| synthetic_kappa(i, n, step as Real * 1e-3))
        .collect()
}

/// A κ with a NaN is refused before any particle moves, naming the particle and the step,
/// in-process and through workers; the coupling stays usable and the steps after it give
/// the numbers of a coupling that never saw it.
#[test]
fn kappa_with_a_nan_is_refused_naming_particle_and_step_and_nothing_moves() {
    watchdog("NaN κ", || {
        let n = 120;
        let params = bench_params("hookean-dumbbell").unwrap();
        let prefix = unique_prefix("fnan");
        let dir = TempDir::new("fnan");
        let mut reference = InProcess::new(&params, n, 4).unwrap();
        let mut inproc = InProcess::new(&params, n, 4).unwrap();
        let mut pool = IceoryxPool::launch(&params, n, 4, options(&prefix, dir.path(), 2)).unwrap();
        let mut s_ref = vec![Mat3::zeros(); n];
        let mut s = vec![Mat3::zeros(); n];
        for step in 0..6u64 {
            reference
                .step(&ctx(step), &kappa(n, step), &mut s_ref)
                .unwrap();
            for c in [
                &mut inproc as &mut dyn Coupling,
                &mut pool as &mut dyn Coupling,
            ] {
                if step == 3 {
                    let mut bad = kappa(n, step);
                    bad[97][(0, 1)] = Real::NAN;
                    let e = c.step(&ctx(step), &bad, &mut s).unwrap_err().to_string();
                    assert!(e.contains("non-finite κ for particle 97 at step 3"), "{e}");
                }
                c.step(&ctx(step), &kappa(n, step), &mut s).unwrap();
                assert!(s == s_ref, "step {step} after a refused κ differs");
            }
        }
        pool.shutdown().unwrap();
    })
}

/// A model error in a worker reaches the macro typed: the code of its `MicroError`
/// variant travels with the Error message (`CouplingError::Worker`), its text kept as the
/// message. Non-stretching Rolie-Poly with τd = 0.001 τe at Δt = 0.005 τe (2.5 τd per
/// explicit half step, as in tests/failures.rs) under a steady shear loses positive
/// definiteness at the same step in-process and in a worker.
#[test]
fn a_model_error_in_a_worker_reaches_the_macro_with_its_code() {
    use macro_solver::coupling::CouplingError;
    use protocol::ErrorCode;
    watchdog("worker error code", || {
        let n = 6;
        let params: ModelParams =
            toml::from_str("name = \"rolie-poly-nonstretch\"\n[[modes]]\ng = 1.0\ntau-d = 0.001\n")
                .unwrap();
        let prefix = unique_prefix("fcode");
        let dir = TempDir::new("fcode");
        let ctx = |step: u64| StepCtx {
            step,
            time: step as Real * 5e-3,
            dt: 5e-3,
            seed: 4,
        };
        let mut shear = Mat3::zeros();
        shear[(0, 1)] = 5.0;
        let kappa = vec![shear; n];
        let mut s = vec![Mat3::zeros(); n];
        let mut inproc = InProcess::new(&params, n, 4).unwrap();
        let (at, e) = (0..400u64)
            .find_map(|k| inproc.step(&ctx(k), &kappa, &mut s).err().map(|e| (k, e)))
            .expect("the in-process model loses positive definiteness");
        assert!(
            matches!(
                e,
                CouplingError::Micro(micro_pool::MicroError::NotPositiveDefinite { .. })
            ),
            "{e}"
        );
        let mut pool = IceoryxPool::launch(&params, n, 4, options(&prefix, dir.path(), 1)).unwrap();
        for k in 0..at {
            pool.step(&ctx(k), &kappa, &mut s).unwrap();
        }
        match pool.step(&ctx(at), &kappa, &mut s).unwrap_err() {
            CouplingError::Worker { code, message } => {
                assert_eq!(code, ErrorCode::NotPositiveDefinite, "{message}");
                assert!(
                    message.contains(&format!("failed at step {at}"))
                        && message.contains("lost positive definiteness"),
                    "{message}"
                );
            }
            other => panic!("not a worker error: {other}"),
        }
    })
}

/// A worker of another protocol version: a hand-written one that registers with version
/// 999 while a pool runs is refused with that reason (the run goes on and notes it), and
/// a `micro-worker` pointed at a run file of version 999 stops with a clear message.
#[test]
fn a_worker_of_another_protocol_version_is_refused_and_the_run_goes_on() {
    watchdog("protocol version", || {
        use micro_pool::ipc::{self, Mode, Services};
        use protocol::*;
        let n = 40;
        let params = bench_params("oldroyd-b").unwrap();
        let prefix = unique_prefix("fproto");
        let dir = TempDir::new("fproto");
        let mut pool = IceoryxPool::launch(&params, n, 4, options(&prefix, dir.path(), 1)).unwrap();
        let mut s = vec![Mat3::zeros(); n];
        pool.step(&ctx(0), &kappa(n, 0), &mut s).unwrap();
        let info = RunInfo::read(dir.path()).unwrap();
        let config = ipc::config(&info.prefix).unwrap();
        let node = ipc::node("old-worker", &config).unwrap();
        let sv = Services::new(&node, info.run_id, info.workers as usize, Mode::Open).unwrap();
        let control = sv.control.subscriber_builder().create().unwrap();
        let msgs = sv.worker_msg.publisher_builder().create().unwrap();
        let wake = sv.wake_macro.notifier_builder().create().unwrap();
        let mut reg = WorkerMsg::new(info.run_id, WorkerMsgKind::Register, 77);
        reg.protocol_version = 999;
        reg.model = ModelKind::OldroydB as u32;
        reg.node = node.id().value();
        msgs.send_copy(reg).unwrap();
        wake.notify().unwrap();
        let mut step = 1;
        let reason = loop {
            pool.step(&ctx(step), &kappa(n, step), &mut s).unwrap();
            step += 1;
            if let Some(m) = control.receive().unwrap()
                && m.kind == ControlKind::Reject as u32
                && m.target == 77
            {
                break RejectReason::from_code(m.reason);
            }
            assert!(step < 100_000, "no answer to the registration");
        };
        assert_eq!(reason, Some(RejectReason::ProtocolVersion));
        let notes = pool.notes();
        assert!(
            notes.iter().any(|t| t.contains(&format!(
                "speaks protocol version 999, this run version {PROTOCOL_VERSION}"
            ))),
            "{notes:?}"
        );
        pool.step(&ctx(step), &kappa(n, step), &mut s).unwrap();
        drop((control, msgs, wake, sv, node));
        pool.shutdown().unwrap();

        let other = TempDir::new("fproto2");
        let mut file = serde_json::to_value(&info).unwrap();
        file["protocol-version"] = 999.into();
        std::fs::write(other.path().join(RUN_FILE), file.to_string()).unwrap();
        let o = run_watched(
            Command::new(bin("micro-worker"))
                .arg("--run-dir")
                .arg(other.path())
                .args(["--attach-timeout", "1"]),
            "micro-worker of another version",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!(
                "written by protocol version 999, this binary speaks version {PROTOCOL_VERSION}"
            )),
            "{err}"
        );
    })
}

/// Shared memory that cannot be had: more workers than a run takes, or segments larger
/// than /dev/shm can hold, are refused before anything is allocated; more hand-started
/// workers than the services have ports for are told so, and the run is not disturbed.
#[test]
fn shared_memory_that_cannot_be_had_is_a_clear_error() {
    watchdog("shared memory", || {
        let params: ModelParams = bench_params("oldroyd-b").unwrap();
        let prefix = unique_prefix("fshm");
        let dir = TempDir::new("fshm");
        let e = IceoryxPool::launch(&params, 1000, 1, options(&prefix, dir.path(), 300))
            .err()
            .expect("300 workers")
            .to_string();
        assert!(e.contains("300 workers: a run takes at most 256"), "{e}");
        // 10^11 particles: κ alone would be 21 TB.
        let e = IceoryxPool::launch(&params, 100_000_000_000, 1, options(&prefix, dir.path(), 1))
            .err()
            .expect("a segment past /dev/shm")
            .to_string();
        assert!(
            e.contains("shared memory cannot be allocated")
                && e.contains("/dev/shm has")
                && e.contains("MB free"),
            "{e}"
        );
        // One slot, two spare ports: five hand-started workers for it.
        let run_dir = dir.path().join("ext");
        let workers: Vec<_> = (0..5)
            .map(|_| {
                Command::new(bin("micro-worker"))
                    .arg("--run-dir")
                    .arg(&run_dir)
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let mut o = options(&prefix, &run_dir, 1);
        o.workers = WorkerSource::External { count: 1 };
        let n = 30;
        let mut pool = IceoryxPool::launch(&params, n, 4, o).unwrap();
        let serving = pool.workers()[0].pid;
        let mut s = vec![Mat3::zeros(); n];
        let mut reference = InProcess::new(&params, n, 4).unwrap();
        let mut s_ref = vec![Mat3::zeros(); n];
        let mut others: Vec<_> = workers.into_iter().filter(|w| w.id() != serving).collect();
        assert_eq!(others.len(), 4);
        let mut step = 0;
        while !others.iter().all(|w| has_exited(w.id())) {
            pool.step(&ctx(step), &kappa(n, step), &mut s).unwrap();
            reference
                .step(&ctx(step), &kappa(n, step), &mut s_ref)
                .unwrap();
            assert!(s == s_ref, "the surplus workers disturbed step {step}");
            step += 1;
            std::thread::sleep(Duration::from_millis(5));
        }
        pool.shutdown().unwrap();
        for w in &mut others {
            let status = wait_watched(w, "surplus micro-worker");
            let mut err = String::new();
            std::io::Read::read_to_string(w.stderr.as_mut().unwrap(), &mut err).unwrap();
            let full = status.code() == Some(4)
                && err.contains("the run refused this worker: the run already has all its workers");
            let no_room =
                status.code() == Some(1) && err.contains("has no room for another worker");
            eprintln!(
                "surplus worker: {status}: {}",
                err.lines().last().unwrap_or("")
            );
            assert!(full || no_room, "{status}: {err}");
        }
    })
}

/// A run directory that cannot be written: at the start (its path runs through a file),
/// and mid-run (the checkpoint directory turns into a file): a clear error naming the
/// path; once the directory is writable again, `mss resume` completes the run with the
/// outputs of an unbroken one.
#[test]
fn an_unwritable_run_directory_is_a_clear_error_and_loses_no_completed_step() {
    watchdog("unwritable run directory", || {
        let prefix = unique_prefix("fdir");
        let dir = TempDir::new("fdir");
        let config = scene(dir.path(), 12.0, "[checkpoint]\nevery-steps = 500\n");
        let blocker = dir.path().join("a-file");
        std::fs::write(&blocker, "").unwrap();
        let o = run_watched(
            &mut mss_run(&prefix, &config, &blocker.join("run"), &["--workers", "0"]),
            "run under a file",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(
            err.contains("a-file/run: cannot create it: Not a directory"),
            "{err}"
        );

        let refd = dir.path().join("ref");
        assert!(
            run_watched(
                &mut mss_run(&prefix, &config, &refd, &["--workers", "0"]),
                "reference"
            )
            .status
            .success()
        );
        let out = dir.path().join("run");
        let mut child = mss_run(&prefix, &config, &out, &["--workers", "2"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for_text(
            &out.join("run.log"),
            "checkpoint (scheduled) at step 500",
            &mut child,
        );
        let ck = out.join("checkpoints");
        let moved = out.join("checkpoints.moved");
        std::fs::rename(&ck, &moved).unwrap();
        std::fs::write(&ck, "").unwrap();
        let status = wait_watched(&mut child, "run with an unwritable checkpoint directory");
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert!(!status.success());
        assert!(
            err.contains("cannot write")
                && err.contains("checkpoints/step-0000001000-e000.partial"),
            "{err}"
        );
        let st: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("status.json")).unwrap())
                .unwrap();
        assert_eq!(st["state"], "failed");
        std::fs::remove_file(&ck).unwrap();
        std::fs::rename(&moved, &ck).unwrap();
        let o = run_watched(
            mss_cmd(&prefix)
                .arg("resume")
                .arg(&out)
                .arg("--no-progress")
                .current_dir(root()),
            "resume",
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_same_outputs(&refd, &out, "unwritable checkpoint directory, then resume");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// Malformed commands to a running run (wrong session, other protocol version, unknown
/// kind, unknown model, a parameter file outside the run directory, a text length past
/// its field, too many workers, parameters of another model) are each refused with a
/// reply saying why; the run goes on and ends with the outputs of an unperturbed run.
#[test]
fn malformed_commands_are_refused_and_the_run_goes_on() {
    watchdog("malformed commands", || {
        use iceoryx2::prelude::*;
        use micro_pool::ipc;
        use protocol::*;
        let prefix = unique_prefix("fcmd");
        let dir = TempDir::new("fcmd");
        let config = scene(dir.path(), 12.0, "");
        let refd = dir.path().join("ref");
        assert!(
            run_watched(
                &mut mss_run(&prefix, &config, &refd, &["--workers", "0"]),
                "reference"
            )
            .status
            .success()
        );
        let out = dir.path().join("run");
        let mut child = mss_run(&prefix, &config, &out, &["--workers", "0"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_text(&out.join("status.json"), "\"running\"", &mut child);
        let st: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("status.json")).unwrap())
                .unwrap();
        let session: RunId = st["session"].as_str().unwrap().parse().unwrap();
        let config_ = ipc::config(st["prefix"].as_str().unwrap()).unwrap();
        let node = ipc::node("rogue-client", &config_).unwrap();
        let name = ServiceName::new(&service_name(session, Channel::Command)).unwrap();
        let service = node
            .service_builder(&name)
            .request_response::<CommandMsg, CommandReply>()
            .open()
            .unwrap();
        let client = service.client_builder().create().unwrap();
        std::fs::create_dir_all(out.join("requests")).unwrap();
        std::fs::write(
            out.join("requests/ucm.json"),
            r#"{"name": "ucm", "lambda": 1.0}"#,
        )
        .unwrap();
        let swap = |model: ModelKind, text: &str| {
            let mut m = CommandMsg::new(session, CommandKind::Swap);
            m.model = model as u32;
            m.text_len = put_text(&mut m.text, text);
            m
        };
        let mut cases: Vec<(CommandMsg, &str)> = Vec::new();
        cases.push((
            CommandMsg::new(RunId(1), CommandKind::Workers),
            "this run is session",
        ));
        let mut m = CommandMsg::new(session, CommandKind::Workers);
        m.protocol_version = 1;
        cases.push((m, "command of protocol version 1"));
        let mut m = CommandMsg::new(session, CommandKind::Workers);
        m.kind = 99;
        cases.push((m, "unknown command kind 99"));
        let mut m = swap(ModelKind::OldroydB, "");
        m.model = 77;
        cases.push((m, "unknown model code 77"));
        cases.push((
            swap(ModelKind::OldroydB, "requests/../../../etc/passwd"),
            "must be requests/<name>.json",
        ));
        let mut m = swap(ModelKind::OldroydB, "requests/x.json");
        m.text_len = 9999;
        cases.push((m, "past the 240-byte field"));
        let mut m = CommandMsg::new(session, CommandKind::Workers);
        m.workers = 100_000;
        cases.push((m, "100000 workers: at most 256"));
        cases.push((
            swap(ModelKind::OldroydB, "requests/ucm.json"),
            "the message names model oldroyd-b, its parameters are for ucm",
        ));
        for (msg, want) in cases {
            let pending = client.send_copy(msg).unwrap();
            let reply = loop {
                if let Some(r) = pending.receive().unwrap() {
                    break *r.payload();
                }
                assert!(child.try_wait().unwrap().is_none(), "the run ended early");
                std::thread::sleep(Duration::from_millis(2));
            };
            assert_eq!(reply.accepted, 0, "{want}: accepted");
            assert!(reply.text().contains(want), "{want}: {}", reply.text());
        }
        drop((client, service, node));
        let status = wait_watched(&mut child, "the run after malformed commands");
        assert!(status.success());
        let log = std::fs::read_to_string(out.join("run.log")).unwrap();
        assert_eq!(log.matches("command refused: ").count(), 8, "{log}");
        assert_same_outputs(&refd, &out, "malformed commands");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// A stalled worker (SIGSTOP) does not freeze the run in silence: the log reports the
/// wait, naming the worker, its pid and the step timeout, every min(10 s, timeout/2),
/// and the step times out after `coupling.step-timeout` naming the worker.
#[test]
fn a_stalled_worker_is_reported_and_times_out() {
    watchdog("stalled worker", || {
        let prefix = unique_prefix("stall");
        let dir = TempDir::new("stall");
        let config = startup_scene(
            dir.path(),
            "stall",
            30.0,
            "[coupling]\nstep-timeout = 2.0\n[faults]\non-worker-death = \"fail\"\n",
        );
        let out = dir.path().join("run");
        let mut run = mss_run(&prefix, &config, &out, &["--workers", "2"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let status = wait_for_text(&out.join("status.json"), "\"pid\"", &mut run);
        let v: serde_json::Value = serde_json::from_str(&status).unwrap();
        let pid = v["workers"][1]["pid"].as_u64().unwrap() as u32;
        signal(pid, libc::SIGSTOP);
        let end = wait_watched(&mut run, "a run with a stalled worker");
        // The macro may have killed it already on its way out; if not, let it see that
        // the macro is gone.
        // SAFETY: kill(2) on a pid this test's run started; no memory is touched.
        unsafe { libc::kill(pid as libc::pid_t, libc::SIGCONT) };
        let mut err = String::new();
        std::io::Read::read_to_string(run.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert!(!end.success(), "{err}");
        let log = std::fs::read_to_string(out.join("run.log")).unwrap();
        assert!(
            log.contains(&format!("waiting 1 s for the σ(p) of worker 1 (pid {pid}"))
                && log.contains("(coupling.step-timeout = 2 s)"),
            "{log}"
        );
        assert!(
            err.contains(&format!("worker 1 (pid {pid}")) && err.contains("within 2 s"),
            "{err}"
        );
        wait_exited(&[pid], "the stalled worker, continued after its run ended");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}
