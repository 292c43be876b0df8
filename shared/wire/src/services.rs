//! Service names and settings, defined once for every publisher and subscriber (DESIGN §4).
//!
//! Names are hierarchical: `roadfuse/<site>/sensors/<sensor>/detections`, `roadfuse/<site>/tracks`,
//! `roadfuse/<site>/stats`, and the two event services that wake a waiting reader:
//! `roadfuse/<site>/detections/ready` (every detection publisher of the site notifies it after a
//! send; the tracker listens) and `roadfuse/<site>/tracks/ready` (the track publisher notifies,
//! probes and viewers listen). Settings are constants here and applied by [`open_detections`] and
//! [`open_tracks`]; iceoryx2 refuses to open an existing service with incompatible settings, so
//! both sides must come through these functions. The names and settings are plain data; the
//! `open_*` functions need the `ipc` feature (iceoryx2).

#[cfg(feature = "ipc")]
use iceoryx2::prelude::*;
#[cfg(feature = "ipc")]
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::WireError;
#[cfg(feature = "ipc")]
use crate::{DetectionFrame, TrackFrame};

/// The publish/subscribe settings of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubSettings {
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once.
    pub max_subscribers: usize,
    /// Nodes allowed to hold the service open.
    pub max_nodes: usize,
    /// Samples a subscriber may have queued before back-pressure (or overflow) applies.
    pub subscriber_max_buffer_size: usize,
    /// Samples a late-joining subscriber receives from the past.
    pub history_size: usize,
    /// `true`: a full subscriber queue drops its oldest sample; `false`: the publisher sees
    /// back-pressure, so nothing is lost (replay mode relies on this for detections).
    pub safe_overflow: bool,
}

/// Detection services: one driver publishes, the tracker (plus optional recorders) subscribe.
/// No overflow: replay is lossless by back-pressure (DESIGN §5).
pub const DETECTIONS: PubSubSettings = PubSubSettings {
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    subscriber_max_buffer_size: 64,
    history_size: 0,
    safe_overflow: false,
};

/// A sensor's tap service: its driver publishes a copy of every detection frame for observers
/// (the recorder, the viewer) while any observer is attached. Its queues overflow (the oldest
/// frame is replaced), so an observer that stops reading, or is stopped, can never stall the
/// driver; an observer sees what it missed as gaps in the frames' sequence numbers. The
/// detections service itself stays lossless by back-pressure for the tracker.
pub const TAP: PubSubSettings = PubSubSettings {
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 8,
    subscriber_max_buffer_size: 256,
    history_size: 0,
    safe_overflow: true,
};

/// The tracks service: the tracker publishes, probes and viewers subscribe. A slow viewer must
/// never stall the tracker, so its queue overflows (the tracker's own track log is lossless).
pub const TRACKS: PubSubSettings = PubSubSettings {
    max_publishers: 1,
    max_subscribers: 8,
    max_nodes: 16,
    subscriber_max_buffer_size: 16,
    history_size: 1,
    safe_overflow: true,
};

/// Checks a site or sensor name for use as a service-name segment.
pub fn check_segment(what: &'static str, name: &str) -> Result<(), WireError> {
    let ok = (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(WireError::BadName {
            what,
            name: name.to_owned(),
        })
    }
}

/// `roadfuse/<site>/sensors/<sensor>/detections`
pub fn detections_name(site: &str, sensor: &str) -> Result<String, WireError> {
    check_segment("site", site)?;
    check_segment("sensor", sensor)?;
    Ok(format!("roadfuse/{site}/sensors/{sensor}/detections"))
}

/// `roadfuse/<site>/sensors/<sensor>/tap`: the observers' copy of a sensor's detections.
pub fn tap_name(site: &str, sensor: &str) -> Result<String, WireError> {
    check_segment("site", site)?;
    check_segment("sensor", sensor)?;
    Ok(format!("roadfuse/{site}/sensors/{sensor}/tap"))
}

/// `roadfuse/<site>/tracks`
pub fn tracks_name(site: &str) -> Result<String, WireError> {
    check_segment("site", site)?;
    Ok(format!("roadfuse/{site}/tracks"))
}

/// `roadfuse/<site>/stats`
pub fn stats_name(site: &str) -> Result<String, WireError> {
    check_segment("site", site)?;
    Ok(format!("roadfuse/{site}/stats"))
}

/// The event settings of the wake-up services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventSettings {
    /// Notifiers allowed at once (one per publisher).
    pub max_notifiers: usize,
    /// Listeners allowed at once (one per waiting reader).
    pub max_listeners: usize,
    /// Nodes allowed to hold the service open.
    pub max_nodes: usize,
}

/// `roadfuse/<site>/detections/ready` and `roadfuse/<site>/tracks/ready`: every publisher of the
/// site's detection services (or of its tracks service) may notify, every reader may listen.
pub const WAKE: EventSettings = EventSettings {
    max_notifiers: 32,
    max_listeners: 8,
    max_nodes: 40,
};

/// `roadfuse/<site>/detections/ready`: notified after every detection frame of the site.
pub fn detections_ready_name(site: &str) -> Result<String, WireError> {
    check_segment("site", site)?;
    Ok(format!("roadfuse/{site}/detections/ready"))
}

/// `roadfuse/<site>/tracks/ready`: notified after every track frame of the site.
pub fn tracks_ready_name(site: &str) -> Result<String, WireError> {
    check_segment("site", site)?;
    Ok(format!("roadfuse/{site}/tracks/ready"))
}

#[cfg(feature = "ipc")]
/// Opens (or creates) the event service `name` with the [`WAKE`] settings.
pub fn open_wake<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, WireError> {
    let service_name = ServiceName::new(name).map_err(|e| WireError::Service {
        service: name.to_owned(),
        reason: format!("{e:?}"),
    })?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(WAKE.max_notifiers)
        .max_listeners(WAKE.max_listeners)
        .max_nodes(WAKE.max_nodes)
        .open_or_create()
        .map_err(|e| WireError::Service {
            service: name.to_owned(),
            reason: format!("{e:?}"),
        })
}

#[cfg(feature = "ipc")]
fn open<S: Service, T: core::fmt::Debug + ZeroCopySend>(
    node: &Node<S>,
    name: String,
    settings: PubSubSettings,
) -> Result<PortFactory<S, T, ()>, WireError> {
    let service_name = ServiceName::new(&name).map_err(|e| WireError::Service {
        service: name.clone(),
        reason: format!("{e:?}"),
    })?;
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .max_publishers(settings.max_publishers)
        .max_subscribers(settings.max_subscribers)
        .max_nodes(settings.max_nodes)
        .subscriber_max_buffer_size(settings.subscriber_max_buffer_size)
        .history_size(settings.history_size)
        .enable_safe_overflow(settings.safe_overflow)
        .open_or_create()
        .map_err(|e| WireError::Service {
            service: name,
            reason: format!("{e:?}"),
        })
}

#[cfg(feature = "ipc")]
/// Opens (or creates) a sensor's detections service with the [`DETECTIONS`] settings.
pub fn open_detections<S: Service>(
    node: &Node<S>,
    site: &str,
    sensor: &str,
) -> Result<PortFactory<S, DetectionFrame, ()>, WireError> {
    open(node, detections_name(site, sensor)?, DETECTIONS)
}

#[cfg(feature = "ipc")]
/// Opens (or creates) a sensor's tap service with the [`TAP`] settings.
pub fn open_tap<S: Service>(
    node: &Node<S>,
    site: &str,
    sensor: &str,
) -> Result<PortFactory<S, DetectionFrame, ()>, WireError> {
    open(node, tap_name(site, sensor)?, TAP)
}

#[cfg(feature = "ipc")]
/// Opens (or creates) the site's tracks service with the [`TRACKS`] settings.
pub fn open_tracks<S: Service>(
    node: &Node<S>,
    site: &str,
) -> Result<PortFactory<S, TrackFrame, ()>, WireError> {
    open(node, tracks_name(site)?, TRACKS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_hierarchical_and_checked() {
        assert_eq!(
            detections_name("helsinki-1", "radar").as_deref(),
            Ok("roadfuse/helsinki-1/sensors/radar/detections")
        );
        assert_eq!(tracks_name("s").as_deref(), Ok("roadfuse/s/tracks"));
        assert_eq!(stats_name("s").as_deref(), Ok("roadfuse/s/stats"));
        assert_eq!(
            tap_name("s", "lidar").as_deref(),
            Ok("roadfuse/s/sensors/lidar/tap")
        );
        assert!(tap_name("s", "a/b").is_err());
        assert_eq!(
            detections_ready_name("s").as_deref(),
            Ok("roadfuse/s/detections/ready")
        );
        assert_eq!(
            tracks_ready_name("s").as_deref(),
            Ok("roadfuse/s/tracks/ready")
        );
        assert!(tracks_ready_name("a b").is_err());
        assert!(matches!(
            detections_name("a/b", "radar"),
            Err(WireError::BadName { what: "site", .. })
        ));
        assert!(matches!(
            detections_name("a", ""),
            Err(WireError::BadName { what: "sensor", .. })
        ));
        assert!(check_segment("sensor", &"x".repeat(65)).is_err());
    }

    #[cfg(feature = "ipc")]
    #[test]
    fn both_sides_open_the_same_service_in_process() {
        // A process-local service type: no shared memory files, nothing left behind.
        let node = NodeBuilder::new()
            .create::<local::Service>()
            .expect("local node");
        let a = open_detections(&node, "wiretest", "radar").expect("create");
        let b = open_detections(&node, "wiretest", "radar").expect("open with same settings");
        let publisher = a.publisher_builder().create().expect("publisher");
        let subscriber = b.subscriber_builder().create().expect("subscriber");
        let mut sample = publisher.loan_uninit().expect("loan");
        let frame = DetectionFrame::init_in_place(sample.payload_mut(), 3, 9, 1_000);
        frame
            .push(crate::Detection::at(4.0, 5.0))
            .expect("valid detection");
        // SAFETY: `init_in_place` initialised the whole payload.
        let sample = unsafe { sample.assume_init() };
        sample.send().expect("send");
        let got = subscriber.receive().expect("receive").expect("a sample");
        assert_eq!(got.payload().header.sequence, 9);
        assert_eq!(
            got.payload().detections(),
            &[crate::Detection::at(4.0, 5.0)]
        );
    }
}
