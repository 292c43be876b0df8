//! Live inputs over UDP: the receiving side of the datagram format
//! ([`roadfuse_wire::datagram`], `docs/datagram-format.md`), which turns validated datagrams of
//! one sensor into `DetectionFrame`s in the site ENU frame ([`ingest`], run by the `udp-ingest`
//! process), the conversion of a datagram's frame (ENU, WGS84, a platform's body frame) to
//! the site ENU frame ([`convert`]), and the sending side, which plays a recording's frames as
//! datagrams ([`stream`], run by `roadfuse stream`).

pub mod convert;
pub mod ingest;
pub mod stream;

use std::net::UdpSocket;

/// Asks the kernel for a receive buffer of `bytes` on `socket` (`SO_RCVBUF`; Linux doubles the
/// value for its bookkeeping and caps it at `net.core.rmem_max`) and returns what it granted,
/// as `SO_RCVBUF` reads back.
pub fn set_receive_buffer(socket: &UdpSocket, bytes: usize) -> std::io::Result<usize> {
    use std::os::fd::AsRawFd;
    let fd = socket.as_raw_fd();
    let want = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    let len = core::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: setsockopt(2) on a socket we own, with a pointer to a c_int and its size.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&raw const want).cast(),
            len,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let mut got: libc::c_int = 0;
    let mut got_len = len;
    // SAFETY: getsockopt(2) on a socket we own, into a c_int with its size.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&raw mut got).cast(),
            &raw mut got_len,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(usize::try_from(got).unwrap_or(0))
}
