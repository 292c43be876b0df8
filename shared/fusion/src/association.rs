//! Gated nearest-neighbour association (paper, Methods, "Measurement-to-Track Association"):
//! every (track, detection) pair with `d² = νᵀS⁻¹ν ≤ γ` is a candidate; candidates are sorted by
//! a cost (the paper's `d²`, or the negative log-likelihood `d² + ln det S`, see
//! [`crate::config::AssociationCost`]) and assigned greedily under a one-to-one constraint. Ties
//! are broken by track id, then detection index, so the result never depends on memory order or
//! on the sort algorithm.
//!
//! The associator owns its buffers; [`Associator::assign`] allocates only if the number of gated
//! pairs exceeds every earlier peak (the buffer then keeps the larger size).
//!
//! **Spatial gating.** [`Associator::assign_spatial`] finds the same gated pairs without testing
//! every track against every detection. `d² = νᵀS⁻¹ν ≥ |ν|² / λmax(S)` and
//! `λmax(S) ≤ λmax(HPHᵀ) + λmax(R)`, so a pair can pass `d² ≤ γ` only if the detection lies
//! within `r = sqrt(γ (λmax(HPHᵀ) + max λmax(R)))` of the track. Detections are binned into a
//! square grid (cells of the median track radius) by sorting their cell keys into a
//! preallocated buffer; each track visits the cells its radius touches. The gated pairs are then
//! the same set as brute force finds, and the total order of the sort makes the assignments
//! identical (tested).

/// One accepted track–detection assignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assignment {
    /// Squared Mahalanobis distance of the pair.
    pub d2: f64,
    /// The assignment cost (`d²`, or `d² + ln det S`).
    pub cost: f64,
    /// Id of the track (the tie-break key).
    pub track_id: u64,
    /// Index of the track in the caller's candidate list.
    pub track: u32,
    /// Index of the detection in the caller's candidate list.
    pub det: u32,
}

/// Reusable gate-and-assign machinery.
#[derive(Debug, Clone)]
pub struct Associator {
    pairs: Vec<Assignment>,
    /// Detections sorted by grid cell: `(cell x, cell y, detection index)`.
    cells: Vec<(i64, i64, u32)>,
    /// Finite track radii, for the cell size.
    radii: Vec<f64>,
    assigned: Vec<Assignment>,
    track_taken: Vec<bool>,
    det_taken: Vec<bool>,
}

impl Associator {
    /// Buffers for up to `max_tracks` × `max_dets` per pass (pair buffer sized for a typical
    /// gated fraction, growing only beyond it).
    pub fn with_capacity(max_tracks: usize, max_dets: usize) -> Self {
        let pair_cap = (max_tracks.saturating_mul(4))
            .max(max_dets.saturating_mul(4))
            .max(64);
        Self {
            pairs: Vec::with_capacity(pair_cap),
            cells: Vec::with_capacity(max_dets),
            radii: Vec::with_capacity(max_tracks),
            assigned: Vec::with_capacity(max_tracks.min(max_dets).max(1)),
            track_taken: vec![false; max_tracks],
            det_taken: vec![false; max_dets],
        }
    }

    /// Associates `n_tracks` tracks with `n_dets` detections. `d2(i, j)` returns the squared
    /// Mahalanobis distance of track `i` and detection `j` and the pair's assignment cost, or
    /// `None` when it cannot be computed; pairs with `d² > gate` are rejected. Returns the
    /// assignments in ascending cost order.
    ///
    /// `n_tracks` and `n_dets` must not exceed the capacities given at construction.
    pub fn assign(
        &mut self,
        n_tracks: usize,
        track_id: impl Fn(usize) -> u64,
        n_dets: usize,
        gate: f64,
        mut d2: impl FnMut(usize, usize) -> Option<(f64, f64)>,
    ) -> &[Assignment] {
        self.begin(n_tracks, n_dets);
        for i in 0..n_tracks {
            let id = track_id(i);
            for j in 0..n_dets {
                push_gated(&mut self.pairs, gate, id, i, j, d2(i, j));
            }
        }
        self.finish()
    }

    /// [`Self::assign`] with spatial gating (see the module docs): the same assignments, visiting
    /// only the detections within each track's gate radius. `track_at(i)` gives track `i`'s
    /// position and `λmax` of its position covariance `HPHᵀ`; `det_at(j)` detection `j`'s
    /// position; `r_max` bounds `λmax(R)` over the detections. A track whose radius is not
    /// finite is tested against every detection.
    #[allow(clippy::too_many_arguments)]
    pub fn assign_spatial(
        &mut self,
        n_tracks: usize,
        track_id: impl Fn(usize) -> u64,
        track_at: impl Fn(usize) -> (f64, f64, f64),
        n_dets: usize,
        det_at: impl Fn(usize) -> (f64, f64),
        r_max: f64,
        gate: f64,
        mut d2: impl FnMut(usize, usize) -> Option<(f64, f64)>,
    ) -> &[Assignment] {
        self.begin(n_tracks, n_dets);
        // Gate radius of a track, inflated a little against rounding (the bound must hold).
        let radius = |lambda_p: f64| (gate * (lambda_p + r_max)).sqrt() * (1.0 + 1e-9) + 1e-9;
        self.radii.clear();
        for i in 0..n_tracks {
            let r = radius(track_at(i).2);
            if r.is_finite() {
                self.radii.push(r);
            }
        }
        let cell_m = if self.radii.is_empty() {
            1.0
        } else {
            let mid = self.radii.len() / 2;
            let (_, m, _) = self.radii.select_nth_unstable_by(mid, f64::total_cmp);
            m.clamp(0.25, 1e4)
        };
        let key = |v: f64| (v / cell_m).floor() as i64;
        self.cells.clear();
        for j in 0..n_dets {
            let (x, y) = det_at(j);
            // A non-finite position cannot pass any gate; brute force rejects it too.
            if x.is_finite() && y.is_finite() {
                self.cells.push((key(x), key(y), j as u32));
            }
        }
        self.cells.sort_unstable();
        for i in 0..n_tracks {
            let id = track_id(i);
            let (x, y, lambda_p) = track_at(i);
            let r = radius(lambda_p);
            let (x0, x1, y0, y1) = (key(x - r), key(x + r), key(y - r), key(y + r));
            let span = (x1 - x0 + 1).saturating_mul(y1 - y0 + 1);
            if !(r.is_finite() && x.is_finite() && y.is_finite()) || span > self.cells.len() as i64
            {
                // Unbounded, or more cells than detections: every detection.
                for j in 0..n_dets {
                    push_gated(&mut self.pairs, gate, id, i, j, d2(i, j));
                }
                continue;
            }
            for cx in x0..=x1 {
                let lo = self.cells.partition_point(|c| (c.0, c.1) < (cx, y0));
                let hi = self.cells.partition_point(|c| (c.0, c.1) <= (cx, y1));
                for &(_, _, j) in &self.cells[lo..hi] {
                    let j = j as usize;
                    push_gated(&mut self.pairs, gate, id, i, j, d2(i, j));
                }
            }
        }
        self.finish()
    }

    /// Clears the buffers for a pass over `n_tracks` × `n_dets`.
    fn begin(&mut self, n_tracks: usize, n_dets: usize) {
        debug_assert!(n_tracks <= self.track_taken.len() && n_dets <= self.det_taken.len());
        self.pairs.clear();
        self.assigned.clear();
        self.track_taken[..n_tracks].fill(false);
        self.det_taken[..n_dets].fill(false);
    }

    /// Sorts the gated pairs and assigns greedily, one to one.
    fn finish(&mut self) -> &[Assignment] {
        // A total order on (cost, track id, detection index): an unstable sort is deterministic.
        self.pairs.sort_unstable_by(|a, b| {
            a.cost
                .total_cmp(&b.cost)
                .then(a.track_id.cmp(&b.track_id))
                .then(a.det.cmp(&b.det))
        });
        for p in &self.pairs {
            let (t, d) = (p.track as usize, p.det as usize);
            if !self.track_taken[t] && !self.det_taken[d] {
                self.track_taken[t] = true;
                self.det_taken[d] = true;
                self.assigned.push(*p);
            }
        }
        &self.assigned
    }

    /// Whether detection `j` was assigned in the last [`Self::assign`].
    pub fn det_assigned(&self, j: usize) -> bool {
        self.det_taken[j]
    }

    /// The assignments of the last [`Self::assign`].
    pub fn assignments(&self) -> &[Assignment] {
        &self.assigned
    }
}

/// Records pair (`i`, `j`) with its `(d², cost)` when it was computable and passes the gate.
fn push_gated(
    pairs: &mut Vec<Assignment>,
    gate: f64,
    track_id: u64,
    i: usize,
    j: usize,
    d2_cost: Option<(f64, f64)>,
) {
    if let Some((d2, cost)) = d2_cost.filter(|(d, _)| *d <= gate) {
        pairs.push(Assignment {
            d2,
            cost,
            track_id,
            track: i as u32,
            det: j as u32,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs the associator on a dense table of d² values (row = track, column = detection).
    fn run(table: &[&[f64]], ids: &[u64], gate: f64) -> Vec<(u32, u32)> {
        let mut a = Associator::with_capacity(8, 8);
        let n_dets = table.first().map_or(0, |r| r.len());
        a.assign(
            table.len(),
            |i| ids[i],
            n_dets,
            gate,
            |i, j| Some((table[i][j], table[i][j])),
        )
        .iter()
        .map(|p| (p.track, p.det))
        .collect()
    }

    #[test]
    fn gate_is_respected_inclusive() {
        let got = run(&[&[5.0, 5.000001]], &[1], 5.0);
        assert_eq!(got, vec![(0, 0)]);
        let got = run(&[&[5.1], &[7.0]], &[1, 2], 5.0);
        assert!(got.is_empty());
    }

    #[test]
    fn greedy_by_d2_is_one_to_one() {
        // Sorted gated pairs: (1,0)=0.5 (0,0)=1 (2,0)=1.5 (2,1)=1.6 (0,1)=2 (1,1)=3 (1,2)=4
        // (0,2)=9; (2,2)=20 is outside the gate. Greedy: (1,0) taken; (0,0), (2,0) lose det 0;
        // (2,1) taken; (0,1) loses det 1; (1,1), (1,2) lose track 1; (0,2) taken.
        let got = run(
            &[&[1.0, 2.0, 9.0], &[0.5, 3.0, 4.0], &[1.5, 1.6, 20.0]],
            &[10, 11, 12],
            10.0,
        );
        assert_eq!(got, vec![(1, 0), (2, 1), (0, 2)]);
    }

    #[test]
    fn sorted_output_and_not_global_optimum() {
        // Greedy, not Hungarian: (0,0)=1 is taken first, forcing (1,1)=9 although
        // (0,1)+(1,0) = 2+2 would be cheaper in total. This is the paper's procedure.
        let got = run(&[&[1.0, 2.0], &[2.0, 9.0]], &[1, 2], 10.0);
        assert_eq!(got, vec![(0, 0), (1, 1)]);
    }

    #[test]
    fn ties_break_by_track_id_then_detection_index() {
        // All equal: the track with the smaller id (index 1, id 3) wins det 0 first.
        let got = run(&[&[1.0, 1.0], &[1.0, 1.0]], &[7, 3], 5.0);
        assert_eq!(got, vec![(1, 0), (0, 1)]);
        // Same track, equal distances: the lower detection index wins.
        let got = run(&[&[2.0, 2.0, 2.0]], &[1], 5.0);
        assert_eq!(got, vec![(0, 0)]);
    }

    #[test]
    fn uncomputable_pairs_are_skipped() {
        let mut a = Associator::with_capacity(2, 2);
        let got = a.assign(
            2,
            |i| i as u64,
            2,
            5.0,
            |i, j| (i != j).then_some((1.0, 1.0)),
        );
        assert_eq!(got.len(), 2);
        assert!(got.iter().all(|p| p.track != p.det));
        assert!(a.det_assigned(0) && a.det_assigned(1));
    }

    /// A random scene: tracks with SPD position covariances from tight to very wide, and
    /// detections with per-detection R, clustered so that gates overlap.
    #[allow(clippy::type_complexity)]
    fn scene(
        seed: u64,
        n_tracks: usize,
        n_dets: usize,
    ) -> (Vec<(f64, f64, [f64; 3])>, Vec<(f64, f64, [f64; 3])>) {
        let mut rng = crate::synthetic::SplitMix64::new(seed);
        // A point in a 200 m × 30 m road patch with an SPD covariance of the given scale.
        let point = |scale: f64, rng: &mut crate::synthetic::SplitMix64| {
            let (x, y) = (200.0 * rng.uniform(), 30.0 * rng.uniform());
            let (a, d) = (
                scale * (0.05 + rng.uniform()),
                scale * (0.05 + rng.uniform()),
            );
            let b = (rng.uniform() - 0.5) * (a * d).sqrt();
            (x, y, [a, b, d])
        };
        // Every fifth track is wide (a radar-born or coasting track); every other detection has
        // the radar's R (σ 9 m), the rest the LiDAR's.
        let tracks = (0..n_tracks)
            .map(|k| point(if k % 5 == 0 { 80.0 } else { 0.3 }, &mut rng))
            .collect();
        let dets = (0..n_dets)
            .map(|k| point(if k % 2 == 0 { 0.25 } else { 81.0 }, &mut rng))
            .collect();
        (tracks, dets)
    }

    fn d2_cost(t: &(f64, f64, [f64; 3]), z: &(f64, f64, [f64; 3])) -> Option<(f64, f64)> {
        let (a, b, d) = (t.2[0] + z.2[0], t.2[1] + z.2[1], t.2[2] + z.2[2]);
        let det = a * d - b * b;
        let (nx, ny) = (z.0 - t.0, z.1 - t.1);
        (det > 0.0).then(|| {
            let d2 = (d * nx * nx - 2.0 * b * nx * ny + a * ny * ny) / det;
            (d2, d2 + det.ln())
        })
    }

    fn lambda_max(p: &[f64; 3]) -> f64 {
        let (a, b, d) = (p[0], p[1], p[2]);
        0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt()
    }

    #[test]
    fn spatial_gating_assigns_exactly_as_brute_force() {
        for seed in 0..200u64 {
            let (n_t, n_d) = (1 + (seed as usize * 7) % 60, (seed as usize * 13) % 80);
            let (tracks, dets) = scene(seed, n_t, n_d);
            let gate = [5.0, 24.0, 44.0][seed as usize % 3];
            let r_max = dets.iter().map(|z| lambda_max(&z.2)).fold(0.0, f64::max);
            let mut brute = Associator::with_capacity(n_t, n_d);
            let want = brute
                .assign(
                    n_t,
                    |i| 100 + i as u64,
                    n_d,
                    gate,
                    |i, j| d2_cost(&tracks[i], &dets[j]),
                )
                .to_vec();
            let mut spatial = Associator::with_capacity(n_t, n_d);
            let got = spatial
                .assign_spatial(
                    n_t,
                    |i| 100 + i as u64,
                    |i| (tracks[i].0, tracks[i].1, lambda_max(&tracks[i].2)),
                    n_d,
                    |j| (dets[j].0, dets[j].1),
                    r_max,
                    gate,
                    |i, j| d2_cost(&tracks[i], &dets[j]),
                )
                .to_vec();
            assert_eq!(got, want, "seed {seed}: {n_t} tracks, {n_d} detections");
            // The scene is not trivial: gates are contested.
            if n_t > 20 && n_d > 20 {
                assert!(!want.is_empty(), "seed {seed}");
            }
        }
    }

    #[test]
    fn spatial_gating_visits_far_fewer_pairs_in_a_large_sparse_scene() {
        // 1,000 tight tracks along 10 km and a detection at each: brute force would test 10⁶
        // pairs; the grid tests a handful per track.
        let n = 1000;
        let tracks: Vec<_> = (0..n)
            .map(|k| (10.0 * k as f64, 0.0, [0.1, 0.0, 0.1]))
            .collect();
        let dets: Vec<_> = (0..n)
            .map(|k| (10.0 * k as f64 + 0.2, 0.1, [0.25, 0.0, 0.25]))
            .collect();
        let mut calls = 0usize;
        let mut a = Associator::with_capacity(n, n);
        let got = a
            .assign_spatial(
                n,
                |i| i as u64,
                |i| (tracks[i].0, tracks[i].1, lambda_max(&tracks[i].2)),
                n,
                |j| (dets[j].0, dets[j].1),
                0.25,
                24.0,
                |i, j| {
                    calls += 1;
                    d2_cost(&tracks[i], &dets[j])
                },
            )
            .len();
        assert_eq!(got, n);
        assert!(calls < 10 * n, "{calls} pair tests for {n} tracks");
    }
}
