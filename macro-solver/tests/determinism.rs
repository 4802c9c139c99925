//! The SPH step gives bit-identical results on 1 and 2 threads (every parallel loop is a
//! gather over a particle's own neighbours; no reductions depend on the split).

use macro_solver::config::Config;
use macro_solver::coupling::InProcess;
use macro_solver::run::geometry;
use macro_solver::solver::{Params, Solver};

fn run(threads: usize) -> (Vec<[u64; 2]>, Vec<[u64; 2]>) {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/poiseuille-oldroyd-b.toml"
    ))
    .unwrap();
    let cfg = Config::from_str(&text, "poiseuille-oldroyd-b.toml").unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let geom = geometry(&cfg);
        let mut c = InProcess::new(&cfg.raw.model, geom.fluid.len(), 1).unwrap();
        let mut s = Solver::new(Params::from_config(&cfg), geom, cfg.h, 1.0);
        for _ in 0..300 {
            s.step(&mut c).unwrap();
        }
        let bits = |v: &Vec<micro_pool::math::Vec2>| {
            v.iter().map(|p| [p.x.to_bits(), p.y.to_bits()]).collect()
        };
        (bits(&s.x), bits(&s.v))
    })
}

#[test]
fn one_and_two_threads_agree_bitwise() {
    assert_eq!(run(1), run(2));
}
