//! Gated nearest-neighbour association (paper, Methods, "Measurement-to-Track Association"):
//! every (track, detection) pair with `d² = νᵀS⁻¹ν ≤ γ` is a candidate; candidates are sorted by
//! a cost (the paper's `d²`, or the negative log-likelihood `d² + ln det S`, see
//! [`crate::config::AssociationCost`]) and assigned greedily under a one-to-one constraint. Ties
//! are broken by track id, then detection index, so the result never depends on memory order or
//! on the sort algorithm.
//!
//! The associator owns its buffers; [`Associator::assign`] allocates only if the number of gated
//! pairs exceeds every earlier peak (the buffer then keeps the larger size).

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
        debug_assert!(n_tracks <= self.track_taken.len() && n_dets <= self.det_taken.len());
        self.pairs.clear();
        self.assigned.clear();
        self.track_taken[..n_tracks].fill(false);
        self.det_taken[..n_dets].fill(false);
        for i in 0..n_tracks {
            let id = track_id(i);
            for j in 0..n_dets {
                if let Some((d, cost)) = d2(i, j).filter(|(d, _)| *d <= gate) {
                    self.pairs.push(Assignment {
                        d2: d,
                        cost,
                        track_id: id,
                        track: i as u32,
                        det: j as u32,
                    });
                }
            }
        }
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
}
