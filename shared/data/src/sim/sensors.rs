//! Sensor models of the simulator: line-of-sight occlusion, the roadside radar, the CV LiDAR
//! detector, and the GNSS/INS units. Each returns both what the sensor reports (in its native
//! frame, before any driver transform) and the labels the tests use to check it.

use roadfuse_fusion::motion::wrap_angle;
use roadfuse_fusion::synthetic::SplitMix64;

use super::config::{LidarModel, RadarModel};
use super::world::Placed;
use crate::manifest::Reports;

/// Whether the segment from `a` to `b` crosses the footprint (an oriented rectangle) of `v`.
pub fn segment_hits_box(a: (f64, f64), b: (f64, f64), v: &Placed) -> bool {
    // Into the vehicle's body frame.
    let (s, c) = v.yaw_rad.sin_cos();
    let to_body = |p: (f64, f64)| {
        let (dx, dy) = (p.0 - v.east_m, p.1 - v.north_m);
        (c * dx + s * dy, -s * dx + c * dy)
    };
    let (p0, p1) = (to_body(a), to_body(b));
    let half = [0.5 * v.vehicle.length_m, 0.5 * v.vehicle.width_m];
    // Slab test on [0, 1].
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (axis, h) in half.iter().enumerate() {
        let (o, d) = if axis == 0 {
            (p0.0, p1.0 - p0.0)
        } else {
            (p0.1, p1.1 - p0.1)
        };
        if d.abs() < 1e-12 {
            if o.abs() > *h {
                return false;
            }
        } else {
            let (mut ta, mut tb) = ((-h - o) / d, (h - o) / d);
            if ta > tb {
                core::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Whether the line of sight from `eye` to vehicle `target` (its centre) is blocked by any other
/// vehicle except `skip` (the sensor's own vehicle).
pub fn occluded(eye: (f64, f64), target: &Placed, all: &[Placed], skip: Option<u32>) -> bool {
    let goal = (target.east_m, target.north_m);
    all.iter().any(|v| {
        v.vehicle.id != target.vehicle.id
            && Some(v.vehicle.id) != skip
            && segment_hits_box(eye, goal, v)
    })
}

/// Student-t sample with `dof` degrees of freedom, scaled to standard deviation `sigma`.
pub fn student_t(rng: &mut SplitMix64, dof: u32, sigma: f64) -> f64 {
    let z = rng.normal();
    let chi2: f64 = (0..dof).map(|_| rng.normal().powi(2)).sum();
    let t = z / (chi2 / f64::from(dof)).sqrt();
    // Var(t_ν) = ν/(ν−2).
    t * sigma / (f64::from(dof) / f64::from(dof - 2)).sqrt()
}

/// Poisson sample (Knuth), for small means.
pub fn poisson(rng: &mut SplitMix64, mean: f64) -> usize {
    let l = (-mean).exp();
    let (mut k, mut p) = (0usize, 1.0);
    loop {
        p *= rng.uniform();
        if p <= l || k > 1000 {
            return k;
        }
        k += 1;
    }
}

/// One radar object as measured, in the radar's (miscalibrated) ENU frame; the caller converts
/// to WGS84 and the radar clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadarHit {
    /// True vehicle id; 0 for clutter.
    pub vehicle_id: u32,
    /// The true reflection point (the near face or the centre, as the model reports), ENU, m.
    pub ref_east_m: f64,
    /// The true reflection point, north, m.
    pub ref_north_m: f64,
    /// Measured east (before the radar's miscalibration is applied), m.
    pub east_m: f64,
    /// Measured north, m.
    pub north_m: f64,
    /// Measured speed, m/s.
    pub speed_mps: f64,
    /// Measured ENU heading, rad (before miscalibration).
    pub yaw_rad: f64,
}

/// One detection opportunity: a vehicle inside a sensor's coverage at a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opportunity {
    /// Vehicle id.
    pub vehicle_id: u32,
    /// Range from the sensor, m.
    pub range_m: f64,
    /// Whether its line of sight was blocked.
    pub occluded: bool,
    /// Modelled detection probability.
    pub p_detect: f64,
    /// Whether it was detected.
    pub detected: bool,
}

/// Draws whether vehicle `v`, in a sensor's coverage at `range_m`, is detected: with probability
/// `p_detect`, times `occluded_factor` when its line of sight is `blocked`. Records the
/// opportunity and returns whether it was detected.
fn draw(
    rng: &mut SplitMix64,
    v: &Placed,
    range_m: f64,
    blocked: bool,
    mut p_detect: f64,
    occluded_factor: f64,
    opportunities: &mut Vec<Opportunity>,
) -> bool {
    if blocked {
        p_detect *= occluded_factor;
    }
    let detected = rng.uniform() < p_detect;
    opportunities.push(Opportunity {
        vehicle_id: v.vehicle.id,
        range_m,
        occluded: blocked,
        p_detect,
        detected,
    });
    detected
}

/// Bearing of `(e, n)` from the origin relative to the boresight, rad.
fn off_boresight(e: f64, n: f64, boresight_yaw: f64) -> f64 {
    wrap_angle(n.atan2(e) - boresight_yaw).abs()
}

/// One radar scan. The radar stands at `pole` (site ENU, m; the first radar at the origin) and
/// faces `boresight_yaw` (ENU, rad); it measures the point `m.reports` says (the near face or
/// the box centre).
pub fn radar_scan(
    m: &RadarModel,
    pole: (f64, f64),
    boresight_yaw: f64,
    all: &[Placed],
    rng: &mut SplitMix64,
    hits: &mut Vec<RadarHit>,
    opportunities: &mut Vec<Opportunity>,
) {
    let half_fov = m.half_fov_deg.to_radians();
    for v in all {
        // The vehicle relative to the radar (exactly its ENU position for a radar at the origin).
        let (re, rn) = (v.east_m - pole.0, v.north_m - pole.1);
        let range = re.hypot(rn);
        if range > m.max_range_m || off_boresight(re, rn, boresight_yaw) > half_fov {
            continue;
        }
        let los = rn.atan2(re);
        let aspect = 0.55 + 0.45 * (los - v.yaw_rad).cos().abs();
        let mut p = m.detection_prob * (1.0 - (range / m.max_range_m).powi(2)) * aspect;
        if v.vehicle.v_mps < 0.3 {
            p *= m.stationary_factor;
        } else if v.yaw_rad.cos() * re + v.yaw_rad.sin() * rn > 0.0 {
            // Heading away from the radar.
            p *= m.receding_factor;
        }
        let blocked = occluded(pole, v, all, None);
        if !draw(rng, v, range, blocked, p, m.occluded_factor, opportunities) {
            continue;
        }
        let (ref_e, ref_n) = match m.reports {
            Reports::NearFace => {
                // The radar sees the face of the vehicle that points toward it.
                let (hs, hc) = v.yaw_rad.sin_cos();
                let away = hc * re + hs * rn > 0.0;
                let sign = if away { -1.0 } else { 1.0 };
                (
                    v.east_m + sign * 0.5 * v.vehicle.length_m * hc,
                    v.north_m + sign * 0.5 * v.vehicle.length_m * hs,
                )
            }
            Reports::Centre => (v.east_m, v.north_m),
        };
        hits.push(RadarHit {
            vehicle_id: v.vehicle.id,
            ref_east_m: ref_e,
            ref_north_m: ref_n,
            east_m: ref_e + student_t(rng, m.noise_dof, m.sigma_m),
            north_m: ref_n + student_t(rng, m.noise_dof, m.sigma_m),
            speed_mps: (v.vehicle.v_mps + m.speed_sigma_mps * rng.normal()).max(0.0),
            yaw_rad: wrap_angle(v.yaw_rad + m.heading_sigma_deg.to_radians() * rng.normal()),
        });
    }
    for _ in 0..poisson(rng, m.clutter_per_scan) {
        let r = m.max_range_m * rng.uniform().sqrt();
        let b = boresight_yaw + half_fov * (2.0 * rng.uniform() - 1.0);
        let (e, n) = (pole.0 + r * b.cos(), pole.1 + r * b.sin());
        hits.push(RadarHit {
            vehicle_id: 0,
            ref_east_m: e,
            ref_north_m: n,
            east_m: e,
            north_m: n,
            speed_mps: 12.0 * rng.uniform(),
            yaw_rad: wrap_angle(core::f64::consts::TAU * rng.uniform()),
        });
    }
}

/// One LiDAR detection in ENU with its label; the caller converts it to the CV body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarHit {
    /// True vehicle id; 0 for a false positive.
    pub vehicle_id: u32,
    /// True centre, east, m.
    pub true_east_m: f64,
    /// True centre, north, m.
    pub true_north_m: f64,
    /// Detected centre, east, m.
    pub east_m: f64,
    /// Detected centre, north, m.
    pub north_m: f64,
    /// Detected ENU yaw, rad.
    pub yaw_rad: f64,
    /// Detected box length, m.
    pub length_m: f64,
    /// Detected box width, m.
    pub width_m: f64,
    /// Detector confidence.
    pub confidence: f64,
}

/// One LiDAR frame from the CV `cv`.
pub fn lidar_frame(
    m: &LidarModel,
    cv: &Placed,
    all: &[Placed],
    rng: &mut SplitMix64,
    hits: &mut Vec<LidarHit>,
    opportunities: &mut Vec<Opportunity>,
) {
    let eye = (cv.east_m, cv.north_m);
    for v in all {
        if v.vehicle.id == cv.vehicle.id {
            continue;
        }
        let range = (v.east_m - eye.0).hypot(v.north_m - eye.1);
        if range > m.max_range_m {
            continue;
        }
        let blocked = occluded(eye, v, all, Some(cv.vehicle.id));
        let p = m.detection_prob * (1.0 - (range / m.max_range_m).powi(4));
        if !draw(rng, v, range, blocked, p, m.occluded_factor, opportunities) {
            continue;
        }
        let confidence =
            (0.92 - 0.5 * range / m.max_range_m + 0.08 * rng.normal()).clamp(0.05, 0.99);
        // Unit line of sight from the vehicle back to the sensor (range > 0: vehicles never
        // overlap the CV).
        let (ux, uy) = if range > 0.0 {
            ((eye.0 - v.east_m) / range, (eye.1 - v.north_m) / range)
        } else {
            (0.0, 0.0)
        };
        hits.push(LidarHit {
            vehicle_id: v.vehicle.id,
            true_east_m: v.east_m,
            true_north_m: v.north_m,
            east_m: v.east_m + m.centre_bias_m * ux + m.sigma_m * rng.normal(),
            north_m: v.north_m + m.centre_bias_m * uy + m.sigma_m * rng.normal(),
            yaw_rad: wrap_angle(v.yaw_rad + m.yaw_sigma_rad * rng.normal()),
            length_m: (v.vehicle.length_m + 0.15 * rng.normal()).max(0.5),
            width_m: (v.vehicle.width_m + 0.08 * rng.normal()).max(0.5),
            confidence,
        });
    }
    for _ in 0..poisson(rng, m.false_positives_per_frame) {
        let r = m.false_positive_range_m * rng.uniform().sqrt();
        let b = core::f64::consts::TAU * rng.uniform();
        let (e, n) = (eye.0 + r * b.cos(), eye.1 + r * b.sin());
        let confidence = if rng.uniform() < m.false_positive_low_conf_fraction {
            0.02 + 0.17 * rng.uniform()
        } else {
            0.2 + 0.25 * rng.uniform()
        };
        hits.push(LidarHit {
            vehicle_id: 0,
            true_east_m: e,
            true_north_m: n,
            east_m: e,
            north_m: n,
            yaw_rad: wrap_angle(core::f64::consts::TAU * rng.uniform()),
            length_m: 1.0 + 3.0 * rng.uniform(),
            width_m: 0.8 + 1.0 * rng.uniform(),
            confidence,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::{Role, Vehicle};

    fn car(id: u32, e: f64, n: f64) -> Placed {
        Placed {
            vehicle: Vehicle {
                id,
                role: Role::Background,
                lane: 0,
                u_m: 0.0,
                v_mps: 5.0,
                desired_mps: 10.0,
                length_m: 4.5,
                width_m: 1.8,
            },
            east_m: e,
            north_m: n,
            yaw_rad: 0.0,
        }
    }

    #[test]
    fn a_car_in_line_blocks_and_one_beside_does_not() {
        let target = car(1, -40.0, 0.0);
        let blocker = car(2, -20.0, 0.3);
        let beside = car(3, -20.0, 3.0);
        assert!(occluded((0.0, 0.0), &target, &[target, blocker], None));
        assert!(!occluded((0.0, 0.0), &target, &[target, beside], None));
        // The sensor's own vehicle never blocks.
        assert!(!occluded((0.0, 0.0), &target, &[target, blocker], Some(2)));
    }

    #[test]
    fn slab_test_edges() {
        let c = car(1, 0.0, 0.0);
        assert!(segment_hits_box((-10.0, 0.89), (10.0, 0.89), &c));
        assert!(!segment_hits_box((-10.0, 0.91), (10.0, 0.91), &c));
        assert!(
            !segment_hits_box((-10.0, 0.0), (-3.0, 0.0), &c),
            "segment ends before the box"
        );
        assert!(segment_hits_box((-3.0, -3.0), (3.0, 3.0), &c), "diagonal");
    }

    #[test]
    fn student_t_has_the_configured_standard_deviation() {
        let mut rng = SplitMix64::new(4);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| student_t(&mut rng, 5, 1.3)).collect();
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n as f64;
        assert!((var.sqrt() - 1.3).abs() < 0.03, "std {}", var.sqrt());
        // Heavier tails than a Gaussian: P(|x| > 3σ) is 0.27 % for a Gaussian; for t₅ scaled to
        // unit variance it is about 1.0 %.
        let tail = xs.iter().filter(|x| x.abs() > 3.0 * 1.3).count() as f64 / n as f64;
        assert!(tail > 0.006, "tail {tail}");
    }

    #[test]
    fn poisson_mean() {
        let mut rng = SplitMix64::new(5);
        let n = 100_000;
        let mean = (0..n).map(|_| poisson(&mut rng, 1.5)).sum::<usize>() as f64 / n as f64;
        assert!((mean - 1.5).abs() < 0.02, "{mean}");
    }
}
