//! Multi-mode Maxwell fits of G(t): non-negative least squares on fixed, log-spaced
//! relaxation times, then G′(ω), G″(ω), η0, ⟨τ⟩w and the crossover from the modes.

/// A discrete relaxation spectrum G(t) = Σ g_i exp(−t/τ_i).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Spectrum {
    /// Moduli g_i (σe).
    pub g: Vec<f64>,
    /// Times τ_i (τe).
    pub tau: Vec<f64>,
}

impl Spectrum {
    /// G(t).
    pub fn g_t(&self, t: f64) -> f64 {
        self.g
            .iter()
            .zip(&self.tau)
            .map(|(g, tau)| g * (-t / tau).exp())
            .sum()
    }
    /// (G′, G″) at ω.
    pub fn dynamic(&self, w: f64) -> (f64, f64) {
        self.g
            .iter()
            .zip(&self.tau)
            .fold((0.0, 0.0), |(a, b), (g, tau)| {
                let wt = w * tau;
                (
                    a + g * wt * wt / (1.0 + wt * wt),
                    b + g * wt / (1.0 + wt * wt),
                )
            })
    }
    /// η0 = Σ g τ.
    pub fn eta0(&self) -> f64 {
        self.g.iter().zip(&self.tau).map(|(g, t)| g * t).sum()
    }
    /// ⟨τ⟩w = ∫ t G / ∫ G = Σ g τ² / Σ g τ.
    pub fn tau_w(&self) -> f64 {
        self.g
            .iter()
            .zip(&self.tau)
            .map(|(g, t)| g * t * t)
            .sum::<f64>()
            / self.eta0()
    }
    /// 1/ω at the terminal crossover G′ = G″ (the lowest ω where they cross).
    pub fn crossover(&self) -> f64 {
        let mut prev: Option<(f64, f64)> = None;
        let (lo, hi) = (1e-6f64.ln(), 10f64.ln());
        let n = 2000;
        for i in 0..=n {
            let w = (lo + (hi - lo) * i as f64 / n as f64).exp();
            let (a, b) = self.dynamic(w);
            let d = (a / b).ln();
            if let Some((wp, dp)) = prev
                && dp < 0.0
                && d >= 0.0
            {
                let wc = (wp.ln() + (w.ln() - wp.ln()) * (-dp) / (d - dp)).exp();
                return 1.0 / wc;
            }
            prev = Some((w, d));
        }
        f64::NAN
    }
}

/// Fits G(t) samples (t, G, weight) with modes at `tau` by non-negative least squares
/// (Lawson–Hanson active set).
pub fn fit(samples: &[(f64, f64, f64)], tau: &[f64]) -> Spectrum {
    let n = tau.len();
    // Normal equations A^T W A g = A^T W y.
    let mut ata = vec![0.0; n * n];
    let mut aty = vec![0.0; n];
    for &(t, y, w) in samples {
        let row: Vec<f64> = tau.iter().map(|tt| (-t / tt).exp()).collect();
        for i in 0..n {
            aty[i] += w * row[i] * y;
            for j in 0..n {
                ata[i * n + j] += w * row[i] * row[j];
            }
        }
    }
    let g = nnls(&ata, &aty, n);
    Spectrum {
        g,
        tau: tau.to_vec(),
    }
}

/// Solves min ‖A g − y‖ with g ≥ 0 given AᵀA and Aᵀy (Lawson–Hanson).
fn nnls(ata: &[f64], aty: &[f64], n: usize) -> Vec<f64> {
    let mut x = vec![0.0; n];
    let mut passive = vec![false; n];
    let grad = |x: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|i| aty[i] - (0..n).map(|j| ata[i * n + j] * x[j]).sum::<f64>())
            .collect()
    };
    let solve = |set: &[bool]| -> Vec<f64> {
        let idx: Vec<usize> = (0..n).filter(|&i| set[i]).collect();
        let k = idx.len();
        let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
        let mut b = nalgebra::DVector::<f64>::zeros(k);
        for (r, &i) in idx.iter().enumerate() {
            b[r] = aty[i];
            for (c, &j) in idx.iter().enumerate() {
                a[(r, c)] = ata[i * n + j];
            }
            a[(r, r)] += 1e-12 * ata[i * n + i].max(1e-300);
        }
        let z = a
            .lu()
            .solve(&b)
            .unwrap_or_else(|| nalgebra::DVector::zeros(k));
        let mut out = vec![0.0; n];
        for (r, &i) in idx.iter().enumerate() {
            out[i] = z[r];
        }
        out
    };
    for _ in 0..3 * n {
        let w = grad(&x);
        let cand = (0..n)
            .filter(|&i| !passive[i] && w[i] > 1e-14)
            .max_by(|&a, &b| w[a].total_cmp(&w[b]));
        let Some(t) = cand else { break };
        passive[t] = true;
        loop {
            let z = solve(&passive);
            if (0..n).filter(|&i| passive[i]).all(|i| z[i] > 0.0) {
                x = z;
                break;
            }
            let mut alpha = 1.0f64;
            for i in 0..n {
                if passive[i] && z[i] <= 0.0 {
                    alpha = alpha.min(x[i] / (x[i] - z[i]));
                }
            }
            for i in 0..n {
                x[i] += alpha * (z[i] - x[i]);
                if passive[i] && x[i] <= 1e-15 {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
        }
    }
    x
}

/// Log-spaced relaxation times, `per_decade` per decade over [lo, hi].
pub fn log_times(lo: f64, hi: f64, per_decade: usize) -> Vec<f64> {
    let n = ((hi / lo).log10() * per_decade as f64).round() as usize;
    (0..=n)
        .map(|i| lo * 10f64.powf(i as f64 / per_decade as f64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_two_mode_spectrum() {
        let truth = Spectrum {
            g: vec![1.0, 0.3],
            tau: vec![10.0, 300.0],
        };
        let samples: Vec<_> = log_times(0.1, 3000.0, 10)
            .into_iter()
            .map(|t| (t, truth.g_t(t), 1.0))
            .collect();
        let s = fit(&samples, &log_times(1.0, 1000.0, 4));
        assert!(
            (s.eta0() - truth.eta0()).abs() / truth.eta0() < 0.02,
            "{} vs {}",
            s.eta0(),
            truth.eta0()
        );
        assert!((s.tau_w() - truth.tau_w()).abs() / truth.tau_w() < 0.03);
        // A single Maxwell mode crosses at 1/ω = τ.
        let one = Spectrum {
            g: vec![1.0],
            tau: vec![200.0],
        };
        assert!((one.crossover() - 200.0).abs() < 1.0);
    }
}
