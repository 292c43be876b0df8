//! The in-process pipeline (drivers and tracker node as threads over crossbeam) on a simulated
//! run: every frame published is received and accepted, and repeated runs give identical track
//! logs.

use std::path::{Path, PathBuf};

use roadfuse_data::recording::{CvOptions, cv_frames, radar_frames};
use roadfuse_data::sim::{SimConfig, SimOptions, generate};
use roadfuse_fusion::config::{Method, bundled};
use roadfuse_pipeline::{PublishOptions, SensorStream, run_in_process};
use roadfuse_runtime::scheduler::SchedulerConfig;

fn dataset() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roadfuse-pipeline-{}", std::process::id()));
    if !dir.join("dataset.toml").is_file() {
        let opts = SimOptions {
            runs: 1,
            calibration_runs: 0,
            seed: 11,
        };
        generate(&SimConfig::default(), &dir, &opts, 1, &mut |_, _| {}).expect("generate");
    }
    dir
}

fn streams(ds: &Path) -> Vec<SensorStream> {
    let theta = SimConfig::default().true_calibration;
    let (radar, _) = radar_frames(ds, "run01", theta, 1).expect("radar");
    let (lidar, _) = cv_frames(ds, "run01", &CvOptions::default(), 2).expect("lidar");
    vec![
        SensorStream {
            sensor_id: 1,
            name: "radar".into(),
            frames: radar,
        },
        SensorStream {
            sensor_id: 2,
            name: "lidar".into(),
            frames: lidar,
        },
    ]
}

#[test]
fn in_process_replay_is_lossless_and_repeatable() {
    let ds = dataset();
    let cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
    let mut logs = Vec::new();
    for _ in 0..2 {
        let s = streams(&ds);
        let published: Vec<u64> = s.iter().map(|s| s.frames.len() as u64 + 1).collect();
        let mut log = Vec::new();
        let (report, stats) = run_in_process(
            cfg.clone(),
            SchedulerConfig::default(),
            s,
            PublishOptions::default(),
            &mut log,
            &|| false,
        )
        .expect("run");
        eprintln!(
            "{:?}\n{:?}\n{:?}",
            report.scheduler, report.received, report.boundary
        );
        assert_eq!(
            stats.iter().map(|s| s.frames).collect::<Vec<_>>(),
            published
        );
        for (i, (_, n)) in report.received.iter().enumerate() {
            assert_eq!(*n, published[i], "every published frame received");
            assert_eq!(report.scheduler.sensors[i].accepted, published[i]);
            assert_eq!(
                report.scheduler.sensors[i].late + report.scheduler.sensors[i].overflow,
                0
            );
        }
        assert!(report.track_rows > 0);
        logs.push(log);
    }
    assert_eq!(logs[0], logs[1], "identical track logs");
}
