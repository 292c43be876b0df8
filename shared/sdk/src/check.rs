//! The per-detection checks of the tracker's input boundary, applied at the source
//! ([`check_detection`]), in the boundary's order (`roadfuse_runtime::boundary`, checks 6–8):
//! [`Detection::validate`], the site radius, then the plausible speed and position variances.
//! The settings are the boundary's own ([`BoundaryConfig`]): a driver built with the defaults
//! refuses exactly what a tracker with the default `--site-radius-m` drops.

use roadfuse_runtime::boundary::BoundaryConfig;
use roadfuse_wire::Detection;

use crate::error::DetectionProblem;

/// Checks one detection as the tracker's input boundary does; the error names the field and
/// the value.
pub fn check_detection(d: &Detection, boundary: &BoundaryConfig) -> Result<(), DetectionProblem> {
    d.validate()?;
    let r = boundary.site_radius_m;
    let r2 = r * r;
    if d.x_m * d.x_m + d.y_m * d.y_m > r2 {
        return Err(DetectionProblem::OutOfSite {
            x_m: d.x_m,
            y_m: d.y_m,
            distance_m: d.x_m.hypot(d.y_m),
            site_radius_m: r,
        });
    }
    if d.speed_mps > boundary.max_speed_mps {
        return Err(DetectionProblem::Implausible {
            field: "speed_mps",
            value: d.speed_mps,
            limit: boundary.max_speed_mps,
        });
    }
    // NaN (no covariance) compares false: only a reported variance can be implausible.
    for (field, value) in [("cov_xx_m2", d.cov_xx_m2), ("cov_yy_m2", d.cov_yy_m2)] {
        if value > r2 {
            return Err(DetectionProblem::Implausible {
                field,
                value,
                limit: r2,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_runtime::boundary::{DropReason, InputGuard, Verdict};
    use roadfuse_wire::{DetectionFrame, MAX_DETECTIONS};

    /// Detections each at fault in one way (and good ones between them).
    fn zoo() -> Vec<Detection> {
        vec![
            Detection::at(10.0, -3.0),
            Detection::at(f64::NAN, 0.0),
            Detection::at(0.0, f64::INFINITY),
            Detection::at(1.0, 1.0).with_motion(5.0, f64::NAN),
            Detection::at(1.0, 1.0).with_motion(-1.0, 0.0),
            Detection::at(1.0, 1.0).with_covariance(1.0, 2.0, 1.0),
            Detection::at(1.0, 1.0).with_confidence(1.5),
            Detection::at(1500.0, 1500.0),
            Detection::at(1.0, 1.0).with_motion(151.0, 0.0),
            Detection::at(1.0, 1.0).with_covariance(4.1e6, 0.0, 1.0),
            Detection::at(1.0, 1.0).with_covariance(1.0, 0.0, 4.1e6),
            Detection::at(1999.0, 0.0).with_motion(149.0, 3.0),
            Detection::at(0.0, 0.0).with_covariance(0.25, 0.0, 0.25),
        ]
    }

    #[test]
    fn each_problem_names_its_field_and_value() {
        let b = BoundaryConfig::default();
        let expect: [Option<(&str, f64, DropReason)>; 13] = [
            None,
            Some(("x_m", f64::NAN, DropReason::DetectionInvalid)),
            Some(("y_m", f64::INFINITY, DropReason::DetectionInvalid)),
            Some(("speed_mps", 5.0, DropReason::DetectionInvalid)),
            Some(("speed_mps", -1.0, DropReason::DetectionInvalid)),
            // det = 1·1 − 2² = −3.
            Some(("cov_xx_m2", -3.0, DropReason::DetectionInvalid)),
            Some(("confidence", 1.5, DropReason::DetectionInvalid)),
            Some(("x_m,y_m", 1500.0 * 2f64.sqrt(), DropReason::OutOfSite)),
            Some(("speed_mps", 151.0, DropReason::Implausible)),
            Some(("cov_xx_m2", 4.1e6, DropReason::Implausible)),
            Some(("cov_yy_m2", 4.1e6, DropReason::Implausible)),
            None,
            None,
        ];
        for (i, (d, want)) in zoo().iter().zip(expect).enumerate() {
            match (check_detection(d, &b), want) {
                (Ok(()), None) => {}
                (Err(p), Some((field, value, reason))) => {
                    assert_eq!(p.field(), field, "detection {i}: {p}");
                    assert!(
                        p.value().to_bits() == value.to_bits() || (p.value() - value).abs() < 1e-9,
                        "detection {i}: {} vs {value}",
                        p.value()
                    );
                    assert_eq!(p.drop_reason(), reason, "detection {i}");
                    assert!(
                        p.to_string()
                            .contains(field.split(',').next().unwrap_or(field)),
                        "{p}"
                    );
                }
                (got, want) => panic!("detection {i}: {got:?}, expected {want:?}"),
            }
        }
    }

    #[test]
    fn the_source_refuses_exactly_what_the_boundary_drops() {
        // The tracker's boundary on the same detections, with default and with tight settings.
        for b in [
            BoundaryConfig::default(),
            BoundaryConfig {
                site_radius_m: 50.0,
                max_speed_mps: 10.0,
                ..BoundaryConfig::default()
            },
        ] {
            let dets = zoo();
            let mut frame = DetectionFrame::boxed(4, 0, 1_000);
            frame.detections[..dets.len()].copy_from_slice(&dets);
            frame.header.count = dets.len() as u32;
            assert!(dets.len() <= MAX_DETECTIONS);
            let mut guard = InputGuard::new(b, &[4]).expect("guard");
            let verdict = guard.check(0, &frame, 0);
            assert!(matches!(verdict, Verdict::Accept { .. }), "{verdict:?}");
            let stats = guard.stats(0).expect("stats").clone();
            let mut refused = [0u64; DropReason::COUNT];
            for (j, d) in dets.iter().enumerate() {
                let source = check_detection(d, &b);
                assert_eq!(source.is_ok(), verdict.keep(j), "detection {j}: {source:?}");
                if let Err(p) = source {
                    refused[p.drop_reason().index()] += 1;
                }
            }
            assert_eq!(refused, stats.dropped, "the same reasons, counted alike");
        }
    }
}
