//! The report's figures besides the error clouds (each a PNG with an SVG next to it): RMSE
//! against the LiDAR rate with the per-segment spread as error bars, and the bird's-eye view of
//! one segment with the track matched to the reference highlighted.

use std::collections::BTreeMap;
use std::path::Path;

use roadfuse_data::manifest::SegmentKind;
use roadfuse_fusion::config::Method;
use roadfuse_plot::{BirdsEye, LineChart, Series};

use crate::ablate::RateRow;
use crate::{Experiment, Hooks, Job, Result, Variant, kind_name};
use roadfuse_eval::TrackPoint;

/// RMSE against the LiDAR rate, one line per method and tune, ±1 standard deviation of the
/// per-segment RMSE as error bars.
pub(super) fn rate_plot(rows: &[RateRow], out: &Path) -> Result<()> {
    let mut series: Vec<Series> = Vec::new();
    for r in rows {
        let name = format!("{} ({} tune)", r.method, r.tune);
        match series.iter_mut().find(|s| s.name == name) {
            Some(s) => {
                s.points.push((r.rate_hz, r.rmse_m));
                s.errors.push(r.rmse_sd_m);
            }
            None => series.push(Series {
                name,
                points: vec![(r.rate_hz, r.rmse_m)],
                errors: vec![r.rmse_sd_m],
            }),
        }
    }
    roadfuse_plot::line_chart(
        out.join("rmse_vs_rate.png"),
        &LineChart {
            title: "RMSE against LiDAR refresh rate".into(),
            x_label: "LiDAR rate [Hz]".into(),
            y_label: "segment-averaged RMSE [m] (bars: ±1 SD over segments)".into(),
            log_x: true,
            log_y: false,
            series,
        },
    )?;
    Ok(())
}

/// The bird's-eye view of run `run`'s depart segment with AEKF.
pub(super) fn birdseye(
    exp: &Experiment,
    run: usize,
    tune: &str,
    out: &Path,
    hooks: &Hooks<'_>,
) -> Result<()> {
    let job = Job {
        run,
        cfg: exp.config(Method::Aekf, tune)?,
        variant: Variant::default(),
    };
    let o = exp.run_job(&job, true, hooks.stop)?;
    let Some(tracks) = &o.tracks else {
        return Ok(());
    };
    birdseye_of(
        exp,
        run,
        tracks,
        &format!("AEKF ({tune} tune)"),
        &out.join("birdseye.png"),
    )?;
    Ok(())
}

/// Draws to `path` (a PNG, with an SVG next to it) the bird's-eye view of run `run`'s depart
/// segment (else its first): the reference, the detections and the confirmed `tracks` (per
/// step stamp, as a track log holds them) near the reference, over the 30 s around the
/// segment's middle, with the target's track ([`matched_track`]) highlighted; `what` names the
/// tracks in the title. `false` when the run has no segment (nothing drawn).
pub fn birdseye_of(
    exp: &Experiment,
    run: usize,
    tracks: &BTreeMap<i64, Vec<TrackPoint>>,
    what: &str,
    path: &Path,
) -> Result<bool> {
    let data = &exp.runs[run];
    let Some(seg) = data
        .segments
        .iter()
        .find(|s| s.kind == SegmentKind::Depart)
        .or(data.segments.first())
        .copied()
    else {
        return Ok(false);
    };
    // The 30 s in the middle of the segment, and only what lies within 12 m of the reference at
    // its time: the target's neighbourhood stays legible.
    let mid = seg.start_ns + (seg.end_ns - seg.start_ns) / 2;
    let (t0, t1) = (
        (mid - 15_000_000_000).max(seg.start_ns),
        (mid + 15_000_000_000).min(seg.end_ns),
    );
    let inside = |t: i64| (t0..=t1).contains(&t);
    const NEAR_M: f64 = 12.0;
    let near_ref = |t: i64, x: f64, y: f64| {
        roadfuse_data::convert::reference_at(&data.reference, t, 100_000_000)
            .is_some_and(|(rx, ry)| (x - rx).hypot(y - ry) < NEAR_M)
    };
    let reference: Vec<(f64, f64)> = data
        .reference
        .iter()
        .filter(|r| inside(r.0))
        .map(|r| (r.1, r.2))
        .collect();
    let near = |frames: &[roadfuse_data::convert::SensorFrame]| -> Vec<(f64, f64)> {
        frames
            .iter()
            .filter(|f| inside(f.stamp_ns))
            .flat_map(|f| {
                f.detections
                    .iter()
                    .filter(|d| near_ref(f.stamp_ns, d.x_m, d.y_m))
                    .map(|d| (d.x_m, d.y_m))
            })
            .collect()
    };
    // Per track: its points near the reference, as one line per stretch of consecutive steps
    // (the plot gives one id one colour), so no segment is drawn across a gap.
    let step_ns = roadfuse_runtime::scheduler::SchedulerConfig::default().step_ns;
    let mut lines: Vec<(u64, Vec<(f64, f64)>)> = Vec::new();
    let mut open: std::collections::BTreeMap<u64, (i64, usize)> = Default::default();
    for (&t, pts) in tracks.range(t0..=t1) {
        for p in pts.iter().filter(|p| near_ref(t, p.x_m, p.y_m)) {
            let line = match open.get(&p.id) {
                Some(&(last, k)) if t - last <= step_ns => k,
                _ => {
                    lines.push((p.id, Vec::new()));
                    lines.len() - 1
                }
            };
            open.insert(p.id, (t, line));
            lines[line].1.push((p.x_m, p.y_m));
        }
    }
    let reference_at =
        |t: i64| roadfuse_data::convert::reference_at(&data.reference, t, 100_000_000);
    let highlight = matched_track(tracks.range(t0..=t1), reference_at, exp.eval.gate_m);
    roadfuse_plot::birdseye(
        path,
        &BirdsEye {
            title: format!(
                "{} {} segment, 30 s around its middle, {what}",
                data.name,
                kind_name(seg.kind)
            ),
            reference,
            detections: data
                .streams
                .iter()
                .map(|s| (s.sensor.name.clone(), near(&s.frames)))
                .collect(),
            tracks: lines,
            highlight,
        },
    )?;
    Ok(true)
}

/// The target's track over `steps` (stamp, confirmed tracks): the id that is the nearest track
/// within `gate_m` of the reference (`reference_at` the stamp) at the most steps; ties go to
/// the smaller id. `None` when no track ever comes within the gate.
pub(super) fn matched_track<'a>(
    steps: impl IntoIterator<Item = (&'a i64, &'a Vec<TrackPoint>)>,
    reference_at: impl Fn(i64) -> Option<(f64, f64)>,
    gate_m: f64,
) -> Option<u64> {
    let mut wins: BTreeMap<u64, usize> = BTreeMap::new();
    for (&t, pts) in steps {
        let Some((rx, ry)) = reference_at(t) else {
            continue;
        };
        let nearest = pts
            .iter()
            .map(|p| (p.id, (p.x_m - rx).hypot(p.y_m - ry)))
            .filter(|(_, d)| *d <= gate_m)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        if let Some((id, _)) = nearest {
            *wins.entry(id).or_default() += 1;
        }
    }
    // Most steps first; among equals the smallest id (the map iterates ids ascending).
    wins.into_iter()
        .fold(None, |best: Option<(u64, usize)>, (id, n)| match best {
            Some((_, m)) if m >= n => best,
            _ => Some((id, n)),
        })
        .map(|(id, _)| id)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(id: u64, x: f64) -> TrackPoint {
        TrackPoint {
            id,
            x_m: x,
            y_m: 0.0,
        }
    }

    #[test]
    fn the_matched_track_is_nearest_within_the_gate_most_often() {
        // Reference at x = 0 throughout. Track 7 is nearest at three steps, track 3 at two
        // (once while 7 is absent), track 9 is always too far, NaN never wins.
        let steps: BTreeMap<i64, Vec<TrackPoint>> = [
            (0, vec![at(7, 0.5), at(3, 1.0), at(9, 8.0)]),
            (1, vec![at(7, 0.2), at(3, 2.0)]),
            (2, vec![at(3, 0.1), at(7, 0.4)]),
            (3, vec![at(3, 1.5), at(9, 6.0)]),
            (4, vec![at(7, -0.3), at(9, f64::NAN)]),
        ]
        .into_iter()
        .collect();
        let reference = |_t: i64| Some((0.0, 0.0));
        assert_eq!(matched_track(&steps, reference, 5.0), Some(7));
        // A tighter gate leaves track 7 only two steps (0.2, -0.3; 0.5 and 0.4 fall out) and
        // track 3 one (0.1): still 7.
        assert_eq!(matched_track(&steps, reference, 0.35), Some(7));
        // Nothing within the gate, or no reference: no highlight.
        assert_eq!(matched_track(&steps, reference, 0.05), None);
        assert_eq!(matched_track(&steps, |_| None, 5.0), None);
        // A tie goes to the smaller id.
        let tie: BTreeMap<i64, Vec<TrackPoint>> = [(0, vec![at(5, 0.1)]), (1, vec![at(2, 0.1)])]
            .into_iter()
            .collect();
        assert_eq!(matched_track(&tie, reference, 5.0), Some(2));
    }
}
