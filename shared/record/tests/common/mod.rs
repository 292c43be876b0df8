//! Shared helpers of the recording tests: scratch directories, frames with NaN payloads and
//! edge values, and a tiny deterministic xorshift.

#![allow(dead_code)]

use std::path::PathBuf;

use roadfuse_wire::{
    Detection, DetectionFrame, FLAG_END_OF_STREAM, FLAG_INPUT_GAP, MAX_DETECTIONS, MAX_TRACKS,
    TrackFrame, TrackState, TrackStatus,
};

/// A fresh, empty scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir()
        .join("roadfuse-record-tests")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A quiet NaN with a payload, to check that payloads survive.
pub fn nan_with_payload(payload: u64) -> f64 {
    f64::from_bits(0x7ff8_0000_0000_0000 | (payload & 0x0007_ffff_ffff_ffff))
}

/// A valid detection frame of `count` detections whose values vary with `seed`: absent
/// values are NaNs with distinct payloads; some detections carry motion and covariance.
pub fn detection_frame(
    sensor_id: u16,
    sequence: u64,
    count: usize,
    seed: u64,
) -> Box<DetectionFrame> {
    let mut f = DetectionFrame::boxed(sensor_id, sequence, 1_000_000 * sequence as i64 - 5);
    f.header.publish_mono_ns = 7_000 + sequence as i64;
    for i in 0..count.min(MAX_DETECTIONS) {
        let k = seed.wrapping_mul(31).wrapping_add(i as u64);
        let mut d = Detection::at(k as f64 * 0.125 - 40.0, -(i as f64) * 1.5e-3)
            .with_confidence(((k % 100) as f32) / 100.0)
            .with_object_id(0xA1B2_0000 | i as u32);
        if i % 3 == 1 {
            d = d.with_motion(3.25 + i as f64, -0.5);
        } else {
            d.speed_mps = nan_with_payload(k + 1);
            d.heading_rad = -nan_with_payload(k + 2); // sign bit set too
        }
        if i % 4 == 2 {
            d = d.with_covariance(0.5, 0.125, 0.75);
        } else {
            d.cov_xx_m2 = nan_with_payload(k + 3);
            d.cov_xy_m2 = nan_with_payload(0);
            d.cov_yy_m2 = nan_with_payload(0x5_5555);
        }
        if i == 0 {
            d.x_m = -0.0;
        }
        f.push(d).expect("valid detection");
    }
    f
}

/// A valid track frame with `count` tracks.
pub fn track_frame(step: u64, count: usize) -> Box<TrackFrame> {
    let mut f = TrackFrame::boxed(step, 100_000 * step as i64);
    f.header.publish_mono_ns = 9_000 + step as i64;
    f.header.newest_input_mono_ns = 8_500 + step as i64;
    f.header.revision = (step % 3) as u32;
    for i in 0..count.min(MAX_TRACKS) {
        let mut p_upper = [0.0; 15];
        for (j, p) in p_upper.iter_mut().enumerate() {
            *p = (i * 15 + j) as f64 * 1e-3 + f64::MIN_POSITIVE;
        }
        f.push(TrackState {
            id: 1 + i as u64,
            status: if i % 2 == 0 {
                TrackStatus::Confirmed as u32
            } else {
                TrackStatus::Tentative as u32
            },
            hits: i as u32,
            misses: (i % 5) as u32,
            reserved: 0,
            x: [i as f64, -(i as f64), 12.0, 0.1 * step as f64, -0.0],
            p_upper,
        })
        .expect("valid track");
    }
    if count >= MAX_TRACKS {
        f.header.truncated = 1;
    }
    f
}

/// Detection frames covering the edge cases: empty, full, end-of-stream, input gap.
pub fn edge_detection_frames(sensor_id: u16) -> Vec<Box<DetectionFrame>> {
    let mut out = vec![
        detection_frame(sensor_id, 0, 0, 1),
        detection_frame(sensor_id, 1, 1, 2),
        detection_frame(sensor_id, 2, MAX_DETECTIONS, 3),
        detection_frame(sensor_id, 3, 7, 4),
    ];
    out[3].header.flags = FLAG_INPUT_GAP;
    let mut eos = detection_frame(sensor_id, 4, 0, 5);
    eos.header.flags = FLAG_END_OF_STREAM;
    out.push(eos);
    out
}

/// xorshift64*: enough randomness for byte flips, no dependency.
pub struct XorShift(pub u64);

impl XorShift {
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}
