//! The report's PNG figures besides the error clouds: RMSE against the LiDAR rate, and the
//! bird's-eye view of one segment.

use std::collections::BTreeMap;
use std::path::Path;

use roadfuse_data::manifest::SegmentKind;
use roadfuse_fusion::config::Method;
use roadfuse_plot::{BirdsEye, LineChart, Series};

use crate::ablate::RateRow;
use crate::{Experiment, Hooks, Job, Result, Variant, kind_name};
use roadfuse_eval::TrackPoint;

pub(super) fn rate_plot(rows: &[RateRow], out: &Path) -> Result<()> {
    let mut series: Vec<Series> = Vec::new();
    for r in rows {
        let name = format!("{} ({} tune)", r.method, r.tune);
        match series.iter_mut().find(|s| s.name == name) {
            Some(s) => s.points.push((r.rate_hz, r.rmse_m)),
            None => series.push(Series {
                name,
                points: vec![(r.rate_hz, r.rmse_m)],
            }),
        }
    }
    roadfuse_plot::line_chart(
        out.join("rmse_vs_rate.png"),
        &LineChart {
            title: "RMSE against LiDAR refresh rate".into(),
            x_label: "LiDAR rate [Hz]".into(),
            y_label: "segment-averaged RMSE [m]".into(),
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

/// Draws to `path` the bird's-eye view of run `run`'s depart segment (else its first): the
/// reference, the detections and the confirmed `tracks` (per step stamp, as a track log holds
/// them) near the reference, over the 30 s around the segment's middle; `what` names the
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
        },
    )?;
    Ok(true)
}
