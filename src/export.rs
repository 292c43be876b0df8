//! `roadfuse export`: a recording (`roadfuse record`, `run --record`) written back as a dataset
//! in the documented format. This file parses the options and prints the summary; the export
//! itself is `roadfuse_record::export`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use roadfuse_data::geodesy::Geodetic;
use roadfuse_record::export::{DEFAULT_LIDAR, ExportOptions, ExportSummary, export as run_export};

/// The options of `roadfuse export`.
#[derive(clap::Args, Debug, Clone)]
pub struct ExportArgs {
    /// The recording's first file (`F.mcap`; its rotation files `F.1.mcap`, … are read too).
    #[arg(long)]
    pub mcap: PathBuf,
    /// The dataset folder to write (created; an existing one must be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// The run's name (default: the recording's file stem).
    #[arg(long)]
    pub run: Option<String>,
    /// The recorded sensor that is the CV LiDAR; every other sensor is exported as a radar.
    #[arg(long, default_value = DEFAULT_LIDAR)]
    pub lidar: String,
    /// The site origin `LAT,LON[,ALT]` (degrees, degrees, ellipsoidal m; default ALT 0), for a
    /// recording without one in its metadata (it takes precedence over the recording's).
    #[arg(long, value_name = "LAT,LON[,ALT]", value_parser = parse_origin)]
    pub origin: Option<Origin>,
}

/// A site origin given on the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin(Geodetic);

/// `LAT,LON[,ALT]`: finite, latitude in [-90, 90], longitude in [-180, 180].
fn parse_origin(text: &str) -> Result<Origin, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if !(2..=3).contains(&parts.len()) {
        return Err(format!("expected LAT,LON or LAT,LON,ALT, got {text:?}"));
    }
    let number = |i: usize, what: &str| -> Result<f64, String> {
        match parts.get(i).map(|p| p.parse::<f64>()) {
            None => Ok(0.0),
            Some(Ok(v)) if v.is_finite() => Ok(v),
            Some(_) => Err(format!("{what} {:?} is not a finite number", parts[i])),
        }
    };
    let (lat_deg, lon_deg, alt_m) = (
        number(0, "latitude")?,
        number(1, "longitude")?,
        number(2, "height")?,
    );
    if !(-90.0..=90.0).contains(&lat_deg) {
        return Err(format!("latitude {lat_deg} is outside [-90, 90]"));
    }
    if !(-180.0..=180.0).contains(&lon_deg) {
        return Err(format!("longitude {lon_deg} is outside [-180, 180]"));
    }
    Ok(Origin(Geodetic {
        lat_deg,
        lon_deg,
        alt_m,
    }))
}

/// Runs `roadfuse export`.
pub fn export(args: &ExportArgs) -> Result<()> {
    if !args.mcap.is_file() {
        bail!("{}: no such recording file", args.mcap.display());
    }
    let opts = ExportOptions {
        recording: args.mcap.clone(),
        out: args.out.clone(),
        run: args.run.clone(),
        lidar: Some(args.lidar.clone()).filter(|l| l != DEFAULT_LIDAR),
        origin: args.origin.map(|o| o.0),
    };
    let summary = run_export(&opts).with_context(|| {
        format!(
            "exporting {} to {}",
            args.mcap.display(),
            args.out.display()
        )
    })?;
    print_summary(&summary);
    Ok(())
}

fn print_summary(s: &ExportSummary) {
    println!(
        "dataset written to {} (run {}, split evaluation)",
        s.out.display(),
        s.run
    );
    for r in &s.radars {
        println!(
            "  radar {}: {} frames, {} detections ({})",
            r.sensor, r.frames, r.rows, r.file
        );
    }
    match &s.lidar {
        Some(l) => println!(
            "  LiDAR {}: {} frames, {} detections ({})",
            l.sensor, l.frames, l.rows, l.file
        ),
        None => println!("  LiDAR: none"),
    }
    println!("  CV poses: {} (stationary at the site origin)", s.cv_poses);
    println!("  reference: {} samples", s.reference_points);
    println!(
        "  segments: {} (from the {}){}",
        s.segments.len(),
        s.segments_from,
        if s.origin_given {
            "; site origin from --origin"
        } else {
            ""
        }
    );
    println!(
        "  arrivals: recorder clock {:+.3} s on the common time base",
        s.arrival_offset_ns as f64 * 1e-9
    );
    for n in &s.notes {
        println!("  note: {n}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins_parse_with_an_optional_height_and_bad_ones_say_why() {
        let o = parse_origin("61.5, 23.75").expect("valid");
        assert_eq!((o.0.lat_deg, o.0.lon_deg, o.0.alt_m), (61.5, 23.75, 0.0));
        assert_eq!(parse_origin("1,2,3.5").expect("valid").0.alt_m, 3.5);
        for (bad, says) in [
            ("61.5", "LAT,LON"),
            ("1,2,3,4", "LAT,LON"),
            ("north,2", "latitude"),
            ("1,inf", "longitude"),
            ("91,0", "outside"),
            ("0,181", "outside"),
            ("0,0,nan", "height"),
        ] {
            let e = parse_origin(bad).expect_err(bad);
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
