//! The simulated intersection: lanes, the two-phase signal, vehicles and the Intelligent Driver
//! Model (IDM) car-following that makes them queue, stop, wait and go.

use roadfuse_fusion::synthetic::SplitMix64;

use super::config::{SignalConfig, SimConfig, TrafficConfig};

/// What a vehicle is in the experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Other traffic.
    Background = 0,
    /// The instrumented target vehicle (the reference).
    Target = 1,
    /// The connected vehicle carrying the LiDAR.
    Cv = 2,
}

/// Which signal phase governs a lane's stop line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    /// Toward the intersection (stops at the approach stop line).
    Approach,
    /// Away from the intersection (enters from the cross street through its own stop line).
    Departure,
}

/// A straight lane: vehicles move from `u = 0` at `start` along `yaw_rad` to `u = length_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lane {
    /// Approach or departure.
    pub kind: LaneKind,
    /// ENU start point (east, north), m.
    pub start: (f64, f64),
    /// ENU direction of travel, rad.
    pub yaw_rad: f64,
    /// Length, m.
    pub length_m: f64,
    /// Position of the stop line along the lane, m.
    pub stop_u_m: f64,
}

impl Lane {
    /// ENU position of lane coordinate `u`.
    pub fn point(&self, u_m: f64) -> (f64, f64) {
        let (s, c) = self.yaw_rad.sin_cos();
        (self.start.0 + u_m * c, self.start.1 + u_m * s)
    }
}

/// One vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Unique id within a run, from 1.
    pub id: u32,
    /// Role in the experiment.
    pub role: Role,
    /// Index into [`World::lanes`].
    pub lane: usize,
    /// Centre position along the lane, m.
    pub u_m: f64,
    /// Speed, m/s.
    pub v_mps: f64,
    /// Desired speed, m/s.
    pub desired_mps: f64,
    /// Length, m.
    pub length_m: f64,
    /// Width, m.
    pub width_m: f64,
}

/// A vehicle's pose in ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    /// The vehicle.
    pub vehicle: Vehicle,
    /// East, m.
    pub east_m: f64,
    /// North, m.
    pub north_m: f64,
    /// ENU heading, rad.
    pub yaw_rad: f64,
}

/// Signal state of one stop line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Light {
    /// Go.
    Green,
    /// Stop if you comfortably can.
    Amber,
    /// Stop.
    Red,
}

/// The two-phase signal with a per-run offset.
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    cfg: SignalConfig,
    offset_s: f64,
}

impl Signal {
    /// A signal whose cycle starts `offset_s` into the approach green.
    pub fn new(cfg: SignalConfig, offset_s: f64) -> Self {
        Self { cfg, offset_s }
    }

    /// Seconds from `t_s` until the light of `kind` next turns red (amber ends); in (0, cycle].
    pub fn time_to_next_red(&self, kind: LaneKind, t_s: f64) -> f64 {
        let c = &self.cfg;
        let cycle = c.cycle_s();
        let approach_end = c.approach_green_s + c.amber_s + c.all_red_s;
        let red_start = match kind {
            LaneKind::Approach => c.approach_green_s + c.amber_s,
            LaneKind::Departure => approach_end + c.departure_green_s + c.amber_s,
        };
        let phase = (t_s + self.offset_s).rem_euclid(cycle);
        let d = (red_start - phase).rem_euclid(cycle);
        if d == 0.0 { cycle } else { d }
    }

    /// The light at a lane kind's stop line at time `t_s`.
    pub fn light(&self, kind: LaneKind, t_s: f64) -> Light {
        let c = &self.cfg;
        let phase = (t_s + self.offset_s).rem_euclid(c.cycle_s());
        let approach_end = c.approach_green_s + c.amber_s + c.all_red_s;
        let (local, green) = match kind {
            LaneKind::Approach => (phase, c.approach_green_s),
            LaneKind::Departure => (phase - approach_end, c.departure_green_s),
        };
        if (0.0..green).contains(&local) {
            Light::Green
        } else if (green..green + c.amber_s).contains(&local) {
            Light::Amber
        } else {
            Light::Red
        }
    }
}

/// The road, the signal and everything on it.
#[derive(Debug, Clone)]
pub struct World {
    /// Approach lanes first, then departure lanes.
    pub lanes: Vec<Lane>,
    /// Vehicles, in no particular order.
    pub vehicles: Vec<Vehicle>,
    /// The signal.
    pub signal: Signal,
    traffic: TrafficConfig,
    next_id: u32,
    n_approach: usize,
}

impl World {
    /// Builds the lanes of `cfg.site` with the signal at `signal_offset_s`.
    pub fn new(cfg: &SimConfig, signal_offset_s: f64) -> Self {
        let s = &cfg.site;
        let mut lanes = Vec::new();
        for &y in &s.approach_lanes_y_m {
            let stop = s.stop_line_x_m - s.approach_entry_x_m;
            lanes.push(Lane {
                kind: LaneKind::Approach,
                start: (s.approach_entry_x_m, y),
                yaw_rad: 0.0,
                length_m: stop + s.approach_downstream_m,
                stop_u_m: stop,
            });
        }
        for &y in &s.departure_lanes_y_m {
            lanes.push(Lane {
                kind: LaneKind::Departure,
                start: (s.stop_line_x_m + s.departure_upstream_m, y),
                yaw_rad: core::f64::consts::PI,
                length_m: s.departure_upstream_m + (s.stop_line_x_m - s.departure_exit_x_m),
                stop_u_m: s.departure_upstream_m,
            });
        }
        Self {
            lanes,
            vehicles: Vec::new(),
            signal: Signal::new(cfg.signal.clone(), signal_offset_s),
            traffic: cfg.traffic.clone(),
            next_id: 1,
            n_approach: s.approach_lanes_y_m.len(),
        }
    }

    /// Index of approach lane `i`.
    pub fn approach_lane(&self, i: usize) -> usize {
        i
    }

    /// Index of departure lane `i`.
    pub fn departure_lane(&self, i: usize) -> usize {
        self.n_approach + i
    }

    /// Rear position of the last vehicle near the entry of `lane` (∞ when empty).
    fn entry_clearance_m(&self, lane: usize) -> f64 {
        self.vehicles
            .iter()
            .filter(|v| v.lane == lane)
            .map(|v| v.u_m - 0.5 * v.length_m)
            .fold(f64::INFINITY, f64::min)
    }

    /// Draws a vehicle body and desired speed.
    fn body(&self, rng: &mut SplitMix64) -> (f64, f64, f64) {
        let t = &self.traffic;
        let len = t.length_m[0] + (t.length_m[1] - t.length_m[0]) * rng.uniform();
        let wid = t.width_m[0] + (t.width_m[1] - t.width_m[0]) * rng.uniform();
        let v0 = t.desired_speed_mps + t.desired_speed_spread_mps * (2.0 * rng.uniform() - 1.0);
        (len, wid, v0)
    }

    /// Adds a background vehicle at the entry of `lane` if there is room; returns whether it did.
    pub fn spawn_background(&mut self, lane: usize, rng: &mut SplitMix64) -> bool {
        let (len, wid, v0) = self.body(rng);
        let room = self.entry_clearance_m(lane);
        let need = len + self.traffic.min_gap_m + 8.0;
        if room < need {
            return false;
        }
        let u = 0.5 * len;
        // Enter at a speed that the IDM gap to the vehicle ahead allows.
        let v = if room.is_finite() {
            v0.min(((room - need) / self.traffic.time_headway_s).max(0.0))
        } else {
            v0
        };
        self.push(Role::Background, lane, u, v, v0, len, wid);
        true
    }

    /// Adds the route pair (target and CV) at the entry of `lane` if there is room: `front`
    /// ahead, `back` behind by `gap_m`. Returns whether it did.
    pub fn spawn_pair(
        &mut self,
        lane: usize,
        front: Role,
        back: Role,
        gap_m: f64,
        rng: &mut SplitMix64,
    ) -> bool {
        let (len_b, wid_b, _) = self.body(rng);
        let (len_f, wid_f, _) = self.body(rng);
        let need = len_b + gap_m + len_f + self.traffic.min_gap_m + 10.0;
        if self.entry_clearance_m(lane) < need {
            return false;
        }
        let u_back = 0.5 * len_b;
        let u_front = u_back + 0.5 * len_b + gap_m + 0.5 * len_f;
        let v0 = self.traffic.desired_speed_mps;
        self.push(front, lane, u_front, v0 * 0.8, v0, len_f, wid_f);
        self.push(back, lane, u_back, v0 * 0.8, v0, len_b, wid_b);
        true
    }

    #[allow(clippy::too_many_arguments)]
    fn push(
        &mut self,
        role: Role,
        lane: usize,
        u_m: f64,
        v_mps: f64,
        desired_mps: f64,
        length_m: f64,
        width_m: f64,
    ) {
        self.vehicles.push(Vehicle {
            id: self.next_id,
            role,
            lane,
            u_m,
            v_mps,
            desired_mps,
            length_m,
            width_m,
        });
        self.next_id += 1;
    }

    /// The IDM acceleration toward a free-road speed `v0` with a gap `gap_m` to an obstacle
    /// moving at `v_lead`.
    fn idm(&self, v: f64, v0: f64, gap_m: f64, v_lead: f64) -> f64 {
        let t = &self.traffic;
        let free = 1.0 - (v / v0).powi(4);
        if !gap_m.is_finite() {
            return t.max_accel_mps2 * free;
        }
        let dv = v - v_lead;
        let s_star = t.min_gap_m
            + (v * t.time_headway_s
                + v * dv / (2.0 * (t.max_accel_mps2 * t.comfort_decel_mps2).sqrt()))
            .max(0.0);
        let gap = gap_m.max(0.1);
        t.max_accel_mps2 * (free - (s_star / gap).powi(2))
    }

    /// Advances every vehicle by `dt_s` at time `t_s` and removes those past their lane's end.
    pub fn step(&mut self, t_s: f64, dt_s: f64) {
        // Leader of each vehicle: the nearest vehicle ahead in the same lane, or the stop line.
        let accel: Vec<f64> = self
            .vehicles
            .iter()
            .map(|me| {
                let lane = self.lanes[me.lane];
                let front = me.u_m + 0.5 * me.length_m;
                let mut gap = f64::INFINITY;
                let mut v_lead = 0.0;
                let mut lead_role = None;
                for other in &self.vehicles {
                    if other.lane == me.lane && other.u_m > me.u_m {
                        let g = other.u_m - 0.5 * other.length_m - front;
                        if g < gap {
                            gap = g;
                            v_lead = other.v_mps;
                            lead_role = Some(other.role);
                        }
                    }
                }
                // The experiment pair drives as a pair: the target follows the CV through the
                // light instead of being split from it by an amber phase.
                let follows_cv = me.role == Role::Target && lead_role == Some(Role::Cv);
                let to_stop = lane.stop_u_m - front;
                if to_stop > -0.5 && !follows_cv {
                    let stop = match self.signal.light(lane.kind, t_s) {
                        Light::Green => false,
                        Light::Red => true,
                        // Stop on amber only when the comfortable stopping distance allows it.
                        Light::Amber => {
                            to_stop > me.v_mps * me.v_mps / (2.0 * self.traffic.comfort_decel_mps2)
                        }
                    };
                    if stop && to_stop.max(0.0) < gap {
                        gap = to_stop.max(0.0);
                        v_lead = 0.0;
                    }
                }
                self.idm(me.v_mps, me.desired_mps, gap, v_lead).max(-8.0)
            })
            .collect();
        for (v, a) in self.vehicles.iter_mut().zip(accel) {
            let v_new = v.v_mps + a * dt_s;
            if v_new <= 0.0 {
                // Stop within the step (ballistic update).
                if a < 0.0 {
                    v.u_m += -v.v_mps * v.v_mps / (2.0 * a);
                }
                v.v_mps = 0.0;
            } else {
                v.u_m += v.v_mps * dt_s + 0.5 * a * dt_s * dt_s;
                v.v_mps = v_new;
            }
        }
        let lanes = &self.lanes;
        self.vehicles
            .retain(|v| v.u_m - 0.5 * v.length_m <= lanes[v.lane].length_m);
    }

    /// Every vehicle with its ENU pose.
    pub fn placed(&self) -> impl Iterator<Item = Placed> + '_ {
        self.vehicles.iter().map(|v| {
            let lane = &self.lanes[v.lane];
            let (e, n) = lane.point(v.u_m);
            Placed {
                vehicle: *v,
                east_m: e,
                north_m: n,
                yaw_rad: lane.yaw_rad,
            }
        })
    }

    /// The vehicle with `role` (target or CV), if it is on the road.
    pub fn find(&self, role: Role) -> Option<Placed> {
        self.placed().find(|p| p.vehicle.role == role)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signal_phases_alternate() {
        let cfg = SignalConfig::default();
        let s = Signal::new(cfg.clone(), 0.0);
        assert_eq!(s.light(LaneKind::Approach, 1.0), Light::Green);
        assert_eq!(s.light(LaneKind::Departure, 1.0), Light::Red);
        let t_dep = cfg.approach_green_s + cfg.amber_s + cfg.all_red_s + 1.0;
        assert_eq!(s.light(LaneKind::Approach, t_dep), Light::Red);
        assert_eq!(s.light(LaneKind::Departure, t_dep), Light::Green);
        assert_eq!(
            s.light(LaneKind::Approach, cfg.approach_green_s + 0.5),
            Light::Amber
        );
        assert_eq!(
            s.light(LaneKind::Approach, cfg.cycle_s() + 1.0),
            Light::Green
        );
    }

    #[test]
    fn time_to_next_red_points_at_the_red_onset() {
        let cfg = SignalConfig::default();
        let s = Signal::new(cfg.clone(), 7.0);
        for kind in [LaneKind::Approach, LaneKind::Departure] {
            for t in [0.0, 13.3, 41.0, 59.9] {
                let d = s.time_to_next_red(kind, t);
                assert!(d > 0.0 && d <= cfg.cycle_s());
                assert_ne!(s.light(kind, t + d - 0.01), Light::Red, "{kind:?} t={t}");
                assert_eq!(s.light(kind, t + d + 0.01), Light::Red, "{kind:?} t={t}");
            }
        }
    }

    #[test]
    fn vehicles_queue_at_red_and_go_at_green() {
        let cfg = SimConfig::default();
        // Offset so that the approach is red from t = 0 for a while.
        let offset = cfg.signal.approach_green_s + cfg.signal.amber_s;
        let mut w = World::new(&cfg, offset);
        let mut rng = SplitMix64::new(1);
        assert!(w.spawn_background(0, &mut rng));
        let lane = w.lanes[0];
        let mut t = 0.0;
        // Red lasts all-red + departure phase: 2 + 26 + 3 + 2 = 33 s. Drive 25 s: stopped before the line.
        while t < 30.0 {
            w.step(t, 0.01);
            t += 0.01;
        }
        let v = w.vehicles[0];
        assert!(v.v_mps < 0.05, "stopped at red, v = {}", v.v_mps);
        let front = v.u_m + 0.5 * v.length_m;
        assert!(
            front <= lane.stop_u_m + 0.01 && front > lane.stop_u_m - 3.0,
            "at the line: {front}"
        );
        while t < 45.0 {
            w.step(t, 0.01);
            t += 0.01;
        }
        assert!(
            w.vehicles.is_empty() || w.vehicles[0].u_m > lane.stop_u_m,
            "went at green"
        );
    }

    #[test]
    fn followers_keep_a_gap() {
        let cfg = SimConfig::default();
        let mut w = World::new(&cfg, 0.0);
        let mut rng = SplitMix64::new(2);
        let mut t = 0.0f64;
        let mut min_gap = f64::INFINITY;
        while t < 120.0 {
            if (t * 100.0).round() as i64 % 300 == 0 {
                w.spawn_background(1, &mut rng);
            }
            w.step(t, 0.01);
            let mut vs: Vec<_> = w.vehicles.iter().filter(|v| v.lane == 1).copied().collect();
            vs.sort_by(|a, b| a.u_m.total_cmp(&b.u_m));
            for p in vs.windows(2) {
                min_gap = min_gap
                    .min((p[1].u_m - 0.5 * p[1].length_m) - (p[0].u_m + 0.5 * p[0].length_m));
            }
            t += 0.01;
        }
        assert!(min_gap > 0.5, "no collisions, min gap {min_gap}");
    }
}
