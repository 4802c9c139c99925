//! Modified SPH (MSPH), first order in 2D.
//! Zhang & Batra, Comput. Mech. 34 (2004) 137, eqs 7–12; the paper's eqs 18–28.
//!
//! The Taylor expansion f_j ≈ f_q + d_j·∇f_q (d_j = x_j − x_q) is multiplied by W_j and
//! by ∇W_j and summed with volumes V_j, giving per query point the 3×3 system
//! M [f, ∂x f, ∂y f]ᵀ = Σ_j V_j f_j [W_j, ∂x W_j, ∂y W_j]ᵀ. It returns value and gradient,
//! exact for linear fields even where the support is cut by a wall. M depends only on
//! positions: it is inverted once per step and applied to every field. A system with
//! reciprocal condition number below [`RCOND_MIN`] falls back to the plain SPH gradient
//! (difference form) and is counted.

use super::cells::Neighbours;
use micro_pool::math::{Mat3, Real, Vec2, Vec3};
use rayon::prelude::*;

/// Smallest reciprocal condition number (1-norm) accepted before falling back.
pub const RCOND_MIN: Real = 1e-4;

/// The inverted MSPH systems of a set of query points.
#[derive(Default)]
pub struct Msph {
    /// M⁻¹ per query; `None` where M was ill-conditioned.
    pub inv: Vec<Option<Mat3>>,
}

fn norm1(m: &Mat3) -> Real {
    (0..3).map(|c| m.column(c).abs().sum()).fold(0.0, Real::max)
}

impl Msph {
    /// M at query i.
    #[inline]
    pub fn system(i: usize, nb: &Neighbours, vol: &[Real]) -> Mat3 {
        let mut m = Mat3::zeros();
        for k in nb.range(i) {
            let v = vol[nb.j[k] as usize];
            let d = nb.d[k];
            let psi = Vec3::new(nb.w[k], nb.fw[k] * d.x, nb.fw[k] * d.y) * v;
            m += psi * Vec3::new(1.0, d.x, d.y).transpose();
        }
        m
    }

    /// M⁻¹, or `None` if M is ill-conditioned (reciprocal condition below [`RCOND_MIN`]).
    #[inline]
    pub fn invert(m: &Mat3) -> Option<Mat3> {
        m.try_inverse().filter(|mi| {
            let rc = 1.0 / (norm1(m) * norm1(mi));
            rc.is_finite() && rc >= RCOND_MIN
        })
    }

    /// Build and invert the systems; returns how many fell back to plain SPH.
    pub fn build(&mut self, nb: &Neighbours, vol: &[Real]) -> usize {
        self.inv.resize(nb.len(), None);
        self.inv
            .par_iter_mut()
            .enumerate()
            .map(|(i, inv)| {
                *inv = Self::invert(&Self::system(i, nb, vol));
                usize::from(inv.is_none())
            })
            .sum()
    }

    /// Σ_j V_j f_j [W_j, ∂x W_j, ∂y W_j] for N fields at query i.
    #[inline]
    pub fn gather<const N: usize>(
        i: usize,
        nb: &Neighbours,
        vol: &[Real],
        fields: &[[Real; N]],
    ) -> [Vec3; N] {
        let mut rhs = [Vec3::zeros(); N];
        for k in nb.range(i) {
            let j = nb.j[k] as usize;
            let d = nb.d[k];
            let psi = Vec3::new(nb.w[k], nb.fw[k] * d.x, nb.fw[k] * d.y) * vol[j];
            for (r, f) in rhs.iter_mut().zip(fields[j].iter()) {
                *r += psi * *f;
            }
        }
        rhs
    }

    /// Value and gradient of N fields at every query point. `fields[j]` holds the N
    /// values at source point j. When `queries_are_sources`, query i is source point i
    /// (its own value anchors the fallback gradient); otherwise queries are free points.
    pub fn solve<const N: usize>(
        &self,
        nb: &Neighbours,
        vol: &[Real],
        fields: &[[Real; N]],
        queries_are_sources: bool,
        out: &mut [[(Real, Vec2); N]],
    ) {
        out.par_iter_mut().enumerate().for_each(|(i, o)| {
            *o = self.solve_one(i, nb, vol, fields, queries_are_sources.then(|| &fields[i]));
        });
    }

    /// Value and gradient at query i.
    #[inline]
    pub fn solve_one<const N: usize>(
        &self,
        i: usize,
        nb: &Neighbours,
        vol: &[Real],
        fields: &[[Real; N]],
        own: Option<&[Real; N]>,
    ) -> [(Real, Vec2); N] {
        match self.inv[i] {
            Some(inv) => Self::gather(i, nb, vol, fields).map(|r| {
                let x = inv * r;
                (x.x, Vec2::new(x.y, x.z))
            }),
            None => Self::fallback(i, nb, vol, fields, own),
        }
    }

    /// Plain SPH where M is ill-conditioned: Shepard value (or the query's own value),
    /// difference-form gradient about it.
    pub fn fallback<const N: usize>(
        i: usize,
        nb: &Neighbours,
        vol: &[Real],
        fields: &[[Real; N]],
        own: Option<&[Real; N]>,
    ) -> [(Real, Vec2); N] {
        let mut wsum = 0.0;
        let mut val = [0.0; N];
        for k in nb.range(i) {
            let j = nb.j[k] as usize;
            wsum += vol[j] * nb.w[k];
            for (a, f) in val.iter_mut().zip(fields[j].iter()) {
                *a += vol[j] * nb.w[k] * f;
            }
        }
        let centre = match own {
            Some(o) => *o,
            None => val.map(|a| if wsum > 0.0 { a / wsum } else { 0.0 }),
        };
        let mut grad = [Vec2::zeros(); N];
        for k in nb.range(i) {
            let j = nb.j[k] as usize;
            let g = nb.d[k] * (nb.fw[k] * vol[j]);
            for ((gr, f), c) in grad.iter_mut().zip(fields[j].iter()).zip(centre.iter()) {
                // ∇_q W(x_j − x_q) = −g: Σ V (f_j − f_q) ∇_q W.
                *gr -= g * (f - c);
            }
        }
        std::array::from_fn(|a| (centre[a], grad[a]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sph::kernel::Wendland;

    /// A linear field is reproduced exactly, also next to a cut support (one-sided).
    #[test]
    fn exact_for_linear_fields_near_a_cut() {
        let s = 1.0;
        let mut pts = Vec::new();
        for j in 0..8 {
            for i in 0..12 {
                // Jitter the lattice so the exactness is not a symmetry accident.
                let jx = 0.1 * ((i * 7 + j * 3) % 5) as Real / 5.0;
                let jy = 0.1 * ((i * 5 + j * 11) % 7) as Real / 7.0;
                pts.push(Vec2::new(
                    -6.0 + (i as Real + 0.5) * s + jx,
                    (j as Real + 0.5) * s + jy,
                ));
            }
        }
        let kernel = Wendland::new(1.3);
        let queries = vec![Vec2::new(0.2, 0.3), Vec2::new(1.0, 4.0)];
        let mut nb = Neighbours::default();
        nb.search(&pts, pts.len(), &queries, &kernel, 12.0, (0.0, 8.0));
        let vol = vec![1.0; pts.len()];
        let mut m = Msph::default();
        assert_eq!(m.build(&nb, &vol), 0);
        let f = |p: Vec2| 2.0 + 3.0 * p.x - 0.5 * p.y;
        let fields: Vec<[Real; 1]> = pts.iter().map(|p| [f(*p)]).collect();
        let mut out = vec![[(0.0, Vec2::zeros())]; 2];
        m.solve(&nb, &vol, &fields, false, &mut out);
        for (q, o) in queries.iter().zip(&out) {
            assert!(
                (o[0].0 - f(*q)).abs() < 1e-10,
                "value {} vs {}",
                o[0].0,
                f(*q)
            );
            assert!((o[0].1 - Vec2::new(3.0, -0.5)).norm() < 1e-10);
        }
    }
}
