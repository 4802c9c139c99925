//! SPEC §6 rung 4: Newtonian flow through the 4:1:4 contraction–expansion channel (the
//! paper's geometry, 3304 fluid particles, no micro model, no workers).

use mss_tests::{mss, read_back_vtk, root, scratch, summary};
use std::time::Duration;

/// 16 τe of the shipped Newtonian config (steady from t ≈ 12 τe: the flow rate settles
/// to 4 digits, README): the centreline velocity is mirror-symmetric about x = 0
/// (Stokes-like flow, Re = C1 U L/η ~ 1e-3), the flow is steady and the density
/// fluctuation stays below 1 %.
/// Tolerances: asymmetry < 3 %, of the last frame and of the window mean (both measured
/// 0.81 %: the particle disorder after the contraction is the only asymmetric ingredient); flow rate over the last 4 τe constant
/// within 0.5 % (measured 0.05 %).
#[test]
fn newtonian_contraction_is_steady_and_symmetric() {
    let dir = scratch("contraction-newtonian");
    let text = std::fs::read_to_string(root().join("configs/contraction-newtonian.toml")).unwrap();
    let text = text
        .replace("end = 60.0", "end = 16.0")
        .replace("output-interval = 5.0", "output-interval = 4.0")
        .replace("average-from = 40.0", "average-from = 12.0");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, text).unwrap();
    let out = mss(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--out",
            dir.join("run").to_str().unwrap(),
            "--no-progress",
        ],
        Duration::from_secs(1200),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&dir.join("run"));
    assert_eq!(s["particles"], 3304);
    let asym = s["centreline_asymmetry"].as_f64().unwrap();
    assert!(asym < 0.03, "centreline asymmetry {asym}");
    let asym_avg = s["centreline_asymmetry_avg"].as_f64().unwrap();
    assert!(
        asym_avg < 0.03,
        "window-mean centreline asymmetry {asym_avg}"
    );
    let d = s["density_fluctuation_max"].as_f64().unwrap();
    assert!(d < 0.01, "density fluctuation {d}");
    // Flow rate history: steady over the last 4 τe.
    let csv = std::fs::read_to_string(dir.join("run/centreline.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(
        head,
        ["time[tau_e]", "vx[b/tau_e]", "flow_rate[b^2/tau_e]"],
        "no exact column without an exact solution"
    );
    let rows: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[2].parse().unwrap())
        })
        .collect();
    let late: Vec<f64> = rows.iter().filter(|r| r.0 >= 12.0).map(|r| r.1).collect();
    let (lo, hi) = late
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, q| {
            (a.0.min(*q), a.1.max(*q))
        });
    assert!((hi - lo) / hi < 0.005, "flow rate not steady: {lo} .. {hi}");
    assert!(lo > 0.0);
    // Momentum balance: in steady flow the walls carry the whole body force; the total
    // momentum's rate of change is below 1 % of the body force (it is what is left of
    // the start-up transient, measured ~1e-4).
    let imb = s["momentum_imbalance"].as_f64().unwrap();
    assert!(imb.abs() < 0.01, "momentum imbalance {imb}");
    let rho = s["mean_density"].as_f64().unwrap();
    assert!((rho - 1.0).abs() < 1e-3, "mean density {rho}");
    // P(tot) = P − ρ F x along the centreline is smooth up to the periodic seam: the step
    // from the last point to its neighbour is like the next one (about −4e-5 per b here);
    // sampled from the particles' own P(tot), the kernel mixed in the other end's values
    // (ρ F Lx = 0.06 apart) and the last point jumped by ~1e-2.
    // The frames and the gridded averages read back with independent readers.
    read_back_vtk(&dir.join("run"));
    let csv = std::fs::read_to_string(dir.join("run/avg_line_y0.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "p_tot[eta0/tau_e]").unwrap();
    let p: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    let n = p.len();
    for (edge, next, what) in [
        (p[1] - p[0], p[2] - p[1], "x = −Lx/2"),
        (p[n - 1] - p[n - 2], p[n - 2] - p[n - 3], "x = +Lx/2"),
    ] {
        assert!(
            edge.abs() < 3.0 * next.abs() + 1e-4,
            "P(tot) jumps at the seam ({what}): {edge:e} against {next:e}"
        );
    }
}

/// Issue 5: a short coupled slip-link run of the paper's scene through two iceoryx2
/// workers (the quickstart scene cut to 4 τe, equilibration 100 τe, 20 chains): it
/// completes, conserves mass (mean density 1 within 1e-3; the particle count is fixed),
/// takes up momentum as the body force drives it (imbalance between 0 and 1: the melt
/// accelerates and the walls already resist) and keeps the density fluctuation below
/// 1 %; time averages, probes and figures are written.
#[test]
fn short_coupled_slip_link_run_in_the_contraction() {
    let dir = scratch("contraction-slip-link");
    let text = std::fs::read_to_string(root().join("configs/quickstart.toml")).unwrap();
    let text = text
        .replace("end = 60.0", "end = 4.0")
        .replace("output-interval = 20.0", "output-interval = 2.0")
        .replace("average-from = 40.0", "average-from = 2.0")
        .replace("sample-interval = 1.0", "sample-interval = 0.5")
        .replace("chains = 50 ", "chains = 20 ")
        .replace("time = 1500.0", "time = 100.0");
    assert!(
        text.contains("chains = 20 ") && text.contains("time = 100.0"),
        "quickstart.toml changed: update this test"
    );
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, text).unwrap();
    let run = dir.join("run");
    let out = mss(
        &[
            "run",
            cfg.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--no-progress",
            "--workers",
            "2",
        ],
        Duration::from_secs(1200),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&run);
    assert_eq!(s["model"], "slip-link");
    assert_eq!(s["workers"], 2, "{}", s["coupling"]);
    let rho = s["mean_density"].as_f64().unwrap();
    assert!((rho - 1.0).abs() < 1e-3, "mean density {rho}");
    let d = s["density_fluctuation_max"].as_f64().unwrap();
    assert!(d < 0.01, "density fluctuation {d}");
    let imb = s["momentum_imbalance"].as_f64().unwrap();
    assert!(imb > 0.0 && imb < 1.0, "momentum imbalance {imb}");
    assert_eq!(s["probes"].as_array().unwrap().len(), 8);
    assert!(s["chain_steps_per_second"].as_f64().unwrap() > 0.0);
    for f in [
        "fields_avg.csv",
        "avg_line_y0.csv",
        "avg_line_ym0p5.csv",
        "avg_line_ym6p5.csv",
        "probes.csv",
        "probe_ns.csv",
        "figures/map_z.png",
        "figures/ns_probes.png",
        "figures/probes.png",
    ] {
        assert!(run.join(f).exists(), "{f} missing");
    }
}
