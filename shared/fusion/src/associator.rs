//! The associator: gated nearest-neighbour assignment (paper, Methods, "Measurement-to-Track
//! Association"). Given the [`crate::hypothesiser`]'s `d²` and cost of each pair, every
//! (track, detection) pair with `d² = νᵀS⁻¹ν ≤ γ` is a candidate. By default
//! ([`AssignmentMethod::Greedy`], the paper's) candidates are taken in ascending order of a cost
//! (the paper's `d²`, or the negative log-likelihood `d² + ln det S`, see
//! [`crate::config::AssociationCost`]) and assigned greedily under a one-to-one constraint.
//! Ties are broken by track id, then detection index: the order `≺` on `(cost, track id,
//! detection)` is total (`f64::total_cmp` on the cost), so the result never depends on memory
//! order or on a sort algorithm. [`AssignmentMethod::Optimal`] assigns the same candidates by
//! global nearest neighbour instead (below).
//!
//! **The greedy as a lazy merge.** The paper's procedure sorts all `P` gated pairs and walks
//! them. Here each track's gated pairs are stored contiguously (its *span*) and its cheapest pair
//! is moved to the front of the span in the same pass; the `n` span heads are sorted once, and a
//! binary heap takes the later candidates of tracks that lose their head. Repeatedly the smaller
//! of the next head and the heap's top is taken: if its detection is free, the pair is assigned
//! and its track leaves the merge; if not, the rest of the track's span is sorted (the first time
//! only) and the track's next pair with a free detection goes into the heap. Cost: `P + n log n`
//! plus, per conflict, a heap operation and at most one sort of one span, instead of `P log P`.
//!
//! *Why this assigns exactly what the global greedy assigns, in the same order.* The global
//! greedy walks all pairs in `≺` order and accepts a pair iff its track and its detection are
//! both free. (1) The merge examines pairs in ascending `≺` order: the heads are sorted, and a
//! pair pushed into the heap comes after, in its span's order, the pair just examined, which was
//! the smallest pair left in either stream; so each examined pair is ≻ every earlier one (a
//! k-way merge). (2) It examines every pair the walk might accept: a track's pairs are examined
//! in order until the track is assigned; the only pairs passed over are those of assigned tracks
//! and those whose detection is already taken, which the walk rejects too (nothing is ever
//! released). (3) By induction along `≺`, before each examined pair both have accepted the same
//! pairs, so the same detections are taken and the pair's track is free in both; both accept iff
//! its detection is free. Hence the same accepted pairs, accepted in the same order. At any time
//! the merge holds at most one pair per track, so `(cost, track id)` decides every comparison;
//! the id enters as the span's rank in id order (the span index when ids ascend, as the
//! tracker's do). Tested against a reference global sort on random scenes with contested gates
//! and tied costs.
//!
//! **Spatial gating.** [`Associator::assign_spatial`] finds the same gated pairs without testing
//! every track against every detection. `d² = νᵀS⁻¹ν ≥ |ν|² / λmax(S)` and
//! `λmax(S) ≤ λmax(HPHᵀ) + λmax(R)` (Weyl), so a pair can pass `d² ≤ γ` only if the detection
//! lies within `r = sqrt(γ (λmax(HPHᵀ) + max λmax(R)))` of the track (`r` inflated by 1e-9 against
//! rounding). The finite detections are binned by a counting sort into a row-major grid over
//! their bounding box (cell edge half the median track radius, enlarged if needed to keep at
//! most 4 cells per detection), so the detections of consecutive cells of one row are one
//! contiguous slice. A track reads one slice per grid row of the square around its circle, keeps
//! without branching the detections with `|ν|² ≤ r²`, and runs the full test on those only.
//! Cell indices are monotone in the coordinate, so the slices hold every detection within `r`.
//! The gated pairs are therefore the same set as brute force finds (found in a different order
//! within a span, which the merge does not see), and the assignments are identical (tested).
//!
//! **Optimal assignment (global nearest neighbour).** Among the one-to-one assignments of the
//! gated pairs, one with the *most* pairs and, among those, the *least total cost* (the
//! configured cost; a pair whose cost is not finite counts as not gated). Cardinality comes
//! first because the costs carry no price for leaving a track unassigned: minimising the total
//! alone would prefer no pairs at all whenever costs are positive (`d²` always is) and would
//! depend on the cost's offset (`ln det S` may be negative). [`AssignmentMethod::Gnn`] gives
//! that price ([`Associator::set_miss_cost`]: the tracker derives it from the sensor's declared
//! P_D and clutter density) and then minimises the total of `cost − K` over the pairs cheaper
//! than `K`, so a track is never pushed onto a worse detection to make room for one more pair. Every gated pair is a plausible measurement of its track, and
//! the failure this mode exists for is greedy leaving a track without a detection because a
//! neighbour took its only one (issue 15). The problem separates over the connected components
//! of the gating graph (tracks and detections as nodes, gated pairs as edges): no pair joins
//! two components, so the most pairs and the least cost are the sums of the components' own,
//! and each component is solved alone ([`Lsap`], shortest augmenting paths on its small dense
//! matrix, forbidden where not gated). Components are found by union-find over preallocated
//! arrays; a component with one track takes that track's cheapest pair, one with one detection
//! its cheapest track (ties by detection index, by track id), which is the optimum without a
//! solve. A component's matrix has its tracks in track-id order and its detections in index
//! order (transposed when it has more tracks than detections, the solver's work growing with
//! the square of the rows), and [`Lsap`] is a deterministic function of its matrix, so the
//! result depends only on the gated pairs' track ids, detection indices and costs — neither on
//! the order of the tracks in memory nor on how the pairs were found (brute force and spatial
//! gating give the same result, tested). The assignments come out in ascending `≺`, as the
//! greedy's. Tested against the enumeration of
//! every one-to-one assignment on random small scenes with tied costs, and against one solve
//! of the whole matrix on large ones.
//!
//! The associator owns its buffers, sized at construction. A pass allocates only if it has more
//! gated pairs than every earlier pass (the pair buffer then keeps the larger size), a larger
//! component matrix than every earlier pass (optimal mode; the matrix buffers start at the pair
//! buffer's size and follow the same policy), or more tracks or detections than the
//! construction capacities.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::assign::Lsap;
use crate::config::AssignmentMethod;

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

/// A gated pair, stored in its track's [`Span`] of the pair buffer.
#[derive(Debug, Clone, Copy)]
struct Gated {
    cost: f64,
    d2: f64,
    det: u32,
}

impl Gated {
    /// Key of the order within one span: `≺` with the track fixed, i.e. `(cost, detection)`.
    #[inline(always)]
    fn span_key(&self) -> u128 {
        (u128::from(order_bits(self.cost)) << 32) | u128::from(self.det)
    }
}

/// The gated pairs of one track: `pairs[start..end]`, the smallest first; `sorted` tells whether
/// `pairs[start + 1..end]` is sorted yet.
#[derive(Debug, Clone, Copy)]
struct Span {
    start: usize,
    end: usize,
    track_id: u64,
    track: u32,
    /// Position in `(track id, span index)` order, set by `finish`.
    rank: u32,
    sorted: bool,
}

/// The position of `x` in the IEEE 754 total order as an unsigned integer:
/// `order_bits(a) < order_bits(b)` exactly when `a.total_cmp(&b)` is `Less`.
#[inline(always)]
fn order_bits(x: f64) -> u64 {
    let b = x.to_bits();
    // Negative values (sign bit set) order backwards: flip every bit; the others go above them.
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

/// Key of a candidate in the merge: its cost, then its span's rank in track-id order, then the
/// span index (which never decides, the rank being unique; it rides along to find the span).
#[inline(always)]
fn merge_key(cost: f64, rank: u32, span: u32) -> u128 {
    (u128::from(order_bits(cost)) << 64) | (u128::from(rank) << 32) | u128::from(span)
}

/// Reusable gate-and-assign machinery.
#[derive(Debug, Clone)]
pub struct Associator {
    /// Gated pairs, contiguous per track (see `spans`).
    pairs: Vec<Gated>,
    /// One per track with at least one gated pair, in track order.
    spans: Vec<Span>,
    /// Scratch for the ranks of the spans when the track ids do not ascend.
    ranks: Vec<u32>,
    /// Merge keys of the spans' first pairs, sorted.
    heads: Vec<u128>,
    /// `(merge key, position in pairs)` of later pairs of tracks that lost their earlier ones.
    heap: BinaryHeap<Reverse<(u128, usize)>>,
    /// The detections binned by cell.
    grid: Grid,
    /// Scratch: the detections within one track's radius.
    near: Vec<u32>,
    /// Finite track radii, for the cell size.
    radii: Vec<f64>,
    /// Per track: position and gate radius.
    circles: Vec<(f64, f64, f64)>,
    assigned: Vec<Assignment>,
    /// Detections in the last pass, and which of them were assigned.
    n_dets: usize,
    det_taken: Vec<bool>,
    /// Optimal mode: the connected components of the gating graph, and the matrix of one.
    comps: Components,
    dense: Dense,
    /// Optimal mode: the solver of one component.
    lsap: Lsap,
    /// `gnn` mode: the price of leaving a track without a detection (see
    /// [`Self::set_miss_cost`]).
    miss_cost: Option<f64>,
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
            spans: Vec::with_capacity(max_tracks),
            ranks: Vec::with_capacity(max_tracks),
            heads: Vec::with_capacity(max_tracks),
            heap: BinaryHeap::with_capacity(max_tracks),
            grid: Grid::with_capacity(max_dets),
            near: vec![0; max_dets],
            radii: Vec::with_capacity(max_tracks),
            circles: Vec::with_capacity(max_tracks),
            assigned: Vec::with_capacity(max_tracks.min(max_dets).max(1)),
            n_dets: 0,
            det_taken: vec![false; max_dets],
            comps: Components::with_capacity(max_tracks, max_dets),
            dense: Dense {
                cost: Vec::with_capacity(pair_cap),
                pair: Vec::with_capacity(pair_cap),
            },
            lsap: Lsap::with_capacities(
                max_tracks.min(max_dets),
                max_tracks.max(max_dets),
                pair_cap,
            ),
            miss_cost: None,
        }
    }

    /// Associates `n_tracks` tracks with `n_dets` detections by `method` (greedy or optimal,
    /// see the module docs). `d2(i, j)` returns the squared Mahalanobis distance of track `i`
    /// and detection `j` and the pair's assignment cost, or `None` when it cannot be computed;
    /// pairs with `d² > gate` are rejected. Returns the assignments in ascending cost order
    /// (ties by track id, then detection index).
    ///
    /// Sizes beyond the capacities given at construction are served by growing the buffers.
    pub fn assign(
        &mut self,
        method: AssignmentMethod,
        n_tracks: usize,
        track_id: impl Fn(usize) -> u64,
        n_dets: usize,
        gate: f64,
        mut d2: impl FnMut(usize, usize) -> Option<(f64, f64)>,
    ) -> &[Assignment] {
        self.begin(n_dets);
        for i in 0..n_tracks {
            let start = self.pairs.len();
            for j in 0..n_dets {
                push_gated(&mut self.pairs, gate, j, d2(i, j));
            }
            self.close_span(start, track_id(i), i);
        }
        self.finish(method)
    }

    /// [`Self::assign`] with spatial gating (see the module docs): the same assignments, visiting
    /// only the detections within each track's gate radius. `track_at(i)` gives track `i`'s
    /// position and `λmax` of its position covariance `HPHᵀ`; `det_at(j)` detection `j`'s
    /// position; `r_max` bounds `λmax(R)` over the detections. A track whose radius or position
    /// is not finite is tested against every detection.
    #[allow(clippy::too_many_arguments)]
    pub fn assign_spatial(
        &mut self,
        method: AssignmentMethod,
        n_tracks: usize,
        track_id: impl Fn(usize) -> u64,
        track_at: impl Fn(usize) -> (f64, f64, f64),
        n_dets: usize,
        det_at: impl Fn(usize) -> (f64, f64),
        r_max: f64,
        gate: f64,
        mut d2: impl FnMut(usize, usize) -> Option<(f64, f64)>,
    ) -> &[Assignment] {
        self.begin(n_dets);
        // Gate radius of a track, inflated a little against rounding (the bound must hold).
        let radius = |lambda_p: f64| (gate * (lambda_p + r_max)).sqrt() * (1.0 + 1e-9) + 1e-9;
        self.radii.clear();
        self.circles.clear();
        for i in 0..n_tracks {
            let (x, y, lambda_p) = track_at(i);
            let r = radius(lambda_p);
            self.circles.push((x, y, r));
            if r.is_finite() {
                self.radii.push(r);
            }
        }
        let median_r = if self.radii.is_empty() {
            1.0
        } else {
            let mid = self.radii.len() / 2;
            *self.radii.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        self.grid
            .build(n_dets, &det_at, median_r * CELL_PER_MEDIAN_RADIUS);
        if self.near.len() < n_dets {
            self.near.resize(n_dets, 0);
        }
        for i in 0..n_tracks {
            let Self {
                pairs,
                grid,
                near,
                circles,
                ..
            } = self;
            let start = pairs.len();
            let (x, y, r) = circles[i];
            if !(r.is_finite() && x.is_finite() && y.is_finite()) {
                // Unbounded: every detection.
                for j in 0..n_dets {
                    push_gated(pairs, gate, j, d2(i, j));
                }
            } else if let Some((c0, c1, r0, r1)) = grid.cover(x, y, r) {
                // The detections of the covered cells that lie within the radius, collected
                // without a branch per detection (each is written, and kept if inside), then the
                // full test on those. Every detection is in one cell, so `k` ≤ `near.len()`.
                let r2 = r * r;
                let mut k = 0;
                for row in r0..=r1 {
                    for p in grid.row_range(row, c0, c1) {
                        let (dx, dy) = (p.x - x, p.y - y);
                        near[k] = p.det;
                        k += usize::from(dx * dx + dy * dy <= r2);
                    }
                }
                for &j in &near[..k] {
                    let j = j as usize;
                    push_gated(pairs, gate, j, d2(i, j));
                }
            }
            self.close_span(start, track_id(i), i);
        }
        self.finish(method)
    }

    /// Clears the buffers for a pass over `n_dets` detections.
    fn begin(&mut self, n_dets: usize) {
        self.pairs.clear();
        self.spans.clear();
        self.assigned.clear();
        if self.det_taken.len() < n_dets {
            self.det_taken.resize(n_dets, false);
        }
        self.det_taken[..n_dets].fill(false);
        self.n_dets = n_dets;
    }

    /// Records the pairs pushed since `start` as the span of track `track` (index) with id
    /// `track_id`, its smallest pair moved to the front.
    fn close_span(&mut self, start: usize, track_id: u64, track: usize) {
        let end = self.pairs.len();
        let Some(slice) = self.pairs.get_mut(start..end).filter(|s| !s.is_empty()) else {
            return;
        };
        let (mut best, mut best_key) = (0, slice[0].span_key());
        for (k, g) in slice.iter().enumerate().skip(1) {
            let key = g.span_key();
            if key < best_key {
                (best, best_key) = (k, key);
            }
        }
        slice.swap(0, best);
        self.spans.push(Span {
            start,
            end,
            track_id,
            track: track as u32,
            rank: 0,
            sorted: end - start <= 2,
        });
    }

    /// One-to-one assignment of the gated pairs by `method`.
    fn finish(&mut self, method: AssignmentMethod) -> &[Assignment] {
        match method {
            AssignmentMethod::Greedy => self.greedy(),
            AssignmentMethod::Optimal => self.optimal(None),
            AssignmentMethod::Gnn => self.optimal(self.miss_cost),
        }
    }

    /// Greedy one-to-one assignment of the gated pairs in ascending `(cost, track id, detection)`
    /// order, as the lazy merge of the spans described (and proved equal to the global greedy)
    /// in the module docs.
    fn greedy(&mut self) -> &[Assignment] {
        let Self {
            pairs,
            spans,
            ranks,
            heads,
            heap,
            assigned,
            det_taken,
            ..
        } = self;
        rank_spans(spans, ranks);
        heads.clear();
        heads.extend(
            spans
                .iter()
                .enumerate()
                .map(|(k, s)| merge_key(pairs[s.start].cost, s.rank, k as u32)),
        );
        heads.sort_unstable();
        heap.clear();
        let mut next_head = 0;
        loop {
            // The smaller of the two ascending streams, the sorted heads and the heap.
            let (key, at) = match (heads.get(next_head), heap.peek()) {
                (Some(&h), Some(&Reverse((k, _)))) if k < h => match heap.pop() {
                    Some(Reverse(e)) => e,
                    None => break,
                },
                (Some(&h), _) => {
                    next_head += 1;
                    (h, spans[h as u32 as usize].start)
                }
                (None, _) => match heap.pop() {
                    Some(Reverse(e)) => e,
                    None => break,
                },
            };
            let k = key as u32 as usize;
            let s = &mut spans[k];
            let g = pairs[at];
            let d = g.det as usize;
            if !det_taken[d] {
                det_taken[d] = true;
                assigned.push(Assignment {
                    d2: g.d2,
                    cost: g.cost,
                    track_id: s.track_id,
                    track: s.track,
                    det: g.det,
                });
                // The track is taken: its other pairs are never looked at.
                continue;
            }
            // The detection went to a smaller pair: on to the track's next pair whose detection
            // is still free (a taken detection never becomes free again).
            if !s.sorted {
                pairs[s.start + 1..s.end].sort_unstable_by_key(Gated::span_key);
                s.sorted = true;
            }
            let next = (at + 1..s.end).find(|&at| !det_taken[pairs[at].det as usize]);
            if let Some(at) = next {
                heap.push(Reverse((merge_key(pairs[at].cost, s.rank, k as u32), at)));
            }
        }
        assigned
    }

    /// The price `K` of leaving a track without a detection in [`AssignmentMethod::Gnn`]
    /// passes from now on (`None`: none, then `gnn` assigns as `optimal`): a pair is assigned
    /// only when its cost is below `K`, and the assignment minimises the total of `cost − K`.
    pub fn set_miss_cost(&mut self, miss_cost: Option<f64>) {
        self.miss_cost = miss_cost.filter(|k| k.is_finite());
    }

    /// Optimal one-to-one assignment of the gated pairs, solved per connected component of the
    /// gating graph (see the module docs); returned in ascending `(cost, track id, detection)`
    /// order. Without a `price`: among the assignments with the most pairs, one of least total
    /// cost. With one (`K`): the least total of `cost − K` over pairs cheaper than `K` (on the
    /// complete matrix of `min(cost − K, 0)` every optimum extends to one with the most pairs
    /// at no cost, so the solver's rule gives the plain optimum; the pairs at 0 are read as
    /// unassigned).
    fn optimal(&mut self, price: Option<f64>) -> &[Assignment] {
        let Self {
            pairs,
            spans,
            ranks,
            assigned,
            n_dets,
            det_taken,
            comps,
            dense,
            lsap,
            ..
        } = self;
        rank_spans(spans, ranks);
        comps.split(pairs, spans, ranks, *n_dets);
        // Whether a pair of this cost is assigned at all.
        let worth = |cost: f64| cost.is_finite() && price.is_none_or(|k| cost < k);
        let mut accept = |k: usize, at: usize| {
            let (s, g) = (&spans[k], &pairs[at]);
            det_taken[g.det as usize] = true;
            assigned.push(Assignment {
                d2: g.d2,
                cost: g.cost,
                track_id: s.track_id,
                track: s.track,
                det: g.det,
            });
        };
        for c in 0..comps.count() {
            let (tracks, dets) = comps.members(c);
            if tracks.len() == 1 {
                // One track: its cheapest pair (the span's head; ties by detection index).
                let k = tracks[0] as usize;
                let at = spans[k].start;
                if worth(pairs[at].cost) {
                    accept(k, at);
                }
                continue;
            }
            if dets.len() == 1 {
                // One detection, so one pair per track (its head): the cheapest, ties by track
                // id (the tracks are in rank order and only a strictly cheaper one replaces).
                let mut best: Option<usize> = None;
                for &k in tracks {
                    let at = spans[k as usize].start;
                    let better = best.is_none_or(|b| {
                        order_bits(pairs[at].cost) < order_bits(pairs[spans[b].start].cost)
                    });
                    if worth(pairs[at].cost) && better {
                        best = Some(k as usize);
                    }
                }
                if let Some(k) = best {
                    accept(k, spans[k].start);
                }
                continue;
            }
            let m = comps.matrix(c, pairs, spans, dense);
            let solution = lsap.solve(m.rows, m.cols, |i, j| {
                let c = m.cost[i * m.cols + j];
                match price {
                    None => c,
                    Some(k) if c.is_finite() => (c - k).min(0.0),
                    Some(_) => 0.0,
                }
            });
            for (i, col) in solution.iter().enumerate() {
                if let Some(j) = *col {
                    let j = j as usize;
                    if !worth(m.cost[i * m.cols + j]) {
                        continue;
                    }
                    let at = m.pair[i * m.cols + j] as usize;
                    let row = if m.transposed { j } else { i };
                    accept(tracks[row] as usize, at);
                }
            }
        }
        assigned.sort_unstable_by_key(|a| (order_bits(a.cost), a.track_id, a.det));
        assigned
    }

    /// Whether detection `j` was assigned in the last pass ([`Self::assign`] or
    /// [`Self::assign_spatial`]); `false` beyond its detections.
    pub fn det_assigned(&self, j: usize) -> bool {
        j < self.n_dets && self.det_taken[j]
    }

    /// The assignments of the last pass, in ascending cost order.
    pub fn assignments(&self) -> &[Assignment] {
        &self.assigned
    }
}

/// Ranks the spans by (track id, span index) into `Span::rank`, and lists them in that order
/// in `order` (`order[rank]` is the span): the identity when the ids ascend (the tracker's
/// tracks are in id order), else one sort of the spans.
fn rank_spans(spans: &mut [Span], order: &mut Vec<u32>) {
    order.clear();
    order.extend(0..spans.len() as u32);
    if spans.windows(2).all(|w| w[0].track_id < w[1].track_id) {
        for (k, s) in spans.iter_mut().enumerate() {
            s.rank = k as u32;
        }
    } else {
        order.sort_unstable_by_key(|&k| (spans[k as usize].track_id, k));
        for (rank, &k) in order.iter().enumerate() {
            spans[k as usize].rank = rank as u32;
        }
    }
}

/// "No entry" in the index arrays of [`Components`].
const NO: u32 = u32::MAX;

/// The connected components of the gating graph of one pass (tracks and detections as nodes,
/// gated pairs as edges), found by union-find, and the dense cost matrix of one component.
/// Every buffer is kept between passes.
#[derive(Debug, Clone)]
struct Components {
    /// Union-find parents: span `k` is node `k`, detection `j` node `spans + j`.
    parent: Vec<u32>,
    /// Per node: the component numbered at its root (`NO` for a root not yet numbered).
    comp_of_root: Vec<u32>,
    /// Per component: where its tracks (and detections) start in `tracks` (`dets`); one entry
    /// more than there are components.
    track_start: Vec<u32>,
    det_start: Vec<u32>,
    /// The spans of each component, in rank (track id) order.
    tracks: Vec<u32>,
    /// The detections of each component, in ascending index.
    dets: Vec<u32>,
    /// Per detection: its position in its component's `dets`.
    local: Vec<u32>,
}

/// The matrix of one component, row-major: its cost (infinite: not gated) and the pair's
/// position in the pair buffer (`NO`: not gated). Kept between components and passes.
#[derive(Debug, Clone)]
struct Dense {
    cost: Vec<f64>,
    pair: Vec<u32>,
}

/// The matrix of one component as [`Lsap`] takes it: rows are its tracks in track-id order and
/// columns its detections in index order, or transposed when it has more tracks than
/// detections (the solver's work grows with the square of the rows).
struct ComponentMatrix<'a> {
    rows: usize,
    cols: usize,
    transposed: bool,
    cost: &'a [f64],
    pair: &'a [u32],
}

impl Components {
    fn with_capacity(max_tracks: usize, max_dets: usize) -> Self {
        let nodes = max_tracks + max_dets;
        Self {
            parent: Vec::with_capacity(nodes),
            comp_of_root: Vec::with_capacity(nodes),
            track_start: Vec::with_capacity(max_tracks + 1),
            det_start: Vec::with_capacity(max_tracks + 1),
            tracks: Vec::with_capacity(max_tracks),
            dets: Vec::with_capacity(max_dets),
            local: Vec::with_capacity(max_dets),
        }
    }

    /// The root of node `x`, halving the path on the way.
    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }

    /// Splits the gated pairs into components, numbered in the rank order of their first
    /// track; `order` lists the spans in rank order.
    fn split(&mut self, pairs: &[Gated], spans: &[Span], order: &[u32], n_dets: usize) {
        let n_spans = spans.len();
        let nodes = n_spans + n_dets;
        self.parent.clear();
        self.parent.extend(0..nodes as u32);
        for (k, s) in spans.iter().enumerate() {
            for g in &pairs[s.start..s.end] {
                let (a, b) = (
                    self.find(k as u32),
                    self.find((n_spans + g.det as usize) as u32),
                );
                // The smaller root stays a root: the partition does not depend on the order of
                // the unions, and neither do the numbers given below.
                let (lo, hi) = (a.min(b), a.max(b));
                self.parent[hi as usize] = lo;
            }
        }
        // Number the components in rank order of their first track; count their members.
        self.comp_of_root.clear();
        self.comp_of_root.resize(nodes, NO);
        self.track_start.clear();
        self.det_start.clear();
        self.track_start.push(0);
        self.det_start.push(0);
        for &k in order {
            let root = self.find(k) as usize;
            if self.comp_of_root[root] == NO {
                self.comp_of_root[root] = self.track_start.len() as u32 - 1;
                self.track_start.push(0);
                self.det_start.push(0);
            }
            self.track_start[self.comp_of_root[root] as usize + 1] += 1;
        }
        self.local.clear();
        self.local.resize(n_dets, NO);
        for j in 0..n_dets {
            let root = self.find((n_spans + j) as u32) as usize;
            // A detection in no gated pair is its own root, never numbered.
            let c = self.comp_of_root[root];
            if c != NO {
                self.det_start[c as usize + 1] += 1;
                // Stashed until the scatter below puts the detection in place.
                self.local[j] = c;
            }
        }
        for v in [&mut self.track_start, &mut self.det_start] {
            for c in 1..v.len() {
                v[c] += v[c - 1];
            }
        }
        // Scatter, using the starts as cursors and shifting them back afterwards: tracks in
        // rank order, detections in index order.
        self.tracks.clear();
        self.tracks.resize(n_spans, NO);
        for &k in order {
            let root = self.find(k) as usize;
            let c = self.comp_of_root[root] as usize;
            let slot = &mut self.track_start[c];
            self.tracks[*slot as usize] = k;
            *slot += 1;
        }
        let n_in = *self.det_start.last().unwrap_or(&0) as usize;
        self.dets.clear();
        self.dets.resize(n_in, NO);
        for j in 0..n_dets {
            let c = self.local[j];
            if c != NO {
                let slot = &mut self.det_start[c as usize];
                self.dets[*slot as usize] = j as u32;
                *slot += 1;
            }
        }
        for v in [&mut self.track_start, &mut self.det_start] {
            for c in (1..v.len()).rev() {
                v[c] = v[c - 1];
            }
            v[0] = 0;
        }
        // Each detection's column within its component.
        for c in 0..self.count() {
            let (d0, d1) = (self.det_start[c] as usize, self.det_start[c + 1] as usize);
            for (col, &j) in self.dets[d0..d1].iter().enumerate() {
                self.local[j as usize] = col as u32;
            }
        }
    }

    /// The number of components of the last [`Self::split`].
    fn count(&self) -> usize {
        self.track_start.len() - 1
    }

    /// The spans and the detections of component `c`.
    fn members(&self, c: usize) -> (&[u32], &[u32]) {
        (
            &self.tracks[self.track_start[c] as usize..self.track_start[c + 1] as usize],
            &self.dets[self.det_start[c] as usize..self.det_start[c + 1] as usize],
        )
    }

    /// The dense matrix of component `c`, written into `dense`.
    fn matrix<'d>(
        &self,
        c: usize,
        pairs: &[Gated],
        spans: &[Span],
        dense: &'d mut Dense,
    ) -> ComponentMatrix<'d> {
        let (t0, t1) = (
            self.track_start[c] as usize,
            self.track_start[c + 1] as usize,
        );
        let n_dets = (self.det_start[c + 1] - self.det_start[c]) as usize;
        let n_tracks = t1 - t0;
        let transposed = n_tracks > n_dets;
        let (rows, cols) = if transposed {
            (n_dets, n_tracks)
        } else {
            (n_tracks, n_dets)
        };
        dense.cost.clear();
        dense.cost.resize(rows * cols, f64::INFINITY);
        dense.pair.clear();
        dense.pair.resize(rows * cols, NO);
        for (t, &k) in self.tracks[t0..t1].iter().enumerate() {
            let s = &spans[k as usize];
            for (at, g) in pairs.iter().enumerate().take(s.end).skip(s.start) {
                let d = self.local[g.det as usize] as usize;
                let cell = if transposed {
                    d * cols + t
                } else {
                    t * cols + d
                };
                // A non-finite cost stays forbidden (the solver's convention).
                dense.cost[cell] = g.cost;
                dense.pair[cell] = at as u32;
            }
        }
        ComponentMatrix {
            rows,
            cols,
            transposed,
            cost: &dense.cost,
            pair: &dense.pair,
        }
    }
}

/// Grid cell edge over the median gate radius of the tracks.
const CELL_PER_MEDIAN_RADIUS: f64 = 0.5;
/// Most grid cells per detection (the cells grow for detections spread over a large area).
const CELLS_PER_DET: usize = 4;
/// Cells allowed in addition to [`CELLS_PER_DET`] per detection.
const CELLS_EXTRA: usize = 16;

/// A detection in the grid.
#[derive(Debug, Clone, Copy, Default)]
struct GridPoint {
    x: f64,
    y: f64,
    det: u32,
}

/// The finite detections of a batch binned into square cells over their bounding box and
/// stored row-major by cell (a counting sort), so that the detections of consecutive cells of
/// one row are one contiguous slice.
#[derive(Debug, Clone)]
struct Grid {
    /// Bounding box of the detections: lower-left and upper-right corners.
    lo: (f64, f64),
    hi: (f64, f64),
    /// Cell edge, m; infinite for the one-cell grid of degenerate extents.
    cell: f64,
    cols: usize,
    rows: usize,
    /// `points[start[c]..start[c + 1]]` are the detections of cell `c = row · cols + col`.
    start: Vec<u32>,
    points: Vec<GridPoint>,
    /// Scratch: `(cell, detection)` of each finite detection, in detection order.
    cell_of: Vec<(u32, u32)>,
}

impl Grid {
    fn with_capacity(max_dets: usize) -> Self {
        Self {
            lo: (0.0, 0.0),
            hi: (0.0, 0.0),
            cell: f64::INFINITY,
            cols: 1,
            rows: 1,
            // Up to twice the cell budget (rounding of the extent), plus the two counters.
            start: Vec::with_capacity(2 * (max_dets * CELLS_PER_DET + CELLS_EXTRA) + 2),
            points: Vec::with_capacity(max_dets),
            cell_of: Vec::with_capacity(max_dets),
        }
    }

    /// Column (or row) of coordinate `v` on an axis starting at `v0` with `n` cells of `cell` m.
    /// Monotone non-decreasing in `v`, which makes the cover of a track conservative.
    #[inline(always)]
    fn index(v: f64, v0: f64, cell: f64, n: usize) -> usize {
        let c = (v - v0) / cell;
        // From 1 on the conversion truncates, i.e. floors (and saturates); below 1 (and for NaN)
        // the index is 0; the clamp keeps it in the grid.
        if c >= 1.0 { (c as usize).min(n - 1) } else { 0 }
    }

    /// Bins the finite detections of `det_at(0..n_dets)` into cells of `cell` m, or larger ones
    /// if the detections spread over more than [`CELLS_PER_DET`] cells each.
    fn build(&mut self, n_dets: usize, det_at: &impl Fn(usize) -> (f64, f64), cell: f64) {
        self.points.clear();
        self.cell_of.clear();
        let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
        let mut n = 0usize;
        for j in 0..n_dets {
            let (x, y) = det_at(j);
            // A non-finite position cannot pass any gate; brute force rejects it too.
            if x.is_finite() && y.is_finite() {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
                n += 1;
            }
        }
        (self.lo, self.hi) = (lo, hi);
        let (w, h) = (hi.0 - lo.0, hi.1 - lo.1);
        // The smallest cell c with (w/c + 1)(h/c + 1) ≤ budget: with u = 1/c the quadratic
        // wh·u² + (w + h)·u + 1 − budget ≤ 0, whose root is written without cancellation.
        let budget = (n * CELLS_PER_DET + CELLS_EXTRA) as f64;
        let (a, b) = (w * h, w + h);
        let u_max = 2.0 * (budget - 1.0) / (b + (b * b + 4.0 * a * (budget - 1.0)).sqrt());
        let cell = cell.max(1.0 / u_max) * (1.0 + 1e-9);
        let cols = (w / cell).floor() + 1.0;
        let rows = (h / cell).floor() + 1.0;
        // Rounding may add a row or a column to the budget; more means an overflowed extent.
        if n > 0 && cell.is_finite() && cell > 0.0 && cols * rows <= 2.0 * budget {
            (self.cell, self.cols, self.rows) = (cell, cols as usize, rows as usize);
        } else {
            // No detections, or coordinates beyond the range of a grid: one cell.
            (self.cell, self.cols, self.rows) = (f64::INFINITY, 1, 1);
        }
        let cells = self.cols * self.rows;
        self.start.clear();
        self.start.resize(cells + 2, 0);
        for j in 0..n_dets {
            let (x, y) = det_at(j);
            if x.is_finite() && y.is_finite() {
                let c = self.cell_at(x, y);
                // Counted two slots ahead, so that the prefix sum makes `start[c + 1]` the
                // start of cell `c`.
                self.start[c + 2] += 1;
                self.cell_of.push((c as u32, j as u32));
            }
        }
        let mut sum = 0;
        for c in &mut self.start[2..] {
            sum += *c;
            *c = sum;
        }
        // Scatter in detection order, `start[c + 1]` being the next free slot of cell `c`;
        // afterwards it is the end of cell `c`, i.e. the start of cell `c + 1`.
        self.points.resize(n, GridPoint::default());
        for &(c, j) in &self.cell_of {
            let (x, y) = det_at(j as usize);
            let slot = &mut self.start[c as usize + 1];
            self.points[*slot as usize] = GridPoint { x, y, det: j };
            *slot += 1;
        }
    }

    /// Cell of a finite position.
    #[inline(always)]
    fn cell_at(&self, x: f64, y: f64) -> usize {
        if self.cell.is_finite() {
            let col = Self::index(x, self.lo.0, self.cell, self.cols);
            let row = Self::index(y, self.lo.1, self.cell, self.rows);
            row * self.cols + col
        } else {
            0
        }
    }

    /// The cells `(first col, last col, first row, last row)` that hold every detection within
    /// `r` of the finite `(x, y)`, or `None` when no detection can be that close.
    #[inline(always)]
    fn cover(&self, x: f64, y: f64, r: f64) -> Option<(usize, usize, usize, usize)> {
        // Rounding is monotone, so a detection at most r from x lies in [fl(x − r), fl(x + r)].
        let (x0, x1, y0, y1) = (x - r, x + r, y - r, y + r);
        if self.points.is_empty()
            || x1 < self.lo.0
            || x0 > self.hi.0
            || y1 < self.lo.1
            || y0 > self.hi.1
        {
            return None;
        }
        if !self.cell.is_finite() {
            return Some((0, 0, 0, 0));
        }
        let (cell, cols, rows) = (self.cell, self.cols, self.rows);
        Some((
            Self::index(x0, self.lo.0, cell, cols),
            Self::index(x1, self.lo.0, cell, cols),
            Self::index(y0, self.lo.1, cell, rows),
            Self::index(y1, self.lo.1, cell, rows),
        ))
    }

    /// The detections of cells `c0..=c1` of row `row`.
    #[inline(always)]
    fn row_range(&self, row: usize, c0: usize, c1: usize) -> &[GridPoint] {
        let base = row * self.cols;
        let (lo, hi) = (self.start[base + c0], self.start[base + c1 + 1]);
        &self.points[lo as usize..hi as usize]
    }
}

/// Records the pair with detection `j` and its `(d², cost)` when it was computable and passes
/// the gate.
#[inline(always)]
fn push_gated(pairs: &mut Vec<Gated>, gate: f64, j: usize, d2_cost: Option<(f64, f64)>) {
    if let Some((d2, cost)) = d2_cost.filter(|(d, _)| *d <= gate) {
        pairs.push(Gated {
            cost,
            d2,
            det: j as u32,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's procedure as written (and as this module did it before the merge): sort all
    /// gated pairs by `(cost, track id, detection)`, walk them, accept a pair iff its track and
    /// its detection are free. The reference for the merge.
    fn reference(
        n_tracks: usize,
        track_id: impl Fn(usize) -> u64,
        n_dets: usize,
        gate: f64,
        mut d2: impl FnMut(usize, usize) -> Option<(f64, f64)>,
    ) -> Vec<Assignment> {
        let mut pairs = Vec::new();
        for i in 0..n_tracks {
            for j in 0..n_dets {
                if let Some((d2, cost)) = d2(i, j).filter(|(d, _)| *d <= gate) {
                    pairs.push(Assignment {
                        d2,
                        cost,
                        track_id: track_id(i),
                        track: i as u32,
                        det: j as u32,
                    });
                }
            }
        }
        pairs.sort_by(|a, b| {
            a.cost
                .total_cmp(&b.cost)
                .then(a.track_id.cmp(&b.track_id))
                .then(a.det.cmp(&b.det))
        });
        let (mut track_taken, mut det_taken) = (vec![false; n_tracks], vec![false; n_dets]);
        let mut out = Vec::new();
        for p in pairs {
            let (t, d) = (p.track as usize, p.det as usize);
            if !track_taken[t] && !det_taken[d] {
                track_taken[t] = true;
                det_taken[d] = true;
                out.push(p);
            }
        }
        out
    }

    /// Runs the greedy associator on a dense table of d² values (row = track, column =
    /// detection).
    fn run(table: &[&[f64]], ids: &[u64], gate: f64) -> Vec<(u32, u32)> {
        run_by(AssignmentMethod::Greedy, table, ids, gate)
    }

    /// Runs the associator by `method` on a dense table of d² values, the cost being d².
    fn run_by(
        method: AssignmentMethod,
        table: &[&[f64]],
        ids: &[u64],
        gate: f64,
    ) -> Vec<(u32, u32)> {
        let mut a = Associator::with_capacity(8, 8);
        let n_dets = table.first().map_or(0, |r| r.len());
        a.assign(
            method,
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
            AssignmentMethod::Greedy,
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

    /// The assignments of `method` on a scene by brute force and by spatial gating (tracks with
    /// ids 100, 101, …): the brute-force associator after its pass, and both results.
    fn brute_and_spatial(
        method: AssignmentMethod,
        tracks: &[(f64, f64, [f64; 3])],
        dets: &[(f64, f64, [f64; 3])],
        gate: f64,
    ) -> (Associator, Vec<Assignment>, Vec<Assignment>) {
        let (n_t, n_d) = (tracks.len(), dets.len());
        let r_max = dets.iter().map(|z| lambda_max(&z.2)).fold(0.0, f64::max);
        let cost = |i: usize, j: usize| d2_cost(&tracks[i], &dets[j]);
        let mut brute = Associator::with_capacity(n_t, n_d);
        let want = brute
            .assign(method, n_t, |i| 100 + i as u64, n_d, gate, cost)
            .to_vec();
        let mut spatial = Associator::with_capacity(n_t, n_d);
        let got = spatial
            .assign_spatial(
                method,
                n_t,
                |i| 100 + i as u64,
                |i| (tracks[i].0, tracks[i].1, lambda_max(&tracks[i].2)),
                n_d,
                |j| (dets[j].0, dets[j].1),
                r_max,
                gate,
                cost,
            )
            .to_vec();
        (brute, want, got)
    }

    #[test]
    fn spatial_gating_assigns_exactly_as_brute_force() {
        for seed in 0..200u64 {
            let (n_t, n_d) = (1 + (seed as usize * 7) % 60, (seed as usize * 13) % 80);
            let (tracks, dets) = scene(seed, n_t, n_d);
            let gate = [5.0, 24.0, 44.0][seed as usize % 3];
            let (_, want, got) = brute_and_spatial(AssignmentMethod::Greedy, &tracks, &dets, gate);
            assert_eq!(got, want, "seed {seed}: {n_t} tracks, {n_d} detections");
            let reference = reference(
                n_t,
                |i| 100 + i as u64,
                n_d,
                gate,
                |i, j| d2_cost(&tracks[i], &dets[j]),
            );
            assert_eq!(want, reference, "seed {seed}: merge vs global sort");
            // The scene is not trivial: gates are contested.
            if n_t > 20 && n_d > 20 {
                assert!(!want.is_empty(), "seed {seed}");
            }
        }
    }

    /// Brute force and spatial gating against the global sort with many conflicts and tied
    /// costs (costs rounded to whole numbers), and with track ids that do not ascend (scrambled,
    /// so the spans are ranked by id), on random scenes.
    #[test]
    fn merge_equals_the_global_greedy_with_ties_and_unordered_ids() {
        let mut contested = 0;
        for seed in 0..300u64 {
            let (n_t, n_d) = (1 + (seed as usize * 11) % 50, 1 + (seed as usize * 5) % 70);
            let (tracks, dets) = scene(1000 + seed, n_t, n_d);
            let gate = [24.0, 44.0][seed as usize % 2];
            let r_max = dets.iter().map(|z| lambda_max(&z.2)).fold(0.0, f64::max);
            // Unique ids in a scrambled order (an odd multiplier permutes u64).
            let ids: Vec<u64> = if seed % 3 == 0 {
                (0..n_t as u64).collect()
            } else {
                (0..n_t as u64)
                    .map(|i| (i ^ seed).wrapping_mul(0x9E37_79B9_7F4A_7C15))
                    .collect()
            };
            let tied = seed % 2 == 0;
            let cost = |i: usize, j: usize| {
                d2_cost(&tracks[i], &dets[j]).map(|(d2, c)| (d2, if tied { d2.round() } else { c }))
            };
            let want = reference(n_t, |i| ids[i], n_d, gate, cost);
            let mut a = Associator::with_capacity(n_t, n_d);
            let brute = a
                .assign(AssignmentMethod::Greedy, n_t, |i| ids[i], n_d, gate, cost)
                .to_vec();
            assert_eq!(brute, want, "seed {seed}: brute force");
            let spatial = a
                .assign_spatial(
                    AssignmentMethod::Greedy,
                    n_t,
                    |i| ids[i],
                    |i| (tracks[i].0, tracks[i].1, lambda_max(&tracks[i].2)),
                    n_d,
                    |j| (dets[j].0, dets[j].1),
                    r_max,
                    gate,
                    cost,
                )
                .to_vec();
            assert_eq!(spatial, want, "seed {seed}: spatial");
            for j in 0..n_d {
                assert_eq!(a.det_assigned(j), want.iter().any(|p| p.det as usize == j));
            }
            assert!(!a.det_assigned(n_d));
            // Scenes where some track lost every gated detection to other tracks.
            let gated_tracks = (0..n_t)
                .filter(|&i| (0..n_d).any(|j| cost(i, j).is_some_and(|(d, _)| d <= gate)))
                .count();
            contested += usize::from(want.len() < gated_tracks.min(n_d));
        }
        assert!(contested > 50, "only {contested} contested scenes");
    }

    /// Runs the optimal associator on a dense table of d² values (row = track, column =
    /// detection), the cost being d².
    fn run_optimal(table: &[&[f64]], ids: &[u64], gate: f64) -> Vec<(u32, u32)> {
        run_by(AssignmentMethod::Optimal, table, ids, gate)
    }

    #[test]
    fn optimal_beats_greedy_on_constructed_conflicts() {
        // Gate 10. Track 0 gates det 0 (d² 1) and det 1 (2); track 1 gates det 0 only (1.5;
        // det 1 at 20 is outside). Greedy walks (0,0)=1, (1,0)=1.5, (0,1)=2: it takes (0,0),
        // then det 0 is gone for track 1 and track 0 is done, so track 1 stays unassigned (one
        // pair, cost 1). Both assignments with two pairs: only (0,1)+(1,0) = 2 + 1.5 = 3.5
        // ((0,0)+(1,1) is not gated), which the optimum must take.
        let table: &[&[f64]] = &[&[1.0, 2.0], &[1.5, 20.0]];
        assert_eq!(run(table, &[1, 2], 10.0), vec![(0, 0)]);
        assert_eq!(run_optimal(table, &[1, 2], 10.0), vec![(1, 0), (0, 1)]);
        // Same cardinality, less cost: d² (0,0)=1 (0,1)=2 (1,0)=2 (1,1)=9, all gated. Greedy
        // takes (0,0)=1 first and is left with (1,1)=9: total 10. The other full assignment
        // (0,1)+(1,0) costs 2 + 2 = 4. Output in ascending (cost, track id, detection): the two
        // cost 2; track 0 (id 1) first.
        let table: &[&[f64]] = &[&[1.0, 2.0], &[2.0, 9.0]];
        assert_eq!(run(table, &[1, 2], 10.0), vec![(0, 0), (1, 1)]);
        assert_eq!(run_optimal(table, &[1, 2], 10.0), vec![(0, 1), (1, 0)]);
        // Where greedy is optimal the two agree: (0,0)=1 + (1,1)=1 against 5 + 5.
        let table: &[&[f64]] = &[&[1.0, 5.0], &[5.0, 1.0]];
        assert_eq!(run_optimal(table, &[1, 2], 10.0), run(table, &[1, 2], 10.0));
    }

    #[test]
    fn optimal_singletons_and_ties() {
        // One track, three gated detections at equal cost: the lowest detection index.
        assert_eq!(run_optimal(&[&[2.0, 2.0, 2.0]], &[1], 5.0), vec![(0, 0)]);
        // One detection, three tracks at equal cost: the smallest track id (index 1, id 3).
        assert_eq!(
            run_optimal(&[&[1.0], &[1.0], &[1.0]], &[7, 3, 9], 5.0),
            vec![(1, 0)]
        );
        // Nothing gated; the gate is inclusive.
        assert!(run_optimal(&[&[6.0, 7.0], &[8.0, 9.0]], &[1, 2], 5.0).is_empty());
        assert_eq!(run_optimal(&[&[5.0]], &[1], 5.0), vec![(0, 0)]);
        // Two separate components, each solved on its own: {t0, t1} × {d0, d1} with the
        // conflict of the first test, and {t2} × {d2}.
        let got = run_optimal(
            &[&[1.0, 2.0, 99.0], &[1.5, 20.0, 99.0], &[99.0, 99.0, 0.5]],
            &[1, 2, 3],
            10.0,
        );
        assert_eq!(got, vec![(2, 2), (1, 0), (0, 1)]);
    }

    /// Enumerated assignments: (pairs, total cost, the pairs).
    type Enumerated = Vec<(usize, f64, Vec<(u32, u32)>)>;

    /// Every one-to-one assignment of the gated pairs (finite cost, `d² ≤ gate`) by
    /// enumeration, as (pairs, total cost, the pairs).
    fn enumerate_all(
        n_t: usize,
        n_d: usize,
        gate: f64,
        cost: &impl Fn(usize, usize) -> Option<(f64, f64)>,
    ) -> Enumerated {
        #[allow(clippy::too_many_arguments)]
        fn go(
            i: usize,
            n_t: usize,
            n_d: usize,
            m: &[Option<f64>],
            used: &mut [bool],
            cur: &mut Vec<(u32, u32)>,
            sum: f64,
            all: &mut Enumerated,
        ) {
            if i == n_t {
                all.push((cur.len(), sum, cur.clone()));
                return;
            }
            go(i + 1, n_t, n_d, m, used, cur, sum, all);
            for j in 0..n_d {
                if let (false, Some(c)) = (used[j], m[i * n_d + j]) {
                    used[j] = true;
                    cur.push((i as u32, j as u32));
                    go(i + 1, n_t, n_d, m, used, cur, sum + c, all);
                    cur.pop();
                    used[j] = false;
                }
            }
        }
        let m: Vec<Option<f64>> = (0..n_t * n_d)
            .map(|k| {
                cost(k / n_d, k % n_d)
                    .filter(|(d2, c)| *d2 <= gate && c.is_finite())
                    .map(|(_, c)| c)
            })
            .collect();
        let mut all = Vec::new();
        go(
            0,
            n_t,
            n_d,
            &m,
            &mut vec![false; n_d],
            &mut Vec::new(),
            0.0,
            &mut all,
        );
        all
    }

    /// Every one-to-one assignment of the gated pairs (finite cost, `d² ≤ gate`) by
    /// enumeration: the best `(pairs, cost)` under (most pairs, then least cost), and how many
    /// assignments reach it (cost within a relative 1e-9).
    fn brute_optimum(
        n_t: usize,
        n_d: usize,
        gate: f64,
        cost: &impl Fn(usize, usize) -> Option<(f64, f64)>,
    ) -> (usize, f64, usize, Vec<(u32, u32)>) {
        let all = enumerate_all(n_t, n_d, gate, cost);
        let k = all.iter().map(|a| a.0).max().unwrap_or(0);
        let best = all
            .iter()
            .filter(|a| a.0 == k)
            .map(|a| a.1)
            .fold(f64::INFINITY, f64::min);
        let close = |x: f64| (x - best).abs() <= 1e-9 * (1.0 + best.abs());
        let winners: Vec<_> = all.iter().filter(|a| a.0 == k && close(a.1)).collect();
        let mut set = winners[0].2.clone();
        set.sort_unstable();
        (k, if k == 0 { 0.0 } else { best }, winners.len(), set)
    }

    /// `gnn` (a price `K` per unassigned track) against the enumeration: the least total of
    /// `cost − K` over the assignments of pairs cheaper than `K`, on random small scenes with
    /// likelihood-like costs and prices; every pair it takes is cheaper than `K`; without a
    /// price it is `optimal`; and on a constructed conflict it leaves the pair `optimal` forces.
    #[test]
    fn gnn_equals_the_least_priced_total_by_enumeration() {
        let mut rng = crate::synthetic::SplitMix64::new(4242);
        let mut a = Associator::with_capacity(2, 2);
        let mut fewer_than_optimal = 0;
        for seed in 0..2000u64 {
            let (n_t, n_d) = (1 + (seed as usize) % 5, 1 + (seed as usize / 5) % 5);
            let (gate, price) = (10.0, 2.0 + 12.0 * rng.uniform());
            let table: Vec<(f64, f64)> = (0..n_t * n_d)
                .map(|_| {
                    let d2 = rng.uniform() * 20.0;
                    (d2, d2 + 4.0 * rng.uniform() - 2.0)
                })
                .collect();
            let cost = |i: usize, j: usize| Some(table[i * n_d + j]);
            let priced = |i: usize, j: usize| {
                let (d2, c) = table[i * n_d + j];
                (c < price).then_some((d2, c - price))
            };
            let best = enumerate_all(n_t, n_d, gate, &priced)
                .iter()
                .map(|e| e.1)
                .fold(0.0, f64::min);
            a.set_miss_cost(Some(price));
            let got = a
                .assign(AssignmentMethod::Gnn, n_t, |i| i as u64, n_d, gate, cost)
                .to_vec();
            let sum: f64 = got.iter().map(|p| p.cost - price).sum();
            assert!(
                (sum - best).abs() <= 1e-9 * (1.0 + best.abs()),
                "seed {seed}: {sum} against {best}"
            );
            assert!(
                got.iter().all(|p| p.cost < price && p.d2 <= gate),
                "seed {seed}"
            );
            let optimal = a
                .assign(
                    AssignmentMethod::Optimal,
                    n_t,
                    |i| i as u64,
                    n_d,
                    gate,
                    cost,
                )
                .len();
            fewer_than_optimal += usize::from(got.len() < optimal);
            a.set_miss_cost(None);
            let unpriced: Vec<_> = a
                .assign(AssignmentMethod::Gnn, n_t, |i| i as u64, n_d, gate, cost)
                .iter()
                .map(|p| (p.track, p.det))
                .collect();
            let opt: Vec<_> = a
                .assign(
                    AssignmentMethod::Optimal,
                    n_t,
                    |i| i as u64,
                    n_d,
                    gate,
                    cost,
                )
                .iter()
                .map(|p| (p.track, p.det))
                .collect();
            assert_eq!(unpriced, opt, "seed {seed}: without a price, as optimal");
        }
        assert!(
            fewer_than_optimal > 200,
            "only {fewer_than_optimal} scenes differ"
        );
        // Track 0 gates detection 0 (cost 1) and 1 (9), track 1 only detection 0 (2); K = 5.
        // Optimal takes both pairs (0–1 at 9, 1–0 at 2); gnn keeps 0–0 (1 − 5 = −4 beats
        // 2 − 5 = −3, and 9 is dearer than the price).
        let table = [[1.0, 9.0], [2.0, 30.0]];
        let cost = |i: usize, j: usize| Some((table[i][j], table[i][j]));
        let pairs = |a: &mut Associator, m| {
            a.assign(m, 2, |i| i as u64, 2, 10.0, cost)
                .iter()
                .map(|p| (p.track, p.det))
                .collect::<Vec<_>>()
        };
        a.set_miss_cost(Some(5.0));
        assert_eq!(
            pairs(&mut a, AssignmentMethod::Optimal),
            vec![(1, 0), (0, 1)]
        );
        assert_eq!(pairs(&mut a, AssignmentMethod::Gnn), vec![(0, 0)]);
    }

    /// The optimal associator against the enumeration of every one-to-one assignment on random
    /// small scenes (up to 6 × 6) with contested gates, tied costs (whole numbers) in a third
    /// of them, negative costs, scrambled track ids and tracks given in a shuffled order: the
    /// same number of pairs and the same total cost, the very same pairs when the optimum is
    /// unique, a valid assignment (gated pairs, one to one, each pair's own d² and cost), the
    /// output in ascending (cost, track id, detection), and the result independent of the order
    /// in which the tracks are passed.
    #[test]
    fn optimal_equals_brute_force_enumeration_on_small_scenes() {
        let mut rng = crate::synthetic::SplitMix64::new(2015);
        let (mut unique, mut better_than_greedy, mut more_pairs) = (0, 0, 0);
        let mut a = Associator::with_capacity(2, 2);
        for seed in 0..3000u64 {
            let n_t = 1 + (seed as usize) % 6;
            let n_d = 1 + (seed as usize / 6) % 6;
            let gate = 10.0;
            // About half of the pairs gated; d² in [0, 20), a likelihood-like offset per
            // track (ln det S, which may be negative), or whole numbers for ties.
            let tied = seed % 3 == 0;
            let likelihood = seed % 3 == 1;
            let offsets: Vec<f64> = (0..n_t).map(|_| 4.0 * rng.uniform() - 2.0).collect();
            let table: Vec<(f64, f64)> = (0..n_t * n_d)
                .map(|k| {
                    let d2 = if tied {
                        (rng.uniform() * 20.0).floor()
                    } else {
                        rng.uniform() * 20.0
                    };
                    let c = if likelihood {
                        d2 + offsets[k / n_d]
                    } else {
                        d2
                    };
                    (d2, c)
                })
                .collect();
            let ids: Vec<u64> = (0..n_t as u64)
                .map(|i| (i ^ seed).wrapping_mul(0x9E37_79B9_7F4A_7C15))
                .collect();
            let cost = |i: usize, j: usize| Some(table[i * n_d + j]);
            let (k, best, winners, set) = brute_optimum(n_t, n_d, gate, &cost);
            let got = a
                .assign(AssignmentMethod::Optimal, n_t, |i| ids[i], n_d, gate, cost)
                .to_vec();
            assert_eq!(got.len(), k, "seed {seed}: pairs");
            let mut used = vec![false; n_d];
            let mut sum = 0.0;
            for p in &got {
                let (i, j) = (p.track as usize, p.det as usize);
                assert!(!used[j], "seed {seed}: detection {j} twice");
                used[j] = true;
                assert_eq!((p.d2, p.cost), table[i * n_d + j], "seed {seed}");
                assert!(p.d2 <= gate, "seed {seed}: not gated");
                assert_eq!(p.track_id, ids[i]);
                sum += p.cost;
            }
            for (j, &u) in used.iter().enumerate() {
                assert_eq!(a.det_assigned(j), u, "seed {seed}");
            }
            let mut tracks: Vec<_> = got.iter().map(|p| p.track).collect();
            tracks.sort_unstable();
            tracks.dedup();
            assert_eq!(tracks.len(), got.len(), "seed {seed}: a track twice");
            assert!(
                (sum - best).abs() <= 1e-9 * (1.0 + best.abs()),
                "seed {seed}: cost {sum} against {best}"
            );
            assert!(
                got.windows(2)
                    .all(|w| (order_bits(w[0].cost), w[0].track_id, w[0].det)
                        < (order_bits(w[1].cost), w[1].track_id, w[1].det)),
                "seed {seed}: order"
            );
            if winners == 1 {
                unique += 1;
                let mut pairs: Vec<_> = got.iter().map(|p| (p.track, p.det)).collect();
                pairs.sort_unstable();
                assert_eq!(pairs, set, "seed {seed}: the unique optimum");
            }
            // The tracks passed in reverse order (same ids): the same pairs.
            let rev = a
                .assign(
                    AssignmentMethod::Optimal,
                    n_t,
                    |i| ids[n_t - 1 - i],
                    n_d,
                    gate,
                    |i, j| cost(n_t - 1 - i, j),
                )
                .iter()
                .map(|p| (n_t as u32 - 1 - p.track, p.det))
                .collect::<Vec<_>>();
            assert_eq!(
                rev,
                got.iter().map(|p| (p.track, p.det)).collect::<Vec<_>>(),
                "seed {seed}: memory order"
            );
            // The scenes are not trivial: greedy is often worse.
            let greedy = a.assign(AssignmentMethod::Greedy, n_t, |i| ids[i], n_d, gate, cost);
            let greedy_sum: f64 = greedy.iter().map(|p| p.cost).sum();
            more_pairs += usize::from(greedy.len() < k);
            better_than_greedy += usize::from(greedy.len() == k && sum < greedy_sum - 1e-9);
        }
        assert!(unique > 1000, "only {unique} scenes with a unique optimum");
        assert!(
            more_pairs > 100,
            "only {more_pairs} scenes where greedy left a pair"
        );
        assert!(
            better_than_greedy > 100,
            "only {better_than_greedy} scenes where greedy paid more"
        );
    }

    /// On larger scenes (up to 60 × 80, wide radar-like gates, so large components), the
    /// component decomposition against one solve of the whole matrix (every track × every
    /// detection, forbidden where not gated): the same number of pairs and the same total
    /// cost; and spatial gating gives exactly the assignments of brute-force gating.
    #[test]
    fn optimal_by_components_equals_one_whole_solve_and_spatial_equals_brute() {
        let mut lsap = Lsap::default();
        let mut largest = 0;
        for seed in 0..200u64 {
            let (n_t, n_d) = (1 + (seed as usize * 7) % 60, (seed as usize * 13) % 80);
            let (tracks, dets) = scene(seed, n_t, n_d);
            let gate = [5.0, 24.0, 44.0][seed as usize % 3];
            let cost = |i: usize, j: usize| d2_cost(&tracks[i], &dets[j]);
            let (brute, want, got) =
                brute_and_spatial(AssignmentMethod::Optimal, &tracks, &dets, gate);
            assert_eq!(got, want, "seed {seed}: spatial against brute-force gating");
            let whole = lsap.solve(n_t, n_d, |i, j| {
                cost(i, j)
                    .filter(|(d2, _)| *d2 <= gate)
                    .map_or(f64::INFINITY, |(_, c)| c)
            });
            let k = whole.iter().flatten().count();
            let total: f64 = whole
                .iter()
                .enumerate()
                .filter_map(|(i, j)| j.map(|j| cost(i, j as usize).map_or(0.0, |(_, c)| c)))
                .sum();
            assert_eq!(want.len(), k, "seed {seed}: pairs");
            let sum: f64 = want.iter().map(|p| p.cost).sum();
            assert!(
                (sum - total).abs() <= 1e-9 * (1.0 + total.abs()),
                "seed {seed}: {sum} against {total}"
            );
            for c in 0..brute.comps.count() {
                let (t, d) = brute.comps.members(c);
                largest = largest.max(t.len().min(d.len()));
            }
        }
        assert!(largest >= 5, "largest component only {largest} wide");
    }

    #[test]
    fn order_bits_is_the_total_order() {
        let v = [
            f64::NEG_INFINITY,
            -f64::MAX,
            -1.5,
            -f64::MIN_POSITIVE,
            -1e-310,
            -0.0,
            0.0,
            1e-310,
            f64::MIN_POSITIVE,
            1.0,
            1.5,
            f64::MAX,
            f64::INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for a in v {
            for b in v {
                assert_eq!(
                    order_bits(a).cmp(&order_bits(b)),
                    a.total_cmp(&b),
                    "{a} vs {b}"
                );
            }
        }
    }

    /// Spatial gating on grids that degenerate: every detection at one point, coordinates near
    /// the limits of `f64`, non-finite detections and tracks, tracks far from every detection, an
    /// elongated road; and more tracks and detections than the construction capacities.
    #[test]
    fn spatial_gating_survives_degenerate_extents() {
        let tight = [0.5, 0.0, 0.5];
        type Points = Vec<(f64, f64, [f64; 3])>;
        let cases: Vec<(Points, Points)> = vec![
            (
                (0..5).map(|k| (k as f64 * 0.3, 0.0, tight)).collect(),
                (0..7).map(|_| (0.5, 0.0, tight)).collect(),
            ),
            (
                vec![
                    (-1e308, 0.0, tight),
                    (1e308, 1e308, tight),
                    (3.0, 4.0, tight),
                ],
                vec![
                    (-1e308, 0.5, tight),
                    (1e308, 1e308, tight),
                    (3.5, 4.0, tight),
                ],
            ),
            (
                vec![
                    (0.0, 0.0, tight),
                    (5.0, 5.0, [f64::INFINITY, 0.0, 1.0]),
                    (f64::NAN, 0.0, tight),
                ],
                vec![
                    (0.2, 0.1, tight),
                    (f64::NAN, 1.0, tight),
                    (f64::INFINITY, 0.0, tight),
                    (5.5, 5.0, tight),
                ],
            ),
            (
                vec![
                    (-5000.0, 3.0, tight),
                    (250.5, 0.0, tight),
                    (9750.2, 0.2, tight),
                ],
                (0..40).map(|k| (250.0 * k as f64, 0.1, tight)).collect(),
            ),
        ];
        for (c, (tracks, dets)) in cases.iter().enumerate() {
            let (n_t, n_d) = (tracks.len(), dets.len());
            let cost = |i: usize, j: usize| d2_cost(&tracks[i], &dets[j]);
            let want = reference(n_t, |i| i as u64, n_d, 24.0, cost);
            // Capacities below the sizes: the buffers grow instead of failing.
            let mut a = Associator::with_capacity(1, 1);
            let got = a
                .assign_spatial(
                    AssignmentMethod::Greedy,
                    n_t,
                    |i| i as u64,
                    |i| (tracks[i].0, tracks[i].1, lambda_max(&tracks[i].2)),
                    n_d,
                    |j| (dets[j].0, dets[j].1),
                    0.5,
                    24.0,
                    cost,
                )
                .to_vec();
            assert_eq!(got, want, "case {c}");
            assert!(!want.is_empty(), "case {c}");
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
                AssignmentMethod::Greedy,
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
