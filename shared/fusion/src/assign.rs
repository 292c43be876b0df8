//! Optimal rectangular assignment (the linear sum assignment problem) with forbidden pairs, for
//! global-nearest-neighbour association (issue 15, beyond the paper's greedy order) and for the
//! whole-scene evaluator's per-frame and per-identity matchings.
//!
//! [`Lsap::solve`] takes a `rows × cols` cost matrix in which a non-finite entry forbids its pair,
//! and returns, among the assignments with the **most** assigned pairs, one of **least** total
//! cost. The problem is solved as a complete one on `rows × (cols + rows)`: row `i` may also take
//! its own dummy column `cols + i` ("unassigned") at a cost `M`, every other dummy is forbidden.
//! With the real costs shifted to `c' = c − min c ∈ [0, w]` (w the spread of the finite costs),
//! an assignment with `k` real pairs costs at most `k·w + (rows − k)·M`, one with `k − 1` at least
//! `(rows − k + 1)·M`; `M = (rows + 1)·w + 1` makes every extra real pair win, so the order is
//! lexicographic (cardinality, then cost), and the complete problem always has a solution.
//!
//! The complete problem is solved by shortest augmenting paths with dual potentials (the
//! Jonker–Volgenant family; D. F. Crouse, "On implementing 2D rectangular assignment
//! algorithms", IEEE TAES 52(4), 2016, algorithm 1): one Dijkstra-like search per row over the
//! reduced costs `c_ij − u_i − v_j ≥ 0`, `O(rows² · cols)` in all. Ties are resolved by the scan
//! order (columns from the highest index down, a free column preferred), so the result is a
//! deterministic function of the matrix.
//!
//! [`Lsap`] owns its buffers: a problem no larger than every earlier one (in rows, in
//! `cols + rows` and in `rows × cols`) allocates nothing.

/// One row's outcome: the column it was assigned, if any.
pub type RowAssignment = Option<u32>;

/// Reusable solver buffers.
#[derive(Debug, Clone, Default)]
pub struct Lsap {
    /// Shifted costs, row-major `rows × cols` (non-finite: forbidden).
    cost: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    shortest: Vec<f64>,
    path: Vec<usize>,
    col4row: Vec<usize>,
    row4col: Vec<usize>,
    remaining: Vec<usize>,
    seen_row: Vec<bool>,
    seen_col: Vec<bool>,
    out: Vec<RowAssignment>,
}

const NONE: usize = usize::MAX;

impl Lsap {
    /// Buffers for problems of up to `rows × cols`.
    pub fn with_capacity(rows: usize, cols: usize) -> Self {
        Self::with_capacities(rows, cols, rows * cols)
    }

    /// Buffers for problems of up to `rows` rows, `cols` columns and `cells` entries
    /// (`rows × cols` would be far more than needed when large problems are long and thin).
    pub fn with_capacities(rows: usize, cols: usize, cells: usize) -> Self {
        let wide = cols + rows;
        Self {
            cost: Vec::with_capacity(cells),
            u: Vec::with_capacity(rows),
            v: Vec::with_capacity(wide),
            shortest: Vec::with_capacity(wide),
            path: Vec::with_capacity(wide),
            col4row: Vec::with_capacity(rows),
            row4col: Vec::with_capacity(wide),
            remaining: Vec::with_capacity(wide),
            seen_row: Vec::with_capacity(rows),
            seen_col: Vec::with_capacity(wide),
            out: Vec::with_capacity(rows),
        }
    }

    /// The assignment of a `rows × cols` problem whose cost of `(row, col)` is `cost(row, col)`
    /// (non-finite: the pair is forbidden): a column per row or `None`, each column used at
    /// most once; among the assignments with the most pairs, one of least total cost.
    pub fn solve(
        &mut self,
        rows: usize,
        cols: usize,
        mut cost: impl FnMut(usize, usize) -> f64,
    ) -> &[RowAssignment] {
        self.cost.clear();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..rows {
            for j in 0..cols {
                let c = cost(i, j);
                let c = if c.is_finite() { c } else { f64::INFINITY };
                if c.is_finite() {
                    lo = lo.min(c);
                    hi = hi.max(c);
                }
                self.cost.push(c);
            }
        }
        let (shift, spread) = if lo.is_finite() {
            (lo, hi - lo)
        } else {
            (0.0, 0.0)
        };
        for c in &mut self.cost {
            *c -= shift;
        }
        let big = (rows as f64 + 1.0) * spread + 1.0;
        self.complete(rows, cols, big);
        self.out.clear();
        for i in 0..rows {
            let j = self.col4row[i];
            self.out.push((j < cols).then_some(j as u32));
        }
        &self.out
    }

    /// Shortest augmenting paths on the complete `rows × (cols + rows)` problem.
    fn complete(&mut self, rows: usize, cols: usize, big: f64) {
        let wide = cols + rows;
        let reset = |v: &mut Vec<f64>, n: usize| {
            v.clear();
            v.resize(n, 0.0);
        };
        reset(&mut self.u, rows);
        reset(&mut self.v, wide);
        self.col4row.clear();
        self.col4row.resize(rows, NONE);
        self.row4col.clear();
        self.row4col.resize(wide, NONE);
        let cost = &self.cost;
        let c = |i: usize, j: usize| -> f64 {
            if j < cols {
                cost[i * cols + j]
            } else if j - cols == i {
                big
            } else {
                f64::INFINITY
            }
        };
        for cur in 0..rows {
            self.remaining.clear();
            self.remaining.extend((0..wide).rev());
            self.shortest.clear();
            self.shortest.resize(wide, f64::INFINITY);
            self.path.clear();
            self.path.resize(wide, NONE);
            self.seen_row.clear();
            self.seen_row.resize(rows, false);
            self.seen_col.clear();
            self.seen_col.resize(wide, false);
            let mut min_val = 0.0;
            let mut i = cur;
            let sink = loop {
                self.seen_row[i] = true;
                let mut lowest = f64::INFINITY;
                let mut index = NONE;
                for (it, &j) in self.remaining.iter().enumerate() {
                    let r = min_val + c(i, j) - self.u[i] - self.v[j];
                    if r < self.shortest[j] {
                        self.path[j] = i;
                        self.shortest[j] = r;
                    }
                    let s = self.shortest[j];
                    if s < lowest || (s == lowest && self.row4col[j] == NONE) {
                        lowest = s;
                        index = it;
                    }
                }
                // The row's own dummy column is always reachable: `lowest` is finite.
                min_val = lowest;
                let j = self.remaining.swap_remove(index);
                self.seen_col[j] = true;
                if self.row4col[j] == NONE {
                    break j;
                }
                i = self.row4col[j];
            };
            self.u[cur] += min_val;
            for r in 0..rows {
                if self.seen_row[r] && r != cur {
                    self.u[r] += min_val - self.shortest[self.col4row[r]];
                }
            }
            for j in 0..wide {
                if self.seen_col[j] {
                    self.v[j] -= min_val - self.shortest[j];
                }
            }
            let mut j = sink;
            loop {
                let r = self.path[j];
                self.row4col[j] = r;
                std::mem::swap(&mut self.col4row[r], &mut j);
                if r == cur {
                    break;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every partial one-to-one assignment by enumeration: (pairs, cost) of the best under
    /// (most pairs, then least cost).
    fn brute(rows: usize, cols: usize, m: &[f64]) -> (usize, f64) {
        struct Search<'a> {
            rows: usize,
            cols: usize,
            m: &'a [f64],
            used: Vec<bool>,
            best: (usize, f64),
        }
        impl Search<'_> {
            fn go(&mut self, i: usize, k: usize, sum: f64) {
                if i == self.rows {
                    if k > self.best.0 || (k == self.best.0 && sum < self.best.1) {
                        self.best = (k, sum);
                    }
                    return;
                }
                self.go(i + 1, k, sum);
                for j in 0..self.cols {
                    let c = self.m[i * self.cols + j];
                    if !self.used[j] && c.is_finite() {
                        self.used[j] = true;
                        self.go(i + 1, k + 1, sum + c);
                        self.used[j] = false;
                    }
                }
            }
        }
        let mut s = Search {
            rows,
            cols,
            m,
            used: vec![false; cols],
            best: (0, f64::INFINITY),
        };
        s.go(0, 0, 0.0);
        if s.best.0 == 0 {
            s.best.1 = 0.0;
        }
        s.best
    }

    fn score(rows: usize, cols: usize, m: &[f64], a: &[RowAssignment]) -> (usize, f64) {
        let mut used = vec![false; cols];
        let mut k = 0;
        let mut sum = 0.0;
        for (i, j) in a.iter().enumerate().take(rows) {
            if let Some(j) = j {
                let j = *j as usize;
                assert!(!used[j], "column {j} used twice");
                used[j] = true;
                let c = m[i * cols + j];
                assert!(c.is_finite(), "forbidden pair ({i}, {j}) assigned");
                k += 1;
                sum += c;
            }
        }
        (k, sum)
    }

    use crate::synthetic::SplitMix64 as Rng;

    #[test]
    fn equals_brute_force_on_random_small_problems() {
        let mut rng = Rng::new(7);
        let mut lsap = Lsap::with_capacity(2, 2);
        for case in 0..3000 {
            let rows = 1 + (rng.next_u64() % 6) as usize;
            let cols = 1 + (rng.next_u64() % 6) as usize;
            let forbid = rng.uniform() * 0.8;
            let integer = case % 3 == 0; // many ties
            let m: Vec<f64> = (0..rows * cols)
                .map(|_| {
                    if rng.uniform() < forbid {
                        f64::INFINITY
                    } else if integer {
                        (rng.next_u64() % 4) as f64 - 1.0
                    } else {
                        rng.uniform() * 20.0 - 5.0
                    }
                })
                .collect();
            let a = lsap.solve(rows, cols, |i, j| m[i * cols + j]).to_vec();
            assert_eq!(a.len(), rows);
            let (k, sum) = score(rows, cols, &m, &a);
            let (bk, bsum) = brute(rows, cols, &m);
            assert_eq!(k, bk, "case {case}: pairs, {rows}x{cols} {m:?} -> {a:?}");
            assert!(
                (sum - bsum).abs() <= 1e-9 * (1.0 + bsum.abs()),
                "case {case}: cost {sum} vs {bsum}, {rows}x{cols} {m:?} -> {a:?}"
            );
        }
    }

    #[test]
    fn beats_greedy_on_a_conflict() {
        // Row 0 prefers column 0 (1.0) but may also take column 1 (2.0); row 1 can only take
        // column 0 (1.5). Greedy by cost gives (0,0) and leaves row 1 out; the optimum assigns
        // both: (0,1) and (1,0), 3.5 in all.
        let inf = f64::INFINITY;
        let m = [1.0, 2.0, 1.5, inf];
        let mut lsap = Lsap::default();
        assert_eq!(lsap.solve(2, 2, |i, j| m[i * 2 + j]), [Some(1), Some(0)]);
        // With equal cardinality the cheaper total wins: 3x2, row 2 forbidden everywhere.
        let m = [4.0, 1.0, 1.0, 3.0, inf, inf];
        assert_eq!(
            lsap.solve(3, 2, |i, j| m[i * 2 + j]),
            [Some(1), Some(0), None]
        );
    }

    #[test]
    fn degenerate_shapes_and_nan() {
        let mut lsap = Lsap::default();
        assert!(lsap.solve(0, 5, |_, _| 1.0).is_empty());
        assert_eq!(lsap.solve(3, 0, |_, _| 1.0), [None, None, None]);
        assert_eq!(lsap.solve(2, 2, |_, _| f64::NAN), [None, None]);
        // Huge and tiny magnitudes side by side.
        let m = [1e12, -1e12, 0.0, 5.0];
        let a = lsap.solve(2, 2, |i, j| m[i * 2 + j]).to_vec();
        assert_eq!(a, [Some(1), Some(0)]);
    }

    #[test]
    fn a_problem_within_capacity_keeps_the_buffers() {
        let mut lsap = Lsap::with_capacity(8, 8);
        let _ = lsap.solve(8, 8, |i, j| (i * 8 + j) as f64);
        let caps = (lsap.cost.capacity(), lsap.v.capacity(), lsap.out.capacity());
        for n in 1..=8 {
            let _ = lsap.solve(n, 9 - n, |i, j| ((i + 3 * j) % 5) as f64);
        }
        assert_eq!(
            (lsap.cost.capacity(), lsap.v.capacity(), lsap.out.capacity()),
            caps
        );
    }
}
