//! Fickian particle shifting (Lind, Xu, Stansby & Rogers, J. Comput. Phys. 231 (2012)
//! 1499, eq 13; amplitude as Skillen et al., CMAME 265 (2013) 163, eq 21):
//! Δx_i = −A h |v_i| Δt ∇C_i, with the particle concentration C_i = Σ_j V_j W_ij.
//!
//! It moves particles down concentration gradients only. A uniformly sheared lattice has
//! ∇C ≈ 0, so unlike Xu's form it does not push the rows of a channel flow about (in
//! poiseuille-oldroyd-b at 20 spacings per H, Xu's form tripled the velocity error).
//! ∇_i C = Σ_j V_j ∇_i W_ij = −Σ_j V_j ∇_j W(x_j − x_i): the first column of the MSPH
//! system below its first row, so it costs nothing extra.

use super::xu_shifting::MAX_SHIFT;
use micro_pool::math::{Real, Vec2};

/// Shift from −∇C (= the MSPH entries (M₁₀, M₂₀)), speed |v_i| and Δt.
#[inline]
pub fn shift(a: Real, h: Real, speed: Real, dt: Real, minus_grad_c: Vec2, spacing: Real) -> Vec2 {
    let mut dx = minus_grad_c * (a * h * speed * dt);
    let cap = MAX_SHIFT * spacing;
    let len = dx.norm();
    if len > cap {
        dx *= cap / len;
    }
    dx
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sph::cells::Neighbours;
    use crate::sph::kernel::Wendland;
    use crate::sph::msph::Msph;
    use crate::sph::xu_shifting;

    /// A particle displaced from its lattice site is shifted back towards it, by both laws.
    #[test]
    fn displaced_particle_is_pushed_back() {
        let kernel = Wendland::new(1.3);
        let mut pts = Vec::new();
        for j in -6..6 {
            for i in -6..6 {
                pts.push(Vec2::new(i as Real + 0.5, j as Real + 0.5));
            }
        }
        let centre = pts
            .iter()
            .position(|p| (p - Vec2::new(0.5, 0.5)).norm() < 1e-12)
            .unwrap();
        let disp = Vec2::new(0.2, -0.1);
        pts[centre] += disp;
        let mut nb = Neighbours::default();
        let q = vec![pts[centre]];
        nb.search(&pts, pts.len(), &q, &kernel, 12.0, (-6.0, 6.0));
        let mass = 1.0
            / (-4..=4)
                .flat_map(|i| (-4..=4).map(move |j| (i, j)))
                .map(|(i, j): (i32, i32)| kernel.w(((i * i + j * j) as Real).sqrt()))
                .sum::<Real>();
        let vol = vec![mass; pts.len()];
        let m = Msph::system(0, &nb, &vol);
        let fick = shift(2.0, 1.3, 1.0, 0.01, Vec2::new(m[(1, 0)], m[(2, 0)]), 1.0);
        let xu = xu_shifting::shift(0.1, 0.01, 1.0, &nb.sums[0]);
        for s in [fick, xu] {
            assert!(
                s.dot(&disp) < 0.0,
                "shift {s} does not oppose displacement {disp}"
            );
        }
    }
}
