//! `minimal-driver`: a complete roadfuse sensor driver, written only against the public driver
//! SDK (`roadfuse-sdk`), as an integrator would write one. It plays a sensor that sees one
//! vehicle driving along a straight line, `x = x0 + v·t` at `y`, and reports it while it is in
//! view (`|x| ≤ view`); out of view the sensor sees nothing and sends heartbeats instead.
//!
//! Every step:
//! 1. `Cli` flattens the SDK's `DriverArgs` (`--config-dir`, `--sensor`, the iceoryx2 options,
//!    `--wait`, and the clock: live by default, `--replay START_NS` to run as fast as a
//!    replay-mode tracker takes frames) beside the driver's own options.
//! 2. `Driver::open` loads and checks the configuration folder, finds the sensor in
//!    `sensors.toml` (its id goes into every frame), applies the `[process.minimal-driver]`
//!    real-time options of `runtime.toml` and opens the sensor's publisher in the deployment's
//!    private iceoryx2 setup. Frames and heartbeats go at the sensor's nominal `rate_hz`.
//! 3. Frame `k` is due at sample time `start + k·period`: `wait_until` sleeps until then (live)
//!    or returns at once (replay), and returns false once SIGTERM or SIGINT arrived.
//! 4. In view, `publish` fills the frame in place through a closure: `push` checks each
//!    detection as the tracker's input boundary would (a NaN, a position outside the site, an
//!    absurd speed are refused with the field and the value, and nothing of the frame is sent).
//! 5. Out of view, `idle` sends an empty frame stamped now, so that the tracker knows the sensor
//!    is alive and sees nothing (not absent), at most once per period.
//! 6. `finish` sends end-of-stream only when the drive is over (`--duration-s`): a live driver
//!    stopped by a signal leaves none, and rejoins when restarted. It waits until the tracker
//!    read the last frames, then prints what was published.

use clap::Parser;
use roadfuse_sdk::{Detection, Driver, DriverArgs, DriverOptions, Ending};

/// A sensor that sees one vehicle driving along a straight line.
#[derive(Parser)]
#[command(name = "minimal-driver", version)]
struct Cli {
    #[command(flatten)]
    driver: DriverArgs,
    /// The vehicle's east position at the start, m.
    #[arg(long, default_value_t = -150.0, allow_negative_numbers = true)]
    x0_m: f64,
    /// Its north position (the line it drives along), m.
    #[arg(long, default_value_t = 60.0, allow_negative_numbers = true)]
    y_m: f64,
    /// Its speed east, m/s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    speed_mps: f64,
    /// The sensor sees the vehicle while |x| ≤ this, m.
    #[arg(long, default_value_t = 100.0)]
    view_m: f64,
    /// Frames per second (also the heartbeat rate); default: the sensor's `rate_hz`.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Stop after this much sample time, s (default: run until stopped).
    #[arg(long)]
    duration_s: Option<f64>,
}

fn main() -> anyhow::Result<()> {
    roadfuse_sdk::init_logging();
    let cli = Cli::parse();
    let mut opts = DriverOptions::new("minimal-driver");
    if let Some(hz) = cli.rate_hz {
        anyhow::ensure!(hz.is_finite() && hz > 0.0, "--rate-hz must be > 0");
        opts = opts.heartbeat_hz(hz);
    }
    let mut driver = Driver::open(&cli.driver, &opts)?;
    let rate_hz = cli.rate_hz.unwrap_or(driver.sensor().rate_hz);
    let (start_ns, period_ns) = (driver.now_ns(), (1e9 / rate_hz) as i64);
    let frames = cli.duration_s.map(|s| (s * rate_hz).round() as i64);
    let mut k = 0;
    let ending = loop {
        if frames.is_some_and(|n| k >= n) {
            break Ending::SourceEnded;
        }
        let t_ns = start_ns + k * period_ns;
        if !driver.wait_until(t_ns) {
            break Ending::Stopped;
        }
        let x_m = cli.x0_m + cli.speed_mps * (t_ns - start_ns) as f64 * 1e-9;
        if x_m.abs() <= cli.view_m {
            let seen = Detection::at(x_m, cli.y_m).with_object_id(1);
            driver.publish(t_ns, |frame| frame.push(seen))?;
        } else {
            driver.idle()?;
        }
        k += 1;
    };
    driver.finish(ending)?;
    Ok(())
}
