//! `roadfuse-view`: the live viewer (issue 17.1). It subscribes over iceoryx2 to every
//! configured sensor's detections and to the tracks service, and serves what it reads over the
//! Foxglove WebSocket protocol with the `foxglove` SDK, so that the Foxglove app shows a unit
//! live. `roadfuse view` and the `view` process binary both call [`run`].
//!
//! Modules: [`convert`] holds the pure frame → message conversions, [`check`] the validation
//! of received frames, [`reference`] the dataset reference of a replayed run, [`live`] the
//! server, the drain loop and the counters. It never slows the pipeline: see [`live`].
//!
//! # What a Foxglove user sees
//!
//! Connect the Foxglove app (Open connection → Foxglove WebSocket) to `ws://HOST:PORT`
//! (default `ws://127.0.0.1:8765`; `--host 0.0.0.0` to reach it from another machine; the
//! server's subprotocol is the SDK's `foxglove.sdk.v1`). The channels:
//!
//! | topic | schema (encoding) | what it holds |
//! |---|---|---|
//! | `/detections/<sensor>` | `foxglove.SceneUpdate` (protobuf) | one per sensor of `sensors.toml`: each detection frame as one entity per detection (`<sensor>/<index>`): a 1 m sphere at `x_m, y_m`, an arrow along the reported heading when the sensor reports motion (its length the distance covered in 1 s, at least 1 m), the 2σ covariance ellipse when the detection carries one; metadata `sensor`, `object_id`, `confidence`. Each update replaces the sensor's previous scene; heartbeats keep it |
//! | `/tracks` | `foxglove.SceneUpdate` (protobuf) | one entity per track (id = track id): a 4.5 × 1.8 × 1.5 m box at the position turned to the heading ψ, a white arrow of the speed (distance covered in 1 s), the 2σ ellipse of the position covariance (P's top-left 2×2) as a closed line strip, a label `#<id> <status>` (`tentative`, `confirmed`, or `coasting`: confirmed but without a detection this step); colours red, yellow, grey by status |
//! | `/tracks/state` | `roadfuse.TrackFrameState` (JSON, jsonschema) | per track frame: `step`, `stamp_ns`, `revision`, `truncated`, and per track `id`, `status`, `hits`, `misses`, `x` = `[px_m, py_m, v_mps, psi_rad, psi_dot_radps]` exactly as published (f64, shortest round-trip form) and `ellipse_2sigma` = `[a_m, b_m, angle_rad]`; with `--dataset --run` also `reference` = `{east_m, north_m}` at `stamp_ns` |
//! | `/reference` | `foxglove.SceneUpdate` (protobuf) | with `--dataset --run` only: the target vehicle's reference (its GNSS fixes in the site frame, interpolated at each track frame's stamp) as a green 2 m sphere labelled `reference`, and the connected vehicle (from the run's CV GNSS/INS) as a blue box labelled `CV` |
//! | `/health` | `roadfuse.ViewHealth` (JSON, jsonschema) | every `--health-interval-s` (1 s): `viewer` (per input `received`, `invalid`, `heartbeats`, `missed` (gaps in the frames' sequence or step: what the tap or the tracks service replaced while the viewer was behind), `sent`; `replays`, `clients`) and, with `--status FILE`, `tracker` = the tracker's status file (`steps`, `confirmed_tracks`, `update_p99_us`, per sensor `rate_hz`, `accepted`, `late`, …) or `tracker_error` |
//! | `/tf` | `foxglove.FrameTransforms` (protobuf) | the fixed sensors' poses from `sensors.toml` (`coverage` position and boresight; a radar without one at the origin): `site` → `sensor/<name>`; a sensor on the CV (`frame = "body"`, `pose_source = "cv_gnss"`) gets the CV's pose at each track frame when replaying a dataset run, and none otherwise |
//!
//! Every entity is in the frame `site`: the site ENU frame, x east, y north, metres from the
//! site origin (the radar). Message log times are the frames' sample times (`stamp_ns` on the
//! common time base; the sensor poses at 0, `/health` at the newest sample time seen). A
//! client that subscribes gets the latest frame of the channel at once.
//!
//! Panels: **3D** with display frame `site`, showing `/tracks`, `/detections/*`, `/reference`
//! and `/tf`; **Raw Messages** on `/tracks/state` for the exact state values; **Plot** on
//! `/tracks/state.tracks[:].x[2]` (speeds), `/health.tracker.sensors[0].late` or
//! `/health.viewer.tracks.received`.
//!
//! Frames that fail validation ([`check`]) are counted (`invalid`) and never shown. At exit
//! (SIGINT/SIGTERM) the viewer prints its counters ([`Report`]).

pub mod check;
pub mod convert;
pub mod live;
pub mod reference;

use std::path::PathBuf;

pub use live::{InputCounters, Report, serve};

/// The viewer's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Address the WebSocket server listens on (`0.0.0.0`: every interface).
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// TCP port of the WebSocket server (0: a free port, see --port-file).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Write the bound port to this file once the server listens (for tests and tools).
    #[arg(long, value_name = "FILE")]
    pub port_file: Option<PathBuf>,
    /// A tracker status file (`status_<run>.json`) to publish on /health, read every
    /// --health-interval-s.
    #[arg(long, value_name = "FILE")]
    pub status: Option<PathBuf>,
    /// Dataset folder of the run being replayed: publish the target's reference on /reference.
    #[arg(long, value_name = "DIR", requires = "run")]
    pub dataset: Option<PathBuf>,
    /// With --dataset: the run being replayed.
    #[arg(long, value_name = "NAME", requires = "dataset")]
    pub run: Option<String>,
    /// Period of /health (and of reading --status), s.
    #[arg(long, default_value_t = 1.0)]
    pub health_interval_s: f64,
    /// Messages queued per client before the oldest are dropped (a slow client loses its own
    /// oldest messages; nothing else waits for it).
    #[arg(long, default_value_t = 1024)]
    pub backlog: usize,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: roadfuse_pipeline::process::ProcessArgs,
}

/// Every problem of a viewer's options.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{} invalid option{}:\n  - {}", .0.len(), if .0.len() == 1 { "" } else { "s" }, .0.join("\n  - "))]
pub struct ArgsError(pub Vec<String>);

/// Bounds of `--health-interval-s`, s.
pub const HEALTH_INTERVAL_S: (f64, f64) = (0.05, 3600.0);
/// Bounds of `--backlog`, messages.
pub const BACKLOG: (usize, usize) = (1, 1 << 20);

impl Args {
    /// Checks every option and lists every problem at once, each naming its flag.
    pub fn check(&self) -> Result<(), ArgsError> {
        let mut problems = Vec::new();
        if self.host.trim().is_empty() || self.host.chars().any(|c| c.is_whitespace()) {
            problems.push(format!(
                "--host {:?}: give an address or host name without spaces",
                self.host
            ));
        }
        let h = self.health_interval_s;
        if !h.is_finite() || h < HEALTH_INTERVAL_S.0 || h > HEALTH_INTERVAL_S.1 {
            problems.push(format!(
                "--health-interval-s {h}: must be finite, in [{}, {}]",
                HEALTH_INTERVAL_S.0, HEALTH_INTERVAL_S.1
            ));
        }
        if !(BACKLOG.0..=BACKLOG.1).contains(&self.backlog) {
            problems.push(format!(
                "--backlog {}: must be in [{}, {}]",
                self.backlog, BACKLOG.0, BACKLOG.1
            ));
        }
        if let Some(p) = &self.port_file {
            let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
            if p.as_os_str().is_empty() || p.is_dir() {
                problems.push(format!("--port-file {:?}: not a file path", p.display()));
            } else if let Some(d) = parent
                && !d.is_dir()
            {
                problems.push(format!(
                    "--port-file {}: its folder {} does not exist",
                    p.display(),
                    d.display()
                ));
            }
        }
        if let Some(p) = &self.status
            && (p.as_os_str().is_empty() || p.is_dir())
        {
            problems.push(format!("--status {:?}: not a file path", p.display()));
        }
        if let Some(d) = &self.dataset
            && !d.is_dir()
        {
            problems.push(format!("--dataset {}: not a folder", d.display()));
        }
        if let Some(r) = &self.run
            && r.trim().is_empty()
        {
            problems.push("--run: empty run name".to_owned());
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ArgsError(problems))
        }
    }
}

/// The viewer process: serves until SIGINT/SIGTERM, then prints its counters ([`Report`]).
pub fn run(args: &Args) -> anyhow::Result<()> {
    let report = serve(args, &|| false, &mut |_| {})?;
    println!("{report}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(argv: &[&str]) -> Args {
        Cli::try_parse_from(std::iter::once("view").chain(argv.iter().copied()))
            .expect("parses")
            .args
    }

    #[test]
    fn the_defaults_are_valid_and_listen_on_localhost_8765() {
        let a = parse(&[]);
        assert_eq!((a.host.as_str(), a.port), ("127.0.0.1", 8765));
        assert_eq!(a.check(), Ok(()));
    }

    #[test]
    fn every_bad_option_is_listed_by_its_flag() {
        let a = parse(&[
            "--host",
            "",
            "--health-interval-s",
            "NaN",
            "--backlog",
            "0",
            "--port-file",
            "/nonexistent-folder-of-roadfuse/port",
            "--dataset",
            "/nonexistent-dataset-of-roadfuse",
            "--run",
            "r1",
        ]);
        let e = a.check().expect_err("invalid");
        let text = e.to_string();
        for flag in [
            "--host",
            "--health-interval-s",
            "--backlog",
            "--port-file",
            "--dataset",
        ] {
            assert!(text.contains(flag), "{flag} missing from {text}");
        }
        assert_eq!(e.0.len(), 5, "{text}");
        let a = parse(&["--health-interval-s", "1e9"]);
        assert!(a.check().is_err());
    }

    #[test]
    fn dataset_and_run_go_together() {
        let cli = |argv: &[&str]| {
            Cli::try_parse_from(std::iter::once("view").chain(argv.iter().copied())).map(|_| ())
        };
        assert!(cli(&["--dataset", "d"]).is_err());
        assert!(cli(&["--run", "r"]).is_err());
        assert!(cli(&["--dataset", "d", "--run", "r"]).is_ok());
    }
}
