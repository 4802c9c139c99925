//! Small statistics helpers: mean, standard deviation, block-averaged standard errors.

use crate::math::Real;

/// Mean of a sample.
pub fn mean(x: &[Real]) -> Real {
    x.iter().sum::<Real>() / x.len().max(1) as Real
}

/// Sample standard deviation.
pub fn sd(x: &[Real]) -> Real {
    let m = mean(x);
    (x.iter().map(|v| (v - m) * (v - m)).sum::<Real>() / (x.len().max(2) - 1) as Real).sqrt()
}

/// Standard error of the mean of a correlated time series by block averaging into
/// `blocks` blocks (errors of the block means, assumed independent).
pub fn block_error(x: &[Real], blocks: usize) -> Real {
    let b = blocks.min(x.len()).max(2);
    let n = x.len() / b;
    if n == 0 {
        return Real::NAN;
    }
    let means: Vec<Real> = (0..b).map(|i| mean(&x[i * n..(i + 1) * n])).collect();
    sd(&means) / (b as Real).sqrt()
}

/// Standard error of the mean of independent values.
pub fn sem(x: &[Real]) -> Real {
    sd(x) / (x.len() as Real).sqrt()
}
