//! The crossbeam implementation of the transport traits: bounded in-process channels between
//! the threads of one process, with boxed frames recycled through a return channel so that
//! steady-state sending allocates nothing (the offline evaluation runs the driver and tracker
//! code over them).

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError, bounded};
use roadfuse_wire::{DetectionFrame, TrackFrame};

use super::{
    DetectionSink, DetectionSource, TrackSink, TrackSource, TransportError, WireFrame, reinit,
};
use crate::clock::monotonic_ns;

/// The sending end of a recycling channel: frames go out on `tx` and come back, once read, on
/// `recycle`.
struct SendEnd<T> {
    tx: Sender<Box<T>>,
    recycle: Receiver<Box<T>>,
    name: String,
}

/// The receiving end of a recycling channel.
struct RecvEnd<T> {
    rx: Receiver<Box<T>>,
    recycle: Sender<Box<T>>,
}

/// A bounded channel of `capacity` frames with `capacity + 2` frames from `fresh` preallocated
/// and recycled.
fn recycling_pair<T>(
    name: &str,
    capacity: usize,
    fresh: impl Fn() -> Box<T>,
) -> (SendEnd<T>, RecvEnd<T>) {
    let (tx, rx) = bounded(capacity);
    let (rtx, rrx) = bounded(capacity + 2);
    for _ in 0..capacity + 2 {
        let _ = rtx.try_send(fresh());
    }
    (
        SendEnd {
            tx,
            recycle: rrx,
            name: name.to_owned(),
        },
        RecvEnd { rx, recycle: rtx },
    )
}

impl<T: WireFrame> SendEnd<T> {
    fn disconnected(&self) -> TransportError {
        TransportError::Disconnected {
            channel: self.name.clone(),
        }
    }

    /// Builds a recycled frame in place from the state of a freshly loaned iceoryx2 slot, and
    /// stamps it.
    fn fill(frame: &mut T, build: &mut dyn FnMut(&mut T)) {
        let f = reinit(frame);
        build(f);
        f.stamp_publish(monotonic_ns());
    }
}

impl<T> RecvEnd<T> {
    /// Calls `read` with the next frame, if one is there, and sends the frame back for reuse.
    fn try_read(&self, read: &mut dyn FnMut(&T)) -> Result<bool, TryRecvError> {
        let frame = self.rx.try_recv()?;
        read(&frame);
        let _ = self.recycle.try_send(frame);
        Ok(true)
    }
}

/// Sending half of an in-process detection channel.
pub struct ChannelDetectionSender(SendEnd<DetectionFrame>);

/// Receiving half of an in-process detection channel.
pub struct ChannelDetectionReceiver {
    end: RecvEnd<DetectionFrame>,
    disconnected: bool,
}

/// A bounded in-process detection channel of `capacity` frames (back-pressure when full), with
/// `capacity + 2` frames preallocated and recycled.
pub fn channel_pair(
    name: &str,
    capacity: usize,
) -> (ChannelDetectionSender, ChannelDetectionReceiver) {
    let (tx, rx) = recycling_pair(name, capacity, || DetectionFrame::boxed(0, 0, 0));
    (
        ChannelDetectionSender(tx),
        ChannelDetectionReceiver {
            end: rx,
            disconnected: false,
        },
    )
}

impl DetectionSink for ChannelDetectionSender {
    fn send(&mut self, build: &mut dyn FnMut(&mut DetectionFrame)) -> Result<(), TransportError> {
        // Waiting for a recycled frame is the back-pressure: all frames are in flight.
        let mut frame = self.0.recycle.recv().map_err(|_| self.0.disconnected())?;
        SendEnd::fill(frame.as_mut(), build);
        self.0.tx.send(frame).map_err(|_| self.0.disconnected())
    }

    fn subscribers(&self) -> usize {
        // In-process wiring always connects the receiver before the sender is used.
        1
    }
}

impl DetectionSource for ChannelDetectionReceiver {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        match self.end.try_read(read) {
            Ok(read) => Ok(read),
            Err(TryRecvError::Empty) => Ok(false),
            Err(TryRecvError::Disconnected) => {
                self.disconnected = true;
                Ok(false)
            }
        }
    }

    fn is_disconnected(&self) -> bool {
        self.disconnected
    }
}

/// Sending half of an in-process track channel (drops frames when the reader is behind, like
/// the tracks service).
pub struct ChannelTrackSender(SendEnd<TrackFrame>);

/// Receiving half of an in-process track channel.
pub struct ChannelTrackReceiver(RecvEnd<TrackFrame>);

/// A bounded in-process track channel.
pub fn track_channel_pair(
    name: &str,
    capacity: usize,
) -> (ChannelTrackSender, ChannelTrackReceiver) {
    let (tx, rx) = recycling_pair(name, capacity, || TrackFrame::boxed(0, 0));
    (ChannelTrackSender(tx), ChannelTrackReceiver(rx))
}

impl TrackSink for ChannelTrackSender {
    fn send(&mut self, build: &mut dyn FnMut(&mut TrackFrame)) -> Result<(), TransportError> {
        let Ok(mut frame) = self.0.recycle.try_recv() else {
            // Every frame is queued at a slow reader: drop this one, as the tracks service does.
            return Ok(());
        };
        SendEnd::fill(frame.as_mut(), build);
        match self.0.tx.try_send(frame) {
            Ok(()) | Err(TrySendError::Full(_)) => Ok(()),
            Err(TrySendError::Disconnected(_)) => Err(self.0.disconnected()),
        }
    }
}

impl TrackSource for ChannelTrackReceiver {
    fn try_recv(&mut self, read: &mut dyn FnMut(&TrackFrame)) -> Result<bool, TransportError> {
        Ok(self.0.try_read(read).unwrap_or(false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_wire::Detection;

    #[test]
    fn channel_round_trip_keeps_order_and_content() {
        let (mut tx, mut rx) = channel_pair("test", 4);
        let producer = std::thread::spawn(move || {
            for i in 0..100u64 {
                tx.send(&mut |f| {
                    f.header.sequence = i;
                    f.push(Detection::at(i as f64, 0.0)).expect("room");
                })
                .expect("send");
            }
        });
        let mut got = Vec::new();
        while got.len() < 100 {
            rx.try_recv(&mut |f| {
                got.push((
                    f.header.sequence,
                    f.detections()[0].x_m,
                    f.header.publish_mono_ns,
                ))
            })
            .expect("recv");
        }
        producer.join().expect("producer");
        assert!(!rx.try_recv(&mut |_| {}).expect("recv"), "nothing left");
        for (i, (seq, x, mono)) in got.iter().enumerate() {
            assert_eq!((*seq, *x), (i as u64, i as f64));
            assert!(*mono > 0);
        }
        assert!(rx.is_disconnected());
    }
}
