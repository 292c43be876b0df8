//! Whole-scene scoring (issue 15, beyond the paper's single target): every track against every
//! ground-truth object, frame by frame, with three families of metrics.
//!
//! - **CLEAR-MOT** (K. Bernardin, R. Stiefelhagen, "Evaluating multiple object tracking
//!   performance: the CLEAR MOT metrics", EURASIP JIVP 2008). Per frame, each correspondence
//!   (truth, track) of the previous frame is kept while both are present and within the match
//!   threshold, even when another track is closer; the rest are matched optimally: the most
//!   pairs within the threshold, and among those the least total distance (with
//!   [`roadfuse_fusion::assign::Lsap`]). A matched truth object whose last matched track (in any
//!   earlier frame of the sequence, as `py-motmetrics` counts it) was another one is an **ID
//!   switch**. Unmatched truth objects are misses (FN), unmatched tracks false positives (FP).
//!   MOTA = 1 − (FN + FP + IDSW) / GT, GT the truth object-frames; MOTP = mean distance of the
//!   matched pairs, m.
//! - **IDF1** (E. Ristani et al., "Performance measures and a data set for multi-target,
//!   multi-camera tracking", ECCV workshops 2016). One global one-to-one matching between truth
//!   identities and track identities over the sequence that maximises IDTP, the number of
//!   frames in which the pair is present and within the match threshold. IDFN = truth
//!   object-frames − IDTP, IDFP = track-frames − IDTP; IDF1 = 2·IDTP / (2·IDTP + IDFP + IDFN),
//!   IDP = IDTP / (IDTP + IDFP), IDR = IDTP / (IDTP + IDFN).
//! - **GOSPA** (A. S. Rahmathullah, Á. F. García-Fernández, L. Svensson, "Generalized optimal
//!   sub-pattern assignment metric", FUSION 2017) with α = 2, p = 2 and cut-off c, per frame:
//!   d(X, Y)² = min over assignments γ of Σ_{(i,j)∈γ} d(x_i, y_j)² + c²/2 · (|X| + |Y| − 2|γ|),
//!   only pairs closer than c being worth assigning; decomposed into localisation (Σ d² of the
//!   assigned pairs), missed (c²/2 per unassigned truth object) and false (c²/2 per unassigned
//!   track). Reported as the mean of d over frames and the per-frame means of the three terms
//!   (m², which sum to the mean of d²).
//!
//! **Don't care objects** (KITTI's DontCare, MOTChallenge's ignored boxes). A vehicle that is
//! present but does not count (outside every sensor's coverage, or under the seen rule not
//! detected recently) is not asked for, and a track that follows one is not blamed: a track
//! CLEAR-MOT leaves unmatched within the match threshold of such a vehicle is left out of the
//! frame (counted as `ignored_tracks`), from CLEAR-MOT, IDF1 and GOSPA alike. Without it a
//! tracker that holds a vehicle a little past the edge of the coverage, exactly where it is,
//! would score a false positive per frame.
//!
//! How [`Lsap`] is used. It returns, among the assignments with the **most** pairs, one of least
//! cost. That is CLEAR-MOT's rule exactly (pairs beyond the threshold forbidden). GOSPA and IDF1
//! instead minimise a cost in which *every* pair is allowed and costs at most 0 (GOSPA:
//! min(d, c)² − c², IDF1: −IDTP): on such a complete matrix any assignment extends to one of
//! the most pairs without costing more, so the lexicographic optimum is the plain optimum, and
//! the pairs of cost 0 it adds are read as unassigned. Forbidding the pairs beyond c (or of zero
//! overlap) instead would make Lsap prefer more pairs over a lower cost, which is wrong for both
//! (the tests show a case of each). Rows and columns without any useful pair are left out of
//! each problem: they are unassigned in every optimum.
//!
//! A sequence is scored by one [`SceneScorer`] fed frame by frame; [`SceneScorer::finish`]
//! solves the IDF1 matching and returns [`SceneCounts`], sums that merge across sequences
//! (segments, runs) so that pooled figures are exact; [`SceneCounts::metrics`] gives the
//! [`SceneMetrics`] to print or serialise. Identities are per sequence: IDF1 and ID switches
//! never link two sequences. Pure functions over plain data: no files, no clock.

use std::collections::BTreeMap;

use roadfuse_fusion::assign::Lsap;
use serde::{Deserialize, Serialize};

use crate::matching::TrackPoint;

/// Whole-scene scoring settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// CLEAR-MOT and IDF1 match threshold on the centre distance, m (inclusive). Default 2.0 m:
    /// below the 3.25 m lane spacing, so that a track in the adjacent lane is not a match, and
    /// the centre-distance threshold of common vehicle-tracking benchmarks (nuScenes' 2 m).
    pub match_threshold_m: f64,
    /// GOSPA cut-off c, m: the most a pair may contribute, and √2 times what a missed or false
    /// object costs (α = 2). Default 2.0 m, the match threshold, so that the two agree on what
    /// counts as found.
    pub gospa_cutoff_m: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            match_threshold_m: 2.0,
            gospa_cutoff_m: 2.0,
        }
    }
}

impl SceneConfig {
    /// Every problem at once, as `key: message`.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut p = Vec::new();
        for (k, v) in [
            ("match_threshold_m", self.match_threshold_m),
            ("gospa_cutoff_m", self.gospa_cutoff_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                p.push(format!("{k}: must be > 0, got {v}"));
            }
        }
        if p.is_empty() { Ok(()) } else { Err(p) }
    }
}

/// One ground-truth object at a frame (ids are unique within a frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPoint {
    /// Truth identity (vehicle id).
    pub id: u64,
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
}

/// Sums over frames that merge across sequences ([`SceneCounts::merge`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SceneCounts {
    /// Frames scored.
    pub frames: u64,
    /// Truth object-frames (GT).
    pub truth: u64,
    /// Track-frames scored (those on a "don't care" vehicle left out).
    pub tracks: u64,
    /// Track-frames left out: unmatched, but within the match threshold of a vehicle that is
    /// present and does not count (outside every coverage, or not seen recently with the
    /// seen rule), so neither a true nor a false positive.
    pub ignored_tracks: u64,
    /// Matched pairs (CLEAR-MOT true positives).
    pub matched: u64,
    /// Unmatched truth object-frames (FN).
    pub misses: u64,
    /// Unmatched track-frames (FP).
    pub false_positives: u64,
    /// Identity switches.
    pub id_switches: u64,
    /// Σ distance of the matched pairs, m.
    pub matched_distance_m: f64,
    /// Frames of the IDF1 identity matching's pairs within the threshold (IDTP).
    pub idtp: u64,
    /// Σ over frames of the GOSPA distance, m.
    pub gospa_m: f64,
    /// Σ over frames of the GOSPA localisation term (Σ d² of the assigned pairs), m².
    pub gospa_localisation_m2: f64,
    /// Σ over frames of the GOSPA missed term (c²/2 per unassigned truth object), m².
    pub gospa_missed_m2: f64,
    /// Σ over frames of the GOSPA false term (c²/2 per unassigned track), m².
    pub gospa_false_m2: f64,
}

fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 { num / den } else { f64::NAN }
}

impl SceneCounts {
    /// Adds `other`'s sums (another sequence) to these.
    pub fn merge(&mut self, other: &SceneCounts) {
        self.frames += other.frames;
        self.truth += other.truth;
        self.tracks += other.tracks;
        self.ignored_tracks += other.ignored_tracks;
        self.matched += other.matched;
        self.misses += other.misses;
        self.false_positives += other.false_positives;
        self.id_switches += other.id_switches;
        self.matched_distance_m += other.matched_distance_m;
        self.idtp += other.idtp;
        self.gospa_m += other.gospa_m;
        self.gospa_localisation_m2 += other.gospa_localisation_m2;
        self.gospa_missed_m2 += other.gospa_missed_m2;
        self.gospa_false_m2 += other.gospa_false_m2;
    }

    /// The sums of many sequences together.
    pub fn merged<'a>(all: impl IntoIterator<Item = &'a SceneCounts>) -> SceneCounts {
        let mut out = SceneCounts::default();
        for c in all {
            out.merge(c);
        }
        out
    }

    /// The metrics of these sums (NaN where a ratio has nothing to divide by).
    pub fn metrics(&self) -> SceneMetrics {
        let gt = self.truth as f64;
        let frames = self.frames as f64;
        let idtp = self.idtp as f64;
        SceneMetrics {
            mota: ratio(
                gt - (self.misses + self.false_positives + self.id_switches) as f64,
                gt,
            ),
            motp_m: ratio(self.matched_distance_m, self.matched as f64),
            idf1: ratio(2.0 * idtp, (self.truth + self.tracks) as f64),
            idp: ratio(idtp, self.tracks as f64),
            idr: ratio(idtp, gt),
            gospa_mean_m: ratio(self.gospa_m, frames),
            gospa_localisation_m2: ratio(self.gospa_localisation_m2, frames),
            gospa_missed_m2: ratio(self.gospa_missed_m2, frames),
            gospa_false_m2: ratio(self.gospa_false_m2, frames),
            counts: *self,
        }
    }
}

/// The whole-scene metrics of a set of sequences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SceneMetrics {
    /// 1 − (FN + FP + IDSW) / GT (NaN without truth objects; may be very negative).
    pub mota: f64,
    /// Mean distance of the matched pairs, m.
    pub motp_m: f64,
    /// IDF1.
    pub idf1: f64,
    /// Identification precision IDTP / (IDTP + IDFP).
    pub idp: f64,
    /// Identification recall IDTP / (IDTP + IDFN).
    pub idr: f64,
    /// Mean over frames of the GOSPA distance, m.
    pub gospa_mean_m: f64,
    /// Mean over frames of the GOSPA localisation term, m².
    pub gospa_localisation_m2: f64,
    /// Mean over frames of the GOSPA missed term, m².
    pub gospa_missed_m2: f64,
    /// Mean over frames of the GOSPA false term, m².
    pub gospa_false_m2: f64,
    /// The sums behind these.
    pub counts: SceneCounts,
}

/// Scores one sequence frame by frame.
#[derive(Debug, Clone)]
pub struct SceneScorer {
    cfg: SceneConfig,
    lsap: Lsap,
    counts: SceneCounts,
    /// The previous frame's correspondences (truth id, track id).
    previous: Vec<(u64, u64)>,
    /// Each truth object's last matched track.
    last: BTreeMap<u64, u64>,
    /// Frames in which (truth id, track id) were within the threshold.
    overlap: BTreeMap<(u64, u64), u64>,
    scratch: Scratch,
}

/// Per-frame buffers.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Pairwise distances, truth-major.
    dist: Vec<f64>,
    truth_used: Vec<bool>,
    track_used: Vec<bool>,
    /// Tracks on a "don't care" vehicle.
    track_ignored: Vec<bool>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    pairs: Vec<(usize, usize)>,
    current: Vec<(u64, u64)>,
}

/// The rows and columns of `dist` (`n_rows × n_cols`, row-major) not yet used that have at least
/// one pair for which `useful(d)` holds, into `rows` and `cols`.
#[allow(clippy::too_many_arguments)]
fn candidates(
    dist: &[f64],
    n_rows: usize,
    n_cols: usize,
    row_used: &[bool],
    col_used: &[bool],
    useful: impl Fn(f64) -> bool,
    rows: &mut Vec<usize>,
    cols: &mut Vec<usize>,
) {
    rows.clear();
    cols.clear();
    let pair = |i: usize, j: usize| !row_used[i] && !col_used[j] && useful(dist[i * n_cols + j]);
    rows.extend((0..n_rows).filter(|&i| (0..n_cols).any(|j| pair(i, j))));
    cols.extend((0..n_cols).filter(|&j| (0..n_rows).any(|i| pair(i, j))));
}

/// The CLEAR-MOT pairs of one frame, as (truth index, track index) into `pairs`: the previous
/// frame's correspondences still within `threshold_m`, then an optimal assignment of the rest
/// (most pairs within the threshold, then least total distance).
fn clear_frame(
    lsap: &mut Lsap,
    s: &mut Scratch,
    previous: &[(u64, u64)],
    truth: &[TruthPoint],
    tracks: &[TrackPoint],
    threshold_m: f64,
) {
    let (n, m) = (truth.len(), tracks.len());
    s.pairs.clear();
    s.truth_used.clear();
    s.truth_used.resize(n, false);
    s.track_used.clear();
    s.track_used.resize(m, false);
    for &(o, h) in previous {
        let (Some(i), Some(j)) = (
            truth.iter().position(|t| t.id == o),
            tracks.iter().position(|t| t.id == h),
        ) else {
            continue;
        };
        if !s.truth_used[i] && !s.track_used[j] && s.dist[i * m + j] <= threshold_m {
            s.truth_used[i] = true;
            s.track_used[j] = true;
            s.pairs.push((i, j));
        }
    }
    candidates(
        &s.dist,
        n,
        m,
        &s.truth_used,
        &s.track_used,
        |d| d <= threshold_m,
        &mut s.rows,
        &mut s.cols,
    );
    let (rows, cols, dist) = (&s.rows, &s.cols, &s.dist);
    let a = lsap.solve(rows.len(), cols.len(), |r, c| {
        let d = dist[rows[r] * m + cols[c]];
        if d <= threshold_m { d } else { f64::INFINITY }
    });
    for (r, c) in a.iter().enumerate() {
        if let Some(c) = c {
            s.pairs.push((rows[r], cols[*c as usize]));
        }
    }
}

/// One frame's GOSPA terms (localisation, missed, false), m², with α = 2, p = 2, cut-off `c_m`,
/// over the tracks not in `s.track_ignored`.
fn gospa_frame(lsap: &mut Lsap, s: &mut Scratch, n: usize, m: usize, c_m: f64) -> [f64; 3] {
    let c2 = c_m * c_m;
    s.truth_used.clear();
    s.truth_used.resize(n, false);
    s.track_used.clear();
    s.track_used.extend_from_slice(&s.track_ignored);
    let scored = m - s.track_ignored.iter().filter(|&&g| g).count();
    candidates(
        &s.dist,
        n,
        m,
        &s.truth_used,
        &s.track_used,
        |d| d < c_m,
        &mut s.rows,
        &mut s.cols,
    );
    let (rows, cols, dist) = (&s.rows, &s.cols, &s.dist);
    let a = lsap.solve(rows.len(), cols.len(), |r, c| {
        let d = dist[rows[r] * m + cols[c]].min(c_m);
        d * d - c2
    });
    let (mut loc, mut assigned) = (0.0, 0usize);
    for (r, c) in a.iter().enumerate() {
        if let Some(c) = c {
            let d = dist[rows[r] * m + cols[*c as usize]];
            if d < c_m {
                loc += d * d;
                assigned += 1;
            }
        }
    }
    [
        loc,
        0.5 * c2 * (n - assigned) as f64,
        0.5 * c2 * (scored - assigned) as f64,
    ]
}

impl SceneScorer {
    /// A scorer for one sequence.
    pub fn new(cfg: SceneConfig) -> Self {
        Self {
            cfg,
            lsap: Lsap::default(),
            counts: SceneCounts::default(),
            previous: Vec::new(),
            last: BTreeMap::new(),
            overlap: BTreeMap::new(),
            scratch: Scratch::default(),
        }
    }

    /// Scores the next frame of the sequence: the truth objects that count in it and every track
    /// present.
    pub fn frame(&mut self, truth: &[TruthPoint], tracks: &[TrackPoint]) {
        self.frame_ignoring(truth, &[], tracks);
    }

    /// [`Self::frame`] with "don't care" objects (as KITTI's DontCare and MOTChallenge's ignored
    /// boxes): vehicles that are present but do not count (outside every sensor's coverage, or
    /// not seen recently under the seen rule). A track CLEAR-MOT leaves unmatched that lies
    /// within the match threshold of one of them is left out of the frame: it is not a false
    /// positive (it follows a real vehicle) nor a true one (nothing asked for it), and it takes
    /// part in neither IDF1 nor GOSPA. A track matched to a counting object is scored as usual.
    pub fn frame_ignoring(
        &mut self,
        truth: &[TruthPoint],
        ignored: &[TruthPoint],
        tracks: &[TrackPoint],
    ) {
        let (n, m) = (truth.len(), tracks.len());
        let threshold = self.cfg.match_threshold_m;
        let s = &mut self.scratch;
        s.dist.clear();
        for o in truth {
            s.dist
                .extend(tracks.iter().map(|h| (h.x_m - o.x_m).hypot(h.y_m - o.y_m)));
        }
        clear_frame(&mut self.lsap, s, &self.previous, truth, tracks, threshold);
        for &(_, j) in &s.pairs {
            s.track_used[j] = true;
        }
        s.track_ignored.clear();
        s.track_ignored
            .extend(tracks.iter().zip(&s.track_used).map(|(h, &used)| {
                !used
                    && ignored
                        .iter()
                        .any(|g| (h.x_m - g.x_m).hypot(h.y_m - g.y_m) <= threshold)
            }));
        let left_out = s.track_ignored.iter().filter(|&&g| g).count();
        for (i, o) in truth.iter().enumerate() {
            for (j, h) in tracks.iter().enumerate() {
                if !s.track_ignored[j] && s.dist[i * m + j] <= threshold {
                    *self.overlap.entry((o.id, h.id)).or_insert(0) += 1;
                }
            }
        }
        let c = &mut self.counts;
        c.frames += 1;
        c.truth += n as u64;
        c.tracks += (m - left_out) as u64;
        c.ignored_tracks += left_out as u64;
        c.matched += s.pairs.len() as u64;
        c.misses += (n - s.pairs.len()) as u64;
        c.false_positives += (m - left_out - s.pairs.len()) as u64;
        s.current.clear();
        for &(i, j) in &s.pairs {
            let (o, h) = (truth[i].id, tracks[j].id);
            c.matched_distance_m += s.dist[i * m + j];
            if self.last.insert(o, h).is_some_and(|before| before != h) {
                c.id_switches += 1;
            }
            s.current.push((o, h));
        }
        std::mem::swap(&mut self.previous, &mut s.current);
        let [loc, missed, false_] = gospa_frame(&mut self.lsap, s, n, m, self.cfg.gospa_cutoff_m);
        c.gospa_m += (loc + missed + false_).sqrt();
        c.gospa_localisation_m2 += loc;
        c.gospa_missed_m2 += missed;
        c.gospa_false_m2 += false_;
    }

    /// The sequence's sums, with IDTP from the global identity matching.
    pub fn finish(mut self) -> SceneCounts {
        let mut truth_ids: Vec<u64> = self.overlap.keys().map(|k| k.0).collect();
        truth_ids.dedup();
        let mut track_ids: Vec<u64> = self.overlap.keys().map(|k| k.1).collect();
        track_ids.sort_unstable();
        track_ids.dedup();
        let overlap = &self.overlap;
        let a = self.lsap.solve(truth_ids.len(), track_ids.len(), |r, c| {
            -(overlap
                .get(&(truth_ids[r], track_ids[c]))
                .copied()
                .unwrap_or(0) as f64)
        });
        self.counts.idtp = a
            .iter()
            .enumerate()
            .filter_map(|(r, c)| {
                let c = (*c)? as usize;
                overlap.get(&(truth_ids[r], track_ids[c])).copied()
            })
            .sum();
        self.counts
    }
}

/// Scores one whole sequence (every frame's truth objects and tracks, in time order).
pub fn score_sequence<'a>(
    cfg: SceneConfig,
    frames: impl IntoIterator<Item = (&'a [TruthPoint], &'a [TrackPoint])>,
) -> SceneCounts {
    let mut s = SceneScorer::new(cfg);
    for (truth, tracks) in frames {
        s.frame(truth, tracks);
    }
    s.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(id: u64, x: f64, y: f64) -> TruthPoint {
        TruthPoint { id, x_m: x, y_m: y }
    }
    fn h(id: u64, x: f64, y: f64) -> TrackPoint {
        TrackPoint { id, x_m: x, y_m: y }
    }

    /// Scores frames given as (truth, tracks) vectors with the default settings.
    fn score(frames: &[(Vec<TruthPoint>, Vec<TrackPoint>)]) -> SceneMetrics {
        score_sequence(
            SceneConfig::default(),
            frames.iter().map(|(t, h)| (t.as_slice(), h.as_slice())),
        )
        .metrics()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn a_perfect_scene() {
        // Two vehicles moving along x, each with a track exactly on it, for 5 frames.
        let frames: Vec<_> = (0..5)
            .map(|k| {
                let x = k as f64;
                (
                    vec![o(1, x, 0.0), o(2, x, 10.0)],
                    vec![h(7, x, 0.0), h(8, x, 10.0)],
                )
            })
            .collect();
        let m = score(&frames);
        let c = m.counts;
        assert_eq!((c.frames, c.truth, c.tracks, c.matched), (5, 10, 10, 10));
        assert_eq!((c.misses, c.false_positives, c.id_switches), (0, 0, 0));
        assert_eq!(c.idtp, 10);
        assert!(close(m.mota, 1.0) && close(m.motp_m, 0.0), "{m:?}");
        assert!(close(m.idf1, 1.0) && close(m.idp, 1.0) && close(m.idr, 1.0));
        assert!(close(m.gospa_mean_m, 0.0), "{m:?}");
    }

    #[test]
    fn an_identity_swap_mid_way() {
        // Vehicles A (y = 0) and B (y = 10); tracks 1 on A and 2 on B for frames 0..6, swapped
        // (1 on B, 2 on A) for frames 6..10. At frame 6 the previous correspondences are out of
        // the threshold, both are re-matched: two ID switches. MOTA = 1 − 2/20 = 0.9.
        // IDF1: overlaps (A,1) = (B,2) = 6, (A,2) = (B,1) = 4; the best identity matching is
        // A–1, B–2, IDTP = 12, IDF1 = 2·12 / (20 + 20) = 0.6.
        let frames: Vec<_> = (0..10)
            .map(|k| {
                let x = k as f64;
                let (ya, yb) = if k < 6 { (0.0, 10.0) } else { (10.0, 0.0) };
                (
                    vec![o(1, x, 0.0), o(2, x, 10.0)],
                    vec![h(1, x, ya), h(2, x, yb)],
                )
            })
            .collect();
        let m = score(&frames);
        assert_eq!(m.counts.id_switches, 2, "{m:?}");
        assert_eq!(m.counts.matched, 20);
        assert_eq!(m.counts.idtp, 12);
        assert!(close(m.mota, 0.9), "{m:?}");
        assert!(close(m.idf1, 0.6) && close(m.idp, 0.6) && close(m.idr, 0.6));
        assert!(close(m.gospa_mean_m, 0.0));
    }

    #[test]
    fn a_switch_is_counted_against_the_last_match_even_after_a_gap() {
        // A is matched to track 1 (frames 0, 1), unmatched (frames 2, 3), then matched to
        // track 2 (frames 4, 5): one switch. A track re-found after a gap is no switch.
        let frames: Vec<_> = (0..6)
            .map(|k| {
                let tracks = match k {
                    0 | 1 => vec![h(1, 0.0, 0.0)],
                    2 | 3 => vec![],
                    _ => vec![h(2, 0.5, 0.0)],
                };
                (vec![o(1, 0.0, 0.0)], tracks)
            })
            .collect();
        assert_eq!(score(&frames).counts.id_switches, 1);
        let mut back = frames.clone();
        for f in &mut back[4..] {
            f.1 = vec![h(1, 0.5, 0.0)];
        }
        let m = score(&back);
        assert_eq!((m.counts.id_switches, m.counts.misses), (0, 2));
        // MOTP = (0 + 0 + 0.5 + 0.5) / 4.
        assert!(close(m.motp_m, 0.25), "{m:?}");
    }

    #[test]
    fn a_correspondence_is_kept_while_within_the_threshold() {
        // Track 1 follows A 1.5 m off; track 2 sits exactly on A from frame 3 on. The minimum
        // distance would take track 2, the CLEAR-MOT continuity keeps track 1: no switch, and
        // track 2 is a false positive in each of its 3 frames.
        let frames: Vec<_> = (0..6)
            .map(|k| {
                let mut tracks = vec![h(1, 1.5, 0.0)];
                if k >= 3 {
                    tracks.push(h(2, 0.0, 0.0));
                }
                (vec![o(1, 0.0, 0.0)], tracks)
            })
            .collect();
        let m = score(&frames);
        assert_eq!(m.counts.id_switches, 0);
        assert_eq!(m.counts.false_positives, 3);
        assert!(close(m.motp_m, 1.5), "{m:?}");
        // MOTA = 1 − 3/6.
        assert!(close(m.mota, 0.5));
    }

    #[test]
    fn a_ghost_track() {
        // One vehicle tracked exactly for 10 frames; a ghost 50 m away in 4 of them.
        // FP = 4, MOTA = 1 − 4/10 = 0.6; IDTP = 10, IDF1 = 20 / (10 + 14); GOSPA (c = 2) is 0
        // without the ghost and sqrt(c²/2) = √2 with it: mean 4√2/10, false term 4·2/10 m².
        let frames: Vec<_> = (0..10)
            .map(|k| {
                let mut tracks = vec![h(1, k as f64, 0.0)];
                if (3..7).contains(&k) {
                    tracks.push(h(9, 50.0, 50.0));
                }
                (vec![o(1, k as f64, 0.0)], tracks)
            })
            .collect();
        let m = score(&frames);
        assert_eq!(m.counts.false_positives, 4);
        assert!(close(m.mota, 0.6), "{m:?}");
        assert!(close(m.idf1, 20.0 / 24.0) && close(m.idp, 10.0 / 14.0) && close(m.idr, 1.0));
        assert!(close(m.gospa_mean_m, 0.4 * 2f64.sqrt()), "{m:?}");
        assert!(close(m.gospa_false_m2, 0.8) && close(m.gospa_missed_m2, 0.0));
        assert!(close(m.gospa_localisation_m2, 0.0));
    }

    #[test]
    fn a_track_on_a_dont_care_vehicle_is_neither_true_nor_false() {
        // Vehicle 1 counts and track 1 holds it (0.5 m off). Vehicles 2 and 3 are present but do
        // not count. Track 2 follows vehicle 2 (1 m off) and track 4 vehicle 3 (0.5 m off; it is
        // also within 2 m of vehicle 1, which track 1 already holds): both are left out. Track 3
        // is 5 m from vehicle 2: a ghost. Scored: GT 1, tracks 1 and 3.
        let mut scorer = SceneScorer::new(SceneConfig::default());
        let truth = [o(1, 0.0, 0.0)];
        let dont_care = [o(2, 30.0, 0.0), o(3, 0.0, 1.0)];
        let tracks = [
            h(1, 0.5, 0.0),
            h(2, 31.0, 0.0),
            h(3, 35.0, 0.0),
            h(4, -0.5, 1.0),
        ];
        scorer.frame_ignoring(&truth, &dont_care, &tracks);
        let m = scorer.finish().metrics();
        let c = m.counts;
        assert_eq!((c.matched, c.misses), (1, 0));
        assert_eq!(c.ignored_tracks, 2, "tracks 2 and 4: {c:?}");
        assert_eq!((c.tracks, c.false_positives), (2, 1), "track 3 is a ghost");
        // MOTA = 1 − 1/1; IDF1 = 2·1 / (1 + 2); GOSPA: 0.5² + one false c²/2 = 0.25 + 2.
        assert!(close(m.mota, 0.0) && close(m.idf1, 2.0 / 3.0), "{m:?}");
        assert!(close(m.gospa_mean_m, 2.25f64.sqrt()), "{m:?}");
        // The same frame without don't-care objects: every unmatched track is false.
        let mut plain = SceneScorer::new(SceneConfig::default());
        plain.frame(&truth, &tracks);
        let p = plain.finish();
        assert_eq!((p.tracks, p.false_positives, p.ignored_tracks), (4, 3, 0));
    }

    #[test]
    fn a_missed_vehicle() {
        // Two vehicles, only one ever tracked (0.6 m off), 10 frames: FN = 10, GT = 20,
        // MOTA = 0.5, MOTP = 0.6; IDR = 10/20, IDP = 1, IDF1 = 20 / 30.
        // GOSPA per frame: sqrt(0.36 + c²/2) = sqrt(2.36).
        let frames: Vec<_> = (0..10)
            .map(|k| {
                let x = k as f64;
                (vec![o(1, x, 0.0), o(2, x, 20.0)], vec![h(5, x, 0.6)])
            })
            .collect();
        let m = score(&frames);
        assert_eq!((m.counts.misses, m.counts.false_positives), (10, 0));
        assert!(close(m.mota, 0.5) && close(m.motp_m, 0.6), "{m:?}");
        assert!(close(m.idr, 0.5) && close(m.idp, 1.0) && close(m.idf1, 2.0 / 3.0));
        assert!(close(m.gospa_mean_m, 2.36f64.sqrt()), "{m:?}");
        assert!(close(m.gospa_missed_m2, 2.0) && close(m.gospa_localisation_m2, 0.36));
    }

    #[test]
    fn gospa_by_hand_with_the_cutoff() {
        // X = {(0,0), (10,0)}, Y = {(1,0), (10,3), (30,30)}, c = 2: (0,0)–(1,0) at 1 m is
        // assigned; (10,0)–(10,3) at 3 m ≥ c is not worth it. d² = 1 + (c²/2)·(1 + 2) = 7.
        let truth = [o(1, 0.0, 0.0), o(2, 10.0, 0.0)];
        let tracks = [h(1, 1.0, 0.0), h(2, 10.0, 3.0), h(3, 30.0, 30.0)];
        let m = score_sequence(SceneConfig::default(), [(&truth[..], &tracks[..])]).metrics();
        assert!(close(m.gospa_mean_m, 7f64.sqrt()), "{m:?}");
        assert!(close(m.gospa_localisation_m2, 1.0));
        assert!(close(m.gospa_missed_m2, 2.0) && close(m.gospa_false_m2, 4.0));
        // A larger cut-off (4 m) makes the 3 m pair worth assigning: 1 + 9 + 8·1 = 18.
        let cfg = SceneConfig {
            gospa_cutoff_m: 4.0,
            ..SceneConfig::default()
        };
        let m = score_sequence(cfg, [(&truth[..], &tracks[..])]).metrics();
        assert!(close(m.gospa_mean_m, 18f64.sqrt()), "{m:?}");
        // Empty sets: 0; only tracks: sqrt(k c²/2).
        let m = score_sequence(SceneConfig::default(), [(&[][..], &tracks[..])]).metrics();
        assert!(close(m.gospa_mean_m, 6f64.sqrt()));
        let m = score_sequence(SceneConfig::default(), [(&[][..], &[][..])]).metrics();
        assert!(close(m.gospa_mean_m, 0.0) && m.mota.is_nan());
    }

    #[test]
    fn gospa_prefers_fewer_closer_pairs_where_clear_mot_takes_more() {
        // x1 = y1 = (0,0); y2 = (0,1.9), x2 = (1.9,0): x1–y2 and x2–y1 are 1.9 m, x2–y2 2.69 m.
        // GOSPA (c = 2): x1–y1 alone costs 0 + (c²/2)·2 = 4; the two 1.9 m pairs 7.22: d = 2.
        // CLEAR-MOT (threshold 2) takes the most pairs: both 1.9 m pairs, MOTP 1.9.
        let truth = [o(1, 0.0, 0.0), o(2, 1.9, 0.0)];
        let tracks = [h(1, 0.0, 0.0), h(2, 0.0, 1.9)];
        let m = score_sequence(SceneConfig::default(), [(&truth[..], &tracks[..])]).metrics();
        assert!(close(m.gospa_mean_m, 2.0), "{m:?}");
        assert_eq!(m.counts.matched, 2);
        assert!(close(m.motp_m, 1.9), "{m:?}");
    }

    #[test]
    fn idf1_maximises_overlap_not_the_number_of_pairs() {
        // Frames 0..8: A on track 1, B untracked. Frame 8: track 2 on A, track 1 jumps onto B.
        // Overlaps (A,1) = 8, (A,2) = 1, (B,1) = 1: A–1 alone (IDTP 8) beats A–2 + B–1 (2).
        // IDF1 = 16 / (18 + 10). CLEAR-MOT: TP 10, FN 8, one switch (A: 1 → 2): MOTA 1 − 9/18.
        let frames: Vec<_> = (0..9)
            .map(|k| {
                let tracks = if k < 8 {
                    vec![h(1, 0.0, 0.0)]
                } else {
                    vec![h(1, 100.0, 0.0), h(2, 0.0, 0.0)]
                };
                (vec![o(1, 0.0, 0.0), o(2, 100.0, 0.0)], tracks)
            })
            .collect();
        let m = score(&frames);
        assert_eq!(m.counts.idtp, 8, "{m:?}");
        assert!(close(m.idf1, 16.0 / 28.0));
        assert_eq!((m.counts.matched, m.counts.misses), (10, 8));
        assert_eq!(m.counts.id_switches, 1);
        assert!(close(m.mota, 0.5));
    }

    #[test]
    fn sequences_merge_into_pooled_sums_and_keep_identities_apart() {
        // The same tracks on one vehicle in two sequences: track 1, then (second sequence)
        // track 2. Separately no switch; the merged sums are the sums, IDTP included.
        let one: Vec<_> = (0..4)
            .map(|k| (vec![o(1, k as f64, 0.0)], vec![h(1, k as f64, 0.2)]))
            .collect();
        let two: Vec<_> = (0..6)
            .map(|k| (vec![o(1, k as f64, 0.0)], vec![h(2, k as f64, 0.4)]))
            .collect();
        let run = |f: &[(Vec<TruthPoint>, Vec<TrackPoint>)]| {
            score_sequence(
                SceneConfig::default(),
                f.iter().map(|(t, h)| (t.as_slice(), h.as_slice())),
            )
        };
        let (a, b) = (run(&one), run(&two));
        let m = SceneCounts::merged([&a, &b]).metrics();
        assert_eq!(m.counts.frames, 10);
        assert_eq!((m.counts.id_switches, m.counts.idtp), (0, 10));
        assert!(close(m.idf1, 1.0) && close(m.mota, 1.0));
        // MOTP pooled over pairs: (4·0.2 + 6·0.4) / 10; GOSPA mean over frames likewise.
        assert!(
            close(m.motp_m, 0.32) && close(m.gospa_mean_m, 0.32),
            "{m:?}"
        );
        // As one sequence the change of track is a switch, and IDF1 keeps only one identity.
        let mut both = one.clone();
        both.extend(two.iter().cloned());
        let m = run(&both).metrics();
        assert_eq!((m.counts.id_switches, m.counts.idtp), (1, 6));
    }

    #[test]
    fn settings_are_validated_at_once() {
        assert!(SceneConfig::default().validate().is_ok());
        let bad = SceneConfig {
            match_threshold_m: 0.0,
            gospa_cutoff_m: f64::NAN,
        };
        assert_eq!(bad.validate().map_err(|e| e.len()), Err(2));
    }

    use roadfuse_fusion::synthetic::SplitMix64 as Rng;

    /// Called with each assignment's (row, column) pairs.
    type Visit<'a> = &'a mut dyn FnMut(&[(usize, usize)]);

    /// Calls `visit` with every partial one-to-one assignment of an `n × m` problem whose pairs
    /// are allowed by `ok`.
    fn enumerate(n: usize, m: usize, ok: &dyn Fn(usize, usize) -> bool, visit: Visit<'_>) {
        fn go(
            i: usize,
            n: usize,
            m: usize,
            ok: &dyn Fn(usize, usize) -> bool,
            used: &mut Vec<bool>,
            cur: &mut Vec<(usize, usize)>,
            visit: Visit<'_>,
        ) {
            if i == n {
                visit(cur);
                return;
            }
            go(i + 1, n, m, ok, used, cur, visit);
            for j in 0..m {
                if !used[j] && ok(i, j) {
                    used[j] = true;
                    cur.push((i, j));
                    go(i + 1, n, m, ok, used, cur, visit);
                    cur.pop();
                    used[j] = false;
                }
            }
        }
        go(0, n, m, ok, &mut vec![false; m], &mut Vec::new(), visit);
    }

    #[test]
    fn per_frame_matching_equals_brute_force_on_random_small_frames() {
        let mut rng = Rng::new(15);
        let mut lsap = Lsap::default();
        let mut s = Scratch::default();
        let threshold = 2.0;
        let c = 2.0;
        for case in 0..3000 {
            let n = (rng.next_u64() % 6) as usize;
            let m = (rng.next_u64() % 6) as usize;
            // Positions on a small grid (ties happen) or continuous, within a few metres.
            let grid = case % 2 == 0;
            let pos = |rng: &mut Rng| {
                if grid {
                    ((rng.next_u64() % 5) as f64, (rng.next_u64() % 3) as f64)
                } else {
                    (rng.uniform() * 6.0, rng.uniform() * 4.0)
                }
            };
            let truth: Vec<TruthPoint> = (0..n)
                .map(|i| {
                    let (x, y) = pos(&mut rng);
                    o(i as u64, x, y)
                })
                .collect();
            let tracks: Vec<TrackPoint> = (0..m)
                .map(|j| {
                    let (x, y) = pos(&mut rng);
                    h(100 + j as u64, x, y)
                })
                .collect();
            // Some previous correspondences, some no longer valid (absent ids, out of range).
            let mut previous = Vec::new();
            for i in 0..n + 1 {
                if rng.uniform() < 0.4 {
                    previous.push((i as u64, 100 + rng.next_u64() % (m as u64 + 1)));
                }
            }
            previous.sort_unstable();
            previous.dedup_by_key(|p| p.0);
            let mut seen = Vec::new();
            previous.retain(|p| {
                let fresh = !seen.contains(&p.1);
                seen.push(p.1);
                fresh
            });
            s.dist.clear();
            for a in &truth {
                s.dist
                    .extend(tracks.iter().map(|b| (b.x_m - a.x_m).hypot(b.y_m - a.y_m)));
            }
            let d = |i: usize, j: usize| s.dist[i * m + j];
            // The kept pairs, by their definition.
            let kept: Vec<(usize, usize)> = previous
                .iter()
                .filter_map(|&(a, b)| {
                    let i = truth.iter().position(|t| t.id == a)?;
                    let j = tracks.iter().position(|t| t.id == b)?;
                    (d(i, j) <= threshold).then_some((i, j))
                })
                .collect();
            let dist = s.dist.clone();
            clear_frame(&mut lsap, &mut s, &previous, &truth, &tracks, threshold);
            let got = s.pairs.clone();
            for p in &kept {
                assert!(
                    got.contains(p),
                    "case {case}: kept pair {p:?} lost: {got:?}"
                );
            }
            let got_cost: f64 = got.iter().map(|&(i, j)| dist[i * m + j]).sum();
            // Brute force over the rest: most pairs, then least total distance.
            let free_i = |i: usize| kept.iter().all(|k| k.0 != i);
            let free_j = |j: usize| kept.iter().all(|k| k.1 != j);
            let mut best = (0usize, f64::INFINITY);
            enumerate(
                n,
                m,
                &|i, j| free_i(i) && free_j(j) && dist[i * m + j] <= threshold,
                &mut |p| {
                    let cost: f64 = p.iter().map(|&(i, j)| dist[i * m + j]).sum();
                    if p.len() > best.0 || (p.len() == best.0 && cost < best.1) {
                        best = (p.len(), cost);
                    }
                },
            );
            let kept_cost: f64 = kept.iter().map(|&(i, j)| dist[i * m + j]).sum();
            let best_cost = if best.0 == 0 { 0.0 } else { best.1 };
            assert_eq!(got.len(), kept.len() + best.0, "case {case}: pairs");
            assert!(
                (got_cost - kept_cost - best_cost).abs() < 1e-9,
                "case {case}: cost {got_cost} vs {}",
                kept_cost + best_cost
            );
            // Every pair within the threshold, no index twice.
            for (k, &(i, j)) in got.iter().enumerate() {
                assert!(dist[i * m + j] <= threshold);
                assert!(got[..k].iter().all(|p| p.0 != i && p.1 != j));
            }

            // GOSPA by enumeration of every assignment (pairs beyond c capped at c).
            s.dist = dist.clone();
            s.track_ignored = vec![false; m];
            let [loc, missed, false_] = gospa_frame(&mut lsap, &mut s, n, m, c);
            let mut brute = f64::INFINITY;
            enumerate(n, m, &|_, _| true, &mut |p| {
                let v: f64 = p
                    .iter()
                    .map(|&(i, j)| dist[i * m + j].min(c).powi(2))
                    .sum::<f64>()
                    + 0.5 * c * c * (n + m - 2 * p.len()) as f64;
                brute = brute.min(v);
            });
            assert!(
                (loc + missed + false_ - brute).abs() < 1e-9,
                "case {case}: GOSPA² {} vs {brute}",
                loc + missed + false_
            );
        }
    }
}
