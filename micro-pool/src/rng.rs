//! Counter-based random streams keyed on (seed, particle, step).
//!
//! A particle's random numbers for step n depend only on the run seed, the particle's
//! global index and n: the result is the same however the particles are split between
//! threads or worker processes, and a checkpoint needs no RNG state (DESIGN.md, Data).
//! ChaCha8 is a counter-mode cipher: the key holds (seed, particle), the stream id is
//! the step, so every (particle, step) pair opens an independent keystream.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The random stream of one particle at one step.
pub type Stream = ChaCha8Rng;

/// SplitMix64 finaliser: a bijective mix that spreads nearby integers over all bits.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The stream for `particle` at `step` of a run with `seed`.
///
/// `domain` separates independent uses of randomness for the same particle and step
/// (e.g. initial state vs. dynamics), so they never share a keystream.
pub fn stream(seed: u64, domain: u64, particle: u64, step: u64) -> Stream {
    let mut key = [0u8; 32];
    let words = [
        mix64(seed),
        mix64(seed ^ mix64(domain.wrapping_add(0x5151))),
        mix64(particle ^ 0xA5A5_A5A5_0000_0000),
        mix64(particle.rotate_left(17) ^ seed.rotate_left(41) ^ domain),
    ];
    for (chunk, w) in key.chunks_exact_mut(8).zip(words) {
        chunk.copy_from_slice(&w.to_le_bytes());
    }
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(step);
    rng
}

/// Domain of the random numbers that draw a model's initial state.
pub const DOMAIN_INIT: u64 = 1;
/// Domain of the random numbers of a model's time step.
pub const DOMAIN_STEP: u64 = 2;

/// Standard normal variates drawn in bulk from a stream by the ziggurat method
/// (Marsaglia & Tsang, J. Stat. Softw. 5 (2000) 8; 256 layers as in Doornik 2005), which
/// costs a table look-up and a compare for 99 % of draws. Deterministic: the same stream
/// gives the same normals.
///
/// The bits: at the first draw, 32 bytes of the stream seed a xoshiro256++ generator
/// (Blackman & Vigna, ACM TOMS 47 (2021) 36) that then supplies every draw, 128 32-bit
/// words at a time. A slip-link step draws two normals per chain, ~2000 per particle:
/// through ChaCha8 they were 13 % of the step, xoshiro256++ makes them about four times
/// cheaper; the numbers stay keyed on (seed, particle, step) through the seed, and with a
/// period of 2²⁵⁶ − 1 from a random start the streams of different particles and steps
/// do not overlap in any run.
///
/// One 32-bit word per draw: 8 bits pick the layer and 24 bits the position in it, so a
/// normal is resolved to 2⁻²³ of its layer's width (≤ 4e-7), far below anything the
/// Brownian increments of the models resolve. The rare wedge and tail tests use 32-bit
/// uniforms.
pub struct Normals {
    buf: [u32; 128],
    pos: usize,
    t: &'static ZigTables,
    bits: Option<Xoshiro256PlusPlus>,
}

struct ZigTables {
    x: [f64; 257],
    f: [f64; 257],
}

/// Ziggurat constants for 256 layers: the base strip starts at R, every layer has area V.
const ZIG_R: f64 = 3.654_152_885_361_009;
const ZIG_V: f64 = 0.004_928_673_233_99;

fn zig_tables() -> &'static ZigTables {
    static T: std::sync::OnceLock<ZigTables> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        let pdf = |x: f64| (-0.5 * x * x).exp();
        let mut x = [0.0; 257];
        let mut f = [0.0; 257];
        x[0] = ZIG_V / pdf(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..255 {
            x[i + 1] = (-2.0 * (ZIG_V / x[i] + pdf(x[i])).ln()).sqrt();
        }
        x[256] = 0.0;
        for i in 0..257 {
            f[i] = pdf(x[i]);
        }
        ZigTables { x, f }
    })
}

impl Normals {
    /// An empty buffer: the first draw reads the stream.
    pub fn new() -> Self {
        Normals {
            buf: [0; 128],
            pos: 128,
            t: zig_tables(),
            bits: None,
        }
    }

    #[cold]
    #[inline(never)]
    fn refill(&mut self, rng: &mut Stream) {
        let bits = self.bits.get_or_insert_with(|| {
            let mut seed = [0u8; 32];
            rng.fill_bytes(&mut seed);
            Xoshiro256PlusPlus::from_seed(seed)
        });
        rand::RngExt::fill(bits, &mut self.buf[..]);
        self.pos = 0;
    }

    #[inline(always)]
    fn word(&mut self, rng: &mut Stream) -> u32 {
        if self.pos >= 128 {
            self.refill(rng);
        }
        let w = self.buf[self.pos & 127];
        self.pos += 1;
        w
    }

    /// A uniform in [0, 1) on a 2⁻³² grid.
    fn uniform(&mut self, rng: &mut Stream) -> f64 {
        self.word(rng) as f64 * (1.0 / (1u64 << 32) as f64)
    }

    /// The layer (low 8 bits) and a uniform in [−1, 1) from the top 24 bits of a word.
    #[inline(always)]
    fn split(bits: u32) -> (usize, f64) {
        let u = (bits >> 8) as f64 * (1.0 / (1u32 << 23) as f64) - 1.0;
        ((bits & 0xff) as usize, u)
    }

    /// One N(0, 1) variate.
    #[inline(always)]
    pub fn sample(&mut self, rng: &mut Stream) -> f64 {
        let (i, u) = Self::split(self.word(rng));
        let x = u * self.t.x[i];
        if x.abs() < self.t.x[i + 1] {
            return x;
        }
        self.slow(rng, i, u, x)
    }

    /// The base strip's tail and the wedges (≈ 1 % of draws).
    #[cold]
    #[inline(never)]
    fn slow(&mut self, rng: &mut Stream, mut i: usize, mut u: f64, mut x: f64) -> f64 {
        loop {
            if i == 0 {
                // Tail beyond R (Marsaglia 1964).
                loop {
                    let a = -(1.0 - self.uniform(rng)).ln() / ZIG_R;
                    let b = -(1.0 - self.uniform(rng)).ln();
                    if 2.0 * b > a * a {
                        return if u < 0.0 { -(ZIG_R + a) } else { ZIG_R + a };
                    }
                }
            }
            let t = self.t;
            if t.f[i + 1] + (t.f[i] - t.f[i + 1]) * self.uniform(rng) < (-0.5 * x * x).exp() {
                return x;
            }
            (i, u) = Self::split(self.word(rng));
            x = u * t.x[i];
            if x.abs() < t.x[i + 1] {
                return x;
            }
        }
    }
}

impl Default for Normals {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn ziggurat_normals_have_the_right_moments() {
        // 400 000 draws: the standard errors of the mean, variance and kurtosis are
        // 0.0016, 0.0022 and 0.0077; tolerances are 5 of them.
        let mut rng = stream(3, DOMAIN_STEP, 1, 1);
        let mut g = Normals::new();
        let n = 400_000;
        let (mut m1, mut m2, mut m4, mut tail) = (0.0, 0.0, 0.0, 0usize);
        for _ in 0..n {
            let x = g.sample(&mut rng);
            m1 += x;
            m2 += x * x;
            m4 += x * x * x * x;
            if x.abs() > 3.0 {
                tail += 1;
            }
        }
        let nf = n as f64;
        assert!((m1 / nf).abs() < 0.008, "mean {}", m1 / nf);
        assert!((m2 / nf - 1.0).abs() < 0.011, "var {}", m2 / nf);
        assert!((m4 / nf - 3.0).abs() < 0.04, "4th moment {}", m4 / nf);
        // P(|x| > 3) = 0.0027: expect 1080 ± 33.
        assert!((tail as f64 - 1080.0).abs() < 165.0, "tail {tail}");
    }

    #[test]
    fn streams_differ_and_repeat() {
        let a: u64 = stream(1, DOMAIN_STEP, 5, 7).next_u64();
        let b: u64 = stream(1, DOMAIN_STEP, 5, 7).next_u64();
        let c: u64 = stream(1, DOMAIN_STEP, 6, 7).next_u64();
        let d: u64 = stream(1, DOMAIN_STEP, 5, 8).next_u64();
        let e: u64 = stream(2, DOMAIN_STEP, 5, 7).next_u64();
        let f: u64 = stream(1, DOMAIN_INIT, 5, 7).next_u64();
        assert_eq!(a, b);
        for x in [c, d, e, f] {
            assert_ne!(a, x);
        }
    }
}
