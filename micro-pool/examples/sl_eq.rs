//! Quick equilibrium check: cargo run --release -p micro-pool --example sl_eq -- A_CREATE K CHAINS T_EQ T_RUN DT
use micro_pool::models::slip_link::SlipLinkParams;
use micro_pool::rheo::equilibrium::{EquilibriumConfig, run};

fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let mut p = SlipLinkParams::new(7.0, a[2] as usize);
    p.a_create = a[0];
    let cfg = EquilibriumConfig {
        params: p,
        ensembles: a[1] as usize,
        dt: a[5],
        t_equil: a[3],
        t_run: a[4],
        sample_every: 5.0,
        seed: 7,
    };
    let t = std::time::Instant::now();
    let r = run(&cfg, |_| {});
    println!(
        "z {:.3} ± {:.3} sd {:.3} ± {:.3} var/mean {:.3} strand {:.3} send {:.3} L {:.3} sdL {:.3} sig_eq {:.4}±{:.4} S {:?} hook raw {:.3} surv {:.3} dehook {:.3}  ({:.1}s)",
        r.z_mean,
        r.z_mean_err,
        r.z_sd,
        r.z_sd_err,
        r.var_over_mean,
        r.strand_mean,
        r.s_end_mean,
        r.l_mean,
        r.l_sd,
        r.sigma_eq,
        r.sigma_eq_err,
        r.s_diag,
        r.hooking_raw,
        r.hooking_survived,
        r.dehooking,
        t.elapsed().as_secs_f64()
    );
}
