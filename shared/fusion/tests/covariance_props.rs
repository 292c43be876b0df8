//! Property: over arbitrary predict/update sequences the covariance stays exactly symmetric and
//! positive-definite (the Joseph form plus explicit symmetrisation, paper "Sequential EKF Update").

use nalgebra::{Matrix2, Vector2};
use proptest::prelude::*;
use roadfuse_fusion::ekf::Estimate;
use roadfuse_fusion::motion::{Mat5, ProcessNoise, State};

#[derive(Debug, Clone)]
enum Op {
    Predict {
        dt_s: f64,
    },
    Update {
        dx: f64,
        dy: f64,
        sigma_x: f64,
        sigma_y: f64,
        rho: f64,
    },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (0.01f64..2.0).prop_map(|dt_s| Op::Predict { dt_s }),
        (
            -10.0f64..10.0,
            -10.0f64..10.0,
            0.05f64..10.0,
            0.05f64..10.0,
            -0.9f64..0.9
        )
            .prop_map(|(dx, dy, sigma_x, sigma_y, rho)| Op::Update {
                dx,
                dy,
                sigma_x,
                sigma_y,
                rho
            }),
    ]
}

fn assert_spd(p: &Mat5) -> Result<(), TestCaseError> {
    prop_assert_eq!(*p, p.transpose(), "not exactly symmetric");
    let eig = p.symmetric_eigenvalues();
    let min = eig.min();
    prop_assert!(min > 0.0, "min eigenvalue {} of {}", min, p);
    prop_assert!(p.cholesky().is_some());
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn covariance_stays_symmetric_positive_definite(
        x0 in (-100.0f64..100.0, -100.0f64..100.0, 0.0f64..30.0, -3.0f64..3.0, -1.0f64..1.0),
        var0 in (0.01f64..100.0, 0.01f64..100.0, 0.01f64..100.0, 0.01f64..10.0, 0.01f64..1.0),
        noise in (0.1f64..10.0, 0.05f64..2.0),
        ops in proptest::collection::vec(op(), 1..60),
    ) {
        let mut e = Estimate {
            x: State::new(x0.0, x0.1, x0.2, x0.3, x0.4),
            p: Mat5::from_diagonal(&State::new(var0.0, var0.1, var0.2, var0.3, var0.4)),
        };
        let noise = ProcessNoise { sigma_a_mps2: noise.0, sigma_yaw_rate_radps: noise.1 };
        for op in ops {
            match op {
                Op::Predict { dt_s } => e.predict(dt_s, noise),
                Op::Update { dx, dy, sigma_x, sigma_y, rho } => {
                    let z = Vector2::new(e.x[0] + dx, e.x[1] + dy);
                    let c = rho * sigma_x * sigma_y;
                    let r = Matrix2::new(sigma_x * sigma_x, c, c, sigma_y * sigma_y);
                    e.update(&z, &r).map_err(|err| TestCaseError::fail(err.to_string()))?;
                }
            }
            assert_spd(&e.p)?;
            prop_assert!(e.x[3] > -core::f64::consts::PI && e.x[3] <= core::f64::consts::PI);
        }
    }
}
