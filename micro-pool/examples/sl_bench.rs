//! cargo run --release -p micro-pool --example sl_bench -- K SHEAR STEPS REPEATS
use micro_pool::bench::{MicroBench, micro};
use micro_pool::models::slip_link::SlipLinkParams;
fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let b = MicroBench {
        params: SlipLinkParams::new(7.0, 1000),
        particles: a[0] as usize,
        shear: a[1],
        dt: 0.005,
        steps: a[2] as usize,
        repeats: a[3] as usize,
        t_equil: a.get(4).copied().unwrap_or(300.0),
        threads: 0,
    };
    let r = micro(&b, |s| eprintln!("{s}"));
    println!(
        "K {} shear {}: single {:.2} ns, {} threads {:.2} ns, speedup {:.2}, {:.1} B/chain, Z {:.2}",
        b.particles,
        b.shear,
        r.ns_single,
        r.threads,
        r.ns_parallel,
        r.speedup,
        r.bytes_per_chain,
        r.z_mean
    );
}
