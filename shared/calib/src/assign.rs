//! Spatial association of one radar–LiDAR frame pair: Hungarian assignment with a distance gate
//! (paper, Methods, "Temporal and Spatial Calibration": "spatially associated using Hungarian
//! assignment with a d_gate = 4.0 m gate").
//!
//! This module owns the gated assignment. Formally it is the Hungarian assignment on integer
//! millimetre distances where every pair beyond the gate costs more than any set of in-gate
//! pairs, with the gated-out pairs dropped afterwards: the result is the largest set of
//! one-to-one in-gate pairs, and among those the one of least total distance. Because gated-out
//! pairs never join two groups, the problem splits into the connected components of the in-gate
//! graph; a component with one radar object or one LiDAR detection is solved by taking its
//! nearest pair, and only larger components go to `pathfinding`'s Kuhn–Munkres (transposed when
//! it has more rows than columns, which that implementation refuses). In practice almost every
//! component is 1×1, which keeps the objective fast.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

/// Largest gate the integer costs support, metres.
const MAX_GATE_M: f64 = 1e6;

/// Reusable buffers of [`associate`].
#[derive(Debug, Default, Clone)]
pub(crate) struct AssocScratch {
    dist: Vec<f64>,
    row_comp: Vec<usize>,
    col_comp: Vec<usize>,
    stack: Vec<(bool, usize)>,
    rows: Vec<usize>,
    cols: Vec<usize>,
}

const UNSET: usize = usize::MAX;

/// Calls `pair(radar_index, lidar_index, distance_m)` for every associated pair of `radar` and
/// `lidar` positions (ENU, metres) within `gate_m`.
pub(crate) fn associate(
    radar: &[[f64; 2]],
    lidar: &[[f64; 2]],
    gate_m: f64,
    sc: &mut AssocScratch,
    pair: &mut dyn FnMut(usize, usize, f64),
) {
    let (nr, nc) = (radar.len(), lidar.len());
    // A NaN or negative gate admits nothing.
    if nr == 0 || nc == 0 || gate_m.is_nan() || gate_m < 0.0 {
        return;
    }
    let gate = gate_m.min(MAX_GATE_M);
    let gate2 = gate * gate;
    sc.dist.clear();
    let mut any = false;
    for r in radar {
        for l in lidar {
            let (dx, dy) = (r[0] - l[0], r[1] - l[1]);
            let d2 = dx * dx + dy * dy;
            // Non-finite distances and distances beyond the gate are not edges.
            let d = if d2 <= gate2 {
                any = true;
                d2.sqrt()
            } else {
                f64::INFINITY
            };
            sc.dist.push(d);
        }
    }
    if !any {
        return;
    }
    sc.row_comp.clear();
    sc.row_comp.resize(nr, UNSET);
    sc.col_comp.clear();
    sc.col_comp.resize(nc, UNSET);
    let mut comp = 0;
    for r0 in 0..nr {
        if sc.row_comp[r0] != UNSET {
            continue;
        }
        // Breadth over the in-gate graph from row r0.
        sc.rows.clear();
        sc.cols.clear();
        sc.stack.clear();
        sc.stack.push((true, r0));
        sc.row_comp[r0] = comp;
        while let Some((is_row, i)) = sc.stack.pop() {
            if is_row {
                sc.rows.push(i);
                for c in 0..nc {
                    if sc.col_comp[c] == UNSET && sc.dist[i * nc + c].is_finite() {
                        sc.col_comp[c] = comp;
                        sc.stack.push((false, c));
                    }
                }
            } else {
                sc.cols.push(i);
                for r in 0..nr {
                    if sc.row_comp[r] == UNSET && sc.dist[r * nc + i].is_finite() {
                        sc.row_comp[r] = comp;
                        sc.stack.push((true, r));
                    }
                }
            }
        }
        comp += 1;
        if sc.cols.is_empty() {
            continue;
        }
        solve_component(&sc.rows, &sc.cols, &sc.dist, nc, gate, pair);
    }
}

/// The gated assignment inside one connected component.
fn solve_component(
    rows: &[usize],
    cols: &[usize],
    dist: &[f64],
    nc: usize,
    gate_m: f64,
    pair: &mut dyn FnMut(usize, usize, f64),
) {
    let at = |r: usize, c: usize| dist[r * nc + c];
    if rows.len() == 1 || cols.len() == 1 {
        let mut best: Option<(usize, usize, f64)> = None;
        for &r in rows {
            for &c in cols {
                let d = at(r, c);
                if d.is_finite() && best.is_none_or(|b| d < b.2) {
                    best = Some((r, c, d));
                }
            }
        }
        if let Some((r, c, d)) = best {
            pair(r, c, d);
        }
        return;
    }
    let gate_mm = (gate_m * 1000.0).round() as i64;
    let n = rows.len().min(cols.len()) as i64;
    // More than any sum of `n` in-gate costs: cardinality first, then total distance.
    let big = (n + 1) * (gate_mm + 1);
    let cost = |r: usize, c: usize| {
        let d = at(r, c);
        if d.is_finite() {
            (d * 1000.0).round() as i64
        } else {
            big
        }
    };
    if rows.len() <= cols.len() {
        let m = Matrix::from_fn(rows.len(), cols.len(), |(i, j)| cost(rows[i], cols[j]));
        let (_, assignment) = kuhn_munkres_min(&m);
        for (i, &j) in assignment.iter().enumerate() {
            let (r, c) = (rows[i], cols[j]);
            if at(r, c).is_finite() {
                pair(r, c, at(r, c));
            }
        }
    } else {
        let m = Matrix::from_fn(cols.len(), rows.len(), |(j, i)| cost(rows[i], cols[j]));
        let (_, assignment) = kuhn_munkres_min(&m);
        for (j, &i) in assignment.iter().enumerate() {
            let (r, c) = (rows[i], cols[j]);
            if at(r, c).is_finite() {
                pair(r, c, at(r, c));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_fusion::synthetic::SplitMix64;

    fn pairs(radar: &[[f64; 2]], lidar: &[[f64; 2]], gate: f64) -> Vec<(usize, usize, f64)> {
        let mut out = Vec::new();
        associate(
            radar,
            lidar,
            gate,
            &mut AssocScratch::default(),
            &mut |r, c, d| out.push((r, c, d)),
        );
        out.sort_by_key(|p| (p.0, p.1));
        out
    }

    /// Every one-to-one in-gate matching by brute force: (cardinality, total mm).
    fn brute(radar: &[[f64; 2]], lidar: &[[f64; 2]], gate: f64) -> (usize, i64) {
        fn go(
            r: usize,
            used: &mut Vec<bool>,
            cost: &dyn Fn(usize, usize) -> Option<i64>,
            nr: usize,
            nc: usize,
        ) -> (usize, i64) {
            if r == nr {
                return (0, 0);
            }
            let mut best = go(r + 1, used, cost, nr, nc);
            for c in 0..nc {
                if !used[c]
                    && let Some(k) = cost(r, c)
                {
                    used[c] = true;
                    let (n, s) = go(r + 1, used, cost, nr, nc);
                    used[c] = false;
                    let cand = (n + 1, s + k);
                    if cand.0 > best.0 || (cand.0 == best.0 && cand.1 < best.1) {
                        best = cand;
                    }
                }
            }
            best
        }
        let cost = |r: usize, c: usize| {
            let d = (radar[r][0] - lidar[c][0]).hypot(radar[r][1] - lidar[c][1]);
            (d <= gate).then(|| (d * 1000.0).round() as i64)
        };
        go(
            0,
            &mut vec![false; lidar.len()],
            &cost,
            radar.len(),
            lidar.len(),
        )
    }

    #[test]
    fn nearest_pairs_within_the_gate() {
        let radar = [[0.0, 0.0], [10.0, 0.0], [50.0, 50.0]];
        let lidar = [[0.5, 0.0], [10.0, 3.9], [10.0, -4.5], [30.0, 0.0]];
        let got = pairs(&radar, &lidar, 4.0);
        assert_eq!(got.len(), 2);
        assert_eq!((got[0].0, got[0].1), (0, 0));
        assert!((got[0].2 - 0.5).abs() < 1e-12);
        assert_eq!((got[1].0, got[1].1), (1, 1));
        // The gate drops the pair 4.5 m apart, and everything at a tighter gate.
        assert!(pairs(&radar, &lidar, 0.4).is_empty());
        assert!(pairs(&[], &lidar, 4.0).is_empty());
        assert!(pairs(&radar, &[], 4.0).is_empty());
    }

    #[test]
    fn hungarian_beats_greedy() {
        // Greedy would take (0,0) at 1.0 and leave radar 1 unmatched (its only edge is lidar 0).
        let radar = [[0.0, 0.0], [-2.0, 0.0]];
        let lidar = [[-1.0, 0.0], [2.5, 0.0]];
        let got = pairs(&radar, &lidar, 3.0);
        assert_eq!(
            got.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(),
            [(0, 1), (1, 0)]
        );
        // More rows than columns is transposed, not refused.
        let radar = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        let lidar = [[0.9, 0.0], [1.9, 0.0]];
        let got = pairs(&radar, &lidar, 1.5);
        assert_eq!(got.len(), 2);
    }

    #[test]
    fn matches_brute_force_on_random_scenes() {
        let mut rng = SplitMix64::new(7);
        for _ in 0..400 {
            let nr = 1 + (rng.uniform() * 6.0) as usize;
            let nc = 1 + (rng.uniform() * 7.0) as usize;
            let mut pt = || [rng.uniform() * 12.0, rng.uniform() * 6.0];
            let radar: Vec<_> = (0..nr).map(|_| pt()).collect();
            let lidar: Vec<_> = (0..nc).map(|_| pt()).collect();
            let got = pairs(&radar, &lidar, 4.0);
            let total: i64 = got.iter().map(|p| (p.2 * 1000.0).round() as i64).sum();
            let want = brute(&radar, &lidar, 4.0);
            assert_eq!((got.len(), total), want, "{radar:?} {lidar:?}");
            // One-to-one.
            let mut rs: Vec<_> = got.iter().map(|p| p.0).collect();
            let mut cs: Vec<_> = got.iter().map(|p| p.1).collect();
            rs.dedup();
            cs.sort_unstable();
            cs.dedup();
            assert_eq!((rs.len(), cs.len()), (got.len(), got.len()));
        }
    }

    #[test]
    fn non_finite_positions_and_gates_do_not_panic() {
        let radar = [[f64::NAN, 0.0], [1.0, 1.0]];
        let lidar = [[1.0, 1.5], [f64::INFINITY, 0.0]];
        assert_eq!(pairs(&radar, &lidar, 4.0).len(), 1);
        assert_eq!(pairs(&radar, &lidar, f64::INFINITY).len(), 1);
        assert!(pairs(&radar, &lidar, f64::NAN).is_empty());
    }
}
