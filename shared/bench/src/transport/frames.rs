//! The frames of the transport benchmark: what a ping carries, how the peer turns it into an
//! echo, and the byte-for-byte check of an echo against its ping. Every transport sends these
//! same frames, so the figures compare like with like.

use anyhow::{Result, ensure};
use roadfuse_wire::{Detection, DetectionFrame, MAX_DETECTIONS};

use super::{ECHO_SENSOR_ID, PING_SENSOR_ID};

/// The `i`-th detection of ping `seq`: every field set, so that a lost or stale byte shows.
pub(super) fn ping_detection(seq: u64, i: usize) -> Detection {
    Detection::at((seq % 1024) as f64 + i as f64 * 0.5, -(i as f64))
        .with_motion(12.5, 0.25)
        .with_covariance(0.09, 0.01, 0.09)
        .with_confidence(0.875)
        .with_object_id(i as u32 + 1)
}

/// Fills a zeroed frame as ping `seq` with `n` detections.
pub(super) fn fill_ping(f: &mut DetectionFrame, seq: u64, n: usize) {
    f.header.sensor_id = PING_SENSOR_ID;
    f.header.sequence = seq;
    let n = n.min(MAX_DETECTIONS);
    for (i, d) in f.detections.iter_mut().take(n).enumerate() {
        *d = ping_detection(seq, i);
    }
    f.header.count = n as u32;
}

/// Fills a zeroed frame as the echo of `ping`, received at `recv_ns`.
pub(super) fn fill_echo(ping: &DetectionFrame, echo: &mut DetectionFrame, recv_ns: i64) {
    let dets = ping.detections();
    echo.header.sensor_id = ECHO_SENSOR_ID;
    echo.header.sequence = ping.header.sequence;
    echo.header.stamp_ns = recv_ns;
    echo.detections[..dets.len()].copy_from_slice(dets);
    echo.header.count = dets.len() as u32;
}

/// Checks that `echo` answers ping `seq` of `n` detections, byte for byte.
pub(super) fn check_echo(echo: &DetectionFrame, seq: u64, n: usize) -> Result<()> {
    let h = &echo.header;
    ensure!(
        h.sensor_id == ECHO_SENSOR_ID && h.sequence == seq && h.count as usize == n,
        "unexpected echo: sensor {} sequence {} with {} detections, expected sensor {ECHO_SENSOR_ID} \
         sequence {seq} with {n}",
        h.sensor_id,
        h.sequence,
        h.count
    );
    for (i, d) in echo.detections().iter().enumerate() {
        ensure!(
            *d == ping_detection(seq, i),
            "echo {seq}: detection {i} differs from the ping's"
        );
    }
    Ok(())
}

/// The all-zero detection (the state of a freshly loaned, zeroed slot).
const ZERO_DETECTION: Detection = Detection {
    x_m: 0.0,
    y_m: 0.0,
    speed_mps: 0.0,
    heading_rad: 0.0,
    cov_xx_m2: 0.0,
    cov_xy_m2: 0.0,
    cov_yy_m2: 0.0,
    confidence: 0.0,
    object_id: 0,
};

/// Zeroes a recycled frame (as `init_in_place` does a loaned slot).
pub(super) fn zero_frame(f: &mut DetectionFrame) {
    f.reset(0, 0, 0);
    f.detections.fill(ZERO_DETECTION);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echo_check_catches_a_wrong_frame() {
        let mut ping = DetectionFrame::boxed(0, 0, 0);
        fill_ping(&mut ping, 3, 4);
        let mut echo = DetectionFrame::boxed(0, 0, 0);
        fill_echo(&ping, &mut echo, 1234);
        assert_eq!(echo.header.stamp_ns, 1234);
        check_echo(&echo, 3, 4).expect("a proper echo");
        assert!(check_echo(&echo, 4, 4).is_err(), "sequence");
        assert!(check_echo(&echo, 3, 5).is_err(), "count");
        echo.detections[2].object_id = 0;
        assert!(check_echo(&echo, 3, 4).is_err(), "content");
    }

    #[test]
    fn a_recycled_frame_is_zeroed_like_a_fresh_loan() {
        let mut f = DetectionFrame::boxed(0, 0, 0);
        fill_ping(&mut f, 9, MAX_DETECTIONS);
        zero_frame(&mut f);
        let fresh = DetectionFrame::boxed(0, 0, 0);
        assert_eq!(f.header, fresh.header);
        assert!(
            f.detections
                .iter()
                .zip(fresh.detections.iter())
                .all(|(a, b)| a == b)
        );
    }
}
