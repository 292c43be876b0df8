//! [`birdseye`]: bird's-eye view of one road segment in a local ENU frame (metres, equal
//! aspect) — the reference trajectory as a thick line, detections per sensor as scatter markers
//! with a distinct colour and shape each, tracks as lines coloured by track id, and a legend.

use std::path::Path;

use plotters::style::Color;

use crate::axis::{self, Scale};
use crate::canvas::{Canvas, Pen, PlotOptions, render};
use crate::error::{Fail, PlotError};
use crate::frame::{self, AxisReq, FrameSpec};
use crate::legend::{self, Entry, LineKind};
use crate::style::{
    REFERENCE, REFERENCE_LINE, WHITE, series_color, series_marker, size, track_color,
};
use crate::text::{HAlign, VAlign};

/// A bird's-eye view of one segment; all coordinates are `(east, north)` in metres.
///
/// Non-finite coordinates are skipped (and counted in a note); a line is broken at a skipped
/// point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BirdsEye {
    /// Figure title (empty for none).
    pub title: String,
    /// Reference (ground-truth) trajectory, drawn as a thick grey line.
    pub reference: Vec<(f64, f64)>,
    /// `(sensor name, detections)` per sensor, e.g. `("radar", …)`, `("LiDAR", …)`.
    pub detections: Vec<(String, Vec<(f64, f64)>)>,
    /// `(track id, positions)` per track, drawn as lines coloured by id and labelled `#id`.
    /// Colours are given to the distinct ids in ascending order (a fixed palette, then evenly
    /// spread hues), so tracks of one figure never share a colour and never use the first two
    /// sensor colours; entries with the same id share a colour.
    pub tracks: Vec<(u64, Vec<(f64, f64)>)>,
}

/// Write `view` as a PNG of the default size (1000×800) to `path`.
pub fn birdseye(path: impl AsRef<Path>, view: &BirdsEye) -> Result<(), PlotError> {
    birdseye_with(path, view, &PlotOptions::default())
}

/// Write `view` as a PNG to `path` with the given size options.
pub fn birdseye_with(
    path: impl AsRef<Path>,
    view: &BirdsEye,
    options: &PlotOptions,
) -> Result<(), PlotError> {
    render(path.as_ref(), options, |cv| draw(cv, view))
}

/// Tracks listed one by one in the legend up to this many; beyond, one summary entry.
const MAX_LISTED_TRACKS: usize = 6;
/// Tracks labelled with `#id` at their end up to this many.
const MAX_LABELLED_TRACKS: usize = 60;

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

fn draw(cv: &Canvas<'_>, view: &BirdsEye) -> Result<(), Fail> {
    let lines = std::iter::once(&view.reference).chain(view.tracks.iter().map(|(_, t)| t));
    let everything = || {
        view.reference
            .iter()
            .chain(view.detections.iter().flat_map(|(_, d)| d))
            .chain(view.tracks.iter().flat_map(|(_, t)| t))
    };
    let skipped = everything().filter(|p| !finite(p)).count();
    let x_range = axis::padded(
        Scale::Linear,
        axis::extent(everything().filter(|p| finite(p)).map(|p| p.0)),
        0.04,
    );
    let y_range = axis::padded(
        Scale::Linear,
        axis::extent(everything().filter(|p| finite(p)).map(|p| p.1)),
        0.04,
    );
    let frame = frame::draw(
        cv,
        cv.full,
        &FrameSpec {
            title: &view.title,
            x: AxisReq {
                label: "east (m)",
                scale: Scale::Linear,
                range: x_range,
            },
            y: AxisReq {
                label: "north (m)",
                scale: Scale::Linear,
                range: y_range,
            },
            equal_aspect: true,
            text_scale: 1.0,
        },
    )?;

    let mut occupied = Vec::new();
    let mut entries = Vec::new();
    let draw_line = |pts: &[(f64, f64)], pen: &Pen, occupied: &mut Vec<(f64, f64)>| {
        for run in pts.split(|p| !finite(p)) {
            let px: Vec<(f64, f64)> = run.iter().map(|p| frame.to_px(*p)).collect();
            cv.polyline(&px, pen, &frame.plot)?;
            legend::densify(&px, cv.px(4.0), occupied);
        }
        Ok::<(), Fail>(())
    };

    // Reference underneath everything.
    if view.reference.iter().any(finite) {
        draw_line(
            &view.reference,
            &cv.pen(REFERENCE_LINE.to_rgba(), 5.0),
            &mut occupied,
        )?;
        entries.push(Entry {
            label: "reference".to_owned(),
            color: REFERENCE_LINE,
            line: Some(LineKind::Thick),
            marker: None,
        });
    }

    // Detections per sensor.
    for (i, (name, dets)) in view.detections.iter().enumerate() {
        let color = series_color(i);
        let marker = series_marker(i);
        let n = dets.iter().filter(|p| finite(p)).count();
        let (r, alpha) = match n {
            0..=300 => (3.5, 0.85),
            301..=3000 => (2.6, 0.6),
            _ => (1.8, 0.4),
        };
        let edge = (n <= 300).then(|| cv.pen(WHITE.to_rgba(), 0.6));
        for p in dets.iter().filter(|p| finite(p)) {
            let q = frame.to_px(*p);
            if frame.plot.contains(q) {
                cv.marker(q, marker, cv.px(r), color.mix(alpha), edge.as_ref())?;
                occupied.push(q);
            }
        }
        entries.push(Entry {
            label: if name.is_empty() {
                format!("sensor {}", i + 1)
            } else {
                name.clone()
            },
            color,
            line: None,
            marker: Some(marker),
        });
    }

    // Tracks on top, labelled at their last position.
    let mut ids: Vec<u64> = view.tracks.iter().map(|(id, _)| *id).collect();
    ids.sort_unstable();
    ids.dedup();
    let color_of = |id: u64| track_color(ids.binary_search(&id).unwrap_or(0));
    let label_font = cv.font(size::NOTE, true, REFERENCE);
    for (id, pts) in &view.tracks {
        let color = color_of(*id);
        draw_line(pts, &cv.pen(color.to_rgba(), 2.2), &mut occupied)?;
        if let Some(first) = pts.iter().find(|p| finite(p)) {
            let q = frame.to_px(*first);
            cv.marker(
                q,
                crate::style::Marker::Circle,
                cv.px(3.0),
                WHITE.to_rgba(),
                Some(&cv.pen(color.to_rgba(), 1.5)),
            )?;
        }
        if ids.len() <= MAX_LABELLED_TRACKS
            && let Some(last) = pts.iter().rev().find(|p| finite(p))
        {
            let q = frame.to_px(*last);
            let style = crate::text::TextStyle {
                color,
                ..label_font
            };
            cv.text(
                &format!("#{id}"),
                (q.0 + cv.px(4.0), q.1 - cv.px(3.0)),
                &style,
                HAlign::Left,
                VAlign::Bottom,
            )?;
        }
    }
    // Entries of one id (a track drawn in several stretches) are one track in the legend.
    match ids.len() {
        0 => {}
        n if n <= MAX_LISTED_TRACKS => {
            for id in &ids {
                entries.push(Entry {
                    label: format!("track #{id}"),
                    color: color_of(*id),
                    line: Some(LineKind::Solid),
                    marker: None,
                });
            }
        }
        n => {
            let color = view
                .tracks
                .first()
                .map(|(id, _)| color_of(*id))
                .unwrap_or(REFERENCE);
            entries.push(Entry {
                label: format!("{n} tracks (colour by id)"),
                color,
                line: Some(LineKind::Solid),
                marker: None,
            });
        }
    }

    if lines.clone().all(|l| !l.iter().any(finite))
        && view.detections.iter().all(|(_, d)| !d.iter().any(finite))
    {
        frame.center_note(cv, "no data")?;
    }
    frame.finish(cv)?;
    let mut notes = Vec::new();
    if skipped > 0 {
        notes.push(format!(
            "{skipped} non-finite point{} not shown",
            if skipped == 1 { "" } else { "s" }
        ));
    }
    let notes_box = frame.corner_notes(cv, &notes)?;
    legend::draw(cv, &frame, &entries, &occupied, notes_box)
}
