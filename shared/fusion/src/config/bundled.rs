//! The configuration shipped in the repository's `config/` folder, compiled in so that tests,
//! benches and the demo share one source of truth with the deployed files.

use super::{ConfigErrors, Method, MethodsFile, SensorsFile, TrackerConfig, TrackerFile, resolve};

/// `config/sensors.toml` as shipped.
pub const SENSORS_TOML: &str = include_str!("../../../../config/sensors.toml");
/// `config/tracker.toml` as shipped.
pub const TRACKER_TOML: &str = include_str!("../../../../config/tracker.toml");
/// `config/methods.toml` as shipped.
pub const METHODS_TOML: &str = include_str!("../../../../config/methods.toml");

/// The shipped configuration for `method` with `tune` (`full` or `1hz`).
pub fn tracker_config(method: Method, tune: &str) -> Result<TrackerConfig, ConfigErrors> {
    let s = SensorsFile::from_toml(SENSORS_TOML, "config/sensors.toml")?;
    let t = TrackerFile::from_toml(TRACKER_TOML, "config/tracker.toml")?;
    let m = MethodsFile::from_toml(METHODS_TOML, "config/methods.toml")?;
    resolve(&s, &t, &m, "config/methods.toml", method, tune)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_files_hold_the_papers_tables() {
        // Table "Final parameter values selected after tuning" (full rate).
        let want_full = [
            (Method::Lidar, 24.0, 3.5, 0.65, None, Some(0.5)),
            (Method::Radar, 44.0, 8.0, 0.85, Some(1.0), None),
            (Method::Sekf, 32.0, 4.5, 0.95, Some(9.0), Some(0.4)),
            (Method::Aekf, 36.0, 5.0, 0.95, Some(9.0), Some(0.5)),
        ];
        // Table "... after tuning with LiDAR at 1 Hz" (no radar column).
        let want_1hz = [
            (Method::Lidar, 24.0, 8.0, 0.65, None, Some(0.8)),
            (Method::Sekf, 24.0, 10.5, 0.6, Some(10.0), Some(0.6)),
            (Method::Aekf, 46.0, 7.5, 0.9, Some(8.0), Some(0.5)),
        ];
        let m = MethodsFile::from_toml(METHODS_TOML, "methods").expect("valid");
        for (tune, rows) in [("full", &want_full[..]), ("1hz", &want_1hz[..])] {
            assert_eq!(m.tune[tune].len(), rows.len(), "tune {tune}");
            for &(method, gate, sa, sw, sr, sl) in rows {
                let p = &m.tune[tune][method.name()];
                assert_eq!(
                    (
                        p.gate,
                        p.sigma_a_mps2,
                        p.sigma_yaw_rate_radps,
                        p.sigma_radar_m,
                        p.sigma_lidar_m
                    ),
                    (gate, sa, sw, sr, sl),
                    "{tune}.{method}"
                );
                assert!(p.source.is_some(), "{tune}.{method} must cite its table");
            }
        }
    }
}
