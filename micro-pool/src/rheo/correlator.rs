//! Multiple-tau correlator (Ramírez, Sukumaran, Vorselaars & Likhtman, J. Chem. Phys. 133
//! (2010) 154103): C(t) = ⟨A(t0 + t) A(t0)⟩ on a log-spaced lag grid in O(1) memory per
//! level: level l holds `p` values averaged over m^l samples.

/// One multiple-tau correlator for several channels that share a lag grid (their
/// correlations are averaged).
#[derive(Debug, Clone)]
pub struct Correlator {
    p: usize,
    m: usize,
    channels: usize,
    levels: Vec<Level>,
}

#[derive(Debug, Clone)]
struct Level {
    /// Ring of the last p values per channel (newest at `head`).
    shift: Vec<f64>,
    head: usize,
    filled: usize,
    /// Σ products and counts per lag.
    corr: Vec<f64>,
    count: Vec<u64>,
    /// Accumulator for the next level.
    acc: Vec<f64>,
    nacc: usize,
}

impl Correlator {
    /// `p` lags per level, averaging factor `m`, `levels` levels, `channels` channels.
    pub fn new(p: usize, m: usize, levels: usize, channels: usize) -> Self {
        assert!(p >= 2 * m && m >= 2);
        let lv = Level {
            shift: vec![0.0; p * channels],
            head: 0,
            filled: 0,
            corr: vec![0.0; p],
            count: vec![0; p],
            acc: vec![0.0; channels],
            nacc: 0,
        };
        Correlator {
            p,
            m,
            channels,
            levels: vec![lv; levels],
        }
    }

    /// Adds one sample (one value per channel), taken every `dt`.
    pub fn add(&mut self, x: &[f64]) {
        self.add_at(0, x);
    }

    fn add_at(&mut self, l: usize, x: &[f64]) {
        if l >= self.levels.len() {
            return;
        }
        let (p, ch, m) = (self.p, self.channels, self.m);
        let next = {
            let lv = &mut self.levels[l];
            lv.head = (lv.head + p - 1) % p;
            lv.shift[lv.head * ch..(lv.head + 1) * ch].copy_from_slice(x);
            lv.filled = (lv.filled + 1).min(p);
            // Level 0 correlates every lag 0..p; higher levels only lags ≥ p/m (the
            // smaller ones are covered, more finely, by the level below).
            let start = if l == 0 { 0 } else { p / m };
            for j in start..lv.filled {
                let o = ((lv.head + j) % p) * ch;
                let s: f64 = x.iter().zip(&lv.shift[o..o + ch]).map(|(a, b)| a * b).sum();
                lv.corr[j] += s / ch as f64;
                lv.count[j] += 1;
            }
            for (a, v) in lv.acc.iter_mut().zip(x) {
                *a += v;
            }
            lv.nacc += 1;
            if lv.nacc == m {
                let v: Vec<f64> = lv.acc.iter().map(|a| a / m as f64).collect();
                lv.acc.iter_mut().for_each(|a| *a = 0.0);
                lv.nacc = 0;
                Some(v)
            } else {
                None
            }
        };
        if let Some(v) = next {
            self.add_at(l + 1, &v);
        }
    }

    /// (lag in samples, C) on the log grid, lags with data only.
    pub fn result(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        let mut scale = 1.0;
        for (l, lv) in self.levels.iter().enumerate() {
            let start = if l == 0 { 0 } else { self.p / self.m };
            for j in start..self.p {
                if lv.count[j] > 0 {
                    out.push((j as f64 * scale, lv.corr[j] / lv.count[j] as f64));
                }
            }
            scale *= self.m as f64;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponential_autocorrelation_of_an_ou_process() {
        // x_{n+1} = a x_n + sqrt(1 − a²) ξ has C(k) = a^k; 400 000 samples: the error at
        // C ≈ 0.37 (k = 50) is ≈ sqrt(2 · 50 / 4e5) ≈ 0.016; tolerance 0.06.
        use rand::RngExt;
        let mut rng = crate::rng::stream(1, 9, 0, 0);
        let a: f64 = (-1.0f64 / 50.0).exp();
        let mut c = Correlator::new(16, 2, 14, 1);
        let mut x = 0.0;
        for _ in 0..400_000 {
            let u: f64 = rng.random::<f64>() - 0.5;
            x = a * x + (1.0 - a * a).sqrt() * u * 12f64.sqrt();
            c.add(&[x]);
        }
        for (lag, v) in c.result() {
            if lag <= 200.0 {
                let want = a.powf(lag);
                assert!((v - want).abs() < 0.06, "lag {lag}: {v} vs {want}");
            }
        }
    }
}
