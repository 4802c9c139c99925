//! SPEC §6 rung 4: Newtonian flow through the 4:1:4 contraction–expansion channel (the
//! paper's geometry, 3304 fluid particles, no micro model, no workers).

use mss_tests::{mss, root, scratch, summary};
use std::time::Duration;

/// 16 τe of the shipped Newtonian config (steady from t ≈ 12 τe: the flow rate settles
/// to 4 digits, README): the centreline velocity is mirror-symmetric about x = 0
/// (Stokes-like flow, Re = C1 U L/η ~ 1e-3), the flow is steady and the density
/// fluctuation stays below 1 %.
/// Tolerances: asymmetry < 3 % (measured 1.2 %: the particle disorder after the
/// contraction is the only asymmetric ingredient); flow rate over the last 4 τe constant
/// within 0.5 % (measured 0.05 %).
#[test]
fn newtonian_contraction_is_steady_and_symmetric() {
    let dir = scratch("contraction-newtonian");
    let text = std::fs::read_to_string(root().join("configs/contraction-newtonian.toml")).unwrap();
    let text = text
        .replace("end = 60.0", "end = 16.0")
        .replace("output-interval = 5.0", "output-interval = 4.0");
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
    let d = s["density_fluctuation_max"].as_f64().unwrap();
    assert!(d < 0.01, "density fluctuation {d}");
    // Flow rate history: steady over the last 4 τe.
    let csv = std::fs::read_to_string(dir.join("run/centreline.csv")).unwrap();
    let rows: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[3].parse().unwrap())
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
}
