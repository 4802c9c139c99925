//! Scheduled model swaps (`[[swap]]`) through the real binary: a swap to the same model
//! changes nothing, and a chain of swaps (Newtonian → Oldroyd-B → Rolie-Poly →
//! Oldroyd-B) gives the same outputs in-process and through two workers, whose pool
//! starts at the first swap (a Newtonian epoch runs no workers).

use mss_tests::*;
use std::path::{Path, PathBuf};

fn scene(dir: &Path, name: &str, model: &str, end: f64, swaps: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/startup-oldroyd-b.toml")).unwrap();
    let mut text = text.replace("end = 30.0", &format!("end = {end}"));
    if model != "oldroyd-b" {
        text = text
            .replace(
                "[model]\nname = \"oldroyd-b\"\nlambda = 4.0         # E = λ/(C1 H²) = 1",
                &format!("[model]\nname = \"{model}\""),
            )
            .replace("analytic = \"waters-king\"", "analytic = \"none\"");
    }
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, format!("{text}\n{swaps}\n")).unwrap();
    p
}

/// The Oldroyd-B start-up scene of 3 τe, plain and with a swap at `at` to the same model
/// and parameters (which must change none of the outputs).
fn same_model_swap(dir: &Path, at: f64) -> (PathBuf, PathBuf) {
    let swap = format!("[[swap]]\nat = {at:?}\nmodel = \"oldroyd-b\"\nlambda = 4.0\n");
    (
        scene(dir, "plain", "oldroyd-b", 3.0, ""),
        scene(dir, "swapped", "oldroyd-b", 3.0, &swap),
    )
}

#[test]
fn a_scheduled_swap_to_the_same_model_changes_nothing() {
    watchdog("same-model swap", || {
        let prefix = unique_prefix("swsame");
        let dir = TempDir::new("swsame");
        let (plain, swapped) = same_model_swap(dir.path(), 1.0);
        let refd = dir.path().join("ref");
        mss_run_ok(&prefix, &plain, &refd, &["--workers", "0"]);
        for w in ["0", "2"] {
            let out = dir.path().join(format!("w{w}"));
            mss_run_ok(&prefix, &swapped, &out, &["--workers", w]);
            assert_eq!(swap_events(&out), vec![native_swap()]);
            assert_same_outputs(&refd, &out, &format!("same-model swap, {w} workers"));
        }
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

#[test]
fn a_chain_of_swaps_gives_the_same_outputs_in_process_and_through_workers() {
    watchdog("swap chain", || {
        let prefix = unique_prefix("swchain");
        let dir = TempDir::new("swchain");
        let swaps = "[[swap]]\nat = 0.5\nmodel = \"oldroyd-b\"\nlambda = 4.0\n\n\
                     [[swap]]\nat = 1.0\nmodel = \"rolie-poly\"\nbeta = 0.3\n\
                     modes = [{ g = 1.0, tau-d = 4.0, tau-r = 1.0 }, { g = 0.5, tau-d = 1.0, tau-r = 0.3 }]\n\n\
                     [[swap]]\nat = 1.5\nmodel = \"oldroyd-b\"\nlambda = 2.0\ng = 1.5\n";
        let config = scene(dir.path(), "chain", "newtonian", 2.0, swaps);
        let a = dir.path().join("w0");
        mss_run_ok(&prefix, &config, &a, &["--workers", "0"]);
        let chain = |e: u32, from: &str, to: &str| {
            (
                from.to_string(),
                to.to_string(),
                "model-neutral".to_string(),
                e,
            )
        };
        let want = vec![
            chain(1, "newtonian", "oldroyd-b"),
            chain(2, "oldroyd-b", "rolie-poly"),
            chain(3, "rolie-poly", "oldroyd-b"),
        ];
        assert_eq!(swap_events(&a), want);
        let b = dir.path().join("w2");
        mss_run_ok(&prefix, &config, &b, &["--workers", "2"]);
        assert_eq!(swap_events(&b), want);
        let micro =
            |backend: &str, model: &str, n: usize| (backend.to_string(), model.to_string(), n);
        assert_eq!(
            micro_events(&b),
            vec![
                micro("in-process", "newtonian", 0),
                micro("iceoryx2", "oldroyd-b", 2),
                micro("iceoryx2", "rolie-poly", 2),
                micro("iceoryx2", "oldroyd-b", 2),
            ]
        );
        assert_same_outputs(&a, &b, "swap chain: 2 workers vs in-process");
        let s = summary(&b);
        let models: Vec<&str> = s["epochs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["model"].as_str().unwrap())
            .collect();
        assert_eq!(
            models,
            ["newtonian", "oldroyd-b", "rolie-poly", "oldroyd-b"]
        );
        assert_eq!(s["eta0_p"], 3.0, "η0(p) of the last model, g λ");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// A rebuild during a run deletes the executable the macro runs (Linux names it
/// `... (deleted)`): the workers a later swap (or a recovery) spawns must still start,
/// of the macro's own build, and the run must end with the outputs of an unbroken one.
#[test]
fn workers_start_after_the_executable_was_replaced() {
    watchdog("deleted executable", || {
        let prefix = unique_prefix("swdel");
        let dir = TempDir::new("swdel");
        let (plain, swapped) = same_model_swap(dir.path(), 2.5);
        let refd = dir.path().join("ref");
        mss_run_ok(&prefix, &plain, &refd, &["--workers", "2"]);
        let copy = dir.path().join("mss-copy");
        std::fs::copy(bin("mss"), &copy).unwrap();
        let out = dir.path().join("run");
        let mut child = std::process::Command::new(&copy)
            .env("MSS_IPC_PREFIX", &prefix)
            .arg("run")
            .arg(&swapped)
            .arg("--out")
            .arg(&out)
            .args(["--no-progress", "--workers", "2"])
            .current_dir(root())
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        wait_for_text(&out.join("run.log"), "checkpoint (start)", &mut child);
        std::fs::remove_file(&copy).unwrap();
        let status = wait_watched(&mut child, "run with its executable deleted");
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        let log = std::fs::read_to_string(out.join("run.log")).unwrap_or_default();
        assert!(status.success(), "{err}\n{log}");
        assert_eq!(
            swap_events(&out),
            vec![native_swap()],
            "the swap did not happen after the deletion:\n{log}"
        );
        assert_same_outputs(&refd, &out, "executable deleted before a swap");
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}

/// Slip-link → Rolie-Poly (the committed fit) at t = 2 τe in the quickstart with 20 and 50
/// chains: the run goes on 400 steps past the swap (it lost positive definiteness within
/// 40 steps when the import amplified the chains' noise into the slowest mode).
#[test]
fn a_slip_link_to_rolie_poly_swap_on_the_quickstart_stays_positive_definite() {
    watchdog("slip-link → rolie-poly", || {
        let prefix = unique_prefix("swslrp");
        let dir = TempDir::new("swslrp");
        let text = std::fs::read_to_string(root().join("configs/quickstart.toml")).unwrap();
        for chains in [20, 50] {
            let text = text
                .replace("end = 60.0", "end = 4.0")
                .replace("output-interval = 20.0", "output-interval = 2.0")
                .replace("time = 1500.0", "time = 150.0")
                .replace("average-from = 40.0", "average-from = 2.0")
                .replace("chains = 50 ", &format!("chains = {chains} "));
            let config = dir.path().join(format!("q{chains}.toml"));
            std::fs::write(
                &config,
                format!("{text}\n[[swap]]\nat = 2.0\nmodel = \"rolie-poly\"\n"),
            )
            .unwrap();
            let out = dir.path().join(format!("q{chains}"));
            mss_run_ok(&prefix, &config, &out, &["--workers", "2"]);
            let s = swap_events(&out);
            assert_eq!(s.len(), 1, "{s:?}");
            assert_eq!(
                (s[0].0.as_str(), s[0].1.as_str()),
                ("slip-link", "rolie-poly")
            );
            assert_eq!(summary(&out)["steps"], 800);
        }
        assert_eq!(iceoryx_residue(&prefix), Vec::<String>::new());
    })
}
