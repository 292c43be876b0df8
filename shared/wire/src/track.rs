//! `TrackFrame`: the tracker's output for one scheduler step.

use core::mem::{MaybeUninit, align_of, size_of};

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use crate::{SCHEMA_VERSION, WireError, detection::finite};

/// Capacity of one [`TrackFrame`]. A tracker holding more confirmed tracks publishes the first
/// `MAX_TRACKS` in id order and sets [`TrackFrameHeader::truncated`].
pub const MAX_TRACKS: usize = 256;

/// Lifecycle state of a track (paper, Methods, "Track Management").
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// Born from an unassigned detection; not yet confirmed.
    Tentative = 0,
    /// Reached the confirmation threshold; part of the output.
    Confirmed = 1,
}

impl TrackStatus {
    /// Decodes the wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Tentative),
            1 => Some(Self::Confirmed),
            _ => None,
        }
    }
}

/// One track's CTRV state `x = [px, py, v, ψ, ψ̇]` (m, m, m/s, rad, rad/s) and covariance.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
pub struct TrackState {
    /// Track id, unique for the lifetime of a tracker, starting at 1.
    pub id: u64,
    /// [`TrackStatus`] as `u32`.
    pub status: u32,
    /// Steps with at least one associated detection.
    pub hits: u32,
    /// Consecutive steps without an associated detection.
    pub misses: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// State vector.
    pub x: [f64; 5],
    /// Covariance upper triangle, row-major: P00 P01 P02 P03 P04 P11 P12 … P44.
    pub p_upper: [f64; 15],
}

const _: () = assert!(size_of::<TrackState>() == 184);
const _: () = assert!(align_of::<TrackState>() == 8);

/// Index into [`TrackState::p_upper`] of element (row, col), row ≤ col.
pub const fn upper_index(row: usize, col: usize) -> usize {
    let (r, c) = if row <= col { (row, col) } else { (col, row) };
    r * 5 - r * (r + 1) / 2 + c
}

impl TrackState {
    /// Element (row, col) of the full symmetric covariance.
    pub fn p(&self, row: usize, col: usize) -> f64 {
        self.p_upper[upper_index(row, col)]
    }

    /// Checks that state and covariance are finite and the status is known.
    pub fn validate(&self) -> Result<(), WireError> {
        const NAMES: [&str; 5] = ["x.px", "x.py", "x.v", "x.yaw", "x.yaw_rate"];
        for (name, v) in NAMES.iter().zip(self.x) {
            finite(name, v)?;
        }
        for v in self.p_upper {
            finite("p_upper", v)?;
        }
        if TrackStatus::from_u32(self.status).is_none() {
            return Err(WireError::OutOfRange {
                field: "status",
                value: f64::from(self.status),
                allowed: "0 (tentative) or 1 (confirmed)",
            });
        }
        Ok(())
    }
}

/// Header of a [`TrackFrame`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
pub struct TrackFrameHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Number of valid entries in `tracks`.
    pub count: u32,
    /// Scheduler step index k.
    pub step: u64,
    /// Step time t_k on the common time base, ns.
    pub stamp_ns: i64,
    /// CLOCK_MONOTONIC when the frame was sent, ns (for latency only).
    pub publish_mono_ns: i64,
    /// Newest `publish_mono_ns` of the detection frames that fed this step (end-to-end latency).
    pub newest_input_mono_ns: i64,
    /// 1 when more confirmed tracks existed than fit.
    pub truncated: u32,
    /// Revision of the step's output: 0 the first time step `k` is published, +1 each time
    /// a late frame folded into it (or into an earlier step) made the tracker re-run it. The
    /// frame with the highest revision of a step supersedes the others.
    pub revision: u32,
}

/// The confirmed tracks after one step.
#[repr(C)]
#[derive(Debug, Clone)]
#[cfg_attr(
    feature = "ipc",
    derive(ZeroCopySend),
    type_name("roadfuse.TrackFrame.v2")
)]
pub struct TrackFrame {
    /// Which step, how many.
    pub header: TrackFrameHeader,
    /// The first `header.count` entries are valid.
    pub tracks: [TrackState; MAX_TRACKS],
}

const _: () = assert!(size_of::<TrackFrameHeader>() == 48);
const _: () = assert!(size_of::<TrackFrame>() == 48 + 184 * MAX_TRACKS);

/// A track-frame validation failure, with the track index when one entry is at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{error}", index.map(|i| format!("track {i}: ")).unwrap_or_default())]
pub struct TrackFrameError {
    /// Index of the offending track, if the fault is in one.
    pub index: Option<usize>,
    /// What is wrong.
    pub error: WireError,
}

impl TrackFrame {
    /// Checks a received frame: schema version, count within capacity, `truncated` 0 or 1,
    /// every track valid (finite state and covariance, a known status).
    pub fn validate(&self) -> Result<(), TrackFrameError> {
        let h = &self.header;
        let header = |error| Err(TrackFrameError { index: None, error });
        if h.schema_version != SCHEMA_VERSION {
            return header(WireError::SchemaVersion {
                found: h.schema_version,
                expected: SCHEMA_VERSION,
            });
        }
        if h.count as usize > MAX_TRACKS {
            return header(WireError::CountOverCapacity {
                count: h.count,
                capacity: MAX_TRACKS,
            });
        }
        if h.truncated > 1 {
            return header(WireError::OutOfRange {
                field: "truncated",
                value: f64::from(h.truncated),
                allowed: "0 or 1",
            });
        }
        for (i, t) in self.tracks().iter().enumerate() {
            t.validate().map_err(|error| TrackFrameError {
                index: Some(i),
                error,
            })?;
        }
        Ok(())
    }

    /// Zero-fills a frame in place and starts it for `step` at `stamp_ns`.
    pub fn init_in_place(slot: &mut MaybeUninit<Self>, step: u64, stamp_ns: i64) -> &mut Self {
        // SAFETY: all fields are integers or floats; all-zero is a valid value for each.
        let frame = unsafe {
            slot.as_mut_ptr().write_bytes(0, 1);
            slot.assume_init_mut()
        };
        frame.header.schema_version = SCHEMA_VERSION;
        frame.header.step = step;
        frame.header.stamp_ns = stamp_ns;
        frame
    }

    /// A boxed empty frame (tests, in-process transport).
    pub fn boxed(step: u64, stamp_ns: i64) -> Box<Self> {
        let mut slot = Box::<Self>::new_uninit();
        Self::init_in_place(&mut slot, step, stamp_ns);
        // SAFETY: `init_in_place` initialised every byte.
        unsafe { slot.assume_init() }
    }

    /// Validates and appends one track; when full, sets `truncated` and returns [`WireError::Full`].
    pub fn push(&mut self, track: TrackState) -> Result<(), WireError> {
        let n = self.header.count as usize;
        if n >= MAX_TRACKS {
            self.header.truncated = 1;
            return Err(WireError::Full {
                capacity: MAX_TRACKS,
            });
        }
        track.validate()?;
        self.tracks[n] = track;
        self.header.count += 1;
        Ok(())
    }

    /// The valid tracks (count clamped to capacity).
    pub fn tracks(&self) -> &[TrackState] {
        &self.tracks[..(self.header.count as usize).min(MAX_TRACKS)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upper_index_enumerates_the_triangle_row_major() {
        let mut expected = 0;
        for r in 0..5 {
            for c in r..5 {
                assert_eq!(upper_index(r, c), expected);
                assert_eq!(upper_index(c, r), expected);
                expected += 1;
            }
        }
        assert_eq!(expected, 15);
    }

    /// A valid confirmed track.
    fn confirmed_track() -> TrackState {
        TrackState {
            id: 1,
            status: TrackStatus::Confirmed as u32,
            hits: 1,
            misses: 0,
            reserved: 0,
            x: [1.0, 2.0, 3.0, 0.5, 0.0],
            p_upper: [0.0; 15],
        }
    }

    #[test]
    fn a_track_frame_is_validated_header_first_then_each_track_by_index() {
        let mut f = TrackFrame::boxed(1, 0);
        let t = confirmed_track();
        f.push(t).expect("room");
        f.push(t).expect("room");
        assert_eq!(f.validate(), Ok(()));
        f.tracks[1].x[2] = f64::INFINITY;
        let e = f.validate().expect_err("non-finite speed");
        assert_eq!(e.index, Some(1));
        assert!(e.to_string().starts_with("track 1: "), "{e}");
        f.header.truncated = 2;
        assert_eq!(f.validate().expect_err("truncated").index, None);
        f.header.truncated = 0;
        f.header.schema_version += 1;
        assert!(matches!(
            f.validate(),
            Err(TrackFrameError {
                index: None,
                error: WireError::SchemaVersion { .. }
            })
        ));
    }

    #[test]
    fn track_frame_push_and_truncation() {
        let mut f = TrackFrame::boxed(3, 300);
        let t = confirmed_track();
        for _ in 0..MAX_TRACKS {
            f.push(t).expect("room");
        }
        assert_eq!(
            f.push(t),
            Err(WireError::Full {
                capacity: MAX_TRACKS
            })
        );
        assert_eq!(f.header.truncated, 1);
        assert_eq!(f.tracks().len(), MAX_TRACKS);
        let mut bad = t;
        bad.x[2] = f64::NAN;
        let mut g = TrackFrame::boxed(0, 0);
        assert!(matches!(
            g.push(bad),
            Err(WireError::NonFinite { field: "x.v", .. })
        ));
        bad.x[2] = 0.0;
        bad.status = 7;
        assert!(g.push(bad).is_err());
        assert_eq!(g.header.count, 0);
    }

    #[cfg(feature = "ipc")]
    #[test]
    fn type_name_is_versioned() {
        // SAFETY: reading the type name has no preconditions.
        assert_eq!(
            unsafe { <TrackFrame as ZeroCopySend>::type_name() },
            "roadfuse.TrackFrame.v2"
        );
    }
}
