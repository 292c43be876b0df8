//! The deterministic intersection simulator behind `roadfuse sim` (paper, "Experiment Design",
//! "System Configuration", "Data Preprocessing").
//!
//! A divided road with 3 approach and 4 departure lanes runs past a radar on the median; a
//! two-phase signal makes traffic queue, stop, wait and go; every vehicle follows the IDM. Each
//! run the target vehicle and the CV drive the route once: a depart segment with the target in
//! front, a loop outside the field of view, and an approach segment with the CV in front. The
//! sensors observe the scene and the result is written in exactly the dataset format of
//! [`crate::manifest`] and [`crate::records`], in the sensors' native frames, with the radar's
//! true miscalibration applied. An optional second radar on its own pole
//! ([`config::SecondRadarConfig`]) is written as its own recording, drawn from its own random
//! stream so that the first radar's files do not change. The dataset declares each radar with
//! the point it reports (near face or centre). The ground truth and the true calibrations go to
//! a separate `truth/` folder that nothing on the tracking side reads.
//!
//! Each sensor's frames reach the roadside unit through its delivery model
//! ([`config::DeliveryModel`]: delay with jitter, loss; FIFO per sensor). With the default (no
//! delay, no loss) nothing is drawn and nothing extra is written. Otherwise a lost frame is left
//! out of the sensor's file (and its labels and opportunities), each delivered frame's arrival
//! goes to `<run>/<sensor>_arrivals.csv` ([`crate::arrivals`]), and every frame taken, lost or
//! not, to `truth/<run>/<sensor>_delivery.csv`. The delays are drawn from each sensor's own
//! stream, so that they perturb no other draw.
//!
//! The same configuration and seed give byte-identical files: every run has its own PRNG
//! seeded from `(seed, run index)`, no clock or hash-map order is involved, and runs are
//! generated in parallel but written to their own files.

pub mod config;
pub mod sensors;
pub mod world;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use roadfuse_fusion::motion::wrap_angle;
use roadfuse_fusion::synthetic::SplitMix64;
use serde::Serialize;

use crate::arrivals::{FrameArrival, arrivals_path, write_arrivals};
use crate::csvio::{CsvError, write_records};
use crate::geodesy::{EnuFrame, Geodetic, compass_deg_to_enu_rad, enu_rad_to_compass_deg};
use crate::manifest::{
    DEFAULT_RADAR, FORMAT, Manifest, RadarDecl, Reports, Run, Segment, SegmentKind, Site, Split,
    TimeBase,
};
use crate::records::{CvPose, LidarDetection, RadarObject, TargetFix};
use crate::transform::{CalibrationSet, Pose2, enu_to_body};

pub use config::SimConfig;
use sensors::{LidarHit, Opportunity, RadarHit};
use world::{Placed, Role, World};

/// Simulation time step, ns (100 Hz). Sensor periods are multiples of it.
pub const STEP_NS: i64 = 10_000_000;

/// Longest a run may take before the route is declared stuck, s.
const MAX_RUN_S: f64 = 900.0;

/// How many runs and which seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct SimOptions {
    /// Runs to generate (the paper: 15).
    pub runs: usize,
    /// The first `calibration_runs` runs form the calibration split (the paper: 5).
    pub calibration_runs: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            runs: 15,
            calibration_runs: 5,
            seed: 1,
        }
    }
}

/// Where `sim` records how a dataset was generated: `truth/sim.toml`, the simulator
/// configuration, under a first line [`sim_header`] writes and [`generated_with`] reads.
pub const SIM_FILE: &str = "truth/sim.toml";

/// `truth/sim.toml`'s first line: the options a dataset was generated with.
fn sim_header(opts: &SimOptions) -> String {
    format!(
        "# Simulator configuration used; seed {}, {} runs ({} calibration).",
        opts.seed, opts.runs, opts.calibration_runs
    )
}

/// The options `dataset` was generated with, read from the first line of its
/// [`SIM_FILE`]; `None` when it has none or the line is not [`sim_header`]'s (a recorded, not
/// simulated, dataset).
pub fn generated_with(dataset: &Path) -> Option<SimOptions> {
    use std::io::{BufRead, Read};
    let file = std::fs::File::open(dataset.join(SIM_FILE)).ok()?;
    let mut line = String::new();
    // One line, at most 256 bytes: a hostile file costs nothing.
    std::io::BufReader::new(file)
        .take(256)
        .read_line(&mut line)
        .ok()?;
    let rest = line
        .trim_end()
        .strip_prefix("# Simulator configuration used; seed ")?;
    let (seed, rest) = rest.split_once(", ")?;
    let (runs, rest) = rest.split_once(" runs (")?;
    let calibration = rest.strip_suffix(" calibration).")?;
    let opts = SimOptions {
        seed: seed.parse().ok()?,
        runs: runs.parse().ok()?,
        calibration_runs: calibration.parse().ok()?,
    };
    (sim_header(&opts) == line.trim_end()).then_some(opts)
}

/// Why a dataset could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The configuration is invalid.
    #[error("simulator configuration: {}", .0.join("; "))]
    Config(Vec<String>),
    /// A file could not be written.
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// A file could not be written.
    #[error("cannot write {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        message: String,
    },
    /// The route did not complete (e.g. a lane blocked by the configuration).
    #[error("run {run}: the route did not complete within {MAX_RUN_S} s (stuck in phase {phase})")]
    Stuck {
        /// Run name.
        run: String,
        /// Route phase it was stuck in.
        phase: &'static str,
    },
}

/// Motion bins of the reference samples (paper, Table "Distribution of reference samples across
/// motion bins"): stationary < 0.3 m/s ≤ slow < 2.0 m/s ≤ moving.
pub const MOTION_BIN_EDGES_MPS: [f64; 2] = [0.3, 2.0];

/// What was generated.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Runs written.
    pub runs: usize,
    /// Segments (approach + depart).
    pub segments: usize,
    /// Distinct vehicles simulated, all runs.
    pub vehicles: u64,
    /// Radar scans.
    pub radar_scans: u64,
    /// Radar objects (rows of `radar.csv`), clutter included.
    pub radar_objects: u64,
    /// Scans of the second radar (0 without one).
    pub second_radar_scans: u64,
    /// Objects of the second radar (rows of its CSV file), clutter included.
    pub second_radar_objects: u64,
    /// LiDAR frames.
    pub lidar_frames: u64,
    /// LiDAR detections (rows of `lidar.csv`), false positives included.
    pub lidar_detections: u64,
    /// LiDAR detections with confidence below 0.2.
    pub lidar_below_0_2: u64,
    /// Radar scans lost on the way (left out of `radar.csv`).
    pub radar_lost: u64,
    /// Second-radar scans lost on the way.
    pub second_radar_lost: u64,
    /// LiDAR frames lost on the way (left out of `lidar.csv`).
    pub lidar_lost: u64,
    /// CV GNSS samples.
    pub cv_gnss: u64,
    /// Target GNSS samples.
    pub target_gnss: u64,
    /// Target GNSS samples inside segments per motion bin: stationary, slow, moving.
    pub motion_bins: [u64; 3],
    /// Simulated time, s.
    pub simulated_s: f64,
}

impl Summary {
    fn add(&mut self, o: &Summary) {
        self.runs += o.runs;
        self.segments += o.segments;
        self.vehicles += o.vehicles;
        self.radar_scans += o.radar_scans;
        self.radar_objects += o.radar_objects;
        self.second_radar_scans += o.second_radar_scans;
        self.second_radar_objects += o.second_radar_objects;
        self.lidar_frames += o.lidar_frames;
        self.lidar_detections += o.lidar_detections;
        self.lidar_below_0_2 += o.lidar_below_0_2;
        self.radar_lost += o.radar_lost;
        self.second_radar_lost += o.second_radar_lost;
        self.lidar_lost += o.lidar_lost;
        self.cv_gnss += o.cv_gnss;
        self.target_gnss += o.target_gnss;
        for i in 0..3 {
            self.motion_bins[i] += o.motion_bins[i];
        }
        self.simulated_s += o.simulated_s;
    }
}

/// Ground-truth state of one vehicle at a LiDAR frame time (`truth/<run>/vehicles.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct TruthRow {
    /// Time, ns (common base).
    pub t_ns: i64,
    /// Vehicle id.
    pub vehicle_id: u32,
    /// 0 background, 1 target, 2 CV.
    pub role: u8,
    /// Centre east, m.
    pub east_m: f64,
    /// Centre north, m.
    pub north_m: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// ENU heading, rad.
    pub heading_rad: f64,
    /// Length, m.
    pub length_m: f64,
    /// Width, m.
    pub width_m: f64,
}

/// Label of one `radar.csv` row, same order (`truth/<run>/radar_labels.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct RadarLabel {
    /// True scan time on the common base, ns.
    pub t_ns: i64,
    /// True vehicle id, 0 = clutter.
    pub vehicle_id: u32,
    /// True reflection point east (calibrated frame), m.
    pub ref_east_m: f64,
    /// True reflection point north, m.
    pub ref_north_m: f64,
}

/// Label of one `lidar.csv` row, same order (`truth/<run>/lidar_labels.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct LidarLabel {
    /// Frame time, ns.
    pub t_ns: i64,
    /// True vehicle id, 0 = false positive.
    pub vehicle_id: u32,
    /// True centre east, m.
    pub true_east_m: f64,
    /// True centre north, m.
    pub true_north_m: f64,
}

/// One detection opportunity (`truth/<run>/{radar,lidar}_opportunities.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct OpportunityRow {
    /// Frame time, ns.
    pub t_ns: i64,
    /// Vehicle id.
    pub vehicle_id: u32,
    /// Range from the sensor, m.
    pub range_m: f64,
    /// 1 when the line of sight was blocked.
    pub occluded: u8,
    /// Modelled detection probability.
    pub p_detect: f64,
    /// 1 when detected.
    pub detected: u8,
}

impl OpportunityRow {
    fn new(t_ns: i64, o: &Opportunity) -> Self {
        Self {
            t_ns,
            vehicle_id: o.vehicle_id,
            range_m: o.range_m,
            occluded: u8::from(o.occluded),
            p_detect: o.p_detect,
            detected: u8::from(o.detected),
        }
    }
}

/// One frame's delivery (`truth/<run>/<sensor>_delivery.csv`), every frame the sensor took.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct DeliveryRow {
    /// True frame time on the common base, ns.
    pub t_ns: i64,
    /// Rows the frame has in the sensor's file (0: an empty frame, absent from the file).
    pub rows: u32,
    /// The drawn delay, ns.
    pub delay_ns: i64,
    /// Arrival on the common base, ns: `max(t_ns + delay_ns, previous arrival)`; 0 when lost.
    pub arrival_ns: i64,
    /// 1 when the frame was lost (absent from the sensor's file).
    pub lost: u8,
}

/// A sensor's link to the roadside unit: its delivery model, its own random stream and what it
/// delivered.
struct Link {
    model: config::DeliveryModel,
    rng: SplitMix64,
    last_arrival_ns: i64,
    /// One row per delivered frame that has rows in the sensor's file.
    arrivals: Vec<FrameArrival>,
    truth: Vec<DeliveryRow>,
    lost: u64,
}

impl Link {
    fn new(model: config::DeliveryModel, seed: u64) -> Self {
        Self {
            model,
            rng: SplitMix64::new(seed),
            last_arrival_ns: i64::MIN,
            arrivals: Vec::new(),
            truth: Vec::new(),
            lost: 0,
        }
    }

    /// Whether the link draws anything (not the default model).
    fn active(&self) -> bool {
        !self.model.is_none()
    }

    /// Delivers the frame taken at `t_ns` (`frame_t_ns` in its file's time column) with `rows`
    /// rows: draws its loss and its delay (always both, so that the delays do not depend on
    /// the loss probability) and returns whether it arrives.
    fn deliver(&mut self, t_ns: i64, frame_t_ns: i64, rows: usize) -> bool {
        if !self.active() {
            return true;
        }
        let lost = self.rng.uniform() < self.model.loss_prob;
        let z = match self.model.delay_ms.shape {
            config::JitterShape::Normal => self.rng.normal(),
            config::JitterShape::Uniform => 2.0 * self.rng.uniform() - 1.0,
        };
        let delay_ns = self.model.delay_ns(z);
        let arrival_ns = if lost {
            self.lost += 1;
            0
        } else {
            let a = t_ns.saturating_add(delay_ns).max(self.last_arrival_ns);
            self.last_arrival_ns = a;
            if rows > 0 {
                self.arrivals.push(FrameArrival {
                    frame_t_ns,
                    arrival_ns: a,
                });
            }
            a
        };
        self.truth.push(DeliveryRow {
            t_ns,
            rows: rows as u32,
            delay_ns,
            arrival_ns,
            lost: u8::from(lost),
        });
        !lost
    }
}

/// Seed of a sensor's delivery stream in run `index`: its own, never drawn from the run's.
fn link_seed(seed: u64, index: usize, sensor: u64) -> u64 {
    run_seed(seed, index) ^ 0xDE11_7E44_0000_0000 ^ sensor.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// One radar's recording of a run and what it needs between scans.
#[derive(Default)]
struct RadarOutput {
    /// The rows of its CSV file.
    objects: Vec<RadarObject>,
    /// One label per row.
    labels: Vec<RadarLabel>,
    /// Every detection opportunity.
    opp: Vec<OpportunityRow>,
    /// Scans made.
    scans: u64,
    /// Radar object id and last time seen, by true vehicle id.
    ids: BTreeMap<u32, (u32, i64)>,
    /// Last object id given.
    next_id: u32,
    /// Its delivery to the roadside unit.
    link: Option<Link>,
}

/// Where a radar stands and what it is (the first radar's from the site, the second's from its
/// configuration).
struct RadarPole<'a> {
    model: &'a config::RadarModel,
    pole: (f64, f64),
    boresight_yaw: f64,
    theta: crate::transform::RadarCalibration,
}

/// Everything one run produces.
#[derive(Default)]
struct RunOutput {
    radar: RadarOutput,
    /// The second radar's recording, when the configuration has one.
    radar2: Option<RadarOutput>,
    lidar: Vec<LidarDetection>,
    cv: Vec<CvPose>,
    target: Vec<TargetFix>,
    truth: Vec<TruthRow>,
    lidar_labels: Vec<LidarLabel>,
    lidar_opp: Vec<OpportunityRow>,
    /// The LiDAR's delivery to the roadside unit.
    lidar_link: Option<Link>,
    segments: Vec<Segment>,
    summary: Summary,
}

/// Phases of the route of the target and the CV within one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Warmup,
    SpawnDepart,
    Depart,
    LeaveDepart,
    Loop,
    SpawnApproach,
    Approach,
    Tail,
    Done,
}

impl Phase {
    fn name(self) -> &'static str {
        match self {
            Self::Warmup => "warm-up",
            Self::SpawnDepart => "waiting to enter the departure lane",
            Self::Depart => "depart segment",
            Self::LeaveDepart => "leaving the departure lane",
            Self::Loop => "loop outside the field of view",
            Self::SpawnApproach => "waiting to enter the approach lane",
            Self::Approach => "approach segment",
            Self::Tail => "tail",
            Self::Done => "done",
        }
    }
}

/// Run name of run index `i` (0-based): `run01`, `run02`, …
pub fn run_name(i: usize) -> String {
    format!("run{:02}", i + 1)
}

fn split_of(i: usize, opts: &SimOptions) -> Split {
    if i < opts.calibration_runs {
        Split::Calibration
    } else {
        Split::Evaluation
    }
}

fn run_seed(seed: u64, i: usize) -> u64 {
    let mut s = SplitMix64::new(seed ^ (i as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F));
    s.next_u64()
}

/// Height of the road below the radar, m (the radar is on a lamp post).
const ROAD_UP_M: f64 = -6.0;

struct RunSim<'a> {
    cfg: &'a SimConfig,
    frame: EnuFrame,
    boresight_yaw: f64,
    rng: SplitMix64,
    /// The second radar's own stream, so that the first radar's draws do not depend on it.
    rng2: SplitMix64,
    world: World,
    out: RunOutput,
    scratch_radar: Vec<RadarHit>,
    scratch_lidar: Vec<LidarHit>,
    scratch_opp: Vec<Opportunity>,
}

impl<'a> RunSim<'a> {
    /// How long before red onset the pair should enter `lane`: its free-flow travel time to the
    /// stop line minus a spread (arrive on red), or uniform over the cycle.
    fn spawn_lead_s(&mut self, lane: usize) -> f64 {
        let r = &self.cfg.route;
        let cycle = self.cfg.signal.cycle_s();
        if self.rng.uniform() < r.arrive_on_red_prob {
            let l = self.world.lanes[lane];
            let travel_s = l.stop_u_m / (0.9 * self.cfg.traffic.desired_speed_mps);
            (travel_s - r.arrive_on_red_spread_s * self.rng.uniform()).rem_euclid(cycle)
        } else {
            cycle * self.rng.uniform()
        }
    }

    /// Whether red onset of `lane` is `lead_s` (within one step) away.
    fn spawn_due(&self, lane: usize, t_s: f64, lead_s: f64) -> bool {
        let to_red = self
            .world
            .signal
            .time_to_next_red(self.world.lanes[lane].kind, t_s);
        // Late by up to a few seconds is fine (the lane may have been blocked at the moment).
        (0.0..3.0).contains(&(lead_s - to_red)) || (to_red - lead_s).abs() < 0.011
    }

    fn in_fov(&self, p: &Placed, range_m: f64) -> bool {
        let r = p.east_m.hypot(p.north_m);
        let off = wrap_angle(p.north_m.atan2(p.east_m) - self.boresight_yaw).abs();
        r <= range_m && off <= self.cfg.radar.half_fov_deg.to_radians()
    }

    fn geodetic(&self, e: f64, n: f64) -> Geodetic {
        self.frame.from_enu([e, n, ROAD_UP_M])
    }

    fn record(&mut self, t_ns: i64, in_segment: bool) {
        let placed: Vec<Placed> = self.world.placed().collect();
        let cfg = self.cfg;
        if t_ns % cfg.gnss.period_ns == 0 {
            for p in &placed {
                let g = &cfg.gnss;
                match p.vehicle.role {
                    Role::Cv => {
                        let e = p.east_m + g.sigma_m * self.rng.normal();
                        let n = p.north_m + g.sigma_m * self.rng.normal();
                        let geo = self.geodetic(e, n);
                        let heading = enu_rad_to_compass_deg(p.yaw_rad)
                            + g.heading_sigma_deg * self.rng.normal();
                        self.out.cv.push(CvPose {
                            t_ns,
                            lat_deg: geo.lat_deg,
                            lon_deg: geo.lon_deg,
                            alt_m: geo.alt_m,
                            heading_deg: heading.rem_euclid(360.0),
                            speed_mps: (p.vehicle.v_mps + g.velocity_sigma_mps * self.rng.normal())
                                .max(0.0),
                        });
                    }
                    Role::Target => {
                        let e = p.east_m + g.sigma_m * self.rng.normal();
                        let n = p.north_m + g.sigma_m * self.rng.normal();
                        let geo = self.geodetic(e, n);
                        let (s, c) = p.yaw_rad.sin_cos();
                        let ve = p.vehicle.v_mps * c + g.velocity_sigma_mps * self.rng.normal();
                        let vn = p.vehicle.v_mps * s + g.velocity_sigma_mps * self.rng.normal();
                        if in_segment {
                            let speed = ve.hypot(vn);
                            let bin = MOTION_BIN_EDGES_MPS.iter().filter(|e| speed >= **e).count();
                            self.out.summary.motion_bins[bin] += 1;
                        }
                        self.out.target.push(TargetFix {
                            t_ns,
                            lat_deg: geo.lat_deg,
                            lon_deg: geo.lon_deg,
                            alt_m: geo.alt_m,
                            vel_east_mps: ve,
                            vel_north_mps: vn,
                        });
                    }
                    Role::Background => {}
                }
            }
        }
        if t_ns >= cfg.lidar.phase_ns && (t_ns - cfg.lidar.phase_ns) % cfg.lidar.period_ns == 0 {
            for p in &placed {
                self.out.truth.push(TruthRow {
                    t_ns,
                    vehicle_id: p.vehicle.id,
                    role: p.vehicle.role as u8,
                    east_m: p.east_m,
                    north_m: p.north_m,
                    speed_mps: p.vehicle.v_mps,
                    heading_rad: p.yaw_rad,
                    length_m: p.vehicle.length_m,
                    width_m: p.vehicle.width_m,
                });
            }
            if let Some(cv) = placed.iter().find(|p| p.vehicle.role == Role::Cv) {
                self.lidar(t_ns, cv, &placed);
            }
        }
        if t_ns >= cfg.radar.phase_ns && (t_ns - cfg.radar.phase_ns) % cfg.radar.period_ns == 0 {
            self.radar(t_ns, &placed);
        }
        if let Some(r2) = &cfg.second_radar
            && t_ns >= r2.model.phase_ns
            && (t_ns - r2.model.phase_ns) % r2.model.period_ns == 0
        {
            self.radar2(t_ns, &placed, r2);
        }
    }

    fn lidar(&mut self, t_ns: i64, cv: &Placed, placed: &[Placed]) {
        let before = (
            self.out.lidar.len(),
            self.out.lidar_labels.len(),
            self.out.lidar_opp.len(),
            self.out.summary.lidar_below_0_2,
        );
        self.lidar_frame(t_ns, cv, placed);
        let rows = self.out.lidar.len() - before.0;
        let delivered = match &mut self.out.lidar_link {
            Some(link) => link.deliver(t_ns, t_ns, rows),
            None => true,
        };
        if !delivered {
            self.out.lidar.truncate(before.0);
            self.out.lidar_labels.truncate(before.1);
            self.out.lidar_opp.truncate(before.2);
            self.out.summary.lidar_below_0_2 = before.3;
        }
    }

    fn lidar_frame(&mut self, t_ns: i64, cv: &Placed, placed: &[Placed]) {
        self.scratch_lidar.clear();
        self.scratch_opp.clear();
        sensors::lidar_frame(
            &self.cfg.lidar,
            cv,
            placed,
            &mut self.rng,
            &mut self.scratch_lidar,
            &mut self.scratch_opp,
        );
        let pose = Pose2 {
            t_ns,
            east_m: cv.east_m,
            north_m: cv.north_m,
            yaw_rad: cv.yaw_rad,
        };
        for h in &self.scratch_lidar {
            let (x, y) = enu_to_body(&pose, h.east_m, h.north_m);
            self.out.lidar.push(LidarDetection {
                t_ns,
                x_m: x,
                y_m: y,
                yaw_rad: wrap_angle(h.yaw_rad - cv.yaw_rad),
                length_m: h.length_m,
                width_m: h.width_m,
                confidence: h.confidence,
            });
            self.out.lidar_labels.push(LidarLabel {
                t_ns,
                vehicle_id: h.vehicle_id,
                true_east_m: h.true_east_m,
                true_north_m: h.true_north_m,
            });
            if h.confidence < 0.2 {
                self.out.summary.lidar_below_0_2 += 1;
            }
        }
        self.out.summary.lidar_frames += 1;
        self.out.lidar_opp.extend(
            self.scratch_opp
                .iter()
                .map(|o| OpportunityRow::new(t_ns, o)),
        );
    }

    fn radar(&mut self, t_ns: i64, placed: &[Placed]) {
        let pole = RadarPole {
            model: &self.cfg.radar,
            pole: (0.0, 0.0),
            boresight_yaw: self.boresight_yaw,
            theta: self.cfg.true_calibration,
        };
        radar_step(
            &pole,
            &self.frame,
            t_ns,
            placed,
            &mut self.rng,
            &mut self.out.radar,
            &mut self.scratch_radar,
            &mut self.scratch_opp,
        );
    }

    fn radar2(&mut self, t_ns: i64, placed: &[Placed], r2: &config::SecondRadarConfig) {
        let pole = RadarPole {
            model: &r2.model,
            pole: (r2.east_m, r2.north_m),
            boresight_yaw: compass_deg_to_enu_rad(r2.boresight_deg),
            theta: r2.true_calibration,
        };
        let out = self.out.radar2.get_or_insert_with(RadarOutput::default);
        radar_step(
            &pole,
            &self.frame,
            t_ns,
            placed,
            &mut self.rng2,
            out,
            &mut self.scratch_radar,
            &mut self.scratch_opp,
        );
    }
}

/// One scan of the radar `p` at `t_ns`: what it measures, in its own (miscalibrated) frame and
/// clock, as WGS84 rows of its CSV file, with their labels and opportunities.
#[allow(clippy::too_many_arguments)]
fn radar_step(
    p: &RadarPole<'_>,
    frame: &EnuFrame,
    t_ns: i64,
    placed: &[Placed],
    rng: &mut SplitMix64,
    out: &mut RadarOutput,
    hits: &mut Vec<RadarHit>,
    opp: &mut Vec<Opportunity>,
) {
    hits.clear();
    opp.clear();
    sensors::radar_scan(p.model, p.pole, p.boresight_yaw, placed, rng, hits, opp);
    let theta = p.theta;
    for h in hits.iter() {
        // What an uncalibrated radar reports: its own frame and its own clock.
        let (t_radar, e, n) = theta.invert(t_ns, h.east_m, h.north_m);
        let geo = frame.from_enu([e, n, ROAD_UP_M]);
        let yaw = wrap_angle(h.yaw_rad - theta.yaw_rad);
        let object_id = if h.vehicle_id == 0 {
            out.next_id += 1;
            out.next_id
        } else {
            match out.ids.get(&h.vehicle_id) {
                Some(&(id, last)) if t_ns - last <= 1_500_000_000 => id,
                _ => {
                    out.next_id += 1;
                    out.next_id
                }
            }
        };
        if h.vehicle_id != 0 {
            out.ids.insert(h.vehicle_id, (object_id, t_ns));
        }
        out.objects.push(RadarObject {
            t_radar_ns: t_radar,
            object_id,
            lat_deg: geo.lat_deg,
            lon_deg: geo.lon_deg,
            speed_mps: h.speed_mps,
            heading_deg: enu_rad_to_compass_deg(yaw),
        });
        out.labels.push(RadarLabel {
            t_ns,
            vehicle_id: h.vehicle_id,
            ref_east_m: h.ref_east_m,
            ref_north_m: h.ref_north_m,
        });
    }
    out.scans += 1;
    out.opp
        .extend(opp.iter().map(|o| OpportunityRow::new(t_ns, o)));
    let rows = hits.len();
    let (t_radar, _, _) = theta.invert(t_ns, 0.0, 0.0);
    if let Some(link) = &mut out.link
        && !link.deliver(t_ns, t_radar, rows)
    {
        // Lost on the way: the scan's rows, labels and opportunities are left out.
        out.objects.truncate(out.objects.len() - rows);
        out.labels.truncate(out.labels.len() - rows);
        out.opp.truncate(out.opp.len() - opp.len());
    }
}

/// Simulates run `index`.
fn simulate_run(cfg: &SimConfig, opts: &SimOptions, index: usize) -> Result<RunOutput, SimError> {
    let name = run_name(index);
    let mut rng = SplitMix64::new(run_seed(opts.seed, index));
    // The second radar's stream: its own seed from the run's, never drawn from `rng`.
    let rng2 = SplitMix64::new(run_seed(opts.seed, index) ^ 0x5EC0_4D2A_DA12_0002);
    let offset_s = rng.uniform() * cfg.signal.cycle_s();
    let origin = Geodetic {
        lat_deg: cfg.site.origin_lat_deg,
        lon_deg: cfg.site.origin_lon_deg,
        alt_m: cfg.site.origin_alt_m,
    };
    let mut sim = RunSim {
        cfg,
        frame: EnuFrame::new(origin),
        boresight_yaw: compass_deg_to_enu_rad(cfg.site.boresight_deg),
        world: World::new(cfg, offset_s),
        rng,
        rng2,
        out: RunOutput {
            radar: RadarOutput {
                link: Some(Link::new(
                    cfg.radar.delivery,
                    link_seed(opts.seed, index, 1),
                )),
                ..RadarOutput::default()
            },
            radar2: cfg.second_radar.as_ref().map(|r2| RadarOutput {
                link: Some(Link::new(r2.model.delivery, link_seed(opts.seed, index, 2))),
                ..RadarOutput::default()
            }),
            lidar_link: Some(Link::new(
                cfg.lidar.delivery,
                link_seed(opts.seed, index, 3),
            )),
            ..RunOutput::default()
        },
        scratch_radar: Vec::new(),
        scratch_lidar: Vec::new(),
        scratch_opp: Vec::new(),
    };
    let n_lanes = sim.world.lanes.len();
    let rates: Vec<f64> = sim
        .world
        .lanes
        .iter()
        .map(|l| match l.kind {
            world::LaneKind::Approach => cfg.traffic.approach_veh_per_h_per_lane,
            world::LaneKind::Departure => cfg.traffic.departure_veh_per_h_per_lane,
        })
        .collect();
    let mut next_arrival_s: Vec<f64> = (0..n_lanes)
        .map(|l| exp_gap_s(&mut sim.rng, rates[l]))
        .collect();
    let dep_lane = sim.world.departure_lane(cfg.route.departure_lane);
    let app_lane = sim.world.approach_lane(cfg.route.approach_lane);
    let seg_range = cfg.route.segment_range_m;
    let mut phase = Phase::Warmup;
    let mut phase_t0_s = 0.0;
    // Seconds before red onset at which the pair enters its lane (drawn per segment).
    let mut spawn_lead_s = 0.0;
    let mut seg_start: Option<i64> = None;
    let mut step: i64 = 0;
    loop {
        let t_ns = step * STEP_NS;
        let t_s = t_ns as f64 * 1e-9;
        if t_s > MAX_RUN_S {
            return Err(SimError::Stuck {
                run: name,
                phase: phase.name(),
            });
        }
        // Background arrivals (the pair's lane is kept free while the pair enters it).
        for l in 0..n_lanes {
            while next_arrival_s[l] <= t_s {
                let reserved = (phase == Phase::SpawnDepart && l == dep_lane)
                    || (phase == Phase::SpawnApproach && l == app_lane);
                if !reserved {
                    sim.world.spawn_background(l, &mut sim.rng);
                }
                next_arrival_s[l] += exp_gap_s(&mut sim.rng, rates[l]);
            }
        }
        let target = sim.world.find(Role::Target);
        let in_fov = target.is_some_and(|p| sim.in_fov(&p, seg_range));
        match phase {
            Phase::Warmup if t_s >= cfg.traffic.warmup_s => {
                spawn_lead_s = sim.spawn_lead_s(dep_lane);
                phase = Phase::SpawnDepart;
            }
            Phase::SpawnDepart | Phase::SpawnApproach => {
                // Depart: the target in front of the CV; approach: the CV in front.
                let (lane, front, back, next) = if phase == Phase::SpawnDepart {
                    (dep_lane, Role::Target, Role::Cv, Phase::Depart)
                } else {
                    (app_lane, Role::Cv, Role::Target, Phase::Approach)
                };
                let gap = cfg.route.following_gap_m;
                if sim.spawn_due(lane, t_s, spawn_lead_s)
                    && sim.world.spawn_pair(lane, front, back, gap, &mut sim.rng)
                {
                    phase = next;
                }
            }
            Phase::Depart | Phase::Approach => match (seg_start, in_fov) {
                (None, true) => seg_start = Some(t_ns),
                (Some(start), false) => {
                    let (kind, next) = if phase == Phase::Depart {
                        (SegmentKind::Depart, Phase::LeaveDepart)
                    } else {
                        (SegmentKind::Approach, Phase::Tail)
                    };
                    sim.out.segments.push(Segment {
                        kind,
                        start_ns: start,
                        end_ns: t_ns,
                    });
                    seg_start = None;
                    phase = next;
                    phase_t0_s = t_s;
                }
                _ => {}
            },
            Phase::LeaveDepart
                if sim.world.find(Role::Target).is_none() && sim.world.find(Role::Cv).is_none() =>
            {
                phase = Phase::Loop;
                phase_t0_s = t_s;
            }
            Phase::Loop if t_s - phase_t0_s >= cfg.route.loop_time_s => {
                spawn_lead_s = sim.spawn_lead_s(app_lane);
                phase = Phase::SpawnApproach;
            }
            Phase::Tail if t_s - phase_t0_s >= cfg.route.tail_s => phase = Phase::Done,
            _ => {}
        }
        if phase == Phase::Done {
            break;
        }
        sim.record(t_ns, seg_start.is_some());
        sim.world.step(t_s, STEP_NS as f64 * 1e-9);
        step += 1;
    }
    let s = &mut sim.out.summary;
    s.runs = 1;
    s.segments = sim.out.segments.len();
    s.vehicles = u64::from(sim.world.vehicles.iter().map(|v| v.id).max().unwrap_or(0));
    s.radar_scans = sim.out.radar.scans;
    s.radar_objects = sim.out.radar.objects.len() as u64;
    if let Some(r2) = &sim.out.radar2 {
        s.second_radar_scans = r2.scans;
        s.second_radar_objects = r2.objects.len() as u64;
    }
    s.lidar_detections = sim.out.lidar.len() as u64;
    let lost = |l: &Option<Link>| l.as_ref().map_or(0, |l| l.lost);
    s.radar_lost = lost(&sim.out.radar.link);
    s.second_radar_lost = sim.out.radar2.as_ref().map_or(0, |r| lost(&r.link));
    s.lidar_lost = lost(&sim.out.lidar_link);
    s.cv_gnss = sim.out.cv.len() as u64;
    s.target_gnss = sim.out.target.len() as u64;
    s.simulated_s = step as f64 * STEP_NS as f64 * 1e-9;
    // The id counter also covers vehicles that already left.
    s.vehicles = s.vehicles.max(u64::from(
        sim.out
            .truth
            .iter()
            .map(|r| r.vehicle_id)
            .max()
            .unwrap_or(0),
    ));
    Ok(sim.out)
}

fn exp_gap_s(rng: &mut SplitMix64, per_hour: f64) -> f64 {
    if per_hour <= 0.0 {
        return f64::INFINITY;
    }
    -(1.0 - rng.uniform()).ln() * 3600.0 / per_hour
}

fn write_plain<T: Serialize>(path: &Path, rows: &[T]) -> Result<(), SimError> {
    let io = |e: &dyn std::fmt::Display| SimError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(&e))?;
    }
    let mut w = csv::Writer::from_path(path).map_err(|e| io(&e))?;
    for r in rows {
        w.serialize(r).map_err(|e| io(&e))?;
    }
    w.flush().map_err(|e| io(&e))
}

fn write_text(path: &Path, text: &str) -> Result<(), SimError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| SimError::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        })?;
    }
    std::fs::write(path, text).map_err(|e| SimError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

fn write_run(cfg: &SimConfig, out: &Path, name: &str, r: &RunOutput) -> Result<(), SimError> {
    let dir = out.join(name);
    write_records(&dir.join("radar.csv"), &r.radar.objects)?;
    write_records(&dir.join("lidar.csv"), &r.lidar)?;
    write_records(&dir.join("cv_gnss.csv"), &r.cv)?;
    write_records(&dir.join("target_gnss.csv"), &r.target)?;
    let truth = out.join("truth").join(name);
    write_plain(&truth.join("vehicles.csv"), &r.truth)?;
    write_plain(&truth.join("radar_labels.csv"), &r.radar.labels)?;
    write_plain(&truth.join("lidar_labels.csv"), &r.lidar_labels)?;
    write_plain(&truth.join("radar_opportunities.csv"), &r.radar.opp)?;
    if let (Some(r2), Some(c2)) = (&r.radar2, &cfg.second_radar) {
        let n2 = &c2.name;
        write_records(&dir.join(format!("{n2}.csv")), &r2.objects)?;
        write_plain(&truth.join(format!("{n2}_labels.csv")), &r2.labels)?;
        write_plain(&truth.join(format!("{n2}_opportunities.csv")), &r2.opp)?;
    }
    write_plain(&truth.join("lidar_opportunities.csv"), &r.lidar_opp)?;
    let links = [
        (DEFAULT_RADAR, r.radar.link.as_ref()),
        (
            cfg.second_radar.as_ref().map_or("", |c| c.name.as_str()),
            r.radar2.as_ref().and_then(|o| o.link.as_ref()),
        ),
        ("lidar", r.lidar_link.as_ref()),
    ];
    for (sensor, link) in links {
        let Some(link) = link.filter(|l| l.active()) else {
            continue;
        };
        write_arrivals(&out.join(arrivals_path(name, sensor)), &link.arrivals).map_err(|e| {
            SimError::Io {
                path: arrivals_path(name, sensor),
                message: e.to_string(),
            }
        })?;
        write_plain(&truth.join(format!("{sensor}_delivery.csv")), &link.truth)?;
    }
    Ok(())
}

/// Generates the dataset into `out` (created if needed). `progress(done, total)` is called after
/// each run. Runs are simulated on up to `threads` threads; the files do not depend on it.
pub fn generate(
    cfg: &SimConfig,
    out: &Path,
    opts: &SimOptions,
    threads: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Summary, SimError> {
    cfg.validate().map_err(SimError::Config)?;
    if opts.runs == 0 {
        return Err(SimError::Config(vec!["runs: must be at least 1".into()]));
    }
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<(usize, Result<RunOutput, SimError>)>();
    let mut results: Vec<Option<Summary>> = vec![None; opts.runs];
    let mut segments: Vec<Vec<Segment>> = vec![Vec::new(); opts.runs];
    let mut first_error = None;
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, opts.runs) {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= opts.runs {
                        break;
                    }
                    let r = simulate_run(cfg, opts, i)
                        .and_then(|r| write_run(cfg, out, &run_name(i), &r).map(|()| r));
                    if tx.send((i, r)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut done = 0;
        for (i, r) in rx {
            match r {
                Ok(r) => {
                    results[i] = Some(r.summary.clone());
                    segments[i] = r.segments;
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
            done += 1;
            progress(done, opts.runs);
        }
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    let mut summary = Summary::default();
    for s in results.iter().flatten() {
        summary.add(s);
    }
    let manifest = Manifest {
        format: FORMAT.to_owned(),
        site: Site {
            name: "roadfuse-sim-intersection".to_owned(),
            origin_lat_deg: cfg.site.origin_lat_deg,
            origin_lon_deg: cfg.site.origin_lon_deg,
            origin_alt_m: cfg.site.origin_alt_m,
            boresight_deg: cfg.site.boresight_deg,
        },
        time: TimeBase {
            base: "cv_gnss: t_ns columns are CV GNSS time in ns since the start of the session"
                .to_owned(),
            radar_clock: "radar: own clock in t_radar_ns; the offset is part of the calibration"
                .to_owned(),
        },
        radars: radar_decls(cfg),
        runs: (0..opts.runs)
            .map(|i| Run {
                name: run_name(i),
                split: split_of(i, opts),
                radar: None,
                radars: BTreeMap::new(),
                lidar: None,
                cv_gnss: None,
                target_gnss: None,
                segments: segments[i].clone(),
            })
            .collect(),
    };
    write_text(&out.join("dataset.toml"), &manifest.to_toml())?;
    let mut truth_cal = CalibrationSet::new();
    truth_cal.insert(DEFAULT_RADAR, cfg.true_calibration);
    if let Some(r2) = &cfg.second_radar {
        truth_cal.insert(&r2.name, r2.true_calibration);
    }
    write_text(
        &out.join("truth").join("calibration.toml"),
        &truth_cal
            .to_toml("The radars' true miscalibration theta; roadfuse calibrate must recover it."),
    )?;
    let sim_text = toml::to_string(cfg).map_err(|e| SimError::Io {
        path: SIM_FILE.into(),
        message: e.to_string(),
    })?;
    write_text(
        &out.join(SIM_FILE),
        &format!("{}\n{sim_text}", sim_header(opts)),
    )?;
    Ok(summary)
}

/// The `[[radar]]` declarations of a simulated dataset: the first radar (`radar`, at the
/// origin, facing `site.boresight_deg`) and the second when configured, each with the reference
/// point its model measures. A near-face radar's offset is half the mean vehicle length (the
/// simulator measures half of each vehicle's own length).
fn radar_decls(cfg: &SimConfig) -> Vec<RadarDecl> {
    let half_length_m = 0.25 * (cfg.traffic.length_m[0] + cfg.traffic.length_m[1]);
    let decl = |name: &str, m: &config::RadarModel| RadarDecl {
        name: name.to_owned(),
        reports: m.reports,
        face_offset_m: (m.reports == Reports::NearFace).then_some(half_length_m),
        east_m: None,
        north_m: None,
        boresight_deg: None,
    };
    let mut out = vec![decl(DEFAULT_RADAR, &cfg.radar)];
    if let Some(r2) = &cfg.second_radar {
        out.push(RadarDecl {
            east_m: Some(r2.east_m),
            north_m: Some(r2.north_m),
            boresight_deg: Some(r2.boresight_deg),
            ..decl(&r2.name, &r2.model)
        });
    }
    out
}

/// The folder of the bundled default scenario inside `cache_dir`, keyed by the simulator's
/// configuration and options so that a change regenerates it.
pub fn default_scenario_dir(cache_dir: &Path, cfg: &SimConfig, opts: &SimOptions) -> PathBuf {
    let key = format!("{cfg:?}{opts:?}{}", env!("CARGO_PKG_VERSION"));
    let h = crate::fnv1a64(key.as_bytes());
    cache_dir.join(format!("sim-{h:016x}"))
}

/// Options of the small default scenario the main job uses with no arguments: 3 runs (1
/// calibration, 2 evaluation), seed 1, default configuration.
pub const DEFAULT_SCENARIO: SimOptions = SimOptions {
    runs: 3,
    calibration_runs: 1,
    seed: 1,
};

/// The default scenario inside `cache_dir`, generated on first use. Returns its folder and, when
/// it was generated now, the summary. Generation goes to a temporary folder that is renamed into
/// place, so an interrupted first use never leaves a half-written dataset behind.
pub fn ensure_default_scenario(
    cache_dir: &Path,
    threads: usize,
) -> Result<(PathBuf, Option<Summary>), SimError> {
    let cfg = SimConfig::default();
    let dir = default_scenario_dir(cache_dir, &cfg, &DEFAULT_SCENARIO);
    if dir.join(crate::manifest::MANIFEST_FILE).is_file() {
        return Ok((dir, None));
    }
    let tmp = dir.with_extension(format!("tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let summary = generate(&cfg, &tmp, &DEFAULT_SCENARIO, threads, &mut |_, _| {})?;
    match std::fs::rename(&tmp, &dir) {
        Ok(()) => Ok((dir, Some(summary))),
        // Another process won the race: use its copy.
        Err(_) if dir.join(crate::manifest::MANIFEST_FILE).is_file() => {
            let _ = std::fs::remove_dir_all(&tmp);
            Ok((dir, None))
        }
        Err(e) => Err(SimError::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        }),
    }
}
