//! Sticky track-to-reference matching (paper, "Track-to-Reference Matching").
//!
//! For each reference sample (the target's position interpolated at a step time), the matched
//! track is chosen as follows:
//! - while linked to a track id, that track is the match as long as it is present and within the
//!   gate, even if another track passes closer (sticky matching, no artificial switching);
//! - when the linked track is absent or outside the gate, the sample is unmatched and a miss is
//!   counted; once `reacquire_after` consecutive samples were missed, the link is released and
//!   the next sample may acquire the nearest track in the gate (paper: 10 samples, 1 s);
//! - without a link, the nearest confirmed track within the gate is acquired.
//!
//! The initial gate and the reacquisition gate are the same, `gate_m` (paper: 5.0 m).

use serde::{Deserialize, Serialize};

/// Evaluation settings (paper values by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Evaluation gate g_eval, m.
    pub gate_m: f64,
    /// Consecutive missed samples after which another track may be acquired.
    pub reacquire_after: u32,
    /// Motion-bin edges on the reference speed, m/s: stationary < edges[0] ≤ slow < edges[1] ≤
    /// moving.
    pub bin_edges_mps: [f64; 2],
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            gate_m: 5.0,
            reacquire_after: 10,
            bin_edges_mps: [0.3, 2.0],
        }
    }
}

impl EvalConfig {
    /// Every problem at once, as `key: message`.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut p = Vec::new();
        if !(self.gate_m.is_finite() && self.gate_m > 0.0) {
            p.push(format!("gate_m: must be > 0, got {}", self.gate_m));
        }
        let [a, b] = self.bin_edges_mps;
        if !(a.is_finite() && b.is_finite() && 0.0 <= a && a < b) {
            p.push(format!("bin_edges_mps: must be 0 <= a < b, got [{a}, {b}]"));
        }
        if p.is_empty() { Ok(()) } else { Err(p) }
    }

    /// Motion bin of a reference speed: 0 stationary, 1 slow, 2 moving.
    pub fn bin(&self, speed_mps: f64) -> usize {
        self.bin_edges_mps
            .iter()
            .filter(|e| speed_mps >= **e)
            .count()
    }
}

/// One confirmed track at a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    /// Track id.
    pub id: u64,
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
}

/// The reference at a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefSample {
    /// Step time, ns.
    pub t_ns: i64,
    /// Reference east, m.
    pub x_m: f64,
    /// Reference north, m.
    pub y_m: f64,
    /// Reference horizontal speed (from the GNSS velocity), m/s.
    pub speed_mps: f64,
}

/// The outcome of one reference sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Step time, ns.
    pub t_ns: i64,
    /// Motion bin of the reference speed.
    pub bin: usize,
    /// The matched track and its error (track − reference, m), if matched.
    pub track: Option<(u64, f64, f64)>,
}

/// Matches one segment's samples, given in time order, each with the confirmed tracks at its
/// step.
pub fn match_segment<'a>(
    cfg: &EvalConfig,
    samples: impl IntoIterator<Item = (RefSample, &'a [TrackPoint])>,
) -> Vec<Match> {
    let mut linked: Option<u64> = None;
    let mut misses = 0u32;
    let mut out = Vec::new();
    for (r, tracks) in samples {
        let dist = |t: &TrackPoint| (t.x_m - r.x_m).hypot(t.y_m - r.y_m);
        let err = |t: &TrackPoint| (t.id, t.x_m - r.x_m, t.y_m - r.y_m);
        let mut matched = None;
        if let Some(id) = linked {
            match tracks.iter().find(|t| t.id == id) {
                Some(t) if dist(t) <= cfg.gate_m => {
                    matched = Some(err(t));
                    misses = 0;
                }
                _ => {
                    misses += 1;
                    if misses > cfg.reacquire_after {
                        linked = None;
                    }
                }
            }
        }
        if linked.is_none() {
            // Nearest within the gate; ties by the lower id.
            let best = tracks
                .iter()
                .filter(|t| dist(t) <= cfg.gate_m)
                .min_by(|a, b| dist(a).total_cmp(&dist(b)).then(a.id.cmp(&b.id)));
            if let Some(t) = best {
                linked = Some(t.id);
                misses = 0;
                matched = Some(err(t));
            }
        }
        out.push(Match {
            t_ns: r.t_ns,
            bin: cfg.bin(r.speed_mps),
            track: matched,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(k: i64, x: f64) -> RefSample {
        RefSample {
            t_ns: k * 100_000_000,
            x_m: x,
            y_m: 0.0,
            speed_mps: 5.0,
        }
    }

    fn t(id: u64, x: f64, y: f64) -> TrackPoint {
        TrackPoint { id, x_m: x, y_m: y }
    }

    #[test]
    fn sticky_matching_keeps_its_id_when_another_track_passes_closer() {
        // Track 1 follows the reference 1.0 m to the north; track 2 passes through the
        // reference position exactly at samples 3..6.
        let tracks: Vec<Vec<TrackPoint>> = (0..10)
            .map(|k| {
                let mut v = vec![t(1, k as f64, 1.0)];
                if (3..6).contains(&k) {
                    v.push(t(2, k as f64, 0.0));
                }
                v
            })
            .collect();
        let m = match_segment(
            &EvalConfig::default(),
            (0..10).map(|k| (r(k, k as f64), tracks[k as usize].as_slice())),
        );
        assert!(m.iter().all(|s| s.track.map(|x| x.0) == Some(1)), "{m:?}");
        assert!(
            m.iter()
                .all(|s| s.track.is_some_and(|x| (x.2 - 1.0).abs() < 1e-12))
        );
    }

    #[test]
    fn reacquisition_only_after_exactly_ten_misses() {
        // Track 1 is matched at sample 0, then disappears; track 2 sits 0.5 m away from sample 1
        // on. Samples 1..=10 are the 10 misses (unmatched); sample 11 acquires track 2.
        let mut tracks: Vec<Vec<TrackPoint>> = vec![vec![t(1, 0.0, 0.0), t(2, 0.0, 3.0)]];
        for k in 1..15 {
            tracks.push(vec![t(2, k as f64, 0.5)]);
        }
        let m = match_segment(
            &EvalConfig::default(),
            (0..15).map(|k| (r(k, k as f64), tracks[k as usize].as_slice())),
        );
        assert_eq!(m[0].track.map(|x| x.0), Some(1));
        for (k, s) in m.iter().enumerate().take(11).skip(1) {
            assert!(s.track.is_none(), "sample {k} must be a miss");
        }
        for s in &m[11..] {
            assert_eq!(s.track.map(|x| x.0), Some(2));
        }
        // With reacquire_after = 3, sample 4 acquires.
        let cfg = EvalConfig {
            reacquire_after: 3,
            ..EvalConfig::default()
        };
        let m = match_segment(
            &cfg,
            (0..15).map(|k| (r(k, k as f64), tracks[k as usize].as_slice())),
        );
        assert!(m[3].track.is_none() && m[4].track.is_some());
    }

    #[test]
    fn the_linked_track_returning_within_the_window_is_kept() {
        // Track 1 (0.2 m off) is linked; it is missing at samples 2..7 while track 2 (0.4 m off)
        // stays in the gate. Those 5 samples are misses, not matches to track 2, and track 1 is
        // matched again when it returns.
        let tracks: Vec<Vec<TrackPoint>> = (0..12)
            .map(|k| {
                if (2..7).contains(&k) {
                    vec![t(2, k as f64, 0.4)]
                } else {
                    vec![t(1, k as f64, 0.2), t(2, k as f64, 0.4)]
                }
            })
            .collect();
        let m = match_segment(
            &EvalConfig::default(),
            (0..12).map(|k| (r(k, k as f64), tracks[k as usize].as_slice())),
        );
        let ids: Vec<Option<u64>> = m.iter().map(|s| s.track.map(|x| x.0)).collect();
        let mut want = vec![Some(1); 12];
        for w in &mut want[2..7] {
            *w = None;
        }
        assert_eq!(ids, want);
    }

    #[test]
    fn the_gate_is_inclusive_and_respected() {
        let at = |d: f64| vec![t(1, d, 0.0)];
        for (d, inside) in [(5.0, true), (5.0001, false), (0.0, true)] {
            let tr = at(d);
            let m = match_segment(&EvalConfig::default(), [(r(0, 0.0), tr.as_slice())]);
            assert_eq!(m[0].track.is_some(), inside, "distance {d}");
        }
        // A linked track that leaves the gate is a miss, not a match.
        let a = [t(1, 0.0, 0.0)];
        let b = [t(1, 6.0, 0.0)];
        let m = match_segment(
            &EvalConfig::default(),
            [(r(0, 0.0), &a[..]), (r(1, 0.0), &b[..])],
        );
        assert!(m[0].track.is_some() && m[1].track.is_none());
    }

    #[test]
    fn motion_bin_edges() {
        let c = EvalConfig::default();
        assert_eq!(c.bin(0.0), 0);
        assert_eq!(c.bin(0.2999), 0);
        assert_eq!(c.bin(0.3), 1);
        assert_eq!(c.bin(1.9999), 1);
        assert_eq!(c.bin(2.0), 2);
        assert_eq!(c.bin(15.0), 2);
        assert!(c.validate().is_ok());
        let bad = EvalConfig {
            gate_m: 0.0,
            bin_edges_mps: [2.0, 1.0],
            ..c
        };
        assert_eq!(bad.validate().map_err(|e| e.len()), Err(2));
    }
}
