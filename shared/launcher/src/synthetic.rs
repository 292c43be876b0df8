//! The configuration of an N-sensor synthetic deployment (`roadfuse serve --sensors N`, `roadfuse
//! bench pipeline`): the sensor names and kinds (radar0, lidar1, radar2, …), their
//! `sensors.toml`, and the configuration folder the children read (that file, and copies of the
//! user's other files).

use std::path::Path;

use roadfuse_fusion::config::Method;

use crate::LaunchError;

/// The synthetic traffic of a deployment or benchmark, as its flags give it.
#[derive(Debug, Clone, Copy)]
pub struct Traffic<'a> {
    /// Synthetic sensors (`None`: the configured ones).
    pub sensors: Option<usize>,
    /// Moving targets per sensor frame.
    pub targets: usize,
    /// Frame rate of every sensor, Hz.
    pub rate: f64,
    /// Method preset.
    pub method: &'a str,
    /// How long after its deadline a step waits for a late sensor, ms.
    pub slack_ms: f64,
}

impl Traffic<'_> {
    /// Every problem, each naming its flag: 1..=8 sensors, 1..=one frame's capacity targets, a
    /// rate in (0, 1000] Hz, a known method, a slack ≥ 0.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if let Some(n) = self.sensors
            && !(1..=8).contains(&n)
        {
            p.push(format!("--sensors {n}: must be in 1..=8"));
        }
        if !(1..=roadfuse_wire::MAX_DETECTIONS).contains(&self.targets) {
            p.push(format!(
                "--targets {}: must be in 1..={} (one frame's capacity)",
                self.targets,
                roadfuse_wire::MAX_DETECTIONS
            ));
        }
        if !(self.rate.is_finite() && self.rate > 0.0 && self.rate <= 1000.0) {
            p.push(format!("--rate {}: must be in (0, 1000] Hz", self.rate));
        }
        if Method::parse(self.method).is_none() {
            p.push(format!(
                "--method {:?}: expected one of {}",
                self.method,
                Method::NAMES
            ));
        }
        if !(self.slack_ms.is_finite() && self.slack_ms >= 0.0) {
            p.push(format!("--slack-ms {}: must be ≥ 0", self.slack_ms));
        }
        p
    }
}

/// Sensor names and kinds of an N-sensor synthetic deployment: radar0, lidar1, radar2, …
pub fn sensor_names(n: usize) -> Vec<(String, &'static str)> {
    (0..n)
        .map(|i| {
            let kind = if i % 2 == 0 { "radar" } else { "lidar" };
            (format!("{kind}{i}"), kind)
        })
        .collect()
}

/// The command line every synthetic driver of a deployment starts from: `synth-driver` for
/// sensor `name` (the `index`-th, 0-based; its noise seed is `index + 1`), `targets` per frame
/// at `rate_hz`, writing its counters to `counters`. Callers add their pacing flags.
pub fn driver_args(
    name: &str,
    index: usize,
    targets: usize,
    rate_hz: f64,
    counters: &Path,
) -> Vec<String> {
    vec![
        "synth-driver".to_owned(),
        "--sensor".into(),
        name.to_owned(),
        "--targets".into(),
        targets.to_string(),
        "--rate-hz".into(),
        rate_hz.to_string(),
        "--seed".into(),
        (index + 1).to_string(),
        "--counters".into(),
        counters.display().to_string(),
    ]
}

/// The `sensors.toml` of `n` synthetic sensors ([`sensor_names`]), its comment naming `writer`.
pub fn sensors_toml(n: usize, writer: &str) -> String {
    let mut s =
        format!("# Written by {writer}: synthetic sensors, alternately radar- and LiDAR-kind.\n");
    for (i, (name, kind)) in sensor_names(n).iter().enumerate() {
        s.push_str(&format!(
            "\n[[sensor]]\nname = \"{name}\"\nid = {}\nkind = \"{kind}\"\norder = {i}\nsigma_m = {}\ncan_start_tracks = true\n",
            i + 1,
            if *kind == "radar" { 1.0 } else { 0.5 }
        ));
        if *kind == "radar" {
            s.push_str("valid_speed_mps = [0.5, 30.0]\n");
        }
    }
    s
}

/// Writes the configuration folder `dir` of an `n`-sensor synthetic deployment: its
/// `sensors.toml` (the comment naming `writer`) and a copy of each of `copy` from `from`; a file
/// `from` lacks is removed from `dir`, so that no stale copy of an earlier run stands in for it.
pub fn write_config(
    dir: &Path,
    from: &Path,
    n: usize,
    writer: &str,
    copy: &[&str],
) -> Result<(), LaunchError> {
    std::fs::create_dir_all(dir).map_err(LaunchError::file("creating", dir))?;
    let sensors = dir.join("sensors.toml");
    std::fs::write(&sensors, sensors_toml(n, writer))
        .map_err(LaunchError::file("writing", &sensors))?;
    for f in copy {
        let src = from.join(f);
        if src.is_file() {
            std::fs::copy(&src, dir.join(f)).map_err(LaunchError::file("copying", &src))?;
        } else {
            let _ = std::fs::remove_file(dir.join(f));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_folder_has_the_sensors_and_no_stale_copies() {
        let base = std::env::temp_dir().join(format!("launcher-synth-{}", std::process::id()));
        let (from, dir) = (base.join("from"), base.join("to"));
        std::fs::create_dir_all(&from).expect("dir");
        std::fs::create_dir_all(&dir).expect("dir");
        std::fs::write(from.join("tracker.toml"), "# t\n").expect("write");
        std::fs::write(dir.join("methods.toml"), "# stale\n").expect("write");
        write_config(&dir, &from, 3, "a test", &["tracker.toml", "methods.toml"]).expect("ok");
        let s = std::fs::read_to_string(dir.join("sensors.toml")).expect("sensors");
        assert!(s.starts_with("# Written by a test:"));
        assert_eq!(s.matches("[[sensor]]").count(), 3);
        assert!(s.contains("name = \"lidar1\"\nid = 2\nkind = \"lidar\""));
        assert_eq!(
            std::fs::read_to_string(dir.join("tracker.toml")).expect("copied"),
            "# t\n"
        );
        assert!(!dir.join("methods.toml").exists(), "the stale copy is gone");
        let _ = std::fs::remove_dir_all(&base);
    }
}
