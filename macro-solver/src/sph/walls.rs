//! Wall particles with mirrored no-slip velocity and extrapolated stress.
//! The paper's appendix A.3 (after Takeda, Miyama & Sekiya, Prog. Theor. Phys. 92 (1994)
//! 939): v_wall = 2 v_BC − v(x_mirror), v_BC = 0.
//!
//! The paper does not say how wall particles get P and σ. Reflecting the tensor would
//! zero σxy at the wall, so (SPEC §2) the total stress T = σ − P I is extrapolated
//! linearly from the fluid: T_w = T(x_m) + (x_w − x_m)·∇T(x_m), value and gradient from
//! MSPH at the mirror point x_m over the fluid particles.

use super::cells::Neighbours;
use super::msph::Msph;
use crate::config::WallVelocity;
use crate::geometry::Geometry;
use micro_pool::math::{Real, Vec2};
use rayon::prelude::*;

/// Wall velocities from the fluid velocity at the mirror points.
pub fn velocity(
    mode: WallVelocity,
    nb: &Neighbours,
    msph: &Msph,
    vol: &[Real],
    v: &[[Real; 2]],
    out: &mut [Vec2],
) {
    out.par_iter_mut().enumerate().for_each(|(w, o)| {
        let vm = match mode {
            WallVelocity::Msph => {
                let r = msph.solve_one(w, nb, vol, v, None);
                Vec2::new(r[0].0, r[1].0)
            }
            WallVelocity::Shepard => {
                let (mut s, mut acc) = (0.0, Vec2::zeros());
                for k in nb.range(w) {
                    let j = nb.j[k] as usize;
                    let wv = vol[j] * nb.w[k];
                    s += wv;
                    acc += Vec2::new(v[j][0], v[j][1]) * wv;
                }
                if s > 0.0 { acc / s } else { Vec2::zeros() }
            }
        };
        *o = -vm;
    });
}

/// Wall total stress T = σ − P I (xx, xy, yy), extrapolated from the mirror points.
pub fn stress(
    nb: &Neighbours,
    msph: &Msph,
    vol: &[Real],
    t: &[[Real; 3]],
    geom: &Geometry,
    out: &mut [[Real; 3]],
) {
    let (wall, mirror, lx) = (&geom.wall, &geom.mirror, geom.lx);
    out.par_iter_mut().enumerate().for_each(|(w, o)| {
        let r = msph.solve_one(w, nb, vol, t, None);
        let mut d = wall[w] - mirror[w];
        d.x = super::cells::min_image(d.x, lx);
        *o = std::array::from_fn(|c| r[c].0 + d.dot(&r[c].1));
    });
}
