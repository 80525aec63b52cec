//! systemd's service notification protocol (`sd_notify(3)`), and the thread that speaks it for
//! a run: `READY=1` once the loop cycles (armed, or waiting for the robot), a `STATUS=` line at
//! each change of the supervisor's state, and `WATCHDOG=1` only while the control loop's
//! heartbeat ([`RunSignals::cycles`]) advances.
//!
//! The control thread never speaks the protocol: it only stores two atomics per cycle (the
//! cycle count and the state code, [`RunSignals::state`]); the [`ServiceNotifier`] thread reads
//! them. A hung loop stops the count, the thread stops pinging, and systemd's `WatchdogSec=`
//! ends the process (`WatchdogSignal=`, SIGABRT by default) for `Restart=on-failure`.
//!
//! The socket is the datagram socket systemd names in `NOTIFY_SOCKET`: a path, or an
//! abstract-namespace name written with a leading `@`. Without `NOTIFY_SOCKET` (a run from a
//! terminal) nothing is sent.

use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::executor::RunSignals;
use crate::supervisor::State;

/// The datagram socket systemd listens on for this service's notifications.
#[derive(Debug)]
pub struct NotifySocket {
    socket: UnixDatagram,
    addr: SocketAddr,
}

impl NotifySocket {
    /// The socket `NOTIFY_SOCKET` names, or `None` when the variable is unset or empty (not
    /// started by systemd, or not `Type=notify`).
    pub fn from_env() -> io::Result<Option<Self>> {
        match std::env::var_os("NOTIFY_SOCKET") {
            Some(v) if !v.is_empty() => {
                let s = v.to_str().ok_or_else(|| {
                    io::Error::new(io::ErrorKind::InvalidInput, "NOTIFY_SOCKET is not UTF-8")
                })?;
                Self::connect(s).map(Some)
            }
            _ => Ok(None),
        }
    }

    /// A sender to `name`: a filesystem path, or `@name` for the abstract namespace.
    pub fn connect(name: &str) -> io::Result<Self> {
        let addr = match name.strip_prefix('@') {
            Some(abs) => {
                use std::os::linux::net::SocketAddrExt;
                SocketAddr::from_abstract_name(abs.as_bytes())?
            }
            None => SocketAddr::from_pathname(name)?,
        };
        let socket = UnixDatagram::unbound()?;
        Ok(Self { socket, addr })
    }

    /// Sends one notification (newline-separated `KEY=value` assignments).
    pub fn send(&self, message: &str) -> io::Result<()> {
        self.socket
            .send_to_addr(message.as_bytes(), &self.addr)
            .map(|_| ())
    }
}

/// The watchdog interval systemd asks for (`WATCHDOG_USEC`), when it is meant for this process
/// (`WATCHDOG_PID` unset or equal to our pid).
pub fn watchdog_from_env() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.trim().parse().ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID")
        && pid.trim().parse::<u32>().ok() != Some(std::process::id())
    {
        return None;
    }
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// How often the notifier looks at the heartbeat: a quarter of the watchdog interval (systemd's
/// advice is half; a quarter leaves room for one missed look), within 10 ms..1 s; 100 ms
/// without a watchdog (state changes only).
pub fn tick(watchdog: Option<Duration>) -> Duration {
    match watchdog {
        Some(w) => (w / 4).clamp(Duration::from_millis(10), Duration::from_secs(1)),
        None => Duration::from_millis(100),
    }
}

/// What one look at the loop's atomics asks to send.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Look {
    /// `READY=1` (the first cycle has run).
    pub ready: bool,
    /// A new supervisor state to report in `STATUS=`.
    pub status: Option<&'static str>,
    /// `WATCHDOG=1` (the heartbeat advanced since the last look).
    pub watchdog: bool,
}

impl Look {
    /// The notification text, or `None` when there is nothing to send.
    pub fn message(&self) -> Option<String> {
        let mut lines = Vec::new();
        if self.ready {
            lines.push("READY=1".to_string());
        }
        if let Some(s) = self.status {
            lines.push(format!("STATUS=supervisor: {s}"));
        }
        if self.watchdog {
            lines.push("WATCHDOG=1".to_string());
        }
        (!lines.is_empty()).then(|| lines.join("\n"))
    }
}

/// The notifier's memory between looks (pure: [`Watch::look`] decides, the thread sends).
#[derive(Debug, Clone, Default)]
pub struct Watch {
    ready: bool,
    last_cycles: u64,
    last_state: Option<u8>,
}

impl Watch {
    /// One look at the heartbeat `cycles` and the state code `state`. Before the first cycle
    /// nothing is sent (systemd's start timeout covers start-up); after it, `WATCHDOG=1` only if
    /// `cycles` moved since the previous look.
    pub fn look(&mut self, cycles: u64, state: u8, watchdog: bool) -> Look {
        if cycles == 0 {
            return Look::default();
        }
        let ready = !self.ready;
        self.ready = true;
        let status = (self.last_state != Some(state)).then(|| State::name_of_code(state));
        self.last_state = Some(state);
        let advanced = cycles != self.last_cycles;
        self.last_cycles = cycles;
        Look {
            ready,
            status,
            watchdog: watchdog && advanced,
        }
    }
}

/// The thread that notifies systemd for a run. Dropping it without [`ServiceNotifier::stop`]
/// leaves the thread to end with the process.
#[derive(Debug)]
pub struct ServiceNotifier {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    socket: Arc<NotifySocket>,
}

impl ServiceNotifier {
    /// Starts the notifier when systemd asked for notifications (`NOTIFY_SOCKET`; the watchdog
    /// from `WATCHDOG_USEC`). `Ok(None)` outside systemd.
    pub fn from_env(signals: &Arc<RunSignals>) -> io::Result<Option<Self>> {
        match NotifySocket::from_env()? {
            Some(socket) => Self::start(socket, signals, watchdog_from_env()).map(Some),
            None => Ok(None),
        }
    }

    /// Starts the thread on `socket`, pinging the watchdog when `watchdog` is set.
    pub fn start(
        socket: NotifySocket,
        signals: &Arc<RunSignals>,
        watchdog: Option<Duration>,
    ) -> io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let socket = Arc::new(socket);
        let thread = {
            let (stop, socket, signals) =
                (Arc::clone(&stop), Arc::clone(&socket), Arc::clone(signals));
            std::thread::Builder::new()
                .name("rmp-sd-notify".into())
                .spawn(move || notify_loop(&socket, &signals, watchdog, &stop))?
        };
        Ok(Self {
            stop,
            thread: Some(thread),
            socket,
        })
    }

    /// Stops the thread and tells systemd the service is stopping (`STOPPING=1`): the loop has
    /// ended, the log is being finished.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = self
            .socket
            .send("STOPPING=1\nSTATUS=supervisor: finished, finishing the log");
    }
}

fn notify_loop(
    socket: &NotifySocket,
    signals: &RunSignals,
    watchdog: Option<Duration>,
    stop: &AtomicBool,
) {
    let mut watch = Watch::default();
    let tick = tick(watchdog);
    while !stop.load(Ordering::Relaxed) {
        let look = watch.look(
            signals.cycles.load(Ordering::Relaxed),
            signals.state.load(Ordering::Relaxed),
            watchdog.is_some(),
        );
        if let Some(m) = look.message() {
            // A lost notification is not the run's failure: systemd's timeouts act on it.
            let _ = socket.send(&m);
        }
        std::thread::sleep(tick);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_before_the_first_cycle_then_ready_with_status() {
        let mut w = Watch::default();
        assert_eq!(w.look(0, 0, true), Look::default());
        let l = w.look(3, State::Running.code(), true);
        assert!(l.ready && l.watchdog);
        assert_eq!(l.status, Some("running"));
        assert_eq!(
            l.message().as_deref(),
            Some("READY=1\nSTATUS=supervisor: running\nWATCHDOG=1")
        );
    }

    #[test]
    fn a_stalled_heartbeat_gets_no_ping() {
        let mut w = Watch::default();
        w.look(5, 1, true);
        let l = w.look(5, 1, true);
        assert_eq!(l, Look::default());
        assert!(w.look(6, 1, true).watchdog);
        assert!(!w.look(7, 1, false).watchdog, "no watchdog asked for");
    }

    #[test]
    fn tick_is_a_quarter_of_the_watchdog_bounded() {
        assert_eq!(
            tick(Some(Duration::from_secs(2))),
            Duration::from_millis(500)
        );
        assert_eq!(
            tick(Some(Duration::from_millis(8))),
            Duration::from_millis(10)
        );
        assert_eq!(tick(Some(Duration::from_secs(60))), Duration::from_secs(1));
        assert_eq!(tick(None), Duration::from_millis(100));
    }
}
