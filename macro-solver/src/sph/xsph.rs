//! XSPH transport velocity (Monaghan, J. Comput. Phys. 82 (1989) 1; the paper's eq 31):
//! dx_i/dt = v_i + ε1 Σ_j V_j (v_j − v_i) W_ij.

use super::cells::Neighbours;
use micro_pool::math::{Real, Vec2};
use rayon::prelude::*;

/// The XSPH correction ε1 Σ_j V_j (v_j − v_i) W_ij for every query (fluid) particle;
/// `v` and `vol` cover every source particle (fluid, then wall).
pub fn correction(eps: Real, nb: &Neighbours, vol: &[Real], v: &[Vec2], out: &mut [Vec2]) {
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let mut acc = Vec2::zeros();
        for k in nb.range(i) {
            let j = nb.j[k] as usize;
            acc += (v[j] - v[i]) * (vol[j] * nb.w[k]);
        }
        *o = acc * eps;
    });
}
