//! The test side of the bus: raw SocketCAN sockets that watch, inject and flood.
//!
//! These are the "third processes" of the HIL tests: a monitor that records every frame with its
//! receive time, an injector of error frames and malformed frames, and a flooder. They use the
//! socketcan crate like the runtime does, so they exercise the same kernel paths.

use std::io;
use std::time::{Duration, Instant};

use socketcan::{
    CanDataFrame, CanErrorFrame, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions,
    StandardId,
};

/// `ARPHRD_CAN`, the link type a CAN interface shows in `/sys/class/net/IF/type`.
const ARPHRD_CAN: u32 = 280;

/// Checks that `bus` is an up CAN interface that a raw CAN socket can bind to.
pub fn interface_ready(bus: &str) -> Result<(), String> {
    let sys = format!("/sys/class/net/{bus}");
    let link_type = std::fs::read_to_string(format!("{sys}/type"))
        .map_err(|_| format!("no network interface {bus}"))?;
    if link_type.trim().parse::<u32>() != Ok(ARPHRD_CAN) {
        return Err(format!(
            "{bus} is not a CAN interface (type {})",
            link_type.trim()
        ));
    }
    let flags = std::fs::read_to_string(format!("{sys}/flags")).unwrap_or_default();
    let flags = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16).unwrap_or(0);
    if flags & 1 == 0 {
        return Err(format!("{bus} is down (ip link set {bus} up)"));
    }
    CanSocket::open(bus)
        .map(drop)
        .map_err(|e| format!("cannot open a raw CAN socket on {bus}: {e}"))
}

/// Opens a raw CAN socket on `bus` that receives every data frame and, when `errors`, every
/// error frame too.
pub fn open(bus: &str, errors: bool) -> io::Result<CanSocket> {
    let sock = CanSocket::open(bus)?;
    sock.set_filter_accept_all()?;
    if errors {
        sock.set_error_filter_accept_all()?;
    }
    Ok(sock)
}

/// A standard-id data frame; panics only on test-authoring mistakes (id > 0x7FF, > 8 bytes).
pub fn data_frame(id: u16, data: &[u8]) -> CanFrame {
    let id = StandardId::new(id).unwrap_or_else(|| panic!("id {id:#x} is not an 11-bit id"));
    CanFrame::Data(
        CanDataFrame::new(id, data)
            .unwrap_or_else(|| panic!("{} bytes do not fit a CAN frame", data.len())),
    )
}

/// A remote (RTR) frame on a standard id.
pub fn remote_frame(id: u16) -> CanFrame {
    let id = StandardId::new(id).unwrap_or_else(|| panic!("id {id:#x} is not an 11-bit id"));
    CanFrame::Remote(
        socketcan::CanRemoteFrame::new_remote(id, 8).unwrap_or_else(|| panic!("remote frame")),
    )
}

/// A data frame with a 29-bit extended id.
pub fn extended_frame(id: u32, data: &[u8]) -> CanFrame {
    let id = socketcan::ExtendedId::new(id & 0x1FFF_FFFF)
        .unwrap_or_else(|| panic!("id {id:#x} is not a 29-bit id"));
    CanFrame::Data(CanDataFrame::new(id, data).unwrap_or_else(|| panic!("extended frame")))
}

/// A data frame whose DLC says `dlc` bytes while the payload buffer keeps all 8: a frame that is
/// well-formed for the kernel but of the wrong length for an RMP id.
pub fn frame_with_dlc(id: u16, dlc: u8, data: [u8; 8]) -> CanFrame {
    let mut raw: libc::can_frame = unsafe { std::mem::zeroed() };
    raw.can_id = u32::from(id & 0x7FF);
    raw.can_dlc = dlc.min(8);
    raw.data = data;
    CanFrame::from(raw)
}

/// An error frame with the given `CAN_ERR_*` class bits in its id (`CAN_ERR_FLAG` is added) and
/// data bytes, as a driver reports a bus error; on vcan any raw socket can send one.
pub fn error_frame(class: u32, data: &[u8]) -> CanFrame {
    CanFrame::Error(
        CanErrorFrame::new_error(class, data)
            .unwrap_or_else(|e| panic!("error frame {class:#x}: {e}")),
    )
}

/// One frame seen on the bus and when (monotonic, relative to the recorder's start).
#[derive(Debug, Clone)]
pub struct Seen {
    /// Receive time since the recorder started.
    pub t: Duration,
    /// The frame.
    pub frame: CanFrame,
}

impl Seen {
    /// The 11-bit id of a data frame, `None` for error and remote frames.
    pub fn data_id(&self) -> Option<u16> {
        match &self.frame {
            CanFrame::Data(f) => Some((f.raw_id() & 0x7FF) as u16),
            _ => None,
        }
    }

    /// The payload of a data frame (empty for others).
    pub fn data(&self) -> &[u8] {
        match &self.frame {
            CanFrame::Data(f) => f.data(),
            _ => &[],
        }
    }
}

/// Reads every frame from `sock` until `deadline` passes or `stop` returns true.
pub fn record_until(
    sock: &CanSocket,
    start: Instant,
    deadline: Instant,
    mut stop: impl FnMut(&Seen) -> bool,
) -> io::Result<Vec<Seen>> {
    let mut seen = Vec::new();
    loop {
        let now = Instant::now();
        if now >= deadline {
            return Ok(seen);
        }
        let wait = (deadline - now).min(Duration::from_millis(50));
        match sock.read_frame_timeout(wait) {
            Ok(frame) => {
                let s = Seen {
                    t: start.elapsed(),
                    frame,
                };
                let done = stop(&s);
                seen.push(s);
                if done {
                    return Ok(seen);
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) => {}
            Err(e) => return Err(e),
        }
    }
}

/// Reads one frame within `timeout`, or `None`.
pub fn read_within(sock: &CanSocket, timeout: Duration) -> io::Result<Option<CanFrame>> {
    match sock.read_frame_timeout(timeout) {
        Ok(f) => Ok(Some(f)),
        Err(e)
            if matches!(
                e.kind(),
                io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
            ) =>
        {
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

/// A background recorder of every frame on the bus (error frames included), with the kernel's
/// receive times (`SO_TIMESTAMPNS`) relative to its own start: the independent witness of what
/// the processes under test sent, and when, even if this thread is scheduled late.
pub struct Monitor {
    start: Instant,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<io::Result<Vec<Seen>>>>,
}

impl Monitor {
    /// Starts recording on `bus`. The socket is bound before this returns, so no frame sent
    /// afterwards is missed (receive buffer permitting: it is enlarged to 4 MiB).
    pub fn start(bus: &str) -> io::Result<Monitor> {
        let sock = open(bus, true)?;
        let _ = sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, 4 << 20);
        sock.set_recv_timestamp(true)?;
        sock.set_read_timeout(Duration::from_millis(20))?;
        let start = Instant::now();
        let start_wall = std::time::SystemTime::now();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut seen = Vec::with_capacity(1 << 16);
            while !flag.load(std::sync::atomic::Ordering::Relaxed) {
                match sock.read_frame_with_timestamp() {
                    // The kernel's receive time, not when this thread got to read it.
                    Ok((frame, at)) => seen.push(Seen {
                        t: at.duration_since(start_wall).unwrap_or_default(),
                        frame,
                    }),
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                        ) => {}
                    Err(e) => return Err(e),
                }
            }
            Ok(seen)
        });
        Ok(Monitor {
            start,
            stop,
            thread: Some(thread),
        })
    }

    /// The instant the recording's time base starts at.
    pub fn start_instant(&self) -> Instant {
        self.start
    }

    /// Time since the recording started (on the same base as [`Seen::t`]).
    pub fn now(&self) -> Duration {
        self.start.elapsed()
    }

    /// Stops and returns everything seen.
    pub fn finish(mut self) -> Vec<Seen> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(Ok(seen))) => seen,
            Some(Ok(Err(e))) => panic!("bus monitor failed: {e}"),
            Some(Err(_)) => panic!("bus monitor panicked"),
            None => Vec::new(),
        }
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
