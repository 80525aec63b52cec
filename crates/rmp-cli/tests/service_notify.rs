//! The systemd notify protocol against a real listener: a `NOTIFY_SOCKET` datagram socket bound
//! by the test, as systemd binds one for a `Type=notify` service.
//!
//! - in process: the executor in real time on a bus that can freeze the loop (its `sync` blocks,
//!   as a hung driver would); the notifier thread keeps running and must stop `WATCHDOG=1` while
//!   the heartbeat stands still, and resume when the loop does;
//! - the `rmp` binary under `NOTIFY_SOCKET` (an abstract-namespace `@` name) and
//!   `WATCHDOG_USEC`: `READY=1`, `STATUS=` lines, periodic `WATCHDOG=1`, `STOPPING=1`.

use std::os::unix::net::UnixDatagram;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rmp_can::RawFrame;
use rmp_cli::cmd::run::{build_control, build_sim};
use rmp_cli::config::Config;
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::bus::{Bus, BusEvent, RecvError, SendError, Truth};
use rmp_runtime::clock::MonotonicClock;
use rmp_runtime::executor::{Executor, RunSignals};
use rmp_runtime::notify::{NotifySocket, ServiceNotifier};

/// Every datagram received, with when.
type Received = Arc<Mutex<Vec<(Instant, String)>>>;

/// Reads datagrams on `sock` until `done` is set.
fn listen(sock: UnixDatagram, done: Arc<AtomicBool>) -> (Received, std::thread::JoinHandle<()>) {
    let got: Received = Arc::default();
    let g = Arc::clone(&got);
    sock.set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let t = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while !done.load(Ordering::Relaxed) {
            if let Ok(n) = sock.recv(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                g.lock().unwrap().push((Instant::now(), text));
            }
        }
    });
    (got, t)
}

/// Assignments (`KEY=value` lines) received within `[from, to)`, flattened.
fn lines_between(got: &Received, from: Instant, to: Instant) -> Vec<String> {
    got.lock()
        .unwrap()
        .iter()
        .filter(|(t, _)| *t >= from && *t < to)
        .flat_map(|(_, m)| m.lines().map(str::to_string).collect::<Vec<_>>())
        .collect()
}

fn count(lines: &[String], what: &str) -> usize {
    lines.iter().filter(|l| *l == what).count()
}

/// The simulator's bus, whose `sync` blocks while `freeze` is set: the loop hangs inside a
/// cycle, as on a driver call that never returns.
struct FreezingBus {
    inner: SimBus,
    freeze: Arc<AtomicBool>,
}

impl Bus for FreezingBus {
    fn describe(&self) -> &str {
        "freezing-sim"
    }
    fn sync(&mut self, t_s: f64) {
        while self.freeze.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(1));
        }
        self.inner.sync(t_s)
    }
    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.inner.try_recv()
    }
    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        self.inner.try_send(frame)
    }
    fn truth(&self) -> Option<Truth> {
        self.inner.truth()
    }
}

fn socket_path(tag: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("rmp-notify-{tag}-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

#[test]
fn a_frozen_loop_stops_the_watchdog_pings_and_a_resumed_one_restarts_them() {
    let path = socket_path("freeze");
    let listener = UnixDatagram::bind(&path).expect("bind the notify socket");
    let done = Arc::new(AtomicBool::new(false));
    let (got, reader) = listen(listener, Arc::clone(&done));

    let signals = RunSignals::new();
    let freeze = Arc::new(AtomicBool::new(false));
    let watchdog = Duration::from_millis(200); // a look every 50 ms
    let notifier = ServiceNotifier::start(
        NotifySocket::connect(path.to_str().unwrap()).unwrap(),
        &signals,
        Some(watchdog),
    )
    .expect("start the notifier");
    let run = {
        let (signals, freeze) = (Arc::clone(&signals), Arc::clone(&freeze));
        std::thread::spawn(move || {
            let cfg = Config::default();
            let bus = FreezingBus {
                inner: SimBus::new(build_sim(&cfg).expect("sim")),
                freeze,
            };
            let (control, supervisor) = build_control(&cfg).expect("control");
            let mut exec = Executor::new(
                bus,
                MonotonicClock::new(),
                cfg.platform().expect("platform"),
                control,
                supervisor,
                None,
                cfg.executor.clone(),
                signals,
            );
            exec.run(None)
        })
    };
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_millis(1000));
    let t_freeze = Instant::now();
    freeze.store(true, Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(1200));
    let t_thaw = Instant::now();
    freeze.store(false, Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(600));
    let t_stop = Instant::now();
    signals.request_stop();
    let report = run.join().expect("the loop");
    notifier.stop();
    std::thread::sleep(Duration::from_millis(100));
    done.store(true, Ordering::Relaxed);
    reader.join().unwrap();
    let _ = std::fs::remove_file(&path);

    let running = lines_between(&got, t0, t_freeze);
    // The look in flight when the loop froze may still see the last advance: skip two looks.
    let frozen = lines_between(&got, t_freeze + 2 * watchdog / 4, t_thaw);
    let thawed = lines_between(&got, t_thaw, t_stop);
    let all = lines_between(&got, t0, Instant::now() + Duration::from_secs(1));
    eprintln!(
        "WATCHDOG=1 running 1.0 s: {}, frozen 1.1 s: {}, thawed 0.6 s: {}; report {:?} {} cycles",
        count(&running, "WATCHDOG=1"),
        count(&frozen, "WATCHDOG=1"),
        count(&thawed, "WATCHDOG=1"),
        report.end,
        report.cycles
    );
    assert_eq!(all.first().map(String::as_str), Some("READY=1"), "{all:?}");
    assert_eq!(count(&all, "READY=1"), 1, "{all:?}");
    assert!(count(&running, "WATCHDOG=1") >= 15, "{running:?}");
    assert_eq!(
        count(&frozen, "WATCHDOG=1"),
        0,
        "pinged while frozen: {frozen:?}"
    );
    assert!(count(&thawed, "WATCHDOG=1") >= 8, "{thawed:?}");
    assert!(
        all.contains(&"STATUS=supervisor: running".to_string()),
        "{all:?}"
    );
    assert!(
        all.contains(&"STATUS=supervisor: stopping".to_string()),
        "{all:?}"
    );
    assert_eq!(
        all.last().map(String::as_str),
        Some("STATUS=supervisor: finished, finishing the log")
    );
    assert!(all.contains(&"STOPPING=1".to_string()));
}

#[test]
fn rmp_run_notifies_an_abstract_socket_ready_status_watchdog_stopping() {
    let name = format!("rmp-notify-test-{}", std::process::id());
    let listener = {
        use std::os::linux::net::SocketAddrExt;
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        UnixDatagram::bind_addr(&addr).expect("bind the abstract notify socket")
    };
    let done = Arc::new(AtomicBool::new(false));
    let (got, reader) = listen(listener, Arc::clone(&done));
    let t0 = Instant::now();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args([
            "run",
            "--duration",
            "2",
            "--realtime",
            "--no-log",
            "--quiet",
        ])
        .env("NOTIFY_SOCKET", format!("@{name}"))
        .env("WATCHDOG_USEC", "200000")
        .env_remove("WATCHDOG_PID")
        .output()
        .expect("run rmp");
    std::thread::sleep(Duration::from_millis(100));
    done.store(true, Ordering::Relaxed);
    reader.join().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let all = lines_between(&got, t0, Instant::now());
    eprintln!(
        "{} assignments, {} WATCHDOG=1 in a 2 s run",
        all.len(),
        count(&all, "WATCHDOG=1")
    );
    assert_eq!(all.first().map(String::as_str), Some("READY=1"), "{all:?}");
    assert!(
        all.iter().any(|l| l.starts_with("STATUS=supervisor: ")),
        "{all:?}"
    );
    // 2 s at a look every 50 ms: ~40 looks, each with a ping.
    assert!(count(&all, "WATCHDOG=1") >= 25, "{all:?}");
    assert!(all.contains(&"STOPPING=1".to_string()), "{all:?}");
}
