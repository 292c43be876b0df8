//! systemd's service notification protocol (`sd_notify(3)`) without a new crate: readiness,
//! status text, stopping, and the watchdog keep-alive of a `Type=notify` unit with `WatchdogSec=`.
//!
//! systemd passes `$NOTIFY_SOCKET` (a unix datagram socket: a path, or `@name` in the abstract
//! namespace) and, with a watchdog, `$WATCHDOG_USEC` (and `$WATCHDOG_PID`, the process it is
//! meant for). [`Notifier`] reads them once; without `$NOTIFY_SOCKET` (not under systemd) every
//! call is a no-op. [`Notifier::tick`] is cheap and allocation-free: call it every step/loop
//! turn; it sends `WATCHDOG=1` at most every half watchdog period. Sends never block (the socket
//! is non-blocking): a message systemd cannot take now is dropped and counted.

use std::ffi::OsStr;
use std::io;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};

/// Why the notification socket could not be used.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// `$NOTIFY_SOCKET` is neither an absolute path nor `@name`.
    #[error("NOTIFY_SOCKET={0:?}: not an absolute path nor an abstract socket name (@...)")]
    Address(String),
    /// `$WATCHDOG_USEC` is not a positive integer.
    #[error("WATCHDOG_USEC={0:?}: not a positive integer of microseconds")]
    WatchdogUsec(String),
    /// The socket could not be created or connected.
    #[error("NOTIFY_SOCKET={address:?}: {source}")]
    Io {
        /// The address.
        address: String,
        /// The OS error.
        source: io::Error,
    },
}

/// The notification channel to systemd (a no-op when not run by systemd).
#[derive(Debug)]
pub struct Notifier {
    /// Connected to `$NOTIFY_SOCKET`; `None`: not under systemd.
    socket: Option<UnixDatagram>,
    /// Half the watchdog period, ns; `None`: no watchdog for this process.
    watchdog_every_ns: Option<i64>,
    /// When the next `WATCHDOG=1` is due, CLOCK_MONOTONIC ns (the first tick sends one).
    next_watchdog_ns: i64,
    /// Messages that could not be sent.
    send_errors: u64,
}

impl Notifier {
    /// A notifier that sends nothing.
    pub fn disabled() -> Self {
        Self {
            socket: None,
            watchdog_every_ns: None,
            next_watchdog_ns: i64::MIN,
            send_errors: 0,
        }
    }

    /// From this process's environment (`$NOTIFY_SOCKET`, `$WATCHDOG_USEC`, `$WATCHDOG_PID`):
    /// [`Notifier::from_vars`].
    pub fn from_env() -> Result<Self, NotifyError> {
        let socket = std::env::var_os("NOTIFY_SOCKET");
        let usec = std::env::var_os("WATCHDOG_USEC");
        let pid = std::env::var_os("WATCHDOG_PID");
        Self::from_vars(
            socket.as_deref(),
            usec.as_deref(),
            pid.as_deref(),
            std::process::id(),
        )
    }

    /// From the variables given: no socket (or an empty one) gives [`Notifier::disabled`]; the
    /// watchdog is on when `watchdog_usec` is set and `watchdog_pid` is unset or `own_pid`
    /// (systemd's rule: the variable may have been inherited from another process).
    ///
    /// # Errors
    /// A malformed address or `WATCHDOG_USEC`, or a socket that cannot be connected.
    pub fn from_vars(
        notify_socket: Option<&OsStr>,
        watchdog_usec: Option<&OsStr>,
        watchdog_pid: Option<&OsStr>,
        own_pid: u32,
    ) -> Result<Self, NotifyError> {
        let Some(address) = notify_socket.filter(|s| !s.is_empty()) else {
            return Ok(Self::disabled());
        };
        let shown = address.to_string_lossy().into_owned();
        let bytes = address.as_bytes();
        let addr = if let Some(name) = bytes.strip_prefix(b"@") {
            abstract_addr(name).map_err(|source| NotifyError::Io {
                address: shown.clone(),
                source,
            })?
        } else if bytes.starts_with(b"/") {
            SocketAddr::from_pathname(std::path::Path::new(address)).map_err(|source| {
                NotifyError::Io {
                    address: shown.clone(),
                    source,
                }
            })?
        } else {
            return Err(NotifyError::Address(shown));
        };
        let io_err = |source| NotifyError::Io {
            address: shown.clone(),
            source,
        };
        let socket = UnixDatagram::unbound().map_err(io_err)?;
        socket.connect_addr(&addr).map_err(io_err)?;
        socket.set_nonblocking(true).map_err(io_err)?;

        let for_us = watchdog_pid
            .map(|p| p.to_str().and_then(|p| p.trim().parse::<u32>().ok()) == Some(own_pid))
            .unwrap_or(true);
        let watchdog_every_ns = match watchdog_usec {
            Some(u) if for_us => {
                let usec = u
                    .to_str()
                    .and_then(|u| u.trim().parse::<u64>().ok())
                    .filter(|&u| u > 0)
                    .ok_or_else(|| NotifyError::WatchdogUsec(u.to_string_lossy().into_owned()))?;
                // Half the period, as sd_watchdog_enabled(3) recommends; at least 1 ns.
                Some(
                    i64::try_from(usec.saturating_mul(500))
                        .unwrap_or(i64::MAX)
                        .max(1),
                )
            }
            _ => None,
        };
        Ok(Self {
            socket: Some(socket),
            watchdog_every_ns,
            next_watchdog_ns: i64::MIN,
            send_errors: 0,
        })
    }

    /// Whether a notification socket is set (run by systemd with `Type=notify`).
    pub fn enabled(&self) -> bool {
        self.socket.is_some()
    }

    /// How often [`Notifier::tick`] sends `WATCHDOG=1`, ns (half of `WatchdogSec=`); `None`
    /// when systemd watches no watchdog of this process.
    pub fn watchdog_every_ns(&self) -> Option<i64> {
        self.watchdog_every_ns
    }

    /// Messages dropped because the socket refused them (systemd busy or gone).
    pub fn send_errors(&self) -> u64 {
        self.send_errors
    }

    /// Sends `READY=1`: start-up is complete (systemd then considers the unit started).
    pub fn ready(&mut self) -> io::Result<()> {
        self.send(b"READY=1")
    }

    /// Sends `STATUS=<text>` (shown by `systemctl status`; a line break ends the text).
    pub fn status(&mut self, text: &str) -> io::Result<()> {
        if self.socket.is_none() {
            return Ok(());
        }
        let text = text.split(['\n', '\r']).next().unwrap_or("");
        let msg = format!("STATUS={text}");
        self.send(msg.as_bytes())
    }

    /// Sends `STOPPING=1`: the process is shutting down on purpose.
    pub fn stopping(&mut self) -> io::Result<()> {
        self.send(b"STOPPING=1")
    }

    /// Whether a `WATCHDOG=1` is due at `now_mono_ns` (CLOCK_MONOTONIC ns).
    #[inline]
    pub fn watchdog_due(&self, now_mono_ns: i64) -> bool {
        self.watchdog_every_ns.is_some() && now_mono_ns >= self.next_watchdog_ns
    }

    /// Sends `WATCHDOG=1` now (normally through [`Notifier::tick`]).
    pub fn watchdog(&mut self) -> io::Result<()> {
        self.send(b"WATCHDOG=1")
    }

    /// The watchdog keep-alive: sends `WATCHDOG=1` when one is due at `now_mono_ns` and returns
    /// whether it did. Allocation-free and non-blocking; call it as often as convenient (every
    /// step). A refused send is counted ([`Notifier::send_errors`]) and retried next period.
    #[inline]
    pub fn tick(&mut self, now_mono_ns: i64) -> bool {
        let Some(every) = self.watchdog_every_ns else {
            return false;
        };
        if now_mono_ns < self.next_watchdog_ns {
            return false;
        }
        self.next_watchdog_ns = now_mono_ns.saturating_add(every);
        self.watchdog().is_ok()
    }

    fn send(&mut self, msg: &[u8]) -> io::Result<()> {
        let Some(socket) = &self.socket else {
            return Ok(());
        };
        match socket.send(msg) {
            Ok(_) => Ok(()),
            Err(e) => {
                self.send_errors += 1;
                Err(e)
            }
        }
    }
}

#[cfg(target_os = "linux")]
fn abstract_addr(name: &[u8]) -> io::Result<SocketAddr> {
    use std::os::linux::net::SocketAddrExt;
    SocketAddr::from_abstract_name(name)
}

#[cfg(not(target_os = "linux"))]
fn abstract_addr(_name: &[u8]) -> io::Result<SocketAddr> {
    Err(io::Error::new(
        io::ErrorKind::Unsupported,
        "abstract unix sockets exist on Linux only",
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn temp_dir(test: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("roadfuse-sdnotify-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        dir
    }

    /// The next datagram, or `None` if nothing is waiting.
    fn next(server: &UnixDatagram) -> Option<String> {
        let mut buf = [0_u8; 512];
        match server.recv(&mut buf) {
            Ok(n) => Some(String::from_utf8_lossy(&buf[..n]).into_owned()),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => None,
            Err(e) => panic!("recv: {e}"),
        }
    }

    fn os(s: &str) -> &OsStr {
        OsStr::new(s)
    }

    #[test]
    fn messages_and_watchdog_reach_a_path_socket() {
        let dir = temp_dir("path");
        let sock = dir.join("notify.sock");
        let server = UnixDatagram::bind(&sock).expect("bind");
        server.set_nonblocking(true).expect("nonblocking");
        let mut n = Notifier::from_vars(
            Some(sock.as_os_str()),
            Some(os("2000000")),
            Some(os("4242")),
            4242,
        )
        .expect("notifier");
        assert!(n.enabled());
        assert_eq!(n.watchdog_every_ns(), Some(1_000_000_000), "half of 2 s");
        n.ready().expect("ready");
        assert_eq!(next(&server).as_deref(), Some("READY=1"));
        n.status("tracking 7\nsecond line").expect("status");
        assert_eq!(next(&server).as_deref(), Some("STATUS=tracking 7"));

        let t0 = 5_000_000_000;
        assert!(n.watchdog_due(t0));
        assert!(n.tick(t0), "the first tick sends");
        assert_eq!(next(&server).as_deref(), Some("WATCHDOG=1"));
        for dt in [1, 300_000_000, 999_999_999] {
            assert!(!n.tick(t0 + dt), "{dt} ns after the last");
        }
        assert_eq!(next(&server), None);
        assert!(n.tick(t0 + 1_000_000_000));
        assert_eq!(next(&server).as_deref(), Some("WATCHDOG=1"));
        // A late tick sends once and re-arms from then.
        assert!(n.tick(t0 + 7_500_000_000));
        assert!(!n.tick(t0 + 8_000_000_000));
        assert!(n.tick(t0 + 8_500_000_000));
        assert_eq!(next(&server).as_deref(), Some("WATCHDOG=1"));
        assert_eq!(next(&server).as_deref(), Some("WATCHDOG=1"));
        n.stopping().expect("stopping");
        assert_eq!(next(&server).as_deref(), Some("STOPPING=1"));
        assert_eq!(n.send_errors(), 0);

        // systemd gone: the send fails, is counted, and the process carries on.
        drop(server);
        assert!(!n.tick(t0 + 20_000_000_000));
        assert_eq!(n.send_errors(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_full_queue_never_blocks_the_sender() {
        let dir = temp_dir("full");
        let sock = dir.join("notify.sock");
        let _server = UnixDatagram::bind(&sock).expect("bind");
        let mut n = Notifier::from_vars(Some(sock.as_os_str()), None, None, 1).expect("notifier");
        // Nobody reads: the datagram queue fills; sends then fail at once instead of blocking.
        let failed = (0..1_000).filter(|_| n.ready().is_err()).count();
        assert!(failed > 0, "the queue never filled");
        assert_eq!(n.send_errors(), failed as u64);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn abstract_socket_names_are_supported() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("roadfuse-sdnotify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).expect("addr");
        let server = UnixDatagram::bind_addr(&addr).expect("bind abstract");
        let var = format!("@{name}");
        let mut n = Notifier::from_vars(Some(os(&var)), None, None, 1).expect("notifier");
        assert_eq!(n.watchdog_every_ns(), None);
        assert!(!n.tick(i64::MAX), "no watchdog asked for");
        n.ready().expect("ready");
        let mut buf = [0_u8; 64];
        let len = server.recv(&mut buf).expect("recv");
        assert_eq!(&buf[..len], b"READY=1");
    }

    #[test]
    fn without_systemd_everything_is_a_no_op() {
        for var in [None, Some(os(""))] {
            let mut n = Notifier::from_vars(var, Some(os("1000")), None, 1).expect("no-op");
            assert!(!n.enabled());
            assert!(!n.watchdog_due(0));
            assert!(!n.tick(0));
            n.ready().expect("ready");
            n.status("x").expect("status");
            n.stopping().expect("stopping");
            assert_eq!(n.send_errors(), 0);
        }
    }

    #[test]
    fn the_watchdog_of_another_pid_and_bad_values() {
        let dir = temp_dir("pid");
        let sock = dir.join("n.sock");
        let _server = UnixDatagram::bind(&sock).expect("bind");
        let n = Notifier::from_vars(Some(sock.as_os_str()), Some(os("1000")), Some(os("7")), 8)
            .expect("notifier");
        assert_eq!(
            n.watchdog_every_ns(),
            None,
            "WATCHDOG_PID names another process"
        );
        let e = Notifier::from_vars(Some(sock.as_os_str()), Some(os("soon")), None, 8)
            .expect_err("bad WATCHDOG_USEC");
        assert!(e.to_string().contains("WATCHDOG_USEC=\"soon\""), "{e}");
        assert!(
            Notifier::from_vars(Some(sock.as_os_str()), Some(os("0")), None, 8).is_err(),
            "0 µs"
        );
        let e = Notifier::from_vars(Some(os("relative.sock")), None, None, 8)
            .expect_err("relative path");
        assert!(matches!(e, NotifyError::Address(_)), "{e}");
        let e = Notifier::from_vars(Some(dir.join("missing.sock").as_os_str()), None, None, 8)
            .expect_err("no listener");
        assert!(e.to_string().contains("missing.sock"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
