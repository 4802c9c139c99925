//! Cell-list neighbour search, periodic in x, candidate (Verlet) lists and fixed-capacity
//! neighbour tables.
//!
//! Cells are at least one search radius wide, so a query point's neighbours lie in its
//! cell and the eight around it. The box is periodic in x with minimum-image distances;
//! the config demands at least three cells across the period, so no pair is seen twice.
//! The cell search fills candidate lists with a skin beyond the kernel support, kept
//! until the particles have moved by the skin; each step the neighbour table is filled
//! from them. Each query gets a fixed number of slots, filled in parallel; a query with
//! more neighbours than slots makes the table grow and the search run again.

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

impl PairSums {
    /// Add neighbour at offset `d` (|d|² = `dd`, |d| = `r`) with kernel value `w`.
    #[inline]
    fn add(&mut self, d: Vec2, dd: Real, r: Real, w: Real) {
        self.w += w;
        if r > 0.0 {
            self.r += r;
            self.n += 1;
            self.push -= d / (dd * r);
            self.rmin = self.rmin.min(r);
        }
    }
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
    /// The candidate lists the table is filled from.
    candidates: Candidates,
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

    /// Find, for each query, the points of `points[..limit]` within the support, in
    /// ascending index order.
    ///
    /// The points are looked up in candidate lists (Verlet lists): for each query, the
    /// points within the support plus a skin, found with a cell list over a box periodic
    /// in x with period `lx` and holding `y_range`. The lists are built again only when
    /// the largest displacement of the points since their build plus that of the queries
    /// reaches the skin, so every pair within the support is in them. Each query's
    /// neighbours come in ascending index order, which does not depend on when the lists
    /// were built: the table (and all sums over it) is the same bit for bit as with lists
    /// built at this step, after a restart too.
    pub fn search(
        &mut self,
        points: &[Vec2],
        limit: usize,
        queries: &[Vec2],
        kernel: &Wendland,
        lx: Real,
        y_range: (Real, Real),
    ) {
        self.candidates
            .update(points, limit, queries, kernel.support(), lx, y_range);
        if self.cap == 0 {
            self.cap = 32;
        }
        let r2 = kernel.support() * kernel.support();
        let cand = &self.candidates;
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
                .enumerate()
                .map(|(i, ((((((count, sums), js), ds), ws), fws), q))| {
                    let mut k = 0usize;
                    let mut found = 0usize;
                    let mut acc = PairSums {
                        rmin: Real::INFINITY,
                        ..PairSums::default()
                    };
                    for &j in cand.of(i) {
                        let mut d = points[j as usize] - q;
                        d.x = min_image(d.x, lx);
                        let dd = d.norm_squared();
                        if dd < r2 {
                            found += 1;
                            if k < cap {
                                let r = dd.sqrt();
                                let (w, fw) = kernel.w_and_dw_over_r(r);
                                js[k] = j;
                                ds[k] = d;
                                ws[k] = w;
                                fws[k] = fw;
                                acc.add(d, dd, r, w);
                                k += 1;
                            }
                        }
                    }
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

    /// How many times the candidate lists were built (a fresh table counts one).
    pub fn builds(&self) -> u64 {
        self.candidates.builds
    }
}

/// Skin of the candidate lists as a share of the kernel support. The particles of the
/// paper's scenes move by well under 1e-3 b per step, so with the support of 2.6 b the
/// lists last some hundred steps, and hold about 1.2 times the neighbours.
const SKIN: Real = 0.1;

/// Per query, the points within the support plus a skin, in ascending index order, with
/// the positions they were found at.
#[derive(Default)]
struct Candidates {
    cap: usize,
    count: Vec<u32>,
    j: Vec<u32>,
    points_at: Vec<Vec2>,
    queries_at: Vec<Vec2>,
    limit: usize,
    support: Real,
    skin: Real,
    lx: Real,
    builds: u64,
}

impl Candidates {
    fn of(&self, i: usize) -> &[u32] {
        let s = i * self.cap;
        &self.j[s..s + self.count[i] as usize]
    }

    /// Build the lists again if the points or queries moved too far since they were
    /// built (or anything else changed).
    fn update(
        &mut self,
        points: &[Vec2],
        limit: usize,
        queries: &[Vec2],
        support: Real,
        lx: Real,
        y_range: (Real, Real),
    ) {
        let same = self.builds > 0
            && self.points_at.len() == limit
            && self.queries_at.len() == queries.len()
            && self.limit == limit
            && self.support == support
            && self.lx == lx;
        if same {
            let moved = |now: &[Vec2], then: &[Vec2]| {
                now.par_iter()
                    .zip(then.par_iter())
                    .map(|(a, b)| {
                        let mut d = a - b;
                        d.x = min_image(d.x, lx);
                        d.norm_squared()
                    })
                    .reduce(|| 0.0, Real::max)
                    .sqrt()
            };
            if moved(&points[..limit], &self.points_at) + moved(queries, &self.queries_at)
                < self.skin
            {
                return;
            }
        }
        // The cell list needs three cells of support + skin across the period.
        let skin = (SKIN * support).min(0.99 * (lx / 3.0 - support)).max(0.0);
        let radius = support + skin;
        let cells = CellList::new(&points[..limit], lx, y_range, radius);
        let r2 = radius * radius;
        if self.cap == 0 {
            self.cap = 64;
        }
        loop {
            let (n, cap) = (queries.len(), self.cap);
            self.count.resize(n, 0);
            self.j.resize(n * cap, 0);
            let max = self
                .count
                .par_iter_mut()
                .zip(self.j.par_chunks_mut(cap))
                .zip(queries.par_iter())
                .map(|((count, js), q)| {
                    let mut k = 0usize;
                    cells.for_each_near(&points[..limit], *q, |j, d| {
                        if d.norm_squared() < r2 {
                            if k < cap {
                                js[k] = j as u32;
                            }
                            k += 1;
                        }
                    });
                    if k <= cap {
                        js[..k].sort_unstable();
                    }
                    *count = k.min(cap) as u32;
                    k
                })
                .max()
                .unwrap_or(0);
            if max <= cap {
                break;
            }
            self.cap = (max + 8).next_power_of_two();
        }
        self.points_at.clear();
        self.points_at.extend_from_slice(&points[..limit]);
        self.queries_at.clear();
        self.queries_at.extend_from_slice(queries);
        (self.limit, self.support, self.skin, self.lx) = (limit, support, skin, lx);
        self.builds += 1;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The neighbours of query `q` among `points[..limit]` by brute force, ascending, with
    /// the sums the search makes on the way, in the same order.
    fn brute(
        points: &[Vec2],
        limit: usize,
        q: Vec2,
        kernel: &Wendland,
        lx: Real,
    ) -> (Vec<(u32, Vec2, Real, Real)>, PairSums) {
        let r2 = kernel.support() * kernel.support();
        let mut acc = PairSums {
            rmin: Real::INFINITY,
            ..PairSums::default()
        };
        let mut out = Vec::new();
        for (j, p) in points[..limit].iter().enumerate() {
            let mut d = p - q;
            d.x = min_image(d.x, lx);
            let dd = d.norm_squared();
            if dd < r2 {
                let r = dd.sqrt();
                let (w, fw) = kernel.w_and_dw_over_r(r);
                out.push((j as u32, d, w, fw));
                acc.add(d, dd, r, w);
            }
        }
        (out, acc)
    }

    /// Particles that jiggle and drift through the periodic boundary: at every step the
    /// table from the candidate lists is the brute-force one bit for bit (same neighbours
    /// in ascending order, same offsets, kernel values and sums), while the lists are
    /// built again only now and then. Fails if the skin test lets a list go stale (a
    /// missing neighbour), if the order depends on the build, or if lists never last.
    #[test]
    fn candidate_lists_give_the_brute_force_table_at_every_step() {
        let kernel = Wendland::new(1.3);
        let (lx, y_range) = (16.0, (0.0, 8.0));
        let mut pts = Vec::new();
        for j in 0..8 {
            for i in 0..16 {
                pts.push(Vec2::new(-8.0 + i as Real + 0.5, j as Real + 0.5));
            }
        }
        let fluid = pts.len();
        for i in 0..16 {
            pts.push(Vec2::new(-8.0 + i as Real + 0.5, -0.5)); // a wall row, never moves
        }
        let mirrors: Vec<Vec2> = (0..16)
            .map(|i| Vec2::new(-8.0 + i as Real + 0.5, -1.5))
            .collect();
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut unit = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as Real / (1u64 << 53) as Real - 0.5
        };
        let (mut nb, mut nb_mirror) = (Neighbours::default(), Neighbours::default());
        let steps = 400;
        for step in 0..steps {
            for p in &mut pts[..fluid] {
                // Drift 0.02 b per step in x (so particles cross x = ±8), jiggle ±0.01.
                p.x = wrap(p.x + 0.02 + 0.02 * unit(), lx);
                p.y = (p.y + 0.02 * unit()).clamp(0.05, 7.95);
            }
            let queries = pts[..fluid].to_vec();
            nb.search(&pts, pts.len(), &queries, &kernel, lx, y_range);
            nb_mirror.search(&pts, fluid, &mirrors, &kernel, lx, y_range);
            for (table, qs, limit) in [(&nb, &queries, pts.len()), (&nb_mirror, &mirrors, fluid)] {
                for (i, q) in qs.iter().enumerate() {
                    let (want, sums) = brute(&pts, limit, *q, &kernel, lx);
                    let got: Vec<(u32, Vec2, Real, Real)> = table
                        .range(i)
                        .map(|k| (table.j[k], table.d[k], table.w[k], table.fw[k]))
                        .collect();
                    assert_eq!(got, want, "step {step}, query {i}: neighbours differ");
                    let s = &table.sums[i];
                    assert!(
                        s.w.to_bits() == sums.w.to_bits()
                            && s.r.to_bits() == sums.r.to_bits()
                            && s.n == sums.n
                            && s.push == sums.push
                            && s.rmin.to_bits() == sums.rmin.to_bits(),
                        "step {step}, query {i}: sums differ"
                    );
                }
            }
        }
        // Each step moves a particle by up to 0.03 b; the skin is 0.26 b.
        for b in [nb.builds(), nb_mirror.builds()] {
            assert!(
                (2..steps as u64 / 4).contains(&b),
                "{b} builds of the candidate lists in {steps} steps"
            );
        }
    }

    fn wrap(x: Real, lx: Real) -> Real {
        (x + 0.5 * lx).rem_euclid(lx) - 0.5 * lx
    }
}
