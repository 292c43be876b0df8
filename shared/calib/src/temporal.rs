//! Temporal matching: where the radar saw its objects at a given LiDAR time under a candidate
//! clock offset Δt (paper, Methods, "Temporal and Spatial Calibration": "radar and LiDAR
//! detections were temporally matched within a fixed window").
//!
//! This module owns the radar side of a radar–LiDAR frame pair. For a LiDAR frame at `t_l`
//! (common time base) the radar time is `t_r = t_l − Δt` (θ's `t_cal = t_radar + Δt` solved for
//! `t_radar`). With scan `a` the last at or before `t_r` and `b` the next one:
//!
//! **`NearestExtrapolated` (default).** The nearer of `a` and `b` is used when it lies within
//! `window_ns` of `t_r`; each of its objects is moved to `t_r` with the velocity the radar
//! reports for it (unshifted when it reports none). With 10 Hz scans the move is at most 50 ms,
//! so the velocity noise hardly matters, Δt is resolved continuously, and every object carries
//! the noise of exactly one measurement whatever Δt is.
//!
//! **`Interpolated`.** If `b − a ≤ max_scan_gap_ns`, an object present in both (same radar
//! object id) is interpolated linearly to `t_r`; an object present only in the nearer scan is
//! used under the window rule, extrapolated as above (taking both scans' single objects would
//! double the clutter, which has a new id every scan, around mid-interval). A recording gap
//! falls back to the nearer scan. Measured on the simulator, interpolation averages two noisy
//! positions near mid-interval but none at a scan, so the objective dips every 100 ms of Δt
//! (local minima at ±100 ms nearly as deep as the true one) and the estimate is pulled toward
//! a mid-interval phase; this is why it is not the default.
//!
//! Each position is then moved `radar_face_offset_m` along the object's face-to-centre
//! direction and calibrated with θ: `p_cal = Rot(ψ)·p + (Δx, Δy)`.

use crate::data::{NO_LINK, RadarPoint, RunData, Scan};
use crate::options::TemporalMatching;

/// θ-dependent constants of one objective evaluation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placement {
    /// Δt, ns.
    pub dt_ns: i64,
    /// cos ψ.
    pub cos: f64,
    /// sin ψ.
    pub sin: f64,
    /// Δx, m.
    pub dx_m: f64,
    /// Δy, m.
    pub dy_m: f64,
    /// Face-to-centre offset, m.
    pub face_offset_m: f64,
    /// Single-scan window, ns.
    pub window_ns: i64,
    /// Largest interpolated scan gap, ns.
    pub max_scan_gap_ns: i64,
    /// How the radar is brought to the LiDAR time.
    pub mode: TemporalMatching,
}

impl Placement {
    fn place(&self, x: f64, y: f64, dir: [f64; 2], out: &mut Vec<[f64; 2]>) {
        let px = x + self.face_offset_m * dir[0];
        let py = y + self.face_offset_m * dir[1];
        out.push([
            self.cos * px - self.sin * py + self.dx_m,
            self.sin * px + self.cos * py + self.dy_m,
        ]);
    }

    /// An object of a single scan, extrapolated from `scan_t_ns` to `t_r_ns`.
    fn single(&self, p: &RadarPoint, scan_t_ns: i64, t_r_ns: i64, out: &mut Vec<[f64; 2]>) {
        let dt_s = (t_r_ns - scan_t_ns) as f64 * 1e-9;
        self.place(
            p.x_m + p.vx_mps * dt_s,
            p.y_m + p.vy_mps * dt_s,
            p.face_dir,
            out,
        );
    }
}

/// Appends to `out` the calibrated radar positions matched to a LiDAR frame at `t_lidar_ns`.
pub(crate) fn radar_at(run: &RunData, t_lidar_ns: i64, pl: &Placement, out: &mut Vec<[f64; 2]>) {
    let t_r = t_lidar_ns.saturating_sub(pl.dt_ns);
    let k = run.scans.partition_point(|s| s.t_ns <= t_r);
    let a = k.checked_sub(1).and_then(|i| run.scans.get(i));
    let b = run.scans.get(k);
    let within = |s: &Scan| (s.t_ns - t_r).abs() <= pl.window_ns;
    match (pl.mode, a, b) {
        (TemporalMatching::Interpolated, Some(a), Some(b))
            if b.t_ns - a.t_ns <= pl.max_scan_gap_ns =>
        {
            let s = (t_r - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
            // Objects of a single scan come from the nearer one only, so that how many are used
            // does not depend on where t_r falls between the scans.
            let a_nearer = t_r - a.t_ns <= b.t_ns - t_r;
            let a_single = a_nearer && within(a);
            let b_single = !a_nearer && within(b);
            for p in &run.points[a.start..a.end] {
                if p.next != NO_LINK {
                    let Some(q) = run.points.get(p.next as usize) else {
                        continue;
                    };
                    let lerp = |u: f64, v: f64| u + s * (v - u);
                    let dir = [
                        lerp(p.face_dir[0], q.face_dir[0]),
                        lerp(p.face_dir[1], q.face_dir[1]),
                    ];
                    pl.place(lerp(p.x_m, q.x_m), lerp(p.y_m, q.y_m), dir, out);
                } else if a_single {
                    pl.single(p, a.t_ns, t_r, out);
                }
            }
            if b_single {
                for q in &run.points[b.start..b.end] {
                    if !q.has_prev {
                        pl.single(q, b.t_ns, t_r, out);
                    }
                }
            }
        }
        (_, a, b) => {
            // The nearer scan alone, within the window, every object moved to t_r with its
            // reported velocity.
            let nearest = [a, b]
                .into_iter()
                .flatten()
                .min_by_key(|s| (s.t_ns - t_r).unsigned_abs());
            if let Some(s) = nearest.filter(|s| within(s)) {
                for p in &run.points[s.start..s.end] {
                    pl.single(p, s.t_ns, t_r, out);
                }
            }
        }
    }
}
