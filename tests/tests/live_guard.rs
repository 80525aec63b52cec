//! The live server under attack: `rmp run --sim --realtime --live 127.0.0.1:0` against
//! hostile clients — web pages of foreign origins (node's `ws` library, as a browser sends
//! `Origin`), DNS-rebinding `Host` names, a client that pings and never reads, forged frame
//! headers, more connections than the cap, half-open requests until no file descriptor is
//! left, 200 clients vanishing at once. Each test measures what the issue measured (memory,
//! log lines, whether a normal client can still stop the robot) and prints it.
//!
//! All traffic goes to 127.0.0.1. One `rmp` at a time. `RMP_BIN` picks the binary; with
//! `RMP_GUARD_TEST_NO_CONFIG=1` no config file is given (to measure a build that predates the
//! guard's settings: its defaults then apply).

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rmp_tests::foxglove_ws::Client;
use rmp_tests::rmp_bin::rmp_bin;
use serde_json::Value;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// stderr lines of the run, with when they came.
type Lines = Arc<Mutex<Vec<(Instant, String)>>>;

struct Rmp {
    _turn: std::sync::MutexGuard<'static, ()>,
    child: Child,
    addr: SocketAddr,
    lines: Lines,
    dir: PathBuf,
}

impl Rmp {
    /// Starts a simulated real-time run with the live server on a free port, `config` lines
    /// (TOML) as its config file, and at most `nofile` file descriptors if given.
    fn start(name: &str, duration_s: u32, config: &str, nofile: Option<u64>) -> Self {
        let turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let dir = std::env::temp_dir().join(format!("rmp-guard-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut cmd = Command::new(rmp_bin());
        cmd.args(["run", "--sim", "--realtime", "--live", "127.0.0.1:0"])
            .args(["--controller", "external", "--quiet"])
            .args(["--duration", &duration_s.to_string()])
            .arg("--log")
            .arg(dir.join("run.mcap"));
        if !config.is_empty() && std::env::var_os("RMP_GUARD_TEST_NO_CONFIG").is_none() {
            let p = dir.join("rmp.toml");
            std::fs::write(&p, config).expect("config");
            cmd.arg("--config").arg(p);
        }
        if let Some(n) = nofile {
            use std::os::unix::process::CommandExt;
            // SAFETY: setrlimit only, between fork and exec; no allocation, no locks.
            unsafe {
                cmd.pre_exec(move || {
                    let rl = libc::rlimit {
                        rlim_cur: n,
                        rlim_max: n,
                    };
                    if libc::setrlimit(libc::RLIMIT_NOFILE, &rl) == 0 {
                        Ok(())
                    } else {
                        Err(std::io::Error::last_os_error())
                    }
                });
            }
        }
        let mut child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start rmp");
        let stderr = child.stderr.take().expect("stderr");
        let lines: Lines = Arc::default();
        let (tx, rx) = std::sync::mpsc::channel();
        let sink = Arc::clone(&lines);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(rest) = line.split("live view on ws://").nth(1) {
                    let a = rest
                        .split_whitespace()
                        .next()
                        .unwrap_or_default()
                        .to_string();
                    let _ = tx.send(a);
                }
                sink.lock().unwrap().push((Instant::now(), line));
            }
        });
        let addr = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("rmp prints the live URL")
            .parse()
            .expect("host:port");
        Self {
            _turn: turn,
            child,
            addr,
            lines,
            dir,
        }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// VmRSS of rmp, bytes.
    fn rss(&self) -> u64 {
        let s = std::fs::read_to_string(format!("/proc/{}/status", self.pid())).unwrap_or_default();
        s.lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map_or(0, |kb| kb * 1024)
    }

    fn lines_since(&self, t: Instant) -> Vec<String> {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter(|(at, _)| *at >= t)
            .map(|(_, l)| l.clone())
            .collect()
    }

    fn all_lines(&self) -> Vec<String> {
        self.lines_since(Instant::now() - Duration::from_secs(3600))
    }

    /// Waits for the process to end; its exit status.
    fn wait(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.child.try_wait().expect("wait") {
                // Let the reader thread take the last lines.
                std::thread::sleep(Duration::from_millis(200));
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Rmp {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// An observer of `/events` and `/diagnostics`.
fn observer(rmp: &Rmp) -> Client {
    let mut c = Client::connect(rmp.addr).expect("observer connects");
    // (/diagnostics is there since the guard: a build before it has only /events.)
    let topics: Vec<&str> = ["/events", "/diagnostics"]
        .into_iter()
        .filter(|t| c.channel_id(t).is_some())
        .collect();
    c.subscribe(&topics).expect("subscribe");
    c
}

/// The `live-rejected` details seen by `obs` within `timeout` until `done`.
fn watch_rejections(
    obs: &mut Client,
    timeout: Duration,
    done: impl Fn(&[String], &[Value]) -> bool,
) -> (Vec<String>, Vec<Value>) {
    let deadline = Instant::now() + timeout;
    let mut details = Vec::new();
    let mut diagnostics = Vec::new();
    while Instant::now() < deadline {
        let _ = obs.pump();
        for d in obs.take_data() {
            let v = d.json();
            if d.topic == "/events" && v["kind"] == "live-rejected" {
                details.push(v["detail"].as_str().unwrap_or_default().to_string());
            } else if d.topic == "/diagnostics" {
                diagnostics.push(v);
            }
        }
        if done(&details, &diagnostics) {
            break;
        }
    }
    (details, diagnostics)
}

fn subscribe_all(c: &mut Client) {
    let topics: Vec<String> = c.channels.values().map(|ch| ch.topic.clone()).collect();
    let topics: Vec<&str> = topics.iter().map(String::as_str).collect();
    c.subscribe(&topics).expect("subscribe all");
}

/// A masked client frame header (payload to follow, masked with key 0: the bytes as sent).
fn frame_header(opcode: u8, len: u64) -> Vec<u8> {
    let mut f = vec![0x80 | opcode];
    if len < 126 {
        f.push(0x80 | len as u8);
    } else if len <= 0xffff {
        f.push(0x80 | 126);
        f.extend_from_slice(&(len as u16).to_be_bytes());
    } else {
        f.push(0x80 | 127);
        f.extend_from_slice(&len.to_be_bytes());
    }
    f.extend_from_slice(&[0, 0, 0, 0]);
    f
}

/// The status of a raw upgrade request with these headers (0: no answer within `wait`).
fn raw_upgrade(addr: SocketAddr, extra: &str, wait: Duration) -> u16 {
    let Ok(mut s) = TcpStream::connect_timeout(&addr, Duration::from_secs(2)) else {
        return 0;
    };
    let req = format!(
        "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n{extra}\r\n"
    );
    if s.write_all(req.as_bytes()).is_err() {
        return 0;
    }
    status_of(&mut s, wait)
}

/// Reads an HTTP status line within `wait` (0 if none).
fn status_of(s: &mut TcpStream, wait: Duration) -> u16 {
    let _ = s.set_read_timeout(Some(wait));
    let mut buf = [0u8; 64];
    let mut got = Vec::new();
    while got.len() < 12 {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
        }
    }
    String::from_utf8_lossy(&got)
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

#[test]
fn foreign_origins_and_hosts_are_refused_loopback_and_listed_origins_admitted() {
    let rmp = Rmp::start(
        "origin",
        60,
        "[live]\nallowed_origins = [\"https://app.foxglove.dev\"]\n",
        None,
    );
    let mut obs = observer(&rmp);
    let port = rmp.addr.port();
    let cases = serde_json::json!([
        {},
        {"origin": "http://localhost:3000"},
        {"origin": "http://127.0.0.1:8080"},
        {"origin": "https://app.foxglove.dev"},
        {"origin": "http://evil.example"},
        {"origin": "null"},
        {"origin": "https://app.foxglove.dev.evil.example"},
        {"host": format!("evil.example:{port}")},
        {"host": format!("localhost:{port}")},
    ]);
    let expected = [101, 101, 101, 101, 403, 403, 403, 403, 101];
    let dir = rmp_tests::python::workspace_root().join("tests/node");
    let out = Command::new("node")
        .arg(dir.join("origin_check.mjs"))
        .arg(format!("ws://{}", rmp.addr))
        .arg(cases.to_string())
        .current_dir(&dir)
        .output()
        .expect("run node");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let got: Value = serde_json::from_str(stdout.trim()).expect("JSON from node");
    let statuses: Vec<u64> = got
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["status"].as_u64().unwrap_or(0))
        .collect();
    println!("statuses {statuses:?}, expected {expected:?}");
    assert_eq!(statuses, expected);
    let (details, diagnostics) = watch_rejections(&mut obs, Duration::from_secs(5), |d, g| {
        d.iter().any(|x| x.starts_with("foreign-origin"))
            && d.iter().any(|x| x.starts_with("wrong-host"))
            && g.iter()
                .any(|v| v.to_string().contains("refused foreign-origin"))
    });
    println!("/events live-rejected: {details:?}");
    assert!(details.iter().any(|x| x.starts_with("foreign-origin")));
    assert!(details.iter().any(|x| x.starts_with("wrong-host")));
    let last = diagnostics.last().expect("/diagnostics");
    println!("/diagnostics: {last}");
    assert!(last.to_string().contains("refused foreign-origin"));
    let logged = rmp.all_lines();
    assert!(
        logged
            .iter()
            .any(|l| l.contains("refused 127.0.0.1:") && l.contains("evil.example")),
        "{logged:?}"
    );
}

#[test]
fn a_client_that_pings_and_never_reads_is_dropped_with_memory_bounded() {
    let rmp = Rmp::start("ping", 90, "", None);
    let mut c = Client::connect(rmp.addr).expect("connect");
    subscribe_all(&mut c);
    let mut s = c.into_tcp();
    // A small receive buffer: the client's kernel holds little of what it never reads.
    let small: libc::c_int = 4096;
    // SAFETY: setsockopt on this socket, with a c_int that lives for the call.
    unsafe {
        use std::os::fd::AsRawFd;
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&small as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
    s.set_write_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut ping = frame_header(0x9, 125);
    ping.extend_from_slice(&[b'p'; 125]);
    let batch: Vec<u8> = ping
        .iter()
        .copied()
        .cycle()
        .take(ping.len() * 100)
        .collect();
    let rss0 = rmp.rss();
    let t0 = Instant::now();
    let mut peak = rss0;
    let mut sent = 0u64;
    let mut last_sample = t0;
    let mut dropped_at = None;
    // 10 s as fast as the server takes them, then one batch every 100 ms, up to 60 s.
    while t0.elapsed() < Duration::from_secs(60) {
        match s.write_all(&batch) {
            Ok(()) => sent += 100,
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut => {}
            Err(_) => {
                dropped_at = Some(t0.elapsed());
                break;
            }
        }
        if last_sample.elapsed() >= Duration::from_millis(250) {
            last_sample = Instant::now();
            peak = peak.max(rmp.rss());
        }
        if t0.elapsed() > Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    peak = peak.max(rmp.rss());
    let growth_mb = peak.saturating_sub(rss0) as f64 / 1e6;
    println!(
        "pinged {sent} times without reading; rmp RSS {:.1} MB → peak {:.1} MB (+{growth_mb:.1} MB); dropped after {dropped_at:?}",
        rss0 as f64 / 1e6,
        peak as f64 / 1e6
    );
    assert!(growth_mb < 100.0, "+{growth_mb} MB");
    assert!(dropped_at.is_some(), "the client was never dropped");
    let logged = rmp.all_lines();
    assert!(
        logged.iter().any(|l| l.contains("read nothing")),
        "{logged:?}"
    );
}

#[test]
fn a_frame_whose_header_announces_16_mib_is_refused_before_its_payload() {
    let rmp = Rmp::start("frame", 90, "", None);
    let rss0 = rmp.rss();
    let mut peak = rss0;
    let mut written = Vec::new();
    let chunk = vec![b' '; 64 << 10];
    let mut held = Vec::new();
    for _ in 0..20 {
        let c = Client::connect(rmp.addr).expect("connect");
        let mut s = c.into_tcp();
        s.set_write_timeout(Some(Duration::from_secs(2))).unwrap();
        s.write_all(&frame_header(0x2, 16 << 20)).expect("header");
        // 15 MiB of the announced 16: the frame never completes.
        let mut n = 0usize;
        while n < 15 << 20 {
            if s.write_all(&chunk).is_err() {
                break;
            }
            n += chunk.len();
        }
        written.push(n >> 20);
        peak = peak.max(rmp.rss());
        held.push(s);
    }
    std::thread::sleep(Duration::from_millis(500));
    peak = peak.max(rmp.rss());
    let growth_mb = peak.saturating_sub(rss0) as f64 / 1e6;
    println!(
        "20 clients announcing 16 MiB frames; MiB each got to write before the server closed: {written:?}; RSS +{growth_mb:.1} MB"
    );
    assert!(growth_mb < 100.0, "+{growth_mb} MB");
    // Closed at the header: at most what the kernel buffers took.
    assert!(written.iter().all(|n| *n < 8), "{written:?}");
    let logged = rmp.all_lines();
    assert!(
        logged
            .iter()
            .any(|l| l.contains("announces 16777216 bytes")),
        "{logged:?}"
    );
}

#[test]
fn connections_beyond_the_cap_are_refused() {
    let rmp = Rmp::start("cap", 60, "[live]\nmax_connections = 8\n", None);
    // The observer holds one of the 8.
    let mut obs = observer(&rmp);
    let mut open = Vec::new();
    let mut refused = 0;
    for _ in 0..20 {
        match Client::connect(rmp.addr) {
            Ok(c) => open.push(c),
            Err(_) => refused += 1,
        }
    }
    println!(
        "20 more connections beside an observer: {} open, {refused} refused",
        open.len()
    );
    assert!(open.len() <= 7, "{}", open.len());
    assert!(refused >= 13);
    let (details, _) = watch_rejections(&mut obs, Duration::from_secs(5), |d, _| {
        d.iter().any(|x| x.starts_with("too-many-connections"))
    });
    println!("/events live-rejected: {details:?}");
    assert!(
        details
            .iter()
            .any(|x| x.starts_with("too-many-connections"))
    );
    // A slot freed is a slot taken again.
    open.pop();
    std::thread::sleep(Duration::from_millis(300));
    assert!(Client::connect(rmp.addr).is_ok());
}

#[test]
fn half_open_requests_time_out_and_the_listener_survives_running_out_of_descriptors() {
    // 40 descriptors: rmp itself uses ~15; the half-open requests take the rest (before the
    // connection cap of 32 is reached).
    let mut rmp = Rmp::start("halfopen", 120, "", Some(40));
    let addr = rmp.addr;
    // One half-open request: answered 408 within the handshake timeout (5 s) and closed.
    let mut one = TcpStream::connect(addr).expect("connect");
    one.write_all(b"GET / HTTP/1.1\r\nHost: ").expect("write");
    let t = Instant::now();
    let timed_out = status_of(&mut one, Duration::from_secs(12));
    println!(
        "a half-open request got {timed_out} after {:.1} s",
        t.elapsed().as_secs_f64()
    );
    // 1,100 of them: every descriptor is used up.
    let mut half = Vec::new();
    let t = Instant::now();
    for _ in 0..1100 {
        if let Ok(mut s) = TcpStream::connect_timeout(&addr, Duration::from_millis(200)) {
            let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: ");
            half.push(s);
        }
    }
    println!(
        "{} half-open connections made in {:.1} s",
        half.len(),
        t.elapsed().as_secs_f64()
    );
    std::thread::sleep(Duration::from_secs(2));
    drop(half);
    let released = Instant::now();
    // The listener comes back: a normal client connects and stops the robot.
    let deadline = released + Duration::from_secs(40);
    let mut code = 0;
    while Instant::now() < deadline {
        code = raw_upgrade(addr, "", Duration::from_secs(3));
        if code == 101 {
            break;
        }
    }
    println!(
        "after the release: a normal request got {code} within {:.1} s",
        released.elapsed().as_secs_f64()
    );
    assert_eq!(timed_out, 408, "the half-open request was not timed out");
    assert_eq!(code, 101, "the listener did not come back");
    let mut c = Client::connect(addr).expect("connect after the release");
    let r = c
        .call("/rmp/stop", b"{}", Duration::from_secs(5))
        .expect("stop call");
    let r: Value = serde_json::from_slice(&r).unwrap();
    assert_eq!(r["success"], true, "{r}");
    let status = rmp.wait(Duration::from_secs(20));
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    let logged = rmp.all_lines();
    let accept_lines = logged
        .iter()
        .filter(|l| l.contains("accept failed"))
        .count();
    let summary = logged.iter().find(|l| l.starts_with("rmp run: live:"));
    println!("accept-failure lines: {accept_lines}; summary: {summary:?}");
    assert!(accept_lines <= 10, "{accept_lines}");
    assert!(
        summary.is_some_and(|s| s.contains("Too many open files")),
        "{logged:?}"
    );
}

#[test]
fn two_hundred_clients_dropping_at_once_make_a_few_log_lines() {
    let rmp = Rmp::start("drop200", 90, "[live]\nmax_connections = 256\n", None);
    let mut clients = Vec::new();
    for _ in 0..200 {
        clients.push(Client::connect(rmp.addr).expect("connect"));
    }
    // Subscribed only now: a client that reads nothing for 10 s would be dropped as stalled.
    for c in &mut clients {
        subscribe_all(c);
    }
    // Let messages queue up for them, then all vanish.
    std::thread::sleep(Duration::from_secs(1));
    let gone = Instant::now();
    for c in clients {
        c.vanish();
    }
    std::thread::sleep(Duration::from_secs(4));
    let lines = rmp.lines_since(gone);
    println!(
        "200 clients vanished: {} stderr lines in 4 s; first ones: {:?}",
        lines.len(),
        &lines[..lines.len().min(5)]
    );
    assert!(lines.len() <= 20, "{}", lines.len());
}
