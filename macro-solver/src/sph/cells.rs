//! Cell-list neighbour search, periodic in x, and fixed-capacity neighbour tables.
//!
//! Cells are at least one kernel support wide, so a query point's neighbours lie in its
//! cell and the eight around it. The box is periodic in x with minimum-image distances;
//! the config demands at least three cells across the period, so no pair is seen twice.
//! Each query gets a fixed number of slots, filled in parallel; a query with more
//! neighbours than slots makes the table grow and the search run again.

use micro_pool::math::{Real, Vec2};
use rayon::prelude::*;

use super::kernel::Wendland;

/// A cell list over a set of points.
pub struct CellList {
    nx: usize,
    ny: usize,
    cell: Vec2,
    x0: Real,
    y0: Real,
    lx: Real,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl CellList {
    /// Build over `points` in x ∈ [−lx/2, lx/2), y ∈ y_range, with cells ≥ `radius`.
    pub fn new(points: &[Vec2], lx: Real, y_range: (Real, Real), radius: Real) -> Self {
        let nx = (lx / radius).floor() as usize;
        assert!(
            nx >= 3,
            "the periodic length must hold at least three cells"
        );
        let height = (y_range.1 - y_range.0) + 2.0 * radius;
        let ny = ((height / radius).floor() as usize).max(1);
        let cell = Vec2::new(lx / nx as Real, height / ny as Real);
        let (x0, y0) = (-0.5 * lx, y_range.0 - radius);
        let mut list = CellList {
            nx,
            ny,
            cell,
            x0,
            y0,
            lx,
            start: vec![0; nx * ny + 1],
            items: vec![0; points.len()],
        };
        let ids: Vec<usize> = points.iter().map(|p| list.cell_of(*p)).collect();
        for &c in &ids {
            list.start[c + 1] += 1;
        }
        for c in 0..nx * ny {
            list.start[c + 1] += list.start[c];
        }
        let mut fill = list.start.clone();
        for (i, &c) in ids.iter().enumerate() {
            list.items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        list
    }

    fn cell_coords(&self, p: Vec2) -> (usize, usize) {
        let cx =
            (((p.x - self.x0) / self.cell.x).floor() as i64).rem_euclid(self.nx as i64) as usize;
        let cy =
            (((p.y - self.y0) / self.cell.y).floor() as i64).clamp(0, self.ny as i64 - 1) as usize;
        (cx, cy)
    }

    fn cell_of(&self, p: Vec2) -> usize {
        let (cx, cy) = self.cell_coords(p);
        cy * self.nx + cx
    }

    /// Call `f(j, x_j − q)` for every point j in the 3×3 cells around q (minimum image).
    #[inline]
    pub fn for_each_near(&self, points: &[Vec2], q: Vec2, mut f: impl FnMut(usize, Vec2)) {
        let (cx, cy) = self.cell_coords(q);
        let ylo = cy.saturating_sub(1);
        let yhi = (cy + 1).min(self.ny - 1);
        let nx = self.nx as i64;
        let xs: [usize; 3] = [
            (cx as i64 - 1).rem_euclid(nx) as usize,
            cx,
            (cx as i64 + 1).rem_euclid(nx) as usize,
        ];
        for yy in ylo..=yhi {
            for &xx in &xs {
                let c = yy * self.nx + xx;
                for &j in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
                    let p = points[j as usize];
                    let mut d = p - q;
                    d.x = min_image(d.x, self.lx);
                    f(j as usize, d);
                }
            }
        }
    }
}

/// Sums over a query's neighbours that the search computes on the way, so that the
/// density and the shifting vector need no pass of their own.
#[derive(Debug, Clone, Copy, Default)]
pub struct PairSums {
    /// Σ_j W(|d|), the self term included when the query is a source point.
    pub w: Real,
    /// Σ_j |d| over neighbours at r > 0.
    pub r: Real,
    /// Number of neighbours at r > 0.
    pub n: u32,
    /// Σ_j −d/|d|³ over neighbours at r > 0 (Xu's shifting direction before r̄²).
    pub push: Vec2,
    /// Smallest |d| over neighbours at r > 0 (∞ without any).
    pub rmin: Real,
}

/// Neighbour table of a set of query points: for each, the points within the kernel
/// support, with their offset d = x_j − x_q, W and (dW/dr)/r.
#[derive(Default)]
pub struct Neighbours {
    /// Slots per query.
    pub cap: usize,
    /// Neighbours found per query.
    pub count: Vec<u32>,
    /// Neighbour index, `cap` slots per query.
    pub j: Vec<u32>,
    /// Offset x_j − x_q.
    pub d: Vec<Vec2>,
    /// W(|d|).
    pub w: Vec<Real>,
    /// (dW/dr)/r at |d|: ∇_j W(x_j − x_q) = fw · d.
    pub fw: Vec<Real>,
    /// Per-query sums.
    pub sums: Vec<PairSums>,
}

impl Neighbours {
    /// The neighbour slots of query `i`.
    #[inline]
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        let s = i * self.cap;
        s..s + self.count[i] as usize
    }

    /// Number of queries.
    pub fn len(&self) -> usize {
        self.count.len()
    }

    /// Whether there are no queries.
    pub fn is_empty(&self) -> bool {
        self.count.is_empty()
    }

    /// Find, for each query, the points of `points[..limit]` within the support.
    pub fn search(
        &mut self,
        cells: &CellList,
        points: &[Vec2],
        limit: usize,
        queries: &[Vec2],
        kernel: &Wendland,
    ) {
        if self.cap == 0 {
            self.cap = 32;
        }
        let r2 = kernel.support() * kernel.support();
        loop {
            let n = queries.len();
            let cap = self.cap;
            self.count.resize(n, 0);
            self.sums.resize(n, PairSums::default());
            self.j.resize(n * cap, 0);
            self.d.resize(n * cap, Vec2::zeros());
            self.w.resize(n * cap, 0.0);
            self.fw.resize(n * cap, 0.0);
            let max = self
                .count
                .par_iter_mut()
                .zip(self.sums.par_iter_mut())
                .zip(self.j.par_chunks_mut(cap))
                .zip(self.d.par_chunks_mut(cap))
                .zip(self.w.par_chunks_mut(cap))
                .zip(self.fw.par_chunks_mut(cap))
                .zip(queries.par_iter())
                .map(|((((((count, sums), js), ds), ws), fws), q)| {
                    let mut k = 0usize;
                    let mut found = 0usize;
                    let mut acc = PairSums {
                        rmin: Real::INFINITY,
                        ..PairSums::default()
                    };
                    cells.for_each_near(points, *q, |j, d| {
                        if j >= limit {
                            return;
                        }
                        let dd = d.norm_squared();
                        if dd < r2 {
                            found += 1;
                            if k < cap {
                                let r = dd.sqrt();
                                let (w, fw) = kernel.w_and_dw_over_r(r);
                                js[k] = j as u32;
                                ds[k] = d;
                                ws[k] = w;
                                fws[k] = fw;
                                acc.w += w;
                                if r > 0.0 {
                                    acc.r += r;
                                    acc.n += 1;
                                    acc.push -= d / (dd * r);
                                    acc.rmin = acc.rmin.min(r);
                                }
                                k += 1;
                            }
                        }
                    });
                    *count = k as u32;
                    *sums = acc;
                    found
                })
                .max()
                .unwrap_or(0);
            if max <= cap {
                return;
            }
            self.cap = (max + 8).next_power_of_two();
        }
    }
}

/// Minimum-image offset for |dx| < lx.
#[inline]
pub fn min_image(dx: Real, lx: Real) -> Real {
    if dx > 0.5 * lx {
        dx - lx
    } else if dx < -0.5 * lx {
        dx + lx
    } else {
        dx
    }
}
