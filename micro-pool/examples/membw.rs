//! Streaming read bandwidth of this machine:
//! cargo run --release -p micro-pool --example membw [ELEMENTS]
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(256 << 20);
    let v: Vec<f32> = (0..n).map(|i| (i % 7) as f32).collect();
    for gap in [0usize, 1, 3] {
        // Read 2 cache lines (32 floats), skip `gap` × 2 lines.
        let t = std::time::Instant::now();
        let mut acc = [0f32; 32];
        let mut bytes = 0usize;
        for _ in 0..(3 * (256 << 20) / n).max(1) {
            for chunk in v.chunks_exact(32).step_by(gap + 1) {
                for (a, x) in acc.iter_mut().zip(chunk) {
                    *a += x;
                }
                bytes += 128;
            }
        }
        let dt = t.elapsed().as_secs_f64();
        println!(
            "read 2 of every {} lines: {:.2} GB/s useful ({})",
            2 * (gap + 1),
            bytes as f64 / dt / 1e9,
            acc.iter().sum::<f32>()
        );
    }
}
