//! The RMP's factory USB link: a serial tty (`/dev/ttyUSB0` through the kernel's `ftdi_sio`
//! driver, or any tty such as one side of a pty pair) carrying 18-byte frames that each wrap one
//! CAN frame (docs/protocol.md, "USB link"; the framing is [`rmp_can::usb`]).
//!
//! **Plain termios on the fd, not the `serialport` crate.** The real-time path needs exactly
//! four things from the port: a non-blocking `read(2)` of whatever bytes are waiting, a
//! non-blocking `write(2)`, `ppoll(2)` on the fd to wait for the status set in flight, and
//! `POLLHUP`/`EIO` seen as such. termios through `libc` (already a dependency) gives those with
//! no extra thread, no allocation and no hidden timeout; `serialport` wraps reads in a
//! poll-with-timeout per call and maps errors to its own kinds, which would add a syscall and
//! lose the errno the fault handling needs, for features (port enumeration, Windows) the
//! runtime does not use.
//!
//! Settings at open: 460800 baud, 8N1, no flow control, raw mode (`cfmakeraw`), `VMIN = 1`,
//! `VTIME = 0`, `O_NONBLOCK` (a read returns whatever is waiting; with nothing waiting it is
//! `EAGAIN`, so end of file can only mean a hang-up — with `VMIN = 0` Linux returns 0 for both),
//! the input queue flushed (stale bytes from before the run are
//! dropped). If the tty is an FTDI chip (`ttyUSBn` whose usb-serial driver is `ftdi_sio`), its
//! latency timer is set to 1 ms through sysfs; when that is refused the message says how to fix
//! it (see [`LatencyTimer`]).
//!
//! **Timestamps.** A tty has no kernel receive timestamps: frames are stamped with the wall
//! clock when the `read(2)` that returned their bytes came back ([`Bus::last_receive_time`]).
//! A status set's age therefore counts from that read, which is later than its arrival by the
//! FTDI latency timer (1 ms once set, 16 ms by default) plus however long the bytes waited in
//! the tty before the loop read them (at most the cycle's read wait).
//!
//! **Errors.** There are no CAN error frames on USB. What replaces them: the deframer's
//! resynchronisation events (bytes skipped, checksum errors) reach the executor as
//! [`BusEvent::LinkResync`] — counted and logged, never a stop by themselves (lost frames show up
//! as incomplete status sets, which the supervisor already judges) — and a device that vanishes
//! (unplugged cable, the other side of a pty closed: `EIO`, `POLLHUP`, end of file) is a read
//! error, a bus fault with a latched safe stop in the same cycle, as bus-off is on CAN.
//!
//! **Reopening** ([`UsbBus::open_reconnecting`], `rmp run --wait-for-robot` and `--ros2`): a
//! device that hangs up is closed and opened again at the same path when it comes back (a
//! udev symlink such as `/dev/rmp` or `/dev/serial/by-id/…` follows the new `ttyUSBn`). The
//! control thread never opens or closes the tty, since both can block (`open(2)` of a serial
//! port waits on the driver; `close(2)` may wait for output to drain, up to the port's
//! `closing_wait`). A reopen thread of its own does both: on a hang-up the loop hands it the dead
//! descriptor and asks for a new one; the thread closes the old, tries the path every
//! [`REOPEN_INTERVAL`] (exclusive claim, raw 8N1, FTDI latency timer, input flushed) and
//! leaves the new descriptor in a slot the loop takes with a `try_lock` at its next read
//! (never waiting: if the thread holds the lock the loop looks again next cycle). While no
//! device is open, every read and write fails with `ENODEV` (a bus-down episode, one event and
//! a count), so the supervisor sees the link down until the robot's sets arrive again.

use std::ffi::CString;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

use rmp_can::usb::FRAME_LEN;
use rmp_can::{Deframed, Deframer, DeframerStats, Origin, RawFrame, Resync, UsbFrame};

use super::{Bus, BusEvent, RecvError, SendError, classify_send_error};

/// The link's baud rate.
pub const BAUD: u32 = 460_800;

/// Why a USB serial device could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum UsbOpenError {
    /// `open(2)` failed.
    #[error(
        "cannot open USB serial device '{path}': {source}{hint}",
        hint = open_hint(source)
    )]
    Open {
        /// The device path.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The path is not a terminal.
    #[error("'{path}' is not a serial device (tty): {source}")]
    NotATty {
        /// The device path.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// Another program holds the device (its exclusive claim: `flock` and `TIOCEXCL`).
    #[error(
        "USB serial device '{path}' is busy: held by {holder}. A second program on the link \
         would mix its bytes with the run's (commands interleaved, status frames stolen), so it \
         is refused: stop that program first (`rmp monitor` too only listens when nothing else \
         has the device)",
        holder = holder.as_deref().unwrap_or("another program (`fuser -v DEVICE` names it)")
    )]
    Busy {
        /// The device path.
        path: PathBuf,
        /// The holder: `pid N (command line)`, when it can be found.
        holder: Option<String>,
    },
    /// A terminal setting was refused.
    #[error("cannot configure USB serial device '{path}' ({what}): {source}")]
    Configure {
        /// The device path.
        path: PathBuf,
        /// Which setting.
        what: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

fn open_hint(e: &io::Error) -> &'static str {
    match e.raw_os_error() {
        Some(libc::EACCES) | Some(libc::EPERM) => {
            ". Fix: add yourself to the group that owns the device (usually dialout: `sudo \
             usermod -aG dialout $USER`, then log in again), or install the udev rule in the \
             README's USB section"
        }
        Some(libc::ENOENT) | Some(libc::ENXIO) | Some(libc::ENODEV) => {
            ". Is the robot powered and its USB cable plugged in? `ls -l /dev/ttyUSB* \
             /dev/serial/by-id/` lists the serial devices; the RMP is an FTDI chip, USB id \
             0403:e729 (`lsusb`)"
        }
        _ => "",
    }
}

/// What happened to the FTDI latency timer at open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LatencyTimer {
    /// The device is not an FTDI usb-serial device (a pty, another adapter): nothing to set.
    NotFtdi,
    /// Already 1 ms.
    AlreadyOne {
        /// The sysfs file.
        path: PathBuf,
    },
    /// Set to 1 ms.
    Set {
        /// The sysfs file.
        path: PathBuf,
        /// The value before, ms.
        was_ms: u32,
    },
    /// Could not be set: frames may reach the host up to the timer's value late.
    Failed {
        /// The sysfs file.
        path: PathBuf,
        /// The value it has, ms, if readable.
        now_ms: Option<u32>,
        /// The OS error.
        error: String,
    },
}

impl LatencyTimer {
    /// A line for the user, or `None` when there is nothing to say.
    pub fn message(&self, device: &str) -> Option<String> {
        match self {
            LatencyTimer::NotFtdi | LatencyTimer::AlreadyOne { .. } => None,
            LatencyTimer::Set { was_ms, .. } => Some(format!(
                "rmp: {device}: FTDI latency timer set to 1 ms (was {was_ms} ms)"
            )),
            LatencyTimer::Failed {
                path,
                now_ms,
                error,
            } => Some(format!(
                "rmp: warning: {device}: cannot set the FTDI latency timer to 1 ms ({error}); it is {} \
                 so status frames can reach the host that much late and in bursts. Fix: \
                 `echo 1 | sudo tee {}`, or install the udev rule in the README's USB section \
                 (sets it at every plug-in)",
                now_ms.map_or("unknown".to_string(), |v| format!("{v} ms")),
                path.display()
            )),
        }
    }
}

/// The sysfs latency timer of `tty` (`ttyUSB0`) if its usb-serial driver is `ftdi_sio`.
fn ftdi_latency_file(tty: &str) -> Option<PathBuf> {
    let dev = Path::new("/sys/bus/usb-serial/devices").join(tty);
    let driver = std::fs::read_link(dev.join("driver")).ok()?;
    (driver.file_name()? == "ftdi_sio").then(|| dev.join("latency_timer"))
}

/// Sets the FTDI latency timer of the tty behind `path` to 1 ms, if it is an FTDI device.
pub fn set_ftdi_latency(path: &Path) -> LatencyTimer {
    let real = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let Some(name) = real.file_name().and_then(|n| n.to_str()) else {
        return LatencyTimer::NotFtdi;
    };
    let Some(file) = ftdi_latency_file(name) else {
        return LatencyTimer::NotFtdi;
    };
    let read = || -> Option<u32> { std::fs::read_to_string(&file).ok()?.trim().parse().ok() };
    let was = read();
    if was == Some(1) {
        return LatencyTimer::AlreadyOne { path: file };
    }
    match std::fs::write(&file, "1") {
        Ok(()) => LatencyTimer::Set {
            was_ms: was.unwrap_or(0),
            path: file,
        },
        Err(e) => LatencyTimer::Failed {
            path: file,
            now_ms: was,
            error: e.to_string(),
        },
    }
}

/// Opens `path` as a raw 460800 8N1 tty, non-blocking, its input queue flushed — shared with
/// any other opener (the simulator's own side of its pty); the runtime and the monitor use
/// [`open_exclusive_tty`].
pub fn open_raw_tty(path: &Path) -> Result<OwnedFd, UsbOpenError> {
    let fd = open_tty_fd(path)?;
    configure_fd(path, fd.as_raw_fd())?;
    Ok(fd)
}

/// `open(2)` of `path`, read-write, non-blocking, not as the controlling terminal.
fn open_tty_fd(path: &Path) -> Result<OwnedFd, UsbOpenError> {
    let c = CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| UsbOpenError::Open {
        path: path.to_path_buf(),
        source: io::Error::new(io::ErrorKind::InvalidInput, "path contains a NUL byte"),
    })?;
    // SAFETY: a valid NUL-terminated path; the returned fd is owned below.
    let fd = unsafe {
        libc::open(
            c.as_ptr(),
            libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
        )
    };
    if fd < 0 {
        return Err(UsbOpenError::Open {
            path: path.to_path_buf(),
            source: io::Error::last_os_error(),
        });
    }
    // SAFETY: fd is a fresh descriptor nobody else owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

/// [`configure_raw`] with the errors named for `path`.
fn configure_fd(path: &Path, fd: RawFd) -> Result<(), UsbOpenError> {
    configure_raw(fd).map_err(|(what, source)| {
        if what == "tcgetattr" {
            UsbOpenError::NotATty {
                path: path.to_path_buf(),
                source,
            }
        } else {
            UsbOpenError::Configure {
                path: path.to_path_buf(),
                what,
                source,
            }
        }
    })
}

/// Opens `path` as [`open_raw_tty`] does, claimed for this process alone: an exclusive
/// `flock(2)` on the device (what serial tools such as `picocom` and ModemManager honour; it also
/// binds root, which `TIOCEXCL` does not) taken before any line setting is touched, then
/// `TIOCEXCL` (no further `open(2)` of the tty by anyone without `CAP_SYS_ADMIN`, so even a tool
/// that ignores locks cannot open it). A device someone else holds is [`UsbOpenError::Busy`],
/// naming the holder from `/proc/locks` when it can. The lock goes with the descriptor;
/// [`ExclusiveTty`]'s drop clears `TIOCEXCL` (the flag lives as long as the tty, which outlives
/// this process when another one, such as the simulator's pty side, keeps it open).
pub fn open_exclusive_tty(path: &Path) -> Result<ExclusiveTty, UsbOpenError> {
    let busy = |path: &Path| UsbOpenError::Busy {
        path: path.to_path_buf(),
        holder: lock_holder(path),
    };
    let fd = match open_tty_fd(path) {
        Err(UsbOpenError::Open { source, .. }) if source.raw_os_error() == Some(libc::EBUSY) => {
            return Err(busy(path));
        }
        other => other?,
    };
    // Read-only, so a non-tty is named as such before anything is locked or set.
    // SAFETY: isatty on a valid fd.
    if unsafe { libc::isatty(fd.as_raw_fd()) } != 1 {
        return Err(UsbOpenError::NotATty {
            path: path.to_path_buf(),
            source: io::Error::last_os_error(),
        });
    }
    // SAFETY: flock on a valid fd.
    if unsafe { libc::flock(fd.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let e = io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            return Err(busy(path));
        }
        return Err(UsbOpenError::Configure {
            path: path.to_path_buf(),
            what: "flock",
            source: e,
        });
    }
    // SAFETY: TIOCEXCL on a valid tty fd takes no argument.
    if unsafe { libc::ioctl(fd.as_raw_fd(), libc::TIOCEXCL) } != 0 {
        return Err(UsbOpenError::Configure {
            path: path.to_path_buf(),
            what: "TIOCEXCL",
            source: io::Error::last_os_error(),
        });
    }
    configure_fd(path, fd.as_raw_fd())?;
    Ok(ExclusiveTty { fd })
}

/// A tty this process holds exclusively ([`open_exclusive_tty`]).
#[derive(Debug)]
pub struct ExclusiveTty {
    fd: OwnedFd,
}

impl AsRawFd for ExclusiveTty {
    fn as_raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

impl Drop for ExclusiveTty {
    fn drop(&mut self) {
        // SAFETY: TIOCNXCL on a valid fd takes no argument; failure changes nothing.
        unsafe { libc::ioctl(self.fd.as_raw_fd(), libc::TIOCNXCL) };
    }
}

/// `pid N (command line)` of the process whose `flock` holds the device at `path`, read from
/// `/proc/locks` (lines `1: FLOCK  ADVISORY  WRITE 1234 00:18:5 0 EOF`, the file as
/// `major:minor:inode` of its filesystem device in hex).
pub fn lock_holder(path: &Path) -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(path).ok()?;
    let dev = meta.dev();
    let key = format!(
        "{:02x}:{:02x}:{}",
        libc::major(dev),
        libc::minor(dev),
        meta.ino()
    );
    let limit = rmp_log::files::Limit {
        what: "/proc/locks",
        bytes: 4 * 1024 * 1024,
    };
    let locks = std::fs::File::open("/proc/locks").ok()?;
    let text = String::from_utf8(rmp_log::files::read_to_end_bounded(locks, limit).ok()?).ok()?;
    let pid: u32 = text.lines().find_map(|l| {
        let w: Vec<&str> = l.split_whitespace().collect();
        (w.len() >= 6 && w[1] == "FLOCK" && w[5] == key)
            .then(|| w[4].parse().ok())
            .flatten()
    })?;
    let cmdline = std::fs::File::open(format!("/proc/{pid}/cmdline"))
        .ok()
        .and_then(|f| {
            let limit = rmp_log::files::Limit {
                what: "command line",
                bytes: 64 * 1024,
            };
            rmp_log::files::read_to_end_bounded(f, limit).ok()
        })
        .map(|b| {
            let words: Vec<String> = b
                .split(|&c| c == 0)
                .filter(|w| !w.is_empty())
                .map(|w| String::from_utf8_lossy(w).into_owned())
                .collect();
            words.join(" ")
        })
        .filter(|s| !s.is_empty());
    Some(match cmdline {
        Some(c) => format!("pid {pid} ({c})"),
        None => format!("pid {pid}"),
    })
}

/// Raw mode, 460800 baud, 8N1, no flow control, `VMIN = 1`, `VTIME = 0` (a non-blocking read
/// returns what is waiting, `EAGAIN` when nothing is, 0 only on a hang-up); flushes the input.
pub fn configure_raw(fd: RawFd) -> Result<(), (&'static str, io::Error)> {
    // SAFETY: termios is plain data; tcgetattr fills it for a valid fd or fails.
    let mut t: libc::termios = unsafe { std::mem::zeroed() };
    // SAFETY: valid fd and pointer.
    if unsafe { libc::tcgetattr(fd, &mut t) } != 0 {
        return Err(("tcgetattr", io::Error::last_os_error()));
    }
    // SAFETY: t is a valid termios.
    unsafe { libc::cfmakeraw(&mut t) };
    t.c_cflag &= !(libc::CSIZE | libc::PARENB | libc::CSTOPB | libc::CRTSCTS);
    t.c_cflag |= libc::CS8 | libc::CLOCAL | libc::CREAD;
    t.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY);
    t.c_cc[libc::VMIN] = 1;
    t.c_cc[libc::VTIME] = 0;
    // 460800 baud both ways, set in the fields as glibc's cfsetspeed does (that symbol is
    // versioned and does not link into the static build the HIL suite uses).
    t.c_cflag &= !libc::CBAUD;
    t.c_cflag |= libc::B460800;
    t.c_ispeed = libc::B460800;
    t.c_ospeed = libc::B460800;
    // SAFETY: valid fd and termios.
    if unsafe { libc::tcsetattr(fd, libc::TCSANOW, &t) } != 0 {
        return Err(("tcsetattr (raw 8N1)", io::Error::last_os_error()));
    }
    // SAFETY: valid fd.
    unsafe { libc::tcflush(fd, libc::TCIFLUSH) };
    Ok(())
}

/// Waits until `fd` is readable, hung up or failed, or `timeout` passed; `true` unless the
/// timeout passed.
pub fn poll_fd(fd: RawFd, timeout: Duration) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    rc > 0 && (pfd.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR)) != 0
}

/// One non-blocking `read(2)`: `Ok(0)` = nothing waiting; hang-up (end of file on a tty, which
/// with `O_NONBLOCK` never means "no data") and every other error are errors.
pub fn read_some(fd: RawFd, buf: &mut [u8]) -> io::Result<usize> {
    // SAFETY: buf is valid for buf.len() bytes.
    let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    if n > 0 {
        return Ok(n as usize);
    }
    if n == 0 {
        return Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            "device hung up (end of file)",
        ));
    }
    let e = io::Error::last_os_error();
    match e.kind() {
        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
        _ => Err(e),
    }
}

/// One non-blocking `write(2)`; `Ok(n)` may be short.
pub fn write_some(fd: RawFd, bytes: &[u8]) -> io::Result<usize> {
    // SAFETY: bytes is valid for bytes.len() bytes.
    let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
    if n >= 0 {
        Ok(n as usize)
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Counters of the link below the CAN frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct UsbLinkStats {
    /// The deframer's counters (bytes, frames, discarded bytes, checksum errors).
    pub bytes_in: u64,
    /// Frames found.
    pub frames_in: u64,
    /// Bytes discarded while resynchronising.
    pub discarded_bytes: u64,
    /// Checksum errors.
    pub checksum_errors: u64,
    /// Frames from controller board B (0xBB), ignored as the open drivers do.
    pub board_b_frames: u64,
    /// Well-formed frames that are not from the robot (host channel, unknown channel, bad id).
    pub unexpected_frames: u64,
    /// Writes that went out in two parts (the tail written with the next frame).
    pub short_writes: u64,
}

/// Bytes read per `read(2)`: about 28 frames, three status sets.
const READ_CHUNK: usize = 512;

/// How often the reopen thread tries the path of a device that went away.
pub const REOPEN_INTERVAL: Duration = Duration::from_millis(20);

/// What the loop and the reopen thread hand each other (behind a mutex the loop only
/// `try_lock`s).
#[derive(Debug, Default)]
struct Slot {
    /// A descriptor the loop gave up (hung up): the thread closes it.
    dead: Option<ExclusiveTty>,
    /// A fresh descriptor the thread opened: the loop takes it.
    fresh: Option<ExclusiveTty>,
    /// The loop wants a new descriptor.
    want: bool,
    /// Descriptors opened so far.
    reopened: u64,
}

/// The reopen thread of a [`UsbBus`] that reconnects.
#[derive(Debug)]
struct Reopener {
    slot: Arc<Mutex<Slot>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// A dead descriptor not yet handed over (the lock was busy).
    dead: Option<ExclusiveTty>,
}

impl Reopener {
    fn start(path: &Path, want: bool) -> io::Result<Self> {
        let slot = Arc::new(Mutex::new(Slot {
            want,
            ..Slot::default()
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st, p) = (Arc::clone(&slot), Arc::clone(&stop), path.to_path_buf());
        let thread = std::thread::Builder::new()
            .name("rmp-usb-reopen".into())
            .spawn(move || reopen_loop(&p, &s, &st))?;
        Ok(Self {
            slot,
            stop,
            thread: Some(thread),
            dead: None,
        })
    }

    /// The loop gives up `fd` (or only asks, with `None`): never waits for the lock.
    fn hand_over(&mut self, fd: Option<ExclusiveTty>) {
        if fd.is_some() {
            self.dead = fd;
        }
        if let Ok(mut s) = self.slot.try_lock() {
            if s.dead.is_none() {
                s.dead = self.dead.take();
            }
            s.want = true;
        }
    }

    /// A fresh descriptor, if the thread left one (never waits for the lock).
    fn take_fresh(&mut self) -> Option<ExclusiveTty> {
        let mut s = self.slot.try_lock().ok()?;
        if s.dead.is_none() {
            s.dead = self.dead.take();
        }
        if s.fresh.is_none() {
            s.want = true;
        }
        s.fresh.take()
    }
}

impl Drop for Reopener {
    /// Tells the thread to end and does not wait for it: it may be inside an `open(2)` that
    /// blocks, and the run's end must not.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        drop(self.thread.take());
    }
}

/// The reopen thread: closes what the loop gave up, opens `path` while a descriptor is
/// wanted, every [`REOPEN_INTERVAL`].
fn reopen_loop(path: &Path, slot: &Mutex<Slot>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        let (dead, want) = match slot.lock() {
            Ok(mut s) => (s.dead.take(), s.want && s.fresh.is_none()),
            Err(_) => return,
        };
        drop(dead); // close(2) here, off the control thread
        if want && let Ok(fd) = open_exclusive_tty(path) {
            let _ = set_ftdi_latency(path);
            match slot.lock() {
                Ok(mut s) => {
                    s.fresh = Some(fd);
                    s.want = false;
                    s.reopened += 1;
                }
                Err(_) => return,
            }
            continue;
        }
        std::thread::sleep(REOPEN_INTERVAL);
    }
}

/// `true` for an open error that means "not there (yet)": the device is waited for.
fn is_absent(e: &UsbOpenError) -> bool {
    matches!(e, UsbOpenError::Open { source, .. }
        if matches!(source.raw_os_error(), Some(libc::ENOENT | libc::ENXIO | libc::ENODEV | libc::EIO)))
}

/// The error of a read or write while no device is open.
fn no_device() -> io::Error {
    io::Error::from_raw_os_error(libc::ENODEV)
}

/// A USB serial link to the RMP, as a [`Bus`].
#[derive(Debug)]
pub struct UsbBus {
    /// The open tty; `None` while a reconnecting link waits for its device.
    fd: Option<ExclusiveTty>,
    /// The reopen thread, when the link reconnects.
    reopen: Option<Reopener>,
    name: String,
    deframer: Deframer,
    buf: [u8; READ_CHUNK],
    start: usize,
    end: usize,
    /// Wall time the last read returned bytes (the frames in them are stamped with it).
    read_at: Option<SystemTime>,
    last_rx: Option<SystemTime>,
    /// The unwritten tail of a short write, sent before the next frame.
    tx_tail: [u8; FRAME_LEN],
    tx_tail_len: usize,
    stats: UsbLinkStats,
    latency: LatencyTimer,
}

impl UsbBus {
    /// Opens the tty at `path` for this process alone ([`open_exclusive_tty`]: a device
    /// another run or monitor holds is refused), 460800 8N1 raw, non-blocking, and sets the FTDI
    /// latency timer.
    pub fn open(path: &Path) -> Result<Self, UsbOpenError> {
        let fd = open_exclusive_tty(path)?;
        let latency = set_ftdi_latency(path);
        Ok(Self::with_fd(Some(fd), path, latency))
    }

    /// Opens `path` as [`UsbBus::open`] does, and reopens it whenever the device hangs up and
    /// comes back (module doc, "Reopening"). A device not there yet (`ENOENT`, `ENXIO`,
    /// `ENODEV`, `EIO`) is waited for; any other error (not a tty, busy, permission) is
    /// returned.
    pub fn open_reconnecting(path: &Path) -> Result<Self, UsbOpenError> {
        let (fd, latency) = match open_exclusive_tty(path) {
            Ok(fd) => (Some(fd), set_ftdi_latency(path)),
            Err(e) if is_absent(&e) => (None, LatencyTimer::NotFtdi),
            Err(e) => return Err(e),
        };
        let reopen =
            Reopener::start(path, fd.is_none()).map_err(|source| UsbOpenError::Configure {
                path: path.to_path_buf(),
                what: "reopen thread",
                source,
            })?;
        let mut bus = Self::with_fd(fd, path, latency);
        bus.reopen = Some(reopen);
        Ok(bus)
    }

    fn with_fd(fd: Option<ExclusiveTty>, path: &Path, latency: LatencyTimer) -> Self {
        Self {
            fd,
            reopen: None,
            name: format!("usb:{}", path.display()),
            deframer: Deframer::new(),
            buf: [0; READ_CHUNK],
            start: 0,
            end: 0,
            read_at: None,
            last_rx: None,
            tx_tail: [0; FRAME_LEN],
            tx_tail_len: 0,
            stats: UsbLinkStats::default(),
            latency,
        }
    }

    /// `true` while a device is open (a reconnecting link may be waiting for one).
    pub fn is_open(&self) -> bool {
        self.fd.is_some()
    }

    /// Devices opened again after a hang-up so far (0 without reconnecting).
    pub fn reopened(&self) -> u64 {
        self.reopen
            .as_ref()
            .and_then(|r| r.slot.try_lock().ok().map(|s| s.reopened))
            .unwrap_or(0)
    }

    /// A reconnecting link: takes the descriptor the reopen thread left, if any, and starts
    /// afresh on it (partial frames and an unwritten tail of the old device forgotten).
    fn adopt(&mut self) -> bool {
        let Some(fd) = self.reopen.as_mut().and_then(Reopener::take_fresh) else {
            return false;
        };
        self.fd = Some(fd);
        self.deframer.reset();
        self.start = 0;
        self.end = 0;
        self.tx_tail_len = 0;
        true
    }

    /// A reconnecting link whose device failed: the descriptor goes to the reopen thread.
    fn hung_up(&mut self) {
        if let Some(r) = self.reopen.as_mut() {
            r.hand_over(self.fd.take());
        }
    }

    /// What was done with the FTDI latency timer at open.
    pub fn latency_timer(&self) -> &LatencyTimer {
        &self.latency
    }

    /// The link's counters.
    pub fn link_stats(&self) -> UsbLinkStats {
        let d: &DeframerStats = self.deframer.stats();
        UsbLinkStats {
            bytes_in: d.bytes,
            frames_in: d.frames,
            discarded_bytes: d.discarded_bytes,
            checksum_errors: d.checksum_errors,
            ..self.stats
        }
    }

    /// The tty's file descriptor (-1 while none is open).
    pub fn raw_fd(&self) -> RawFd {
        self.fd.as_ref().map_or(-1, AsRawFd::as_raw_fd)
    }

    /// Discards every byte already waiting (stale frames from before start-up).
    pub fn drain(&mut self) -> usize {
        let mut n = 0;
        while let Ok(Some(_)) = self.try_recv() {
            n += 1;
        }
        n
    }

    /// Reads more bytes into the (empty) buffer; `Ok(false)` when none are waiting.
    fn refill(&mut self) -> Result<bool, RecvError> {
        if self.fd.is_none() && !self.adopt() {
            return Err(RecvError::Io(no_device()));
        }
        let n = match read_some(self.raw_fd(), &mut self.buf) {
            Ok(n) => n,
            Err(e) => {
                self.hung_up();
                return Err(RecvError::Io(e));
            }
        };
        self.start = 0;
        self.end = n;
        if n > 0 {
            self.read_at = Some(SystemTime::now());
        }
        Ok(n > 0)
    }

    /// The bus event of a well-formed frame, or `None` for frames the runtime ignores.
    fn frame_event(&mut self, f: &UsbFrame) -> Option<BusEvent> {
        match (f.origin(), f.to_raw()) {
            (Ok(Origin::BoardA), Ok(raw)) => Some(BusEvent::Frame(raw)),
            (Ok(Origin::BoardB), _) => {
                self.stats.board_b_frames += 1;
                None
            }
            _ => {
                self.stats.unexpected_frames += 1;
                Some(BusEvent::Foreign {
                    id: f.can_id().map_or(u32::from(f.channel()), u32::from),
                    extended: false,
                    remote: false,
                })
            }
        }
    }

    fn flush_tail(&mut self) -> Result<bool, SendError> {
        if self.fd.is_none() {
            return Err(SendError::Io(no_device()));
        }
        if self.tx_tail_len == 0 {
            return Ok(true);
        }
        let n = write_some(self.raw_fd(), &self.tx_tail[..self.tx_tail_len]).map_err(|e| {
            match classify_send_error(e) {
                SendError::QueueFull(_) => SendError::QueueFull("tty output full"),
                other => other,
            }
        })?;
        self.tx_tail.copy_within(n..self.tx_tail_len, 0);
        self.tx_tail_len -= n;
        Ok(self.tx_tail_len == 0)
    }
}

impl Bus for UsbBus {
    fn describe(&self) -> &str {
        &self.name
    }

    fn sync(&mut self, _t_s: f64) {}

    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.last_rx = None;
        loop {
            let mut input = &self.buf[self.start..self.end];
            let ev = self.deframer.next_event(&mut input);
            self.start = self.end - input.len();
            match ev {
                Some(Deframed::Frame(f)) => {
                    if let Some(e) = self.frame_event(&f) {
                        self.last_rx = self.read_at;
                        return Ok(Some(e));
                    }
                }
                Some(Deframed::Resync(r)) => {
                    self.last_rx = self.read_at;
                    return Ok(Some(BusEvent::LinkResync {
                        discarded_bytes: r.discarded_bytes(),
                        checksum_error: matches!(r, Resync::Checksum { .. }),
                    }));
                }
                None => {
                    if !self.refill()? {
                        return Ok(None);
                    }
                }
            }
        }
    }

    fn last_receive_time(&self) -> Option<SystemTime> {
        self.last_rx
    }

    fn wait_readable(&mut self, timeout: Duration) -> bool {
        self.start < self.end || (self.fd.is_some() && poll_fd(self.raw_fd(), timeout))
    }

    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        let usb = UsbFrame::from_host(frame).map_err(|e| {
            SendError::Io(io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))
        })?;
        // A frame's tail left by a short write goes first, or the robot loses framing.
        if !self.flush_tail()? {
            return Err(SendError::QueueFull("tty output full"));
        }
        let bytes = usb.bytes();
        let n = match write_some(self.raw_fd(), bytes).map_err(classify_send_error) {
            Ok(n) => n,
            Err(SendError::QueueFull(_)) => return Err(SendError::QueueFull("tty output full")),
            Err(e) => {
                self.hung_up();
                return Err(e);
            }
        };
        if n < FRAME_LEN {
            self.stats.short_writes += 1;
            self.tx_tail[..FRAME_LEN - n].copy_from_slice(&bytes[n..]);
            self.tx_tail_len = FRAME_LEN - n;
        }
        Ok(())
    }
}

/// Parses a `--bus` value: `usb:PATH` is a USB serial device, anything else a CAN interface.
pub fn usb_path(bus: &str) -> Option<&Path> {
    bus.strip_prefix("usb:")
        .filter(|p| !p.is_empty())
        .map(Path::new)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_values_select_usb_by_prefix() {
        assert_eq!(
            usb_path("usb:/dev/ttyUSB0"),
            Some(Path::new("/dev/ttyUSB0"))
        );
        assert_eq!(usb_path("usb:/dev/pts/3"), Some(Path::new("/dev/pts/3")));
        assert_eq!(usb_path("usb:"), None);
        assert_eq!(usb_path("can0"), None);
    }

    #[test]
    fn a_missing_device_says_what_to_check() {
        let e = UsbBus::open(Path::new("/dev/rmp-no-such-tty")).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("/dev/rmp-no-such-tty") && m.contains("lsusb"),
            "{m}"
        );
    }

    #[test]
    fn a_file_that_is_not_a_tty_is_refused() {
        let e = UsbBus::open(Path::new("/dev/null")).unwrap_err();
        assert!(matches!(e, UsbOpenError::NotATty { .. }), "{e}");
    }

    #[test]
    fn a_pty_is_not_an_ftdi_device() {
        assert_eq!(
            set_ftdi_latency(Path::new("/dev/null")),
            LatencyTimer::NotFtdi
        );
        let failed = LatencyTimer::Failed {
            path: "/sys/bus/usb-serial/devices/ttyUSB0/latency_timer".into(),
            now_ms: Some(16),
            error: "Permission denied (os error 13)".into(),
        };
        let m = failed.message("/dev/ttyUSB0").unwrap();
        assert!(
            m.contains("16 ms") && m.contains("sudo tee") && m.contains("udev"),
            "{m}"
        );
    }
}
