//! Counter-based random streams keyed on (seed, particle, step).
//!
//! A particle's random numbers for step n depend only on the run seed, the particle's
//! global index and n: the result is the same however the particles are split between
//! threads or worker processes, and a checkpoint needs no RNG state (DESIGN.md, Data).
//! ChaCha8 is a counter-mode cipher: the key holds (seed, particle), the stream id is
//! the step, so every (particle, step) pair opens an independent keystream.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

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
