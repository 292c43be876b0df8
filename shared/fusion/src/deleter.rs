//! The deleter: a track's lifecycle counters and the rules on them (paper, Methods, "Track
//! Management"). Every prediction counts a miss; a step with an associated detection counts a
//! hit and resets the misses; a tentative track is confirmed once its hits reach
//! `confirm_hits` (paper: 1, "confirmed immediately after a valid measurement"); a track whose
//! consecutive misses exceed `max_misses` is deleted (paper: more than 50, about 5 s).

use roadfuse_wire::TrackStatus;

use crate::config::Limits;
use crate::track::Track;

/// Confirmation and deletion thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Deleter {
    /// Hits at which a tentative track is confirmed.
    pub confirm_hits: u32,
    /// A track is deleted once its consecutive misses exceed this.
    pub max_misses: u32,
}

impl Deleter {
    /// The thresholds of `limits`.
    pub fn new(limits: &Limits) -> Self {
        Self {
            confirm_hits: limits.confirm_hits,
            max_misses: limits.max_misses,
        }
    }

    /// A prediction without (yet) an observation: one more miss.
    #[inline]
    pub fn missed(&self, t: &mut Track) {
        t.misses = t.misses.saturating_add(1);
    }

    /// The track was updated this step (or born in it): one more hit, no misses, and confirmed
    /// once it has enough hits.
    #[inline]
    pub fn hit(&self, t: &mut Track) {
        t.hits = t.hits.saturating_add(1);
        t.misses = 0;
        if t.hits >= self.confirm_hits {
            t.status = TrackStatus::Confirmed;
        }
    }

    /// Whether the track is to be deleted.
    #[inline]
    pub fn expired(&self, t: &Track) -> bool {
        t.misses > self.max_misses
    }

    /// Deletes the expired tracks, keeping the order of the others; returns how many went.
    pub fn sweep(&self, tracks: &mut Vec<Track>) -> usize {
        let before = tracks.len();
        tracks.retain(|t| !self.expired(t));
        before - tracks.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ekf::Estimate;
    use crate::motion::{Mat5, State};

    fn track(id: u64, hits: u32, misses: u32) -> Track {
        Track {
            id,
            status: TrackStatus::Tentative,
            hits,
            misses,
            estimate: Estimate {
                x: State::zeros(),
                p: Mat5::identity(),
            },
            born_sensor: 1,
            born_ns: 0,
            estimate_ns: 0,
            modes: None,
        }
    }

    #[test]
    fn confirmation_after_confirm_hits_and_deletion_after_max_misses() {
        let d = Deleter {
            confirm_hits: 3,
            max_misses: 2,
        };
        let mut t = track(1, 0, 0);
        for k in 1..=3 {
            d.missed(&mut t);
            assert_eq!(t.misses, 1);
            d.hit(&mut t);
            assert_eq!((t.hits, t.misses), (k, 0));
            let want = if k >= 3 {
                TrackStatus::Confirmed
            } else {
                TrackStatus::Tentative
            };
            assert_eq!(t.status, want, "after {k} hits");
        }
        // Two misses are kept, the third deletes.
        let mut tracks = vec![
            track(1, 1, 2),
            track(2, 1, 3),
            track(3, 4, 0),
            track(4, 1, 9),
        ];
        assert_eq!(d.sweep(&mut tracks), 2);
        let ids: Vec<_> = tracks.iter().map(|t| t.id).collect();
        assert_eq!(ids, [1, 3], "order kept");
        let mut u = track(5, u32::MAX, u32::MAX);
        d.missed(&mut u);
        d.hit(&mut u);
        assert_eq!((u.hits, u.misses), (u32::MAX, 0), "counters saturate");
    }

    #[test]
    fn paper_limits() {
        let d = Deleter::new(&Limits::default());
        assert_eq!((d.confirm_hits, d.max_misses), (1, 50));
        assert!(!d.expired(&track(1, 1, 50)) && d.expired(&track(1, 1, 51)));
    }
}
