//! Scene geometry: fluid lattice, wall particle layers and their mirror points.
//!
//! The fluid region is a union of axis-aligned rectangles in a box periodic in x. Fluid
//! particles start on the square lattice of cell centres (spacing b/r) inside it; wall
//! particles fill the lattice points outside it that lie within one kernel support of
//! the fluid. Each wall particle's mirror point is its reflection through the nearest
//! point of the fluid region's boundary (SPEC §2, appendix A.3): across a face for a
//! particle beside a straight wall, through the corner point for a particle diagonal to
//! a salient corner, so the mirror always lies in the fluid.

use micro_pool::math::{Real, Vec2};

/// An axis-aligned rectangle [x0, x1] × [y0, y1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Lower-left corner.
    pub min: Vec2,
    /// Upper-right corner.
    pub max: Vec2,
}

impl Rect {
    fn contains(&self, p: Vec2) -> bool {
        p.x > self.min.x && p.x < self.max.x && p.y > self.min.y && p.y < self.max.y
    }
    fn clamp(&self, p: Vec2) -> Vec2 {
        Vec2::new(
            p.x.clamp(self.min.x, self.max.x),
            p.y.clamp(self.min.y, self.max.y),
        )
    }
}

/// Particles and walls of a scene.
#[derive(Debug, Clone)]
pub struct Geometry {
    /// Periodic length Lx; x ∈ [−Lx/2, Lx/2).
    pub lx: Real,
    /// Lowest and highest y of any particle (walls included).
    pub y_range: (Real, Real),
    /// Particle spacing.
    pub spacing: Real,
    /// The fluid region.
    pub fluid_region: Vec<Rect>,
    /// Initial fluid particle positions.
    pub fluid: Vec<Vec2>,
    /// Wall particle positions.
    pub wall: Vec<Vec2>,
    /// Mirror point of each wall particle (inside the fluid).
    pub mirror: Vec<Vec2>,
}

impl Geometry {
    /// A straight channel of length `lx` (periodic) and width `width`, walls at y = ±width/2.
    pub fn channel(lx: Real, width: Real, spacing: Real, support: Real) -> Geometry {
        let h = 0.5 * width;
        let region = vec![Rect {
            min: Vec2::new(-0.5 * lx, -h),
            max: Vec2::new(0.5 * lx, h),
        }];
        Geometry::from_region(lx, (-h, h), region, spacing, support)
    }

    /// The periodic 4:1:4 contraction–expansion channel (SPEC §2): walls at y = ±width/2
    /// for |x| ≥ lx/2 and at y = ±ly/2 for |x| < lx/2, x periodic over `length`.
    pub fn contraction(
        length: Real,
        width: Real,
        lx: Real,
        ly: Real,
        spacing: Real,
        support: Real,
    ) -> Geometry {
        let (h, hn, l, ln) = (0.5 * width, 0.5 * ly, 0.5 * length, 0.5 * lx);
        let region = vec![
            Rect {
                min: Vec2::new(-l, -h),
                max: Vec2::new(-ln, h),
            },
            Rect {
                min: Vec2::new(-ln, -hn),
                max: Vec2::new(ln, hn),
            },
            Rect {
                min: Vec2::new(ln, -h),
                max: Vec2::new(l, h),
            },
        ];
        Geometry::from_region(length, (-h, h), region, spacing, support)
    }

    /// Lattice-fill a fluid region bounded in y by `y_walls` (the outer walls).
    pub fn from_region(
        lx: Real,
        y_walls: (Real, Real),
        region: Vec<Rect>,
        spacing: Real,
        support: Real,
    ) -> Geometry {
        let layers = (support / spacing).ceil() as i64;
        let nx = (lx / spacing).round() as i64;
        let ny = ((y_walls.1 - y_walls.0) / spacing).round() as i64;
        let mut fluid = Vec::new();
        let mut wall = Vec::new();
        let mut mirror = Vec::new();
        for j in -layers..ny + layers {
            for i in 0..nx {
                let p = Vec2::new(
                    -0.5 * lx + (i as Real + 0.5) * spacing,
                    y_walls.0 + (j as Real + 0.5) * spacing,
                );
                if region.iter().any(|r| r.contains(p)) {
                    fluid.push(p);
                    continue;
                }
                let b = nearest_boundary_point(&region, lx, p);
                let d = (b - p).norm();
                if d < support - 1e-9 * spacing {
                    wall.push(p);
                    let mut m = 2.0 * b - p;
                    m.x = wrap(m.x, lx);
                    mirror.push(m);
                }
            }
        }
        let y_range = (
            y_walls.0 - layers as Real * spacing,
            y_walls.1 + layers as Real * spacing,
        );
        Geometry {
            lx,
            y_range,
            spacing,
            fluid_region: region,
            fluid,
            wall,
            mirror,
        }
    }
}

/// Wrap x into [−lx/2, lx/2).
pub fn wrap(x: Real, lx: Real) -> Real {
    let mut y = x - lx * ((x + 0.5 * lx) / lx).floor();
    if y >= 0.5 * lx {
        y -= lx;
    }
    y
}

/// The nearest point of the (closed) fluid region to p, periodic in x.
fn nearest_boundary_point(region: &[Rect], lx: Real, p: Vec2) -> Vec2 {
    let mut best = p;
    let mut best_d = Real::INFINITY;
    for shift in [-lx, 0.0, lx] {
        let q = Vec2::new(p.x + shift, p.y);
        for r in region {
            let c = r.clamp(q);
            let d = (c - q).norm_squared();
            if d < best_d {
                best_d = d;
                best = Vec2::new(c.x - shift, c.y);
            }
        }
    }
    best
}

impl Geometry {
    /// Whether p lies in the fluid region (closed, with half a spacing of tolerance: a
    /// particle further out has gone through the wall).
    pub fn inside_fluid(&self, p: Vec2) -> bool {
        let tol = 0.5 * self.spacing;
        let b = nearest_boundary_point(&self.fluid_region, self.lx, p);
        (b - p).norm() <= tol
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_mirrors_lie_across_the_wall() {
        let g = Geometry::channel(10.0, 20.0, 1.0, 2.6);
        assert_eq!(g.fluid.len(), 200);
        assert_eq!(g.wall.len(), 2 * 3 * 10);
        for (w, m) in g.wall.iter().zip(&g.mirror) {
            assert!((w.x - m.x).abs() < 1e-12);
            let wall_y = if w.y > 0.0 { 10.0 } else { -10.0 };
            assert!((w.y + m.y - 2.0 * wall_y).abs() < 1e-12);
            assert!(m.y.abs() < 10.0);
        }
    }

    /// The paper's scene: exactly 3304 fluid particles, mirror-symmetric about both axes,
    /// every mirror point inside the fluid, including at the re-entrant and salient corners.
    #[test]
    fn contraction_has_the_papers_particles_and_sound_mirrors() {
        let g = Geometry::contraction(80.0, 56.0, 28.0, 14.0, 1.0, 2.6);
        assert_eq!(g.fluid.len(), 3304);
        let has = |set: &[Vec2], p: Vec2| set.iter().any(|q| (q - p).norm() < 1e-9);
        for p in &g.fluid {
            assert!(has(&g.fluid, Vec2::new(-p.x, p.y)) && has(&g.fluid, Vec2::new(p.x, -p.y)));
        }
        for p in &g.wall {
            assert!(has(&g.wall, Vec2::new(-p.x, p.y)) && has(&g.wall, Vec2::new(p.x, -p.y)));
        }
        for (w, m) in g.wall.iter().zip(&g.mirror) {
            assert!(
                g.fluid_region.iter().any(|r| r.contains(*m)),
                "mirror {m} of wall particle {w} is not in the fluid"
            );
            assert!(
                !g.fluid_region.iter().any(|r| r.contains(*w)),
                "wall particle {w} in the fluid"
            );
        }
        // Salient corner (−14, 28): the diagonal wall particle mirrors through the corner.
        let i = g
            .wall
            .iter()
            .position(|w| (w - Vec2::new(-13.5, 28.5)).norm() < 1e-9)
            .unwrap();
        assert!((g.mirror[i] - Vec2::new(-14.5, 27.5)).norm() < 1e-9);
        // Re-entrant corner (−14, 7): wall particles inside the block's corner mirror across a face.
        let i = g
            .wall
            .iter()
            .position(|w| (w - Vec2::new(-13.5, 7.5)).norm() < 1e-9)
            .unwrap();
        let m = g.mirror[i];
        assert!(
            (m - Vec2::new(-14.5, 7.5)).norm() < 1e-9 || (m - Vec2::new(-13.5, 6.5)).norm() < 1e-9
        );
        // Deep inside the block there are no wall particles (beyond one support).
        assert!(!has(&g.wall, Vec2::new(0.5, 20.5)));
    }

    #[test]
    fn wrap_is_periodic() {
        assert_eq!(wrap(5.0, 10.0), -5.0);
        assert_eq!(wrap(-5.0, 10.0), -5.0);
        assert!((wrap(14.5, 10.0) - 4.5).abs() < 1e-12);
        assert!((wrap(-5.5, 10.0) - 4.5).abs() < 1e-12);
    }
}
