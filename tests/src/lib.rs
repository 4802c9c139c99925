//! Helpers for the integration tests in tests/tests: find the real binaries, run them
//! under a watchdog (a deadlock fails instead of hanging CI), give each test its own
//! directory and iceoryx2 prefix, and look at /dev/shm.
//!
//! The binaries are those cargo builds for the workspace's tests (`cargo test --workspace`
//! or `cargo nextest run --workspace` build `mss` and `micro-worker`, because
//! macro-solver and micro-pool have integration tests of their own). They are looked up
//! next to the test executable; `MSS_BIN_DIR` overrides the folder.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How long any single process or test body may take before the watchdog calls it a
/// deadlock. Generous: the suite never asserts a maximum run time.
pub const WATCHDOG: Duration = Duration::from_secs(240);

/// Path of a workspace binary (`mss`, `micro-worker`).
pub fn bin(name: &str) -> PathBuf {
    let dir = match std::env::var_os("MSS_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let exe = std::env::current_exe().expect("test executable path");
            // target/<profile>/deps/<test> → target/<profile>
            exe.parent()
                .and_then(Path::parent)
                .expect("target dir")
                .to_path_buf()
        }
    };
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not found: run the suite with `cargo test --workspace` (it builds the binaries) or set MSS_BIN_DIR",
        p.display()
    );
    p
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The iceoryx2 prefix of the test `tag` (tags are unique per test). Stable across runs
/// of the suite, so a crashed earlier run's dead nodes are reclaimed by the next one; the
/// residue assertions assume one suite at a time on the machine.
///
/// When the test binary exits, the management file iceoryx2 keeps per prefix is removed
/// for every prefix of it that left nothing else (no process of the test uses it then),
/// so a passing suite leaves no iceoryx2 file behind.
pub fn unique_prefix(tag: &str) -> String {
    let tag: String = tag
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .take(20)
        .collect();
    let prefix = format!("msst_{tag}_");
    PREFIX_CLEANUP.call_once(|| {
        // SAFETY: registers a plain extern "C" function with no arguments.
        unsafe {
            libc::atexit(release_prefixes);
        }
    });
    PREFIXES
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(prefix.clone());
    prefix
}

static PREFIXES: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
static PREFIX_CLEANUP: std::sync::Once = std::sync::Once::new();

extern "C" fn release_prefixes() {
    let prefixes = PREFIXES.lock().map(|p| p.clone()).unwrap_or_default();
    for p in prefixes {
        if !iceoryx_residue(&p).is_empty() {
            continue;
        }
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with(&p) && n.ends_with(".global_mgmt") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// A temporary directory removed on drop.
pub struct TempDir(PathBuf);

impl TempDir {
    /// A fresh, empty directory.
    pub fn new(tag: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("mss-test-{}-{tag}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        TempDir(p)
    }
    /// Its path.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Run `body` on a thread; fail the test if it does not finish within [`WATCHDOG`].
pub fn watchdog<T: Send + 'static>(name: &str, body: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        let r = body();
        let _ = tx.send(());
        r
    });
    match rx.recv_timeout(WATCHDOG) {
        Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => match handle.join() {
            Ok(r) => r,
            Err(p) => std::panic::resume_unwind(p),
        },
        Err(mpsc::RecvTimeoutError::Timeout) => {
            panic!("watchdog: `{name}` did not finish within {WATCHDOG:?}: a deadlock")
        }
    }
}

/// Wait for `child` with the watchdog; on a timeout kill it and fail.
pub fn wait_watched(child: &mut Child, what: &str) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("waitpid") {
            return s;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            let _ = child.wait();
            panic!("watchdog: `{what}` did not finish within {WATCHDOG:?}: a deadlock");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Run a command to its end under the watchdog, capturing its output.
pub fn run_watched(cmd: &mut Command, what: &str) -> Output {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start `{what}`: {e}"));
    // Drain the pipes on threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = Vec::new();
        std::io::Read::read_to_end(&mut out, &mut s).ok();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = Vec::new();
        std::io::Read::read_to_end(&mut err, &mut s).ok();
        s
    });
    let status = wait_watched(&mut child, what);
    Output {
        status,
        stdout: t_out.join().unwrap(),
        stderr: t_err.join().unwrap(),
    }
}

/// Read lines of `child`'s stdout until one satisfies `pred`; returns it (watchdog-bound).
pub fn read_until(child: &mut Child, what: &str, pred: impl Fn(&str) -> bool) -> String {
    let out = child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let start = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(line) if pred(&line) => return line,
            Ok(_) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                panic!("`{what}` ended before the expected line")
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if start.elapsed() > WATCHDOG {
                    let _ = child.kill();
                    panic!("watchdog: `{what}` never printed the expected line");
                }
            }
        }
    }
}

/// Send SIGKILL to a process.
pub fn kill9(pid: u32) {
    // SAFETY: kill(2) with a pid this test started; no memory is touched.
    let r = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    assert_eq!(r, 0, "kill -9 {pid} failed");
}

/// Whether `pid` has exited (gone, or a zombie nobody reaped yet).
pub fn has_exited(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // state is the field after the parenthesised command name
        Ok(s) => {
            s.rsplit(')')
                .next()
                .and_then(|r| r.split_whitespace().next())
                == Some("Z")
        }
    }
}

/// Wait (watchdog-bound) until every pid has exited.
pub fn wait_exited(pids: &[u32], what: &str) {
    let start = Instant::now();
    while !pids.iter().all(|p| has_exited(*p)) {
        assert!(
            start.elapsed() < WATCHDOG,
            "watchdog: {what}: processes {pids:?} never exited"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The /dev/shm files of iceoryx2 prefix `prefix`, less the one management file per
/// prefix that iceoryx2 keeps by design.
pub fn shm_data_files(prefix: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix) && !n.ends_with(".global_mgmt"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Every iceoryx2 file of `prefix` left on the machine: /dev/shm (less the management
/// file, see [`shm_data_files`]) and iceoryx2's folder for nodes and service configs
/// (/tmp/iceoryx2).
pub fn iceoryx_residue(prefix: &str) -> Vec<String> {
    let mut v = shm_data_files(prefix);
    let mut stack = vec![PathBuf::from("/tmp/iceoryx2")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if e.file_name().to_string_lossy().starts_with(prefix) {
                v.push(p.display().to_string());
            }
        }
    }
    v.sort();
    v
}

/// The pids in an `mss` pool description ("worker 0 (pid 123, ...)").
pub fn pids_in(text: &str) -> Vec<u32> {
    text.split("(pid ")
        .skip(1)
        .filter_map(|s| s.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok())
        .collect()
}

/// The `sigma-hash workers=N HASH` lines of `mss bench coupling --checksum`.
pub fn sigma_hashes(stdout: &str) -> Vec<(String, String)> {
    stdout
        .lines()
        .filter_map(|l| {
            let mut it = l.strip_prefix("sigma-hash ")?.split_whitespace();
            Some((it.next()?.to_string(), it.next()?.to_string()))
        })
        .collect()
}

/// A `mss` command with the iceoryx2 prefix set.
pub fn mss_cmd(prefix: &str) -> Command {
    let mut c = Command::new(bin("mss"));
    c.env("MSS_IPC_PREFIX", prefix);
    c
}

/// `mss run CONFIG --out OUT --no-progress EXTRA…` with the iceoryx2 prefix set, from the
/// workspace root.
pub fn mss_run(prefix: &str, config: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = mss_cmd(prefix);
    c.arg("run")
        .arg(config)
        .arg("--out")
        .arg(out)
        .arg("--no-progress")
        .args(extra)
        .current_dir(root());
    c
}

/// [`mss_run`] to its end under the watchdog; panics with its stderr and run.log unless
/// it succeeds. Returns run.log.
pub fn mss_run_ok(prefix: &str, config: &Path, out: &Path, extra: &[&str]) -> String {
    let o = run_watched(&mut mss_run(prefix, config, out, extra), "mss run");
    let log = std::fs::read_to_string(out.join("run.log")).unwrap_or_default();
    assert!(
        o.status.success(),
        "mss run {extra:?} failed:\n{}\n{log}",
        String::from_utf8_lossy(&o.stderr)
    );
    log
}

/// configs/startup-oldroyd-b.toml (the Oldroyd-B start-up channel) ending at `end` τe,
/// with `extra` appended, written to DIR/NAME.toml.
pub fn startup_scene(dir: &Path, name: &str, end: f64, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/startup-oldroyd-b.toml"))
        .expect("configs/startup-oldroyd-b.toml");
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "{}\n{extra}\n",
            text.replace("end = 30.0", &format!("end = {end}"))
        ),
    )
    .expect("a writable test directory");
    p
}

/// `n` hand-started `micro-worker --run-dir RUN_DIR` processes, output discarded (they
/// wait for the run to appear).
pub fn hand_started_workers(run_dir: &Path, n: usize) -> Vec<Child> {
    (0..n)
        .map(|_| {
            Command::new(bin("micro-worker"))
                .arg("--run-dir")
                .arg(run_dir)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("micro-worker starts")
        })
        .collect()
}

/// Waits for hand-started workers; panics unless each exits 0.
pub fn wait_workers_ok(workers: Vec<Child>) {
    for mut w in workers {
        let s = wait_watched(&mut w, "micro-worker");
        assert!(s.success(), "a hand-started worker ended with {s}");
    }
}

/// The workspace root (for configs/).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// A fresh, empty directory for one test, under the target directory.
pub fn scratch(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .join("test-scratch")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Run a command, killing it (and failing the test) if it outlives `limit`: a deadlock
/// fails instead of hanging CI. This is a watchdog, not a timing assertion: the limit is
/// many times the expected run time.
pub fn run_with_watchdog(cmd: &mut Command, limit: Duration) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let start = Instant::now();
    // Drain pipes in threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().expect("stdout");
    let mut err = child.stderr.take().expect("stderr");
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut out, &mut v).ok();
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut err, &mut v).ok();
        v
    });
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if start.elapsed() > limit {
            child.kill().ok();
            child.wait().ok();
            panic!(
                "watchdog: {:?} still running after {:?}; killed",
                cmd, limit
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
    }
}

/// Run `mss` with arguments under the watchdog.
pub fn mss(args: &[&str], limit: Duration) -> Output {
    run_with_watchdog(
        Command::new(bin("mss")).args(args).current_dir(root()),
        limit,
    )
}

/// Read RUN_DIR/summary.json.
pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json parses")
}

/// The output files a run's results are compared by: CSV and VTK (wall times, logs,
/// summaries and run ids legitimately differ between runs).
pub fn compared_outputs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            p.is_file()
                && (n.ends_with(".csv")
                    || n.ends_with(".vtu")
                    || n.ends_with(".pvd")
                    || n.ends_with(".vtp"))
        })
        .collect();
    v.sort();
    v
}

/// Assert that two run directories hold byte-identical CSV and VTK outputs.
pub fn assert_same_outputs(a: &Path, b: &Path, what: &str) {
    let (fa, fb) = (compared_outputs(a), compared_outputs(b));
    assert!(
        fa.iter().any(|p| p.extension().unwrap() == "csv"),
        "no CSV in {}",
        a.display()
    );
    assert!(
        fa.iter().any(|p| p.extension().unwrap() == "vtu"),
        "no VTK in {}",
        a.display()
    );
    let names = |v: &[PathBuf]| {
        v.iter()
            .map(|p| p.file_name().unwrap().to_owned())
            .collect::<Vec<_>>()
    };
    assert_eq!(names(&fa), names(&fb), "{what}: different output files");
    for (x, y) in fa.iter().zip(&fb) {
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{what}: {} differs",
            x.file_name().unwrap().to_string_lossy()
        );
    }
}

/// Wait (watchdog-bound) until `file` contains `needle`; returns its text. Fails early
/// if `child` ends first.
pub fn wait_for_text(file: &Path, needle: &str, child: &mut Child) -> String {
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        if text.contains(needle) {
            return text;
        }
        if let Some(s) = child.try_wait().expect("waitpid") {
            panic!(
                "the process ended ({s}) before {} showed `{needle}`:\n{text}",
                file.display()
            );
        }
        assert!(
            start.elapsed() < WATCHDOG,
            "watchdog: {} never showed `{needle}`",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Send a signal to a process.
pub fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) with a pid this test started; no memory is touched.
    let r = unsafe { libc::kill(pid as libc::pid_t, sig) };
    assert_eq!(r, 0, "kill -{sig} {pid} failed");
}

/// The records of RUN_DIR/events.jsonl.
pub fn events(dir: &Path) -> Vec<macro_solver::run::events::Record> {
    macro_solver::run::events::read(dir).unwrap()
}

/// Each `micro` event of a run: (backend, model, worker count).
pub fn micro_events(dir: &Path) -> Vec<(String, String, usize)> {
    use macro_solver::run::events::Event;
    events(dir)
        .into_iter()
        .filter_map(|r| match r.event {
            Event::Micro {
                backend,
                model,
                workers,
                ..
            } => Some((backend, model, workers.len())),
            _ => None,
        })
        .collect()
}

/// Each `swap` event of a run: (from, to, state, epoch).
pub fn swap_events(dir: &Path) -> Vec<(String, String, String, u32)> {
    use macro_solver::run::events::Event;
    events(dir)
        .into_iter()
        .filter_map(|r| match r.event {
            Event::Swap {
                from,
                to,
                state,
                epoch,
                ..
            } => Some((from, to, state, epoch)),
            _ => None,
        })
        .collect()
}

/// The swap event of a same-model (oldroyd-b) swap into epoch 1.
pub fn native_swap() -> (String, String, String, u32) {
    ("oldroyd-b".into(), "oldroyd-b".into(), "native".into(), 1)
}

/// Read RUN_DIR's VTK files back with `tests/vtk_read.py` (meshio and Python's own XML,
/// base64 and zlib: readers that share no code with mss). Without python3 and meshio
/// the check is skipped with a note on stderr, unless MSS_REQUIRE_VTK_READER=1 (as in
/// `.ci/run`), which makes their absence a failure.
pub fn read_back_vtk(dir: &Path) {
    let required = std::env::var("MSS_REQUIRE_VTK_READER").is_ok_and(|v| v == "1");
    let have = Command::new("python3")
        .args(["-c", "import meshio, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            !required,
            "MSS_REQUIRE_VTK_READER=1 but python3 with meshio is missing (pip install meshio)"
        );
        eprintln!(
            "note: VTK read-back skipped: python3 with meshio not found (pip install meshio)"
        );
        return;
    }
    let o = Command::new("python3")
        .arg(root().join("tests/vtk_read.py"))
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "tests/vtk_read.py {}:\n{}{}",
        dir.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}
