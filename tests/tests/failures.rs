//! Where explicit WCSPH fails (SPEC §2.1), the run stops with a message naming the step,
//! the particle and the quantity, and writes no summary (no garbage results).

use mss_tests::{mss, scratch};
use std::time::Duration;

fn scene(dt: &str, extra: &str) -> String {
    format!(
        r#"version = 1
name = "unstable"
[geometry]
kind = "channel"
length = 10.0
width = 20.0
[physics]
c1 = 0.01
c2 = 1.0
c3 = 25.0
force = [0.02, 0.0]
[time]
end = 2.0
dt = {dt}
output-interval = 1.0
{extra}
[model]
name = "newtonian"
"#
    )
}

#[test]
fn dt_past_the_limit_is_refused_unless_allowed() {
    let dir = scratch("refuse-dt");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, scene("0.01", "")).unwrap();
    let out = mss(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--out",
            dir.join("run").to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`time.dt` = 0.01: exceeds the viscous"),
        "{err}"
    );
    assert!(err.contains("allow-unstable"), "{err}");
}

/// Δt = 14× the viscous and 4.6× the acoustic limit with allow-unstable: the explicit viscous update diverges;
/// a detector must stop the run (non-finite, density drift or a particle through a wall).
#[test]
fn unstable_run_stops_with_a_clear_message() {
    let dir = scratch("unstable-run");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, scene("0.03", "allow-unstable = true")).unwrap();
    let run_dir = dir.join("run");
    let out = mss(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--out",
            run_dir.to_str().unwrap(),
            "--no-progress",
        ],
        Duration::from_secs(120),
    );
    assert!(!out.status.success(), "an unstable run completed");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("step ") && err.contains("particle "), "{err}");
    assert!(
        err.contains("not finite")
            || err.contains("density of fluid particle")
            || err.contains("left the fluid region"),
        "{err}"
    );
    assert!(
        !run_dir.join("summary.json").exists(),
        "a failed run must not write a summary"
    );
    let log = std::fs::read_to_string(run_dir.join("run.log")).unwrap();
    assert!(log.contains("stopped:"), "{log}");
}

/// The clustering detector stops a run whose particles come closer than
/// `sph.min-distance` spacings, naming step, particle and distance, and writes no summary.
/// Here the bound is set just below the lattice spacing (0.995) in the Newtonian 4:1:4
/// flow without shifting, so that the first squeeze of the lattice at the contraction
/// trips it (measured: step 720): this checks the detector and its message; the physical
/// failure it guards against (particles stringing and clustering behind the contraction
/// without shifting, paper Fig. 14) needs hundreds of τe of flow.
#[test]
fn clustering_stops_the_run() {
    let dir = scratch("clustering");
    let cfg = dir.join("c.toml");
    let text =
        std::fs::read_to_string(mss_tests::root().join("configs/contraction-newtonian.toml"))
            .unwrap();
    let text = text
        .replace("end = 60.0", "end = 5.0")
        .replace("average-from = 40.0", "average-from = 4.0")
        .replace(
            "[time]",
            "[sph]\nmin-distance = 0.995\nshifting = 0.0\n\n[time]",
        );
    std::fs::write(&cfg, text).unwrap();
    let run_dir = dir.join("run");
    let out = mss(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--out",
            run_dir.to_str().unwrap(),
            "--no-progress",
        ],
        Duration::from_secs(300),
    );
    assert!(!out.status.success(), "the run completed");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("the particles cluster")
            && err.contains("fluid particle ")
            && err.contains("step "),
        "{err}"
    );
    assert!(!run_dir.join("summary.json").exists());
}
