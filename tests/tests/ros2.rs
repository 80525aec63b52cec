//! ROS 2 interop of `rmp run --ros2`, checked against two independent DDS implementations:
//! Eclipse Cyclone DDS through its Python binding (`cyclonedds` from PyPI, in the venv
//! `scripts/setup.sh` makes), playing a stock ROS 2 node on rmw_cyclonedds_cpp
//! (`tests/ros2/peer.py`, with the ROS type names and QoS of `tests/ros2/rosmsg.py`), and
//! eProsima Fast DDS 2.9 (Debian's `libfastrtps-dev`, which `scripts/setup.sh` installs), playing
//! one on rmw_fastrtps_cpp, ROS 2's default middleware (`tests/fastdds/peer.cpp`, built here with
//! g++ into the target directory on first use; the same events as peer.py).
//!
//! Network rule: every process of a case (`rmp`, the peer) runs inside a private network
//! namespace the case makes ([`rmp_tests::netns`]), whose only interface is a loopback with
//! multicast; nothing is sent on the machine's real interfaces. Without root the namespace
//! cannot be made and the cases fail, saying so: they never skip, and never fall back to the
//! host's network.
//!
//! Each case prints `@@RMP-ROS2 PASS <case>` when it passed (`.ci/run` counts them against the
//! `ros2_test!` cases here) and `@@RMP-ROS2 METRIC k=v` for what it measured, on stderr past
//! libtest's capture. The target takes ~120 s (real-time runs, one case at a time).

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard, mpsc};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use rmp_ros2::msg::builtin_interfaces::Time;
use rmp_ros2::msg::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use rmp_ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist,
    TwistWithCovariance, Vector3,
};
use rmp_ros2::msg::nav_msgs::Odometry;
use rmp_ros2::msg::sensor_msgs::{BatteryState, Imu, JointState};
use rmp_ros2::msg::std_msgs::{Header, StringMsg};
use rmp_ros2::msg::std_srvs::{TriggerRequest, TriggerResponse};
use rmp_ros2::msg::tf2_msgs::TFMessage;
use rmp_ros2::{self as ros2, cdr};
use rmp_tests::netns::Netns;
use rmp_tests::rmp_bin::{may_use_fifo, rmp_bin};

/// A test case that reports its pass to CI's count (see the module documentation).
macro_rules! ros2_test {
    ($(#[$meta:meta])* fn $name:ident() $body:block) => {
        $(#[$meta])*
        #[test]
        fn $name() {
            $body
            rmp_tests::hil::visible(&format!("@@RMP-ROS2 PASS {}", stringify!($name)));
        }
    };
}

/// A fresh private namespace; the error (not root, tools missing) fails the case.
fn netns() -> Netns {
    Netns::new().unwrap_or_else(|e| panic!("{e}"))
}

/// Runs `cmd` to its end; its output, with a failed status a failure naming `what`.
fn run_ok(mut cmd: Command, what: &str) -> Output {
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    assert!(
        out.status.success(),
        "{what}: {}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// What a UDP probe in the namespace saw (see [`PROBE`]).
const PROBE: &str = r#"
import json, socket, struct, sys
res = {}
# Unicast off the machine: no route (TEST-NET-1, never a real host).
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
try:
    s.connect(("192.0.2.1", 9))
    s.send(b"x")
    res["offhost"] = "sent"
except OSError as e:
    res["offhost"] = e.errno
s.close()
# Multicast on the loopback: DDS's discovery group and port (domain 0).
group, port = "239.255.0.1", 7400
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
rx.bind(("", port))
rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
              struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("127.0.0.1")))
rx.settimeout(2.0)
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
tx.sendto(b"rmp-netns-probe", (group, port))
try:
    data, src = rx.recvfrom(100)
    res["multicast"] = data.decode()
except socket.timeout:
    res["multicast"] = None
print(json.dumps(res))
"#;

ros2_test! {
    /// The namespace the DDS cases run in: its only interface is the loopback (up, multicast
    /// on), a command's children are in it too, nothing off the machine is routable, and a
    /// datagram sent to DDS's discovery multicast group (239.255.0.1:7400) comes back on lo.
    fn netns_has_only_a_multicast_loopback() {
        let _turn = turn();
        let ns = netns();
        let want = format!("net:[{}]", ns.inode());
        // A grandchild (sh → sh → readlink) is in the namespace as well.
        let mut c = ns.command("sh");
        c.args(["-c", "sh -c 'readlink /proc/self/ns/net'"]);
        let out = run_ok(c, "readlink in the namespace");
        let got = String::from_utf8_lossy(&out.stdout).trim().to_string();
        assert_eq!(got, want, "a grandchild runs in the private namespace");
        let host = std::fs::read_link("/proc/self/ns/net").expect("host namespace");
        assert_ne!(host.to_string_lossy(), want, "not the host's namespace");

        let mut c = ns.command("ip");
        c.args(["-o", "link", "show"]);
        let links = String::from_utf8(run_ok(c, "ip link").stdout).expect("utf-8");
        let names: Vec<&str> = links
            .lines()
            .filter_map(|l| l.split(": ").nth(1))
            .map(|n| n.split('@').next().unwrap_or(n))
            .collect();
        println!("interfaces in the namespace: {names:?}");
        assert_eq!(names, ["lo"], "{links}");
        let lo = links.lines().next().unwrap_or_default();
        assert!(lo.contains(",UP") && lo.contains("MULTICAST"), "{lo}");

        let mut c = ns.command("ip");
        c.args(["route", "show", "table", "all"]);
        let routes = String::from_utf8(run_ok(c, "ip route").stdout).expect("utf-8");
        println!("routes in the namespace:\n{routes}");
        assert!(routes.contains("224.0.0.0/4 dev lo"), "{routes}");
        assert!(!routes.contains("default"), "{routes}");
        assert!(
            routes.lines().all(|l| l.contains(" dev lo")),
            "every route goes to lo: {routes}"
        );

        let mut c = ns.command(rmp_tests::python::python());
        c.args(["-c", PROBE]);
        let out = run_ok(c, "UDP probe in the namespace");
        let probe: serde_json::Value =
            serde_json::from_slice(&out.stdout).expect("probe prints JSON");
        println!("probe: {probe}");
        // ENETUNREACH (101): no route off the machine.
        assert_eq!(probe["offhost"], 101, "{probe}");
        assert_eq!(probe["multicast"], "rmp-netns-probe", "{probe}");
    }
}

// ---------------------------------------------------------------------------------------------
// The processes: rmp and the Cyclone DDS peer, both inside one namespace.

/// One case at a time: the rate and timing bounds are about one real-time rmp on this
/// machine's two cores, not several cases' processes competing for them.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn turn() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Lines a child prints, as they come, each with its arrival time.
fn lines_of(r: impl std::io::Read + Send + 'static, tag: &'static str) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines().map_while(Result::ok) {
            if !tag.is_empty() {
                eprintln!("[{tag}] {line}");
            }
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// A running `rmp run --sim --realtime --ros2 --controller external` in a namespace.
struct Rmp {
    child: Child,
    stderr: mpsc::Receiver<String>,
    dir: PathBuf,
}

impl Rmp {
    /// Starts rmp in `ns`, in DDS domain `domain` (`ROS_DOMAIN_ID`), with the ROS namespace
    /// `namespace` ("" for none) and `extra` arguments.
    fn start(ns: &Netns, name: &str, domain: u32, namespace: &str, extra: &[&str]) -> Self {
        Self::start_with(ns, name, domain, &ros2_config(namespace), extra)
    }

    /// [`Rmp::start`] with the configuration file `config_toml`.
    fn start_with(ns: &Netns, name: &str, domain: u32, config_toml: &str, extra: &[&str]) -> Self {
        let dir = std::env::temp_dir().join(format!("rmp-ros2-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        let config = dir.join("rmp.toml");
        std::fs::write(&config, config_toml).expect("write config");
        let mut cmd = ns.command(rmp_bin());
        cmd.args([
            "run",
            "--sim",
            "--realtime",
            "--ros2",
            "--controller",
            "external",
        ])
        .args(["--quiet"])
        .args(if extra.contains(&"--log") {
            &[][..]
        } else {
            &["--no-log"][..]
        })
        .arg("--config")
        .arg(&config)
        .args(extra)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env_remove("ROS_LOCALHOST_ONLY")
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE");
        if may_use_fifo() {
            cmd.args(["--rt-priority", "50", "--lock-memory"]);
        }
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start rmp");
        let stderr = lines_of(child.stderr.take().expect("stderr"), "rmp");
        Self { child, stderr, dir }
    }

    /// Waits for the process to end; its exit status.
    fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().expect("wait") {
                return s;
            }
            assert!(Instant::now() < deadline, "rmp did not end in {timeout:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// What rmp printed on stderr so far.
    fn stderr_lines(&self) -> Vec<String> {
        self.stderr.try_iter().collect()
    }
}

impl Drop for Rmp {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Which DDS implementation a peer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PeerKind {
    /// Cyclone DDS, `tests/ros2/peer.py` (JSON commands).
    Cyclone,
    /// Fast DDS 2.9, `tests/fastdds/peer.cpp` (word commands, the same events).
    FastDds,
}

/// A DDS peer playing a stock ROS 2 node, and everything it reported.
struct Peer {
    kind: PeerKind,
    child: Child,
    stdin: ChildStdin,
    rx: mpsc::Receiver<String>,
    events: Vec<Value>,
}

/// The Fast DDS peer's executable: `tests/fastdds/peer.cpp` built with g++ against the system's
/// Fast DDS (`scripts/setup.sh` installs libfastrtps-dev and libfastcdr-dev) into this test
/// target's temporary directory, once per test process.
fn fastdds_peer() -> PathBuf {
    static BUILT: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let src = rmp_tests::python::workspace_root().join("tests/fastdds/peer.cpp");
            let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fastdds-peer");
            let fresh = |o: &PathBuf| {
                let m = |p: &PathBuf| std::fs::metadata(p).and_then(|m| m.modified()).ok();
                matches!((m(o), m(&src)), (Some(b), Some(s)) if b >= s)
            };
            if fresh(&out) {
                return Ok(out);
            }
            let started = Instant::now();
            let r = Command::new("g++")
                .args(["-std=c++17", "-O1", "-Wall", "-o"])
                .arg(&out)
                .arg(&src)
                .args(["-lfastrtps", "-lfastcdr", "-lpthread"])
                .output()
                .map_err(|e| format!("g++: cannot start: {e} (run scripts/setup.sh)"))?;
            if !r.status.success() {
                return Err(format!(
                    "building {} failed (libfastrtps-dev, libfastcdr-dev installed? run \
                     scripts/setup.sh): {}",
                    src.display(),
                    String::from_utf8_lossy(&r.stderr)
                ));
            }
            eprintln!(
                "built the Fast DDS peer in {:.1} s",
                started.elapsed().as_secs_f64()
            );
            Ok(out)
        })
        .clone()
        .unwrap_or_else(|e| panic!("{e}"))
}

impl Peer {
    /// Starts the Cyclone DDS peer in `ns`, in DDS domain `domain`, subscribing `subs`
    /// (`rt/odom=nav_msgs/Odometry:sensor`, …), and waits until its participant exists.
    fn start(ns: &Netns, domain: u32, subs: &[&str]) -> Self {
        Self::start_with_clients(ns, domain, subs, &[])
    }

    /// [`Peer::start`] with more std_srvs/Trigger clients (`rmp/reset_odometry`).
    fn start_with_clients(ns: &Netns, domain: u32, subs: &[&str], clients: &[&str]) -> Self {
        let dir = rmp_tests::python::workspace_root().join("tests/ros2");
        let mut cmd = ns.command(rmp_tests::python::python());
        cmd.arg(dir.join("peer.py"))
            .args(["node", "--domain", &domain.to_string()])
            .current_dir(&dir);
        // The parameter clients too (`ros2 param` makes them before its call).
        for (svc, _) in ros2::params::SERVICE_NAMES {
            cmd.args(["--client", &format!("rmp/{svc}")]);
        }
        for c in clients {
            cmd.args(["--client", c]);
        }
        Self::spawn(cmd, PeerKind::Cyclone, subs)
    }

    /// Starts the Fast DDS peer (as [`Peer::start`]).
    fn start_fastdds(ns: &Netns, domain: u32, subs: &[&str]) -> Self {
        let mut cmd = ns.command(fastdds_peer());
        cmd.args(["--domain", &domain.to_string()]);
        Self::spawn(cmd, PeerKind::FastDds, subs)
    }

    fn spawn(mut cmd: Command, kind: PeerKind, subs: &[&str]) -> Self {
        for s in subs {
            cmd.args(["--sub", s]);
        }
        // The clients of the node's services, made with the node (see peer.py's `client`).
        cmd.args(["--client", "rmp/stop", "--client", "rmp/rearm"]);
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start the {kind:?} peer: {e}"));
        let stdin = child.stdin.take().expect("stdin");
        let rx = lines_of(child.stdout.take().expect("stdout"), "");
        let tag = if kind == PeerKind::Cyclone {
            "peer"
        } else {
            "fastdds"
        };
        let _err = lines_of(child.stderr.take().expect("stderr"), tag);
        let mut peer = Self {
            kind,
            child,
            stdin,
            rx,
            events: Vec::new(),
        };
        assert!(
            peer.wait_for(Duration::from_secs(30), |e| e["ev"] == "ready"),
            "the {kind:?} peer did not start (cyclonedds in the venv, Fast DDS installed? run \
             scripts/setup.sh)"
        );
        peer
    }

    fn send(&mut self, cmd: Value) {
        writeln!(self.stdin, "{cmd}").expect("write to the peer");
        self.stdin.flush().expect("flush the peer's stdin");
    }

    /// A command line of the Fast DDS peer.
    fn send_words(&mut self, line: &str) {
        writeln!(self.stdin, "{line}").expect("write to the peer");
        self.stdin.flush().expect("flush the peer's stdin");
    }

    /// Publishes a geometry_msgs/TwistStamped (v, ω) on `topic` every 1/`rate_hz` s for
    /// `duration_s`, each stamped `age_s` before the wall clock at its write.
    fn publish_stamped(
        &mut self,
        topic: &str,
        v: f64,
        w: f64,
        rate_hz: f64,
        duration_s: f64,
        age_s: f64,
    ) {
        match self.kind {
            PeerKind::Cyclone => self.send(json!({
                "op": "pub", "topic": topic, "type": "geometry_msgs/TwistStamped",
                "msg": {"header": {"frame_id": "base_link"}, "twist": twist(v, w)},
                "rate_hz": rate_hz, "duration_s": duration_s, "qos": "reliable",
                "stamp_age_s": age_s})),
            PeerKind::FastDds => self.send_words(&format!(
                "pub {topic} geometry_msgs/TwistStamped {rate_hz} {duration_s} {v} {w} {age_s}"
            )),
        }
    }

    /// Takes what the peer reported into `events`, until `done` holds for a new event (true)
    /// or the timeout (false).
    fn wait_for(&mut self, timeout: Duration, done: impl Fn(&Value) -> bool) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    let ev: Value = serde_json::from_str(&line)
                        .unwrap_or_else(|e| panic!("the peer printed {line:?}: {e}"));
                    assert_ne!(ev["ev"], "error", "the peer: {ev}");
                    let hit = done(&ev);
                    self.events.push(ev);
                    if hit {
                        return true;
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => return false,
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    panic!("the peer ended: {:?}", self.child.try_wait())
                }
            }
        }
    }

    /// Takes what the peer reports for `d`.
    fn collect(&mut self, d: Duration) {
        self.wait_for(d, |_| false);
    }

    /// Samples on `topic` since event index `from`: (peer time, message).
    fn samples(&self, topic: &str, from: usize) -> Vec<(f64, Value)> {
        self.events[from.min(self.events.len())..]
            .iter()
            .filter(|e| e["ev"] == "sample" && e["topic"] == topic)
            .map(|e| (e["t"].as_f64().expect("t"), e["msg"].clone()))
            .collect()
    }

    /// The peer's time of its `start` event (before its participant existed).
    fn started_at(&self) -> f64 {
        self.events
            .iter()
            .find(|e| e["ev"] == "start")
            .and_then(|e| e["t"].as_f64())
            .expect("start event")
    }

    /// The peer's time of the last event taken.
    fn now(&self) -> f64 {
        self.events
            .iter()
            .rev()
            .find_map(|e| e["t"].as_f64())
            .unwrap_or(0.0)
    }

    /// Publishes `msg` on `topic` every 1/`rate_hz` s for `duration_s` (reliable, as teleop
    /// and rviz do).
    fn publish(&mut self, topic: &str, ros_type: &str, msg: Value, rate_hz: f64, duration_s: f64) {
        if self.kind == PeerKind::FastDds {
            assert_eq!(
                ros_type, "geometry_msgs/Twist",
                "the Fast DDS peer publishes twists"
            );
            let (v, w) = (f(&msg, "/linear/x"), f(&msg, "/angular/z"));
            return self.send_words(&format!(
                "pub {topic} {ros_type} {rate_hz} {duration_s} {v} {w}"
            ));
        }
        self.send(
            json!({"op": "pub", "topic": topic, "type": ros_type, "msg": msg,
                         "rate_hz": rate_hz, "duration_s": duration_s, "qos": "reliable"}),
        );
    }

    /// Calls the rcl_interfaces parameter service `rmp/<kind>` with the request fields of
    /// `fields` (peer.py's `pcall`); its reply's fields.
    fn param_call(&mut self, kind: &str, fields: Value) -> Value {
        let service = format!("rmp/{kind}");
        let mut cmd = json!({"op": "pcall", "kind": kind, "service": service, "timeout_s": 10});
        for (k, v) in fields.as_object().expect("fields").iter() {
            cmd[k] = v.clone();
        }
        self.send(cmd);
        let done = |e: &Value| {
            (e["ev"] == "reply" || e["ev"] == "timeout") && e["service"] == service.as_str()
        };
        assert!(
            self.wait_for(Duration::from_secs(15), done),
            "{service}: no answer"
        );
        let e = self.events.last().expect("event").clone();
        assert_eq!(
            e["ev"],
            "reply",
            "{service}: no reply within 10 s; the peer's events: {:?}",
            self.events
                .iter()
                .filter(|e| e["ev"] != "sample")
                .map(Value::to_string)
                .collect::<Vec<_>>()
        );
        e["msg"].clone()
    }

    /// Calls the std_srvs/Trigger service `service` (`rmp/stop`); its reply (`success`,
    /// `message`), and the call's latency.
    fn call(&mut self, service: &str) -> (Value, f64) {
        match self.kind {
            PeerKind::Cyclone => {
                self.send(json!({"op": "call", "service": service, "timeout_s": 10}))
            }
            PeerKind::FastDds => self.send_words(&format!("call {service} 10")),
        }
        let done =
            |e: &Value| (e["ev"] == "reply" || e["ev"] == "timeout") && e["service"] == service;
        assert!(
            self.wait_for(Duration::from_secs(15), done),
            "{service}: no answer"
        );
        let e = self.events.last().expect("event").clone();
        assert_eq!(
            e["ev"],
            "reply",
            "{service}: no reply within 10 s; the peer's events: {:?}",
            self.events
                .iter()
                .filter(|e| e["ev"] != "sample")
                .map(Value::to_string)
                .collect::<Vec<_>>()
        );
        assert_eq!(
            e["header_ok"], true,
            "{service}: the reply's request header: {e}"
        );
        (
            e["msg"].clone(),
            e["latency_s"].as_f64().unwrap_or(f64::NAN),
        )
    }

    /// The matched count last reported for `topic`'s reader or writer.
    fn matched(&self, topic: &str) -> i64 {
        self.events
            .iter()
            .rev()
            .find(|e| e["ev"] == "matched" && e["topic"] == topic)
            .and_then(|e| e["count"].as_i64())
            .unwrap_or(0)
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = match self.kind {
            PeerKind::Cyclone => writeln!(self.stdin, "{}", json!({"op": "quit"})),
            PeerKind::FastDds => writeln!(self.stdin, "quit"),
        };
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A measured number, on stderr past libtest's capture (CI's log keeps it; so does a pass).
fn metric(k: &str, v: impl std::fmt::Display) {
    rmp_tests::hil::visible(&format!("@@RMP-ROS2 METRIC {k}={v}"));
}

fn twist(v: f64, w: f64) -> Value {
    json!({"linear": {"x": v}, "angular": {"z": w}})
}

fn f(v: &Value, path: &str) -> f64 {
    v.pointer(path)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{path} in {v}"))
}

/// Heading (rad) of a geometry_msgs/Quaternion of a planar pose.
fn yaw(q: &Value) -> f64 {
    let (x, y, z, w) = (f(q, "/x"), f(q, "/y"), f(q, "/z"), f(q, "/w"));
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The configuration of one rmp instance: its ROS namespace ("" for none), and the service
/// mapping of the peer's middleware (rmw_cyclonedds_cpp's request header).
fn ros2_config(namespace: &str) -> String {
    format!("[ros2]\nnamespace = \"/{namespace}\"\nservice_mapping = \"cyclone\"\n")
}

/// The ROS name of `topic` under `namespace` as DDS sees it (`rt/odom`, `rt/r1/odom`).
fn dds_topic(namespace: &str, topic: &str) -> String {
    if namespace.is_empty() {
        format!("rt/{topic}")
    } else {
        format!("rt/{namespace}/{topic}")
    }
}

/// The subscriptions of a stock consumer of rmp: nav2/rviz on /odom (sensor data QoS), tf2's
/// listener on /tf, the diagnostic aggregator on /diagnostics (reliable).
fn consumer_subs(namespace: &str) -> Vec<String> {
    vec![
        format!("{}=nav_msgs/Odometry:sensor", dds_topic(namespace, "odom")),
        format!("{}=tf2_msgs/TFMessage:tf", dds_topic(namespace, "tf")),
        format!(
            "{}=diagnostic_msgs/DiagnosticArray:reliable",
            dds_topic(namespace, "diagnostics")
        ),
    ]
}

fn as_strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Rate and gaps of /odom over a window of samples.
struct OdomWindow {
    span: f64,
    hz: f64,
    max_gap: f64,
    gap_p99: f64,
    min_step: f64,
    max_step: f64,
    /// Samples missing between consecutive stamps (a step of n periods misses n - 1).
    lost: i64,
}

impl OdomWindow {
    fn of(od: &[Odom]) -> Self {
        assert!(od.len() > 10, "{} /odom samples in the window", od.len());
        let span = od.last().unwrap().t - od[0].t;
        let mut gaps: Vec<f64> = od.windows(2).map(|w| w[1].t - w[0].t).collect();
        gaps.sort_by(f64::total_cmp);
        let steps = od.windows(2).map(|w| w[1].stamp - w[0].stamp);
        Self {
            span,
            hz: (od.len() - 1) as f64 / span,
            max_gap: *gaps.last().unwrap(),
            gap_p99: rmp_log::quantile::of_sorted(&gaps, 0.99),
            min_step: steps.clone().fold(f64::MAX, f64::min),
            max_step: steps.clone().fold(0.0, f64::max),
            lost: steps
                .map(|d| (d / 0.01).round() as i64 - 1)
                .filter(|n| *n > 0)
                .sum(),
        }
    }
}

/// What the peer reports it or the network lost on `topic` since event index `from`: the DDS
/// sample-lost count (samples written but never delivered) and whether its reader's history
/// overflowed (samples it took too late to keep).
fn peer_losses(peer: &Peer, topic: &str, from: usize) -> (i64, bool) {
    let evs = &peer.events[from.min(peer.events.len())..];
    let of = |kind: &'static str| {
        evs.iter()
            .filter(move |e| e["ev"] == kind && e["topic"] == topic)
    };
    let lost = of("lost").map(|e| e["change"].as_i64().unwrap_or(0)).sum();
    (lost, of("overflow").next().is_some())
}

/// The loop's missed cycles so far, from a /diagnostics sample (`rmp: timing`).
fn missed_cycles(m: &Value) -> i64 {
    m["status"]
        .as_array()
        .and_then(|s| s.iter().find(|s| s["name"] == "rmp: timing"))
        .and_then(|s| s["values"].as_array())
        .and_then(|v| v.iter().find(|kv| kv["key"] == "missed_cycles"))
        .and_then(|kv| kv["value"].as_str())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("missed_cycles in {m}"))
}

/// Odometry samples reduced to what the cases check: (peer time, stamp s, x, y, yaw, v, ω).
#[derive(Clone, Copy, Debug)]
struct Odom {
    t: f64,
    stamp: f64,
    x: f64,
    y: f64,
    yaw: f64,
    v: f64,
    w: f64,
}

fn odom_of(t: f64, m: &Value) -> Odom {
    Odom {
        t,
        stamp: f(m, "/header/stamp/sec") + f(m, "/header/stamp/nanosec") * 1e-9,
        x: f(m, "/pose/pose/position/x"),
        y: f(m, "/pose/pose/position/y"),
        yaw: yaw(&m["pose"]["pose"]["orientation"]),
        v: f(m, "/twist/twist/linear/x"),
        w: f(m, "/twist/twist/angular/z"),
    }
}

fn odoms(peer: &Peer, topic: &str, from: usize) -> Vec<Odom> {
    peer.samples(topic, from)
        .iter()
        .map(|(t, m)| odom_of(*t, m))
        .collect()
}

/// Waits until the peer has `n` more samples on `topic` (false at the timeout).
fn wait_samples(peer: &mut Peer, topic: &str, n: usize, timeout: Duration) -> bool {
    let from = peer.events.len();
    let topic = topic.to_string();
    let have = std::cell::Cell::new(0usize);
    peer.wait_for(timeout, |e| {
        if e["ev"] == "sample" && e["topic"] == topic.as_str() {
            have.set(have.get() + 1);
        }
        have.get() >= n
    }) || peer.samples(&topic, from).len() >= n
}

ros2_test! {
    /// A stock ROS 2 consumer and teleop/rviz against `rmp run --ros2` (simulator, real time):
    /// discovery, /odom at the status rate without gaps, /tf and /odom agreeing, the frame ids
    /// and covariances, /diagnostics at 1 Hz, /cmd_vel driving the robot and its timeout
    /// stopping it, /goal_pose reached, /rmp/rearm and /rmp/stop answered and effective.
    fn interop_with_a_stock_ros2_node() {
        let _turn = turn();
        let ns = netns();
        let mut rmp = Rmp::start(&ns, "interop", 0, "", &["--duration", "0"]);
        // rmp's participant exists before the peer starts: what is measured is the peer
        // joining and discovering it, as a ROS tool started next to a running driver does.
        std::thread::sleep(Duration::from_secs(2));
        assert!(rmp.is_running(), "rmp ended: {:?}", rmp.stderr_lines());
        let subs = consumer_subs("");
        let mut peer = Peer::start(&ns, 0, &as_strs(&subs));
        assert!(
            wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)),
            "no /odom within 20 s of the peer's start"
        );
        let first = peer.samples("rt/odom", 0)[0].0;
        let discovery = first - peer.started_at();
        metric("discovery_s", format!("{discovery:.3}"));
        assert!(discovery < 10.0, "discovery took {discovery} s");

        // Standing, armed: 5 s of /odom, /tf and /diagnostics. A window with a sample missing
        // is measured again (three windows at most; each retry's cause is printed): the shared
        // machine sometimes stalls even the loop's SCHED_FIFO thread. The last window must
        // lose no sample but those the peer or the network explains: DDS's sample-lost count
        // (the writer's sequence numbers skipped: written, never delivered) or the peer's own
        // reader history overflowing. A cycle rmp missed (its `missed_cycles`) is rmp's loss
        // and excuses nothing: it is printed, not subtracted.
        let mut attempt = 0;
        let (from, od, span) = loop {
            attempt += 1;
            let missed_before = peer
                .samples("rt/diagnostics", 0)
                .last()
                .map_or(0, |(_, m)| missed_cycles(m));
            let from = peer.events.len();
            peer.collect(Duration::from_secs(5));
            let od = odoms(&peer, "rt/odom", from);
            let w = OdomWindow::of(&od);
            // The next /diagnostics covers the window's end.
            let n = peer.samples("rt/diagnostics", 0).len();
            assert!(
                peer.wait_for(Duration::from_secs(3), |e| e["ev"] == "sample"
                    && e["topic"] == "rt/diagnostics"),
                "no /diagnostics"
            );
            let missed = peer.samples("rt/diagnostics", 0)[n..]
                .last()
                .map_or(0, |(_, m)| missed_cycles(m))
                - missed_before;
            metric("odom_hz", format!("{:.2}", w.hz));
            metric("odom_max_gap_ms", format!("{:.1}", w.max_gap * 1e3));
            metric("odom_gap_p99_ms", format!("{:.1}", w.gap_p99 * 1e3));
            metric("odom_stamp_step_ms_min", format!("{:.3}", w.min_step * 1e3));
            metric("odom_stamp_step_ms_max", format!("{:.3}", w.max_step * 1e3));
            let (dds_lost, overflowed) = peer_losses(&peer, "rt/odom", from);
            let explained = if overflowed { i64::MAX } else { dds_lost };
            metric("odom_window_missed_cycles", missed);
            metric("odom_window_lost_samples", w.lost);
            metric("odom_window_dds_lost_samples", dds_lost);
            metric("odom_window_peer_overflowed", overflowed);
            if w.lost > explained && attempt < 3 {
                println!(
                    "window {attempt}: {} /odom samples missing, DDS lost {dds_lost}, the peer's history overflowed: {overflowed}, the loop missed {missed} cycles; measuring again",
                    w.lost
                );
                continue;
            }
            assert!(w.hz >= 95.0, "/odom at {:.2} Hz", w.hz);
            // No sample lost: consecutive stamps one status period (10 ms) apart, never closer,
            // and no stamp missing but for one the transport lost (see above).
            assert!(w.min_step > 0.009, "/odom stamps only {} s apart", w.min_step);
            assert!(
                w.lost <= explained,
                "{} /odom samples lost (stamps step up to {} s); DDS lost {dds_lost}, the peer's history never overflowed, so rmp did not publish them (its loop missed {missed} cycles)",
                w.lost,
                w.max_step
            );
            // … and none held back long on the way (arrival gaps). The bridge's DDS threads
            // and the peer run at normal priority: on this shared two-core machine (load ~13)
            // a stall of either reached 130 ms with every sample delivered, so the bound is
            // 250 ms; a lost sample shows in the stamps, strictly.
            assert!(w.max_gap < 0.25, "/odom arrivals {} s apart", w.max_gap);
            metric("odom_windows_measured", attempt);
            break (from, od, w.span);
        };
        let odom_msg = &peer.samples("rt/odom", from)[0].1;
        assert_eq!(odom_msg["header"]["frame_id"], "odom", "{odom_msg}");
        assert_eq!(odom_msg["child_frame_id"], "base_link", "{odom_msg}");
        check_covariances(odom_msg);

        let (t0, t1) = (od[0].t, od[od.len() - 1].t);
        let tf = peer.samples("rt/tf", from);
        let tf_hz = tf.iter().filter(|(t, _)| *t >= t0 && *t <= t1).count() as f64 / span;
        metric("tf_hz", format!("{tf_hz:.2}"));
        assert!(tf_hz >= 95.0, "/tf at {tf_hz:.2} Hz");
        check_tf_matches_odom(&peer, from);

        let diag = peer.samples("rt/diagnostics", from);
        let diag_in = diag.iter().filter(|(t, _)| *t >= t0 && *t <= t1).count();
        metric("diagnostics_in_5s", diag_in);
        assert!((4..=6).contains(&diag_in), "{diag_in} /diagnostics in 5 s");
        check_diagnostics(&diag.last().expect("diagnostics").1, "running");

        // /cmd_vel: 0.5 m/s, 0.2 rad/s at 20 Hz for 3 s, as teleop publishes it.
        let before = *odoms(&peer, "rt/odom", from).last().unwrap();
        let from = peer.events.len();
        peer.publish("rt/cmd_vel", "geometry_msgs/Twist", twist(0.5, 0.2), 20.0, 3.0);
        assert!(
            peer.wait_for(Duration::from_secs(10), |e| e["ev"] == "published"
                && e["topic"] == "rt/cmd_vel"),
            "publishing ended"
        );
        let last_cmd = peer.now();
        peer.collect(Duration::from_secs(4));
        let od = odoms(&peer, "rt/odom", from);
        let moving: Vec<&Odom> = od
            .iter()
            .filter(|o| o.t > last_cmd - 1.0 && o.t <= last_cmd)
            .collect();
        let v_mean = moving.iter().map(|o| o.v).sum::<f64>() / moving.len() as f64;
        let w_mean = moving.iter().map(|o| o.w).sum::<f64>() / moving.len() as f64;
        let at_last = moving.last().unwrap();
        let moved = (at_last.x - before.x).hypot(at_last.y - before.y);
        metric("cmd_vel_v_mean_m_s", format!("{v_mean:.3}"));
        metric("cmd_vel_w_mean_rad_s", format!("{w_mean:.3}"));
        metric("cmd_vel_moved_m", format!("{moved:.3}"));
        assert!((v_mean - 0.5).abs() < 0.06, "v {v_mean} under 0.5 m/s");
        assert!((w_mean - 0.2).abs() < 0.05, "ω {w_mean} under 0.2 rad/s");
        // 3 s at 0.5 m/s less the start: the balance-mode acceleration limit (0.51 m/s²) takes
        // ~1 s to reach 0.5 m/s (~0.25 m), plus discovery and delivery of the first commands.
        assert!((0.9..1.55).contains(&moved), "moved {moved} m in 3 s at 0.5 m/s");
        // Held for motor_timeout_s (0.5 s) after the last message, then ramped at 1 m/s² capped
        // by the balance envelope (0.51 m/s²: ~1 s): the command is zero ~1.5 s after it, and
        // the balancing robot follows within 0.6 s more. Its balance loop then rocks the body back (measured: -0.047 m/s at
        // 2.2 s, 4.5 cm back over 2 s), settling by 3.5 s.
        let since = |a: f64, b: f64| od.iter().filter(move |o| o.t > last_cmd + a && o.t <= last_cmd + b);
        let held = since(0.3, 0.4).map(|o| o.v).fold(f64::MAX, f64::min);
        let stopped_at = od
            .iter()
            .find(|o| o.t > last_cmd && o.v.abs() < 0.1)
            .map_or(f64::NAN, |o| o.t - last_cmd);
        let rock = since(2.1, 4.0).map(|o| o.v.abs()).fold(0.0, f64::max);
        let settled = since(3.5, 4.0).map(|o| o.v.abs()).fold(0.0, f64::max);
        let end: Vec<&Odom> = since(3.5, 4.0).collect();
        let drift = (end[end.len() - 1].x - end[0].x).hypot(end[end.len() - 1].y - end[0].y);
        metric("cmd_vel_held_v_m_s", format!("{held:.3}"));
        metric("below_0_1_m_s_after_last_cmd_vel_s", format!("{stopped_at:.3}"));
        metric("rock_back_v_max_m_s", format!("{rock:.4}"));
        metric("settled_v_max_m_s", format!("{settled:.4}"));
        metric("settled_drift_m", format!("{drift:.4}"));
        assert!(held > 0.4, "v {held} m/s 0.3-0.4 s after the last /cmd_vel");
        assert!(stopped_at <= 2.1, "|v| < 0.1 m/s only {stopped_at} s after the last /cmd_vel");
        assert!(rock < 0.06, "{rock} m/s 2.1 s after the last /cmd_vel");
        // (the capped ramp ends ~0.5 s later than the 1 m/s² one did, so the rock-back is
        // still fading at 3.5 s: measured 0.020 m/s, 6 mm)
        assert!(settled < 0.03 && drift < 0.01, "not settled 3.5 s after: {settled} m/s, {drift} m");
        // The pose covariance grew as documented with the path driven and the angle turned
        // (the odometry's own path and turn, summed over the samples).
        let msgs = peer.samples("rt/odom", from);
        let (s0, h0) = covariance_model(&msgs[0].1);
        let (s1, h1) = covariance_model(&msgs.last().unwrap().1);
        let path: f64 = od.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
        let turn: f64 = od
            .windows(2)
            .map(|w| (w[1].yaw - w[0].yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI)
            .map(f64::abs)
            .sum();
        let h_want = 0.02 * turn + 0.001 * path;
        metric("odom_cov_path_m", format!("{:.4}", s1 - s0));
        metric("odom_path_m", format!("{path:.4}"));
        metric("odom_cov_heading_rad", format!("{:.5}", h1 - h0));
        metric("odom_heading_model_rad", format!("{h_want:.5}"));
        assert!(((s1 - s0) - path).abs() < 0.05 * path, "covariance path {} m against {path} m", s1 - s0);
        assert!(((h1 - h0) - h_want).abs() < 0.1 * h_want, "covariance heading {} against {h_want}", h1 - h0);
        check_covariances(&msgs.last().unwrap().1);

        // /goal_pose, as rviz's goal tool sends it (frame odom): 0.4 m ahead, 0.2 m left.
        let here = *od.last().unwrap();
        let goal = (here.x + 0.4, here.y + 0.2, 0.3);
        let from = peer.events.len();
        let (s, c) = (goal.2 / 2.0f64).sin_cos();
        peer.publish(
            "rt/goal_pose",
            "geometry_msgs/PoseStamped",
            json!({"header": {"frame_id": "odom"},
                   "pose": {"position": {"x": goal.0, "y": goal.1},
                            "orientation": {"z": s, "w": c}}}),
            0.0,
            0.0,
        );
        let sent = peer.now();
        let reached = |o: &Odom| {
            (o.x - goal.0).hypot(o.y - goal.1) <= 0.06 && (o.yaw - goal.2).abs() <= 0.06 && o.v.abs() < 0.02
        };
        let deadline = Instant::now() + Duration::from_secs(40);
        let mut at = None;
        while at.is_none() && Instant::now() < deadline {
            peer.collect(Duration::from_millis(200));
            at = odoms(&peer, "rt/odom", from).into_iter().find(|o| reached(o));
        }
        let last = *odoms(&peer, "rt/odom", from).last().unwrap();
        let at = at.unwrap_or_else(|| panic!("goal {goal:?} not reached: at {last:?}"));
        metric("goal_reached_s", format!("{:.2}", at.t - sent));

        // /rmp/rearm while armed: answered, refused with the reason (issue 22).
        let (r, latency) = peer.call("rmp/rearm");
        metric("rearm_call_latency_ms", format!("{:.1}", latency * 1e3));
        assert_eq!(r["success"], false, "{r}");
        assert!(r["message"].as_str().unwrap_or("").contains("armed"), "{r}");
        // /rmp/stop: a controlled stop, then the run ends by itself.
        let from = peer.events.len();
        let (r, latency) = peer.call("rmp/stop");
        metric("stop_call_latency_ms", format!("{:.1}", latency * 1e3));
        assert_eq!(r["success"], true, "{r}");
        let replied = peer.now();
        let status = rmp.wait(Duration::from_secs(10));
        assert!(status.success(), "{status}");
        // rmp's own measurement of the command path (its end-of-run line): /cmd_vel taken off
        // DDS → the next 0x413 written.
        std::thread::sleep(Duration::from_millis(100));
        for line in rmp.stderr_lines() {
            if let Some(rest) = line.split("0x413 median ").nth(1) {
                let num = |s: &str| s.split_whitespace().next().unwrap_or("?").to_string();
                metric("cmd_vel_to_0x413_median_ms", num(rest));
                if let Some(p99) = rest.split("p99 ").nth(1) {
                    metric("cmd_vel_to_0x413_p99_ms", num(p99));
                }
            }
        }
        peer.collect(Duration::from_millis(300));
        // /diagnostics on change: the controlled stop is reported at once, not at the next
        // 1 s period.
        let stopping = peer
            .samples("rt/diagnostics", from)
            .into_iter()
            .find(|(_, m)| supervisor_state(m) == "stopping")
            .map(|(t, _)| t - replied)
            .unwrap_or_else(|| panic!("no /diagnostics with the state stopping"));
        metric("diagnostics_on_change_s", format!("{stopping:.3}"));
        assert!(stopping < 0.3, "the stop reached /diagnostics {stopping} s after the reply");
        let od = odoms(&peer, "rt/odom", from);
        let v_end = od.last().map_or(f64::NAN, |o| o.v);
        assert!(v_end.abs() < 0.05, "v {v_end} at the end");
    }
}

/// Every /tf odom → base_link transform since event `from` is the pose /odom carried with the
/// same stamp.
fn check_tf_matches_odom(peer: &Peer, from: usize) {
    let od = peer.samples("rt/odom", from);
    let by_stamp = |m: &Value| {
        (
            m["header"]["stamp"]["sec"].as_i64().unwrap_or(-1),
            m["header"]["stamp"]["nanosec"].as_i64().unwrap_or(-1),
        )
    };
    let mut compared = 0;
    let tf = peer.samples("rt/tf", from);
    for (_, m) in &tf {
        let transforms = m["transforms"].as_array().expect("transforms");
        let base = transforms
            .iter()
            .find(|t| t["child_frame_id"] == "base_link")
            .unwrap_or_else(|| panic!("no base_link transform in {m}"));
        assert_eq!(base["header"]["frame_id"], "odom", "{base}");
        let Some((_, o)) = od.iter().find(|(_, o)| by_stamp(o) == by_stamp(base)) else {
            continue;
        };
        let p = &o["pose"]["pose"];
        let tr = &base["transform"];
        for (a, b) in [
            ("/position/x", "/translation/x"),
            ("/position/y", "/translation/y"),
            ("/position/z", "/translation/z"),
            ("/orientation/x", "/rotation/x"),
            ("/orientation/y", "/rotation/y"),
            ("/orientation/z", "/rotation/z"),
            ("/orientation/w", "/rotation/w"),
        ] {
            assert!(
                (f(p, a) - f(tr, b)).abs() < 1e-9,
                "/tf {b} {} against /odom {a} {}",
                f(tr, b),
                f(p, a)
            );
        }
        compared += 1;
    }
    assert!(
        compared * 10 >= tf.len() * 9,
        "only {compared} of {} /tf samples had an /odom sample of the same stamp",
        tf.len()
    );
}

/// The worst level (0 OK, 1 WARN, 2 ERROR, 3 STALE) in a diagnostic_msgs/DiagnosticArray.
fn worst_level(m: &Value) -> i64 {
    m["status"]
        .as_array()
        .expect("status")
        .iter()
        .map(|s| s["level"].as_i64().expect("level"))
        .max()
        .unwrap_or(-1)
}

/// Mean odometry velocity over samples with peer time in `[t0, t1]`.
fn mean_v(od: &[Odom], t0: f64, t1: f64) -> f64 {
    let sel: Vec<f64> = od
        .iter()
        .filter(|o| o.t >= t0 && o.t <= t1)
        .map(|o| o.v)
        .collect();
    assert!(!sel.is_empty(), "no /odom in [{t0}, {t1}]");
    sel.iter().sum::<f64>() / sel.len() as f64
}

/// Asserts that `od` has samples over the whole of `[t0, t1]` (peer time): at least a quarter
/// of the status rate's 100 Hz, none of its gaps 0.5 s or longer, from the start to the end. A
/// case judging what a robot did by `all` or `max` over its samples passes on none.
fn cover_drive(od: &[Odom], t0: f64, t1: f64, what: &str) {
    let t: Vec<f64> = od
        .iter()
        .map(|o| o.t)
        .filter(|t| (t0..=t1).contains(t))
        .collect();
    let need = ((t1 - t0) * 25.0) as usize;
    metric(&format!("samples {what}"), t.len());
    assert!(
        t.len() >= need.max(10),
        "{what}: {} samples in the {:.2} s drive (need {need})",
        t.len(),
        t1 - t0
    );
    let edges = [t0].into_iter().chain(t.iter().copied()).chain([t1]);
    let gap = edges
        .clone()
        .zip(edges.skip(1))
        .map(|(a, b)| b - a)
        .fold(0.0, f64::max);
    assert!(gap < 0.5, "{what}: no sample for {gap:.3} s of the drive");
}

/// Publishes /cmd_vel `v` at 20 Hz for `secs`; the peer's times of the first and last write.
fn drive(peer: &mut Peer, topic: &str, v: f64, secs: f64) -> (f64, f64) {
    let t0 = peer.now();
    peer.publish(topic, "geometry_msgs/Twist", twist(v, 0.0), 20.0, secs);
    let topic = topic.to_string();
    assert!(
        peer.wait_for(Duration::from_secs_f64(secs + 10.0), |e| e["ev"]
            == "published"
            && e["topic"] == topic.as_str()),
        "publishing {topic} ended"
    );
    (t0, peer.now())
}

ros2_test! {
    /// /rmp/rearm is effective: after a safe stop (the simulator's status frames stop for
    /// 0.3 s) /cmd_vel moves nothing and /diagnostics reports the fault; after the call the
    /// robot is armed again and follows /cmd_vel.
    fn rearm_after_a_safe_stop() {
        let _turn = turn();
        let ns = netns();
        let started = Instant::now();
        let mut rmp = Rmp::start(
            &ns,
            "rearm",
            0,
            "",
            &["--duration", "0", "--fault", "drop-status@5+0.3"],
        );
        std::thread::sleep(Duration::from_secs(1));
        let subs = consumer_subs("");
        let mut peer = Peer::start(&ns, 0, &as_strs(&subs));
        assert!(wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)), "no /odom");
        // Past the fault (robot time 5.0–5.3 s; real time, as --realtime paces it): until
        // /diagnostics reports the safe stop, however slow the machine.
        let safe_stop = |peer: &Peer| {
            peer.samples("rt/diagnostics", 0)
                .last()
                .is_some_and(|(_, m)| supervisor_state(m) == "safe-stop")
        };
        while !safe_stop(&peer) {
            assert!(started.elapsed() < Duration::from_secs(30), "no safe stop on /diagnostics 30 s after the start");
            peer.collect(Duration::from_millis(100));
        }
        metric("safe_stop_seen_after_s", format!("{:.2}", started.elapsed().as_secs_f64()));
        let from = peer.events.len();
        let (t0, t1) = drive(&mut peer, "rt/cmd_vel", 0.5, 1.5);
        peer.collect(Duration::from_millis(500));
        let od = odoms(&peer, "rt/odom", from);
        let v_stopped = mean_v(&od, t0, t1 + 0.5);
        let diag_stopped = peer
            .samples("rt/diagnostics", from)
            .iter()
            .map(|(_, m)| worst_level(m))
            .max()
            .unwrap_or(-1);
        metric("safe_stop_v_mean_m_s", format!("{v_stopped:.4}"));
        metric("safe_stop_diagnostics_level", diag_stopped);
        assert!(v_stopped.abs() < 0.03, "moved at {v_stopped} m/s in the safe stop");
        assert!(diag_stopped >= 2, "/diagnostics level {diag_stopped} in the safe stop");
        let last = peer.samples("rt/diagnostics", from).last().map(|(_, m)| supervisor_state(m));
        assert_eq!(last.as_deref(), Some("safe-stop"), "the supervisor on /diagnostics");

        let (r, _) = peer.call("rmp/rearm");
        assert_eq!(r["success"], true, "{r}");
        // The start-up handshake again (a few status sets), then commands are followed.
        peer.collect(Duration::from_secs(2));
        let from = peer.events.len();
        let (_, t1) = drive(&mut peer, "rt/cmd_vel", 0.5, 2.0);
        let od = odoms(&peer, "rt/odom", from);
        let v_rearmed = mean_v(&od, t1 - 0.7, t1);
        let diag_rearmed = peer
            .samples("rt/diagnostics", from)
            .last()
            .map_or(-1, |(_, m)| worst_level(m));
        metric("rearmed_v_mean_m_s", format!("{v_rearmed:.3}"));
        metric("rearmed_diagnostics_level", diag_rearmed);
        assert!((v_rearmed - 0.5).abs() < 0.08, "v {v_rearmed} after the re-arm");
        assert!(diag_rearmed < diag_stopped, "/diagnostics level {diag_rearmed} when re-armed");
        let last = peer.samples("rt/diagnostics", from).last().map(|(_, m)| supervisor_state(m));
        assert_eq!(last.as_deref(), Some("running"), "the supervisor on /diagnostics");
        assert!(rmp.is_running());
    }
}

/// The `kind=count` pairs of the last /diagnostics' `ros2_rejected_kinds` since `from`.
fn rejected_kinds(peer: &Peer, from: usize) -> std::collections::BTreeMap<String, u64> {
    let last = peer
        .samples("rt/diagnostics", from)
        .last()
        .map(|(_, m)| m.clone());
    let mut out = std::collections::BTreeMap::new();
    let Some(m) = last else { return out };
    for st in m["status"].as_array().into_iter().flatten() {
        for kv in st["values"].as_array().into_iter().flatten() {
            if kv["key"] == "ros2_rejected" {
                out.insert(
                    "total".into(),
                    kv["value"].as_str().unwrap_or("0").parse().unwrap_or(0),
                );
            }
            if kv["key"] == "ros2_rejected_kinds" {
                for pair in kv["value"].as_str().unwrap_or("").split_whitespace() {
                    if let Some((k, n)) = pair.split_once('=') {
                        out.insert(k.to_string(), n.parse().unwrap_or(0));
                    }
                }
            }
        }
    }
    out
}

ros2_test! {
    /// Issue 22, what a hostile ROS 2 peer sends: truncated CDR on /cmd_vel is counted as its
    /// own kind, `bad-cdr` (before: `bad-json`); a /cmd_vel flood is cut at the rate limit
    /// like the live server's (before: every sample taken); a /goal_pose whose quaternion is
    /// not a rotation (norm 2) is refused as out of range (before: silently normalised and
    /// driven to); a re-arm while armed is refused with the reason (before: success); stop
    /// is answered success. Issue 24: a /cmd_vel beyond max_abs_velocity_m_s, one beyond
    /// max_abs_turn_rate_rad_s and a /goal_pose beyond max_goal_distance_m are each refused
    /// and counted as out of range, and the robot does not move.
    fn hostile_input_is_named_limited_and_refused() {
        let _turn = turn();
        let ns = netns();
        let mut rmp = Rmp::start(&ns, "hostile", 0, "", &["--duration", "0"]);
        std::thread::sleep(Duration::from_secs(1));
        let subs = consumer_subs("");
        let mut peer = Peer::start(&ns, 0, &as_strs(&subs));
        assert!(wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)), "no /odom");
        let from = peer.events.len();
        let goal = json!({"header": {"frame_id": "odom"},
                          "pose": {"position": {"x": 0.5}, "orientation": {"w": 2.0}}});
        peer.publish("rt/goal_pose", "geometry_msgs/PoseStamped", goal, 0.0, 0.0);
        peer.publish("rt/cmd_vel", "geometry_msgs/Twist", twist(0.0, 0.0), 2000.0, 1.0);
        assert!(
            peer.wait_for(Duration::from_secs(20), |e| e["ev"] == "published"
                && e["topic"] == "rt/cmd_vel"),
            "the flood ended"
        );
        let flood_sent = peer
            .events
            .iter()
            .rev()
            .find(|e| e["ev"] == "published" && e["topic"] == "rt/cmd_vel")
            .and_then(|e| e["n"].as_u64())
            .unwrap_or(0);
        let mut bad = Peer::start(&ns, 0, &[]);
        bad.publish("rt/cmd_vel", "test/TruncatedTwist", json!({"x": 0.3}), 50.0, 1.0);
        assert!(
            bad.wait_for(Duration::from_secs(20), |e| e["ev"] == "published"),
            "the truncated samples were written"
        );
        // /diagnostics every second: wait for the counts to arrive
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut kinds = rejected_kinds(&peer, from);
        while !(kinds.contains_key("bad-cdr") && kinds.contains_key("flood"))
            && Instant::now() < deadline
        {
            peer.collect(Duration::from_millis(200));
            kinds = rejected_kinds(&peer, from);
        }
        metric("flood_sent", flood_sent);
        // Out of range, each beyond its own limit of the [ros2] defaults (max_abs_velocity_m_s
        // 10, max_abs_turn_rate_rad_s 10, max_goal_distance_m 1000) and nothing else wrong:
        // each sample is refused and counted, and the robot stays where it is. The bucket
        // refills first (the flood emptied it), so none of these is counted as a flood.
        peer.collect(Duration::from_millis(1500));
        let before = *odoms(&peer, "rt/odom", 0).last().expect("odom");
        let from_range = peer.events.len();
        let far_goal = json!({"header": {"frame_id": "odom"},
                              "pose": {"position": {"x": 1500.0}, "orientation": {"w": 1.0}}});
        let sends = [
            ("rt/cmd_vel", "geometry_msgs/Twist", twist(12.0, 0.0)),
            ("rt/cmd_vel", "geometry_msgs/Twist", twist(0.0, -12.0)),
            ("rt/goal_pose", "geometry_msgs/PoseStamped", far_goal),
        ];
        let mut range_sent = 0;
        for (topic, ty, msg) in sends {
            peer.publish(topic, ty, msg, 5.0, 0.5);
            assert!(
                peer.wait_for(Duration::from_secs(10), |e| e["ev"] == "published"
                    && e["topic"] == topic),
                "publishing {topic} ended"
            );
            let n = peer.events.last().and_then(|e| e["n"].as_u64()).unwrap_or(0);
            metric(&format!("out_of_range_sent {topic}"), n);
            assert!(n >= 1, "{topic}: nothing written");
            range_sent += n;
        }
        let want = 1 + range_sent;
        let deadline = Instant::now() + Duration::from_secs(10);
        while kinds.get("out-of-range").copied().unwrap_or(0) < want && Instant::now() < deadline {
            peer.collect(Duration::from_millis(200));
            kinds = rejected_kinds(&peer, from);
        }
        peer.collect(Duration::from_millis(1200));
        kinds = rejected_kinds(&peer, from);
        metric("rejected_kinds", format!("{kinds:?}"));
        let od = odoms(&peer, "rt/odom", from_range);
        let v_max = od.iter().map(|o| o.v.abs()).fold(0.0, f64::max);
        let moved = od.last().map_or(0.0, |o| (o.x - before.x).hypot(o.y - before.y));
        metric("out_of_range_v_max_m_s", format!("{v_max:.4}"));
        metric("out_of_range_moved_m", format!("{moved:.4}"));
        assert!(od.len() > 100, "{} /odom samples while out-of-range input came", od.len());
        assert!(v_max < 0.05 && moved < 0.05, "the robot moved on refused input: v {v_max} m/s, {moved} m");
        let (r, _) = peer.call("rmp/rearm");
        metric("rearm_while_armed", &r);
        assert_eq!(r["success"], false, "{r}");
        assert!(r["message"].as_str().unwrap_or("").contains("armed"), "{r}");

        assert!(kinds.get("bad-cdr").copied().unwrap_or(0) >= 10, "{kinds:?}");
        assert!(!kinds.contains_key("bad-json"), "{kinds:?}");
        // The norm-2 quaternion, and every out-of-range /cmd_vel and /goal_pose written.
        assert_eq!(
            kinds.get("out-of-range").copied(),
            Some(want),
            "out-of-range: 1 bad quaternion + {range_sent} beyond a limit written: {kinds:?}"
        );
        // the bucket: 50 at once and 200 a second; at least half of the rest refused
        let flood = kinds.get("flood").copied().unwrap_or(0);
        assert!(flood_sent > 600, "the peer wrote only {flood_sent}");
        assert!(flood as f64 >= 0.5 * (flood_sent as f64 - 250.0), "{flood} of {flood_sent}");
        let (r, _) = peer.call("rmp/stop");
        assert_eq!(r["success"], true, "{r}");
        let status = rmp.wait(Duration::from_secs(15));
        assert!(status.success(), "{status}");
    }
}

ros2_test! {
    /// Two rmp instances: in different ROS_DOMAIN_IDs neither sees the other; in one domain with
    /// the namespaces r1 and r2 their topics stay apart. Each starts at its own pose (x0), so an
    /// /odom from the wrong robot shows; commands to one leave the other standing.
    fn domains_and_namespaces_keep_two_robots_apart() {
        let _turn = turn();
        // Different domains (0 and 1), no namespace.
        {
            let ns = netns();
            let _a = Rmp::start(&ns, "domain0", 0, "", &["--duration", "0"]);
            let _b = Rmp::start(&ns, "domain1", 1, "", &["--duration", "0", "--x0", "3,0,0"]);
            let subs = ["rt/odom=nav_msgs/Odometry:sensor"];
            let mut p0 = Peer::start(&ns, 0, &subs);
            let mut p1 = Peer::start(&ns, 1, &subs);
            assert!(wait_samples(&mut p0, "rt/odom", 1, Duration::from_secs(20)), "domain 0: no /odom");
            assert!(wait_samples(&mut p1, "rt/odom", 1, Duration::from_secs(20)), "domain 1: no /odom");
            // Discovery settles (a leaked writer would match in this time too).
            p0.collect(Duration::from_secs(3));
            p1.collect(Duration::from_secs(1));
            assert_eq!(p0.matched("rt/odom"), 1, "domain 0: /odom writers");
            assert_eq!(p1.matched("rt/odom"), 1, "domain 1: /odom writers");
            let (f0, f1) = (p0.events.len(), p1.events.len());
            let (_, t1) = drive(&mut p0, "rt/cmd_vel", 0.5, 2.0);
            // The drive's span by the peer's clock: its last write less its 2 s (the time
            // `drive` starts from is the peer's last event, which may be older).
            let t0 = t1 - 2.0;
            p1.collect(Duration::from_millis(100));
            let a = odoms(&p0, "rt/odom", f0);
            let b = odoms(&p1, "rt/odom", f1);
            // Both robots' /odom over the whole drive: `all` and `max` of nothing would pass.
            cover_drive(&a, t0, t1, "domain 0 /odom");
            cover_drive(&b, t0, t1, "domain 1 /odom");
            let va = mean_v(&a, t1 - 0.7, t1);
            let vb = b.iter().map(|o| o.v.abs()).fold(0.0, f64::max);
            metric("domain_commanded_v_m_s", format!("{va:.3}"));
            metric("domain_other_v_max_m_s", format!("{vb:.4}"));
            assert!(a.iter().all(|o| o.x < 2.0), "domain 0 saw the robot at x0 = 3");
            assert!(b.iter().all(|o| (o.x - 3.0).abs() < 0.05), "domain 1 saw the other robot");
            assert!((va - 0.5).abs() < 0.08, "the commanded robot: v {va}");
            assert!(vb < 0.05, "the robot in the other domain moved: {vb} m/s");
        }
        // One domain (7), namespaces r1 and r2.
        {
            let ns = netns();
            let _a = Rmp::start(&ns, "r1", 7, "r1", &["--duration", "0"]);
            let _b = Rmp::start(&ns, "r2", 7, "r2", &["--duration", "0", "--x0", "3,0,0"]);
            let subs = [
                "rt/r1/odom=nav_msgs/Odometry:sensor",
                "rt/r2/odom=nav_msgs/Odometry:sensor",
                "rt/odom=nav_msgs/Odometry:sensor",
            ];
            let mut p = Peer::start(&ns, 7, &subs);
            assert!(wait_samples(&mut p, "rt/r1/odom", 1, Duration::from_secs(20)), "no r1 /odom");
            assert!(wait_samples(&mut p, "rt/r2/odom", 1, Duration::from_secs(20)), "no r2 /odom");
            p.collect(Duration::from_secs(3));
            assert_eq!(p.matched("rt/r1/odom"), 1, "/r1/odom writers");
            assert_eq!(p.matched("rt/r2/odom"), 1, "/r2/odom writers");
            assert_eq!(p.matched("rt/odom"), 0, "/odom (no namespace) writers");
            assert!(p.samples("rt/odom", 0).is_empty(), "an /odom outside the namespaces");
            let from = p.events.len();
            let (_, t1) = drive(&mut p, "rt/r1/cmd_vel", 0.5, 2.0);
            let t0 = t1 - 2.0;
            let a = odoms(&p, "rt/r1/odom", from);
            let b = odoms(&p, "rt/r2/odom", from);
            cover_drive(&a, t0, t1, "/r1/odom");
            cover_drive(&b, t0, t1, "/r2/odom");
            let va = mean_v(&a, t1 - 0.7, t1);
            let vb = b.iter().map(|o| o.v.abs()).fold(0.0, f64::max);
            metric("namespace_commanded_v_m_s", format!("{va:.3}"));
            metric("namespace_other_v_max_m_s", format!("{vb:.4}"));
            assert!(a.iter().all(|o| o.x < 2.0), "/r1/odom carried the robot at x0 = 3");
            assert!(b.iter().all(|o| (o.x - 3.0).abs() < 0.05), "/r2/odom carried the other robot");
            assert!((va - 0.5).abs() < 0.08, "r1: v {va}");
            assert!(vb < 0.05, "r2 moved under r1's /cmd_vel: {vb} m/s");
        }
    }
}

/// One count of the RMP-100's quantities (docs/protocol.md's scale table), as the bridge's covariance
/// table in `rmp_ros2::convert` uses them: wheel displacement (m), yaw displacement (rad),
/// velocity (m/s), yaw rate (rad/s).
const Q_D: f64 = 1.0 / 40181.0;
const Q_PSI: f64 = 2.0 * std::f64::consts::PI / 117_031.0;
const Q_V: f64 = 1.0 / 401.0;
const Q_W: f64 = (1.0 / 7.8) * std::f64::consts::PI / 180.0;
/// Variance of what the bridge does not estimate.
const UNKNOWN: f64 = 1.0e6;

fn covariance(odom: &Value, part: &str) -> Vec<f64> {
    odom[part]["covariance"]
        .as_array()
        .unwrap_or_else(|| panic!("{part}.covariance in {odom}"))
        .iter()
        .map(|x| x.as_f64().expect("finite covariance"))
        .collect()
}

/// The 6×6 covariances of an /odom sample as documented: diagonal; z, roll, pitch and the
/// twist's vy, vz, ωx, ωy unknown (1e6); the twist's vx and ωz the velocity's resolution (q²/24
/// for the mean of two wheel speeds, q²/12); the pose's x and y alike and at least the
/// displacement's resolution.
fn check_covariances(odom: &Value) {
    for part in ["pose", "twist"] {
        let c = covariance(odom, part);
        assert_eq!(c.len(), 36, "{part}.covariance");
        for i in 0..6 {
            for j in 0..6 {
                if i != j {
                    assert_eq!(c[i * 6 + j], 0.0, "{part}.covariance[{i},{j}]");
                }
            }
        }
    }
    let p = covariance(odom, "pose");
    let t = covariance(odom, "twist");
    for i in [2, 3, 4] {
        assert_eq!(p[i * 7], UNKNOWN, "pose variance {i}");
    }
    for i in [1, 2, 3, 4] {
        assert_eq!(t[i * 7], UNKNOWN, "twist variance {i}");
    }
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    assert!(
        rel(t[0], Q_V * Q_V / 24.0) < 1e-3,
        "twist vx variance {}",
        t[0]
    );
    assert!(
        rel(t[35], Q_W * Q_W / 12.0) < 1e-3,
        "twist ωz variance {}",
        t[35]
    );
    assert_eq!(p[0], p[7], "pose x and y variances");
    assert!(p[0] >= Q_D * Q_D / 12.0 * 0.999, "pose x variance {}", p[0]);
    assert!(
        p[35] >= Q_PSI * Q_PSI / 12.0 * 0.999,
        "pose yaw variance {}",
        p[35]
    );
}

/// The path length s (m) and the heading error term 0.02·Σ|Δθ| + 0.001·s (rad) an /odom
/// sample's pose covariance stands for, by the documented error model: x, y variance
/// (0.01·s)² + q_d²/12, yaw variance (0.02·Σ|Δθ| + 0.001·s)² + q_ψ²/12.
fn covariance_model(odom: &Value) -> (f64, f64) {
    let p = covariance(odom, "pose");
    let s = (p[0] - Q_D * Q_D / 12.0).max(0.0).sqrt() / 0.01;
    let h = (p[35] - Q_PSI * Q_PSI / 12.0).max(0.0).sqrt();
    (s, h)
}

/// A /diagnostics sample: the four documented statuses, and the supervisor's state.
fn check_diagnostics(m: &Value, state: &str) {
    let status = m["status"].as_array().expect("status");
    let names: Vec<&str> = status.iter().filter_map(|s| s["name"].as_str()).collect();
    assert_eq!(
        names,
        [
            "rmp: supervisor",
            "rmp: status bits",
            "rmp: timing",
            "rmp: bus"
        ],
        "{m}"
    );
    for s in status {
        let level = s["level"].as_i64().expect("level");
        assert!((0..=3).contains(&level), "{s}");
    }
    assert_eq!(supervisor_state(m), state, "{m}");
}

/// The supervisor's state in a /diagnostics sample (its `state` value).
fn supervisor_state(m: &Value) -> String {
    m["status"][0]["values"]
        .as_array()
        .and_then(|v| v.iter().find(|kv| kv["key"] == "state"))
        .and_then(|kv| kv["value"].as_str())
        .unwrap_or_default()
        .to_string()
}

// ---------------------------------------------------------------------------------------------
// CDR known answers: Cyclone DDS's bytes against rmp's.

/// Cyclone DDS's serialisation of `peer.py`'s fixed messages, by fixture name.
fn cyclone_fixtures() -> Value {
    let dir = rmp_tests::python::workspace_root().join("tests/ros2");
    let mut cmd = Command::new(rmp_tests::python::python());
    cmd.arg(dir.join("peer.py"))
        .arg("fixtures")
        .current_dir(&dir);
    let out = run_ok(
        cmd,
        "peer.py fixtures (is cyclonedds in the venv? run scripts/setup.sh)",
    );
    serde_json::from_slice(&out.stdout).expect("fixtures JSON")
}

fn unhex(s: &str) -> Vec<u8> {
    assert!(s.len().is_multiple_of(2), "odd hex {s}");
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Fixture `$name` of `$fx`: its DDS type name is rmp's for (`$pkg`, `$ty`), rmp's
/// `cdr::to_bytes($value)` is Cyclone's bytes exactly, and rmp's `cdr::from_bytes` of
/// Cyclone's bytes is `$value` (compared by `Debug`, which tells -0.0 and NaN apart).
macro_rules! known_answer {
    ($fx:expr, $name:literal, $pkg:literal, $ty:literal, $t:ty, $value:expr) => {{
        let case = &$fx[$name];
        assert!(case.is_object(), "no fixture {} from peer.py", $name);
        let value: $t = $value;
        let typename = if $ty.contains("_Re") {
            let (srv, part) = $ty.split_once('_').expect("service part");
            let (q, p) = ros2::dds_service_type_names($pkg, srv);
            if part == "Request" { q } else { p }
        } else {
            ros2::dds_type_name($pkg, $ty)
        };
        assert_eq!(case["typename"], typename.as_str(), "{}: DDS type name", $name);
        let want = unhex(case["hex"].as_str().expect("hex"));
        let got = cdr::to_bytes(&value).unwrap_or_else(|e| panic!("{}: encode: {e}", $name));
        if got != want {
            let at = got.iter().zip(&want).position(|(a, b)| a != b).unwrap_or(got.len().min(want.len()));
            panic!(
                "{}: rmp's CDR differs from Cyclone DDS's at byte {at} ({} and {} bytes)\n  rmp:     {}\n  cyclone: {}",
                $name,
                got.len(),
                want.len(),
                hex(&got),
                hex(&want)
            );
        }
        let back: $t = cdr::from_bytes(&want).unwrap_or_else(|e| panic!("{}: decode Cyclone's bytes: {e}", $name));
        assert_eq!(format!("{back:?}"), format!("{value:?}"), "{}: decoded", $name);
        want.len()
    }};
}

fn cov<const N: usize>(scale: f64) -> [f64; N] {
    std::array::from_fn(|i| scale * (i + 1) as f64)
}

fn hdr(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

fn quat(x: f64, y: f64, z: f64, w: f64) -> Quaternion {
    Quaternion { x, y, z, w }
}

fn v3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

ros2_test! {
    /// rmp's CDR (RustDDS's serializer, as every publisher uses it) is Cyclone DDS's, byte for
    /// byte, for fixed messages of every type the bridge speaks — alignment after strings of
    /// every length mod 8, empty and filled sequences, -0.0, a subnormal-adjacent double, NaN
    /// floats, non-ASCII text — and rmp decodes Cyclone's bytes to the same values.
    fn cdr_known_answers_against_cyclone_dds() {
        let _turn = turn();
        let fx = cyclone_fixtures();
        let names: Vec<&String> = fx.as_object().expect("object").keys().collect();
        // 45° about z, as peer.py writes it (decimal literals: no libm on either side).
        let q45 = quat(0.0, 0.0, 0.3826834323650898, 0.9238795325112867);
        let mut bytes = 0;
        bytes += known_answer!(fx, "time", "builtin_interfaces", "Time", Time,
            Time { sec: -2, nanosec: 999_999_999 });
        bytes += known_answer!(fx, "header", "std_msgs", "Header", Header,
            hdr(1_700_000_000, 123_456_789, "odom"));
        bytes += known_answer!(fx, "string", "std_msgs", "String", StringMsg,
            StringMsg { data: "<robot name=\"a&amp;b\">\n  <link name=\"r\u{e4}d\"/>\n</robot>\n".into() });
        bytes += known_answer!(fx, "string_empty", "std_msgs", "String", StringMsg,
            StringMsg { data: String::new() });
        bytes += known_answer!(fx, "twist", "geometry_msgs", "Twist", Twist,
            Twist { linear: v3(0.5, -0.0, 1e-300), angular: v3(0.0, 0.1, -0.7) });
        bytes += known_answer!(fx, "pose_stamped", "geometry_msgs", "PoseStamped", PoseStamped,
            PoseStamped {
                header: hdr(12, 34, "map"),
                pose: Pose {
                    position: Point { x: 0.4, y: 0.2, z: 0.0 },
                    orientation: quat(0.0, 0.0, 0.14943813247359922, 0.9887710779360422),
                },
            });
        bytes += known_answer!(fx, "odometry", "nav_msgs", "Odometry", Odometry,
            Odometry {
                header: hdr(5, 10_000_000, "odom"),
                child_frame_id: "base_link".into(),
                pose: PoseWithCovariance {
                    pose: Pose { position: Point { x: 1.25, y: -3.5, z: 0.0 }, orientation: q45 },
                    covariance: cov(1e-3),
                },
                twist: TwistWithCovariance {
                    twist: Twist { linear: v3(0.5, 0.0, 0.0), angular: v3(0.0, 0.0, -0.25) },
                    covariance: cov(1e-4),
                },
            });
        bytes += known_answer!(fx, "odometry_empty_frames", "nav_msgs", "Odometry", Odometry,
            Odometry {
                header: hdr(0, 0, ""),
                child_frame_id: String::new(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point { x: 0.0, y: 0.0, z: 0.0 },
                        orientation: quat(0.0, 0.0, 0.0, 1.0),
                    },
                    covariance: [0.0; 36],
                },
                twist: TwistWithCovariance { twist: Twist::default(), covariance: [0.0; 36] },
            });
        bytes += known_answer!(fx, "tf_message", "tf2_msgs", "TFMessage", TFMessage,
            TFMessage {
                transforms: vec![
                    TransformStamped {
                        header: hdr(5, 10_000_000, "odom"),
                        child_frame_id: "base_link".into(),
                        transform: Transform { translation: v3(1.25, -3.5, 0.0), rotation: q45 },
                    },
                    TransformStamped {
                        header: hdr(5, 10_000_000, "base_link"),
                        child_frame_id: "wheel".into(),
                        transform: Transform {
                            translation: v3(0.0, 0.0, 0.0),
                            rotation: quat(0.0, 0.0, 0.0, 1.0),
                        },
                    },
                ],
            });
        bytes += known_answer!(fx, "tf_message_empty", "tf2_msgs", "TFMessage", TFMessage,
            TFMessage { transforms: vec![] });
        bytes += known_answer!(fx, "joint_state", "sensor_msgs", "JointState", JointState,
            JointState {
                header: hdr(7, 1, "base_link"),
                name: vec!["left_wheel_joint".into(), "right_wheel_joint".into()],
                position: vec![12.5, -3.25],
                velocity: vec![1.0 / 3.0, -2.0 / 3.0],
                effort: vec![],
            });
        let mut no_accel = [0.0; 9];
        no_accel[0] = -1.0;
        bytes += known_answer!(fx, "imu", "sensor_msgs", "Imu", Imu,
            Imu {
                header: hdr(7, 2, "base_link"),
                orientation: quat(0.01, -0.02, 0.0, 0.99975),
                orientation_covariance: cov(1e-2),
                angular_velocity: v3(0.1, -0.2, 0.3),
                angular_velocity_covariance: cov(1e-3),
                linear_acceleration: v3(0.0, 0.0, 9.80665),
                linear_acceleration_covariance: no_accel,
            });
        bytes += known_answer!(fx, "battery_state", "sensor_msgs", "BatteryState", BatteryState,
            BatteryState {
                header: hdr(8, 3, "base_link"),
                voltage: 73.5,
                temperature: 21.25,
                current: -1.5,
                // Distinct, exactly representable values (not NaN, which all look alike):
                // swapping any two float fields changes the bytes.
                charge: 17.5,
                capacity: 20.25,
                design_capacity: 24.0,
                percentage: 0.875,
                power_supply_status: 2,
                power_supply_health: 1,
                power_supply_technology: 0,
                present: true,
                cell_voltage: vec![],
                cell_temperature: vec![],
                location: "powerbase".into(),
                serial_number: String::new(),
            });
        bytes += known_answer!(fx, "diagnostic_array", "diagnostic_msgs", "DiagnosticArray",
            DiagnosticArray,
            DiagnosticArray {
                header: hdr(9, 4, ""),
                status: vec![
                    DiagnosticStatus {
                        level: 1,
                        name: "rmp: supervisor".into(),
                        message: "armed — ok".into(),
                        hardware_id: "rmp100".into(),
                        values: vec![
                            KeyValue { key: "state".into(), value: "armed".into() },
                            KeyValue { key: "faults".into(), value: String::new() },
                        ],
                    },
                    DiagnosticStatus {
                        level: 0,
                        name: "rmp: bus".into(),
                        message: String::new(),
                        hardware_id: String::new(),
                        values: vec![],
                    },
                ],
            });
        bytes += known_answer!(fx, "trigger_request", "std_srvs", "Trigger_Request", TriggerRequest,
            TriggerRequest { structure_needs_at_least_one_member: 0 });
        bytes += known_answer!(fx, "trigger_response", "std_srvs", "Trigger_Response",
            TriggerResponse,
            TriggerResponse { success: true, message: "stopping".into() });
        bytes += known_answer!(fx, "trigger_response_refused", "std_srvs", "Trigger_Response",
            TriggerResponse,
            TriggerResponse { success: false, message: String::new() });
        // Every fixture peer.py made was compared.
        assert_eq!(names.len(), 17, "fixtures: {names:?}");
        metric("cdr_known_answer_bytes", bytes);
    }
}

ros2_test! {
    /// Issue 22, part 1, over ROS 2 (Cyclone DDS playing teleop_twist): /cmd_vel linear.x =
    /// 1.0 m/s held 0.8 s made the balancing robot fall (position-error safe stop, the wheels
    /// running backwards). Now the robot follows it as fast as its lean allows: no safe stop,
    /// never more than a few cm backwards, forward by more than 0.3 m; then the same backwards.
    fn one_metre_per_second_over_ros2_is_followed_within_the_lean_limits() {
        let _turn = turn();
        let ns = netns();
        let mut rmp = Rmp::start(&ns, "envelope", 0, "", &["--duration", "0"]);
        let subs = consumer_subs("");
        let mut peer = Peer::start(&ns, 0, &as_strs(&subs));
        assert!(wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)), "no /odom");
        peer.collect(Duration::from_secs(2));
        for v in [1.0, -1.0] {
            let from = peer.events.len();
            let x0 = odoms(&peer, "rt/odom", 0).last().map_or(0.0, |o| o.x);
            drive(&mut peer, "rt/cmd_vel", v, 0.8);
            // The timeout hold (0.5 s) and the ramp down at 0.51 m/s², then settling.
            peer.collect(Duration::from_secs(3));
            let od = odoms(&peer, "rt/odom", from);
            assert!(od.len() > 50, "{} /odom samples", od.len());
            let wrong_way = od.iter().map(|o| -v.signum() * (o.x - x0)).fold(0.0, f64::max);
            let moved = v.signum() * (od.last().expect("odom").x - x0);
            let v_min = od.iter().map(|o| v.signum() * o.v).fold(f64::MAX, f64::min);
            metric(&format!("envelope_{v}_moved_m"), format!("{moved:.3}"));
            metric(&format!("envelope_{v}_wrong_way_m"), format!("{wrong_way:.3}"));
            metric(&format!("envelope_{v}_min_v_m_s"), format!("{v_min:.3}"));
            let state = peer
                .samples("rt/diagnostics", from)
                .last()
                .map(|(_, m)| supervisor_state(m));
            assert_eq!(state.as_deref(), Some("running"), "the supervisor after {v} m/s");
            assert!(wrong_way < 0.05, "{v} m/s: {wrong_way} m the wrong way");
            assert!(v_min > -0.1, "{v} m/s: wheels ran the wrong way at {v_min} m/s");
            assert!(moved > 0.3, "{v} m/s: moved only {moved} m");
        }
        assert!(rmp.is_running());
    }
}

// ---------------------------------------------------------------------------------------------
// Fast DDS (rmw_fastrtps_cpp, ROS 2's default middleware) and geometry_msgs/TwistStamped.

/// The configuration of an rmp the Fast DDS peer talks to: the `enhanced` service mapping (the
/// default, rmw_fastrtps's), and `[ros2]` lines `extra`.
fn fastdds_config(extra: &str) -> String {
    format!("[ros2]\nservice_mapping = \"enhanced\"\n{extra}")
}

/// rmp's own `/cmd_vel` → 0x413 latency line (its end-of-run summary) as METRIC lines named
/// `<prefix>_cmd_vel_to_0x413_{median,p99}_ms`; the run summary's refused and stale counts.
fn end_of_run(rmp: &Rmp, prefix: &str) -> (Option<u64>, Option<u64>) {
    std::thread::sleep(Duration::from_millis(100));
    let mut counts = (None, None);
    for line in rmp.stderr_lines() {
        if let Some(rest) = line.split("0x413 median ").nth(1) {
            let num = |s: &str| s.split_whitespace().next().unwrap_or("?").to_string();
            metric(&format!("{prefix}_cmd_vel_to_0x413_median_ms"), num(rest));
            if let Some(p99) = rest.split("p99 ").nth(1) {
                metric(&format!("{prefix}_cmd_vel_to_0x413_p99_ms"), num(p99));
            }
        }
        // "…, 12 refused (10 stale), …"
        if let Some((head, tail)) = line.split_once(" refused (") {
            counts.0 = head.rsplit(' ').next().and_then(|n| n.parse().ok());
            counts.1 = tail.split(' ').next().and_then(|n| n.parse().ok());
        }
    }
    counts
}

/// The first event time of `ev` on `topic` (`matched`, `sample`) since the peer started.
fn first_event(peer: &Peer, ev: &str, topic: &str) -> Option<f64> {
    peer.events
        .iter()
        .find(|e| e["ev"] == ev && e["topic"] == topic)
        .and_then(|e| e["t"].as_f64())
        .map(|t| t - peer.started_at())
}

ros2_test! {
    /// A stock ROS 2 node on Fast DDS 2.9 (rmw_fastrtps_cpp's wire behaviour) against
    /// `rmp run --ros2` with the default `enhanced` service mapping: it discovers the node,
    /// takes /odom at the status rate with SensorDataQoS (best effort), /diagnostics; its
    /// /cmd_vel drives the robot; /rmp/rearm (refused while armed, with the reason) and
    /// /rmp/stop are answered to its request's sample identity, and the stop ends the run.
    fn interop_with_a_fast_dds_node() {
        let _turn = turn();
        let ns = netns();
        let mut rmp = Rmp::start_with(&ns, "fastdds", 0, &fastdds_config(""), &["--duration", "0"]);
        std::thread::sleep(Duration::from_secs(2));
        assert!(rmp.is_running(), "rmp ended: {:?}", rmp.stderr_lines());
        let subs = consumer_subs("");
        // /tf is not taken by this peer (its types: Odometry, DiagnosticArray).
        let subs: Vec<&str> = subs.iter().map(String::as_str).filter(|s| !s.contains("/tf=")).collect();
        let mut peer = Peer::start_fastdds(&ns, 0, &subs);
        assert!(
            wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)),
            "no /odom within 20 s of the Fast DDS peer's start"
        );
        let matched = first_event(&peer, "matched", "rt/odom").unwrap_or(f64::NAN);
        let first = first_event(&peer, "sample", "rt/odom").unwrap_or(f64::NAN);
        metric("fastdds_discovery_s", format!("{matched:.3}"));
        metric("fastdds_first_odom_s", format!("{first:.3}"));
        assert!(first < 10.0, "the first /odom came {first} s after the peer's start");

        // 3 s standing: /odom at the status rate, /diagnostics at 1 Hz.
        let from = peer.events.len();
        peer.collect(Duration::from_secs(3));
        let w = OdomWindow::of(&odoms(&peer, "rt/odom", from));
        metric("fastdds_odom_hz", format!("{:.2}", w.hz));
        metric("fastdds_odom_max_gap_ms", format!("{:.1}", w.max_gap * 1e3));
        metric("fastdds_odom_lost_samples", w.lost);
        assert!(w.hz > 90.0, "/odom at {} Hz to the Fast DDS peer", w.hz);
        let diag = peer.samples("rt/diagnostics", from);
        assert!(diag.len() >= 2, "{} /diagnostics in 3 s", diag.len());
        check_diagnostics(&diag.last().expect("diagnostics").1, "running");

        // /cmd_vel 0.3 m/s for 3 s (reliable, 20 Hz, teleop's way); the last second is at
        // speed (the balancing start takes the first).
        let (_, t1) = drive(&mut peer, "rt/cmd_vel", 0.3, 3.0);
        peer.collect(Duration::from_millis(200));
        let od = odoms(&peer, "rt/odom", from);
        let v_mean = mean_v(&od, t1 - 1.0, t1);
        metric("fastdds_cmd_vel_v_mean_m_s", format!("{v_mean:.3}"));
        assert!((v_mean - 0.3).abs() < 0.06, "v {v_mean} m/s commanded 0.3 over Fast DDS");

        // The services, as rmw_fastrtps_cpp calls them.
        let (r, latency) = peer.call("rmp/rearm");
        metric("fastdds_rearm_call_latency_ms", format!("{:.1}", latency * 1e3));
        // Which GUID the reply's related sample identity named: rmw_fastrtps's service (and
        // RustDDS's) names the client's reply reader, which the request carried.
        let guid = peer.events.last().map(|e| e["guid"].clone()).unwrap_or_default();
        metric("fastdds_reply_related_guid", &guid);
        assert_eq!(guid, "reader", "the reply names the client's reply reader");
        assert_eq!(r["success"], false, "{r}");
        assert!(r["message"].as_str().unwrap_or("").contains("armed"), "{r}");
        let (r, latency) = peer.call("rmp/stop");
        metric("fastdds_stop_call_latency_ms", format!("{:.1}", latency * 1e3));
        assert_eq!(r["success"], true, "{r}");
        let status = rmp.wait(Duration::from_secs(10));
        assert!(status.success(), "{status}");
        end_of_run(&rmp, "fastdds");
        let errors: Vec<&Value> = peer.events.iter().filter(|e| e["ev"] == "error").collect();
        assert!(errors.is_empty(), "the Fast DDS peer: {errors:?}");
    }
}

/// The robot's |v| at most, and the distance it moved, over /odom since event `from`.
fn still(peer: &Peer, from: usize) -> (f64, f64) {
    let od = odoms(peer, "rt/odom", from);
    assert!(od.len() > 50, "{} /odom samples", od.len());
    let v_max = od.iter().map(|o| o.v.abs()).fold(0.0, f64::max);
    let (a, b) = (od[0], *od.last().expect("odom"));
    (v_max, (b.x - a.x).hypot(b.y - a.y))
}

/// Publishes TwistStamped 0.3 m/s from `peer` at 20 Hz for `secs`, each stamped `age_s` before
/// its write; returns the samples written.
fn drive_stamped(peer: &mut Peer, age_s: f64, secs: f64) -> u64 {
    peer.publish_stamped("rt/cmd_vel", 0.3, 0.0, 20.0, secs, age_s);
    assert!(
        peer.wait_for(Duration::from_secs_f64(secs + 10.0), |e| e["ev"]
            == "published"
            && e["topic"] == "rt/cmd_vel"),
        "publishing rt/cmd_vel ended"
    );
    peer.events
        .last()
        .and_then(|e| e["n"].as_u64())
        .unwrap_or(0)
}

ros2_test! {
    /// `[ros2] cmd_vel_stamped = true`: /cmd_vel is geometry_msgs/TwistStamped (ros2_control's
    /// diff_drive_controller, nav2). From a Fast DDS and from a Cyclone DDS peer: a fresh
    /// stamped command drives the robot; one stamped 2 s ago (motor_timeout_s 0.5) is refused
    /// as `stale`, counted in /diagnostics and the run summary, and the robot stays; a plain
    /// geometry_msgs/Twist writer does not match the TwistStamped reader and moves nothing.
    fn cmd_vel_stamped_takes_fresh_and_refuses_stale_commands() {
        let _turn = turn();
        let ns = netns();
        let cfg = fastdds_config("cmd_vel_stamped = true\n");
        let mut rmp = Rmp::start_with(&ns, "stamped", 0, &cfg, &["--duration", "0"]);
        std::thread::sleep(Duration::from_secs(1));
        let subs = [
            "rt/odom=nav_msgs/Odometry:sensor",
            "rt/diagnostics=diagnostic_msgs/DiagnosticArray:reliable",
        ];
        let mut fast = Peer::start_fastdds(&ns, 0, &subs);
        let mut cyc = Peer::start(&ns, 0, &subs);
        for p in [&mut fast, &mut cyc] {
            assert!(wait_samples(p, "rt/odom", 1, Duration::from_secs(20)), "{:?}: no /odom", p.kind);
        }
        let mut stale_sent = 0;
        for kind in [PeerKind::FastDds, PeerKind::Cyclone] {
            let name = format!("{kind:?}").to_lowercase();
            let peer = if kind == PeerKind::FastDds { &mut fast } else { &mut cyc };
            // fresh: drives
            let from = peer.events.len();
            let n = drive_stamped(peer, 0.0, 3.0);
            let t1 = peer.now();
            peer.collect(Duration::from_millis(200));
            let v = mean_v(&odoms(peer, "rt/odom", from), t1 - 1.0, t1);
            metric(&format!("{name}_stamped_fresh_sent"), n);
            metric(&format!("{name}_stamped_fresh_v_mean_m_s"), format!("{v:.3}"));
            assert!((v - 0.3).abs() < 0.06, "{kind:?}: v {v} m/s on fresh TwistStamped 0.3");
            // the hold and the ramp to zero
            peer.collect(Duration::from_secs(3));
            // stale: refused, the robot stays
            let from = peer.events.len();
            let n = drive_stamped(peer, 2.0, 1.5);
            stale_sent += n;
            peer.collect(Duration::from_millis(1500));
            let (v_max, moved) = still(peer, from);
            metric(&format!("{name}_stamped_stale_sent"), n);
            metric(&format!("{name}_stamped_stale_v_max_m_s"), format!("{v_max:.4}"));
            metric(&format!("{name}_stamped_stale_moved_m"), format!("{moved:.4}"));
            assert!(v_max < 0.05 && moved < 0.05, "{kind:?}: stale commands moved the robot: {v_max} m/s, {moved} m");
            let deadline = Instant::now() + Duration::from_secs(5);
            let mut kinds = rejected_kinds(peer, 0);
            while kinds.get("stale").copied().unwrap_or(0) < stale_sent && Instant::now() < deadline {
                peer.collect(Duration::from_millis(200));
                kinds = rejected_kinds(peer, 0);
            }
            metric(&format!("{name}_stamped_rejected_kinds"), format!("{kinds:?}"));
            assert_eq!(kinds.get("stale").copied(), Some(stale_sent), "{kinds:?}");
        }
        // A plain Twist on the TwistStamped topic: another type, no match, nothing moves.
        let from = cyc.events.len();
        cyc.publish("rt/cmd_vel", "geometry_msgs/Twist", twist(0.3, 0.0), 20.0, 1.5);
        assert!(cyc.wait_for(Duration::from_secs(12), |e| e["ev"] == "published"), "publishing ended");
        cyc.collect(Duration::from_millis(1000));
        let (v_max, moved) = still(&cyc, from);
        metric("twist_on_stamped_v_max_m_s", format!("{v_max:.4}"));
        assert!(v_max < 0.05 && moved < 0.05, "a Twist writer moved a TwistStamped node: {v_max} m/s, {moved} m");
        // Only a /diagnostics sample read after the writer says anything (none read: an empty
        // map, which would pass).
        assert!(!cyc.samples("rt/diagnostics", from).is_empty(), "no /diagnostics after the Twist writer");
        let kinds = rejected_kinds(&cyc, from);
        assert!(!kinds.contains_key("bad-cdr"), "a Twist sample reached the TwistStamped reader: {kinds:?}");

        let (r, _) = fast.call("rmp/stop");
        assert_eq!(r["success"], true, "{r}");
        let status = rmp.wait(Duration::from_secs(10));
        assert!(status.success(), "{status}");
        let (refused, stale) = end_of_run(&rmp, "stamped");
        metric("stamped_run_summary_refused", format!("{refused:?}"));
        metric("stamped_run_summary_stale", format!("{stale:?}"));
        assert_eq!(stale, Some(stale_sent), "the run summary's stale count");
    }
}

ros2_test! {
    /// `/robot_description` is latched as robot_state_publisher's is: a subscriber that joins
    /// after rmp published it (reliable, transient local, as rviz2's RobotModel subscribes)
    /// still gets it, once, and it is what `rmp urdf` prints for the same config. The first
    /// peer seeing `/odom` proves the one publication (made before the loop starts) is past.
    /// `/tf` carries the URDF's wheel frames.
    fn robot_description_reaches_a_late_subscriber() {
        let _turn = turn();
        let ns = netns();
        let mut rmp = Rmp::start(&ns, "urdf", 0, "", &["--duration", "0"]);
        let mut early = Peer::start(
            &ns,
            0,
            &["rt/odom=nav_msgs/Odometry:sensor", "rt/tf=tf2_msgs/TFMessage:tf"],
        );
        assert!(
            wait_samples(&mut early, "rt/odom", 10, Duration::from_secs(20)),
            "no /odom within 20 s: {:?}",
            rmp.stderr_lines()
        );
        let tf = early.samples("rt/tf", 0);
        let (_, last) = tf.last().expect("a /tf sample");
        let children: Vec<&str> = last["transforms"]
            .as_array()
            .expect("transforms")
            .iter()
            .filter_map(|t| t["child_frame_id"].as_str())
            .collect();
        assert_eq!(children, ["base_link", "left_wheel", "right_wheel"], "{last}");
        let wheel = &last["transforms"][1];
        assert_eq!(wheel["header"]["frame_id"], "base_link", "{wheel}");
        assert_eq!(f(wheel, "/transform/translation/y"), 0.234, "{wheel}");
        assert_eq!(f(wheel, "/transform/translation/z"), 0.2, "{wheel}");
        // Joined ≥ 1 s after the publication, from a participant of its own.
        std::thread::sleep(Duration::from_secs(1));
        let late_at = Instant::now();
        let mut late = Peer::start(&ns, 0, &["rt/robot_description=std_msgs/String:latched"]);
        // The sample may come before the peer's `ready` (its reader exists first).
        let topic = "rt/robot_description";
        assert!(
            !late.samples(topic, 0).is_empty()
                || late.wait_for(Duration::from_secs(20), |e| e["ev"] == "sample"
                    && e["topic"] == topic),
            "the late subscriber got no /robot_description in 20 s; its events: {:?}",
            late.events
        );
        metric(
            "robot_description_late_join_s",
            format!("{:.3}", late_at.elapsed().as_secs_f64()),
        );
        late.collect(Duration::from_secs(2));
        let got = late.samples(topic, 0);
        assert_eq!(got.len(), 1, "published once");
        let data = got[0].1["data"].as_str().expect("data");
        let mut urdf = Command::new(rmp_bin());
        urdf.args(["urdf", "--config"]).arg(rmp.dir.join("rmp.toml"));
        let printed = run_ok(urdf, "rmp urdf");
        assert_eq!(data, String::from_utf8_lossy(&printed.stdout), "as rmp urdf prints it");
        assert!(data.contains("<joint name=\"left_wheel_joint\" type=\"continuous\">"));
        metric("robot_description_bytes", data.len());
        assert!(rmp.is_running(), "rmp ended: {:?}", rmp.stderr_lines());
    }
}

/// The `/events` records of an MCAP log whose text contains `needle`, read by the `mcap`
/// package's reader (the venv's), as text.
fn log_events_with(log: &std::path::Path, needle: &str) -> Vec<String> {
    const READ: &str = r#"
import sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    for _s, ch, msg in make_reader(f).iter_messages(topics=["/events"]):
        text = msg.data.decode("utf-8", "replace")
        if sys.argv[2] in text:
            print(text.replace("\n", " "))
"#;
    let out = rmp_tests::python::run_script(READ, &[log.as_os_str(), needle.as_ref()]);
    assert!(
        out.status.success(),
        "reading {}: {}",
        log.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::to_string)
        .collect()
}

ros2_test! {
    /// ROS 2 parameters over rcl_interfaces, as `ros2 param` calls them (a Cyclone DDS peer on
    /// rmw_cyclonedds_cpp's service mapping): list, describe, get; a lowered
    /// `limits.max_v_m_s` is answered successful, published on /parameter_events and caps the
    /// robot under a faster /cmd_vel; a read-only one, one above the configured limit and a
    /// wrong type are refused with the reason and change nothing; an atomic set of the linear
    /// inversion and the hold time makes /cmd_vel drive backwards; the accepted sets are on
    /// `/events` (`parameter-set`).
    fn parameters_list_get_set_and_refuse() {
        let _turn = turn();
        let ns = netns();
        let dir = std::env::temp_dir().join(format!("rmp-ros2-params-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("log dir");
        let log = dir.join("run.mcap");
        let log_arg = log.to_string_lossy().to_string();
        let mut rmp = Rmp::start(&ns, "params", 0, "", &["--duration", "0", "--log", &log_arg]);
        std::thread::sleep(Duration::from_secs(1));
        let subs = [
            "rt/odom=nav_msgs/Odometry:sensor",
            "rt/parameter_events=rcl_interfaces/ParameterEvent:reliable",
        ];
        let mut peer = Peer::start(&ns, 0, &subs);
        assert!(wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)), "no /odom");

        let listed = peer.param_call("list_parameters", json!({"prefixes": [], "depth": 0}));
        let names: Vec<&str> = listed["result"]["names"]
            .as_array()
            .expect("names")
            .iter()
            .filter_map(Value::as_str)
            .collect();
        metric("parameters_listed", names.len());
        for want in [
            "limits.max_v_m_s",
            "limits.max_omega_rad_s",
            "ros2.motor_timeout_s",
            "ros2.invert_linear_vel_cmds",
            "controller.external.motor_timeout_s",
        ] {
            assert!(names.contains(&want), "{want} not listed: {names:?}");
        }
        let described = peer.param_call(
            "describe_parameters",
            json!({"names": ["limits.max_v_m_s", "limits.max_accel_m_s2"]}),
        );
        let d = &described["descriptors"];
        assert_eq!(d[0]["read_only"], false, "{d}");
        assert_eq!(d[1]["read_only"], true, "{d}");
        let configured = f(&d[0], "/floating_point_range/0/to_value");
        metric("configured_max_v_m_s", configured);
        let got = peer.param_call("get_parameters", json!({"names": ["limits.max_v_m_s", "ros2.node_name"]}));
        assert_eq!(got["values"][0]["type"], 3, "{got}");
        assert_eq!(f(&got["values"][0], "/double_value"), configured, "{got}");
        assert_eq!(got["values"][1]["string_value"], "rmp", "{got}");
        let types = peer.param_call("get_parameter_types", json!({"names": ["ros2.invert_linear_vel_cmds", "nope"]}));
        assert_eq!(types["types"], json!([1, 0]), "{types}");

        // Refused: read-only, above the configured limit, wrong type. Nothing changes.
        let param = |name: &str, ty: &str, v: Value| json!({"parameters": [{"name": name, "type": ty, "value": v}]});
        for (name, ty, v, why) in [
            ("limits.max_accel_m_s2", "double", json!(0.1), "read-only"),
            ("limits.max_v_m_s", "double", json!(configured + 0.5), "only be lowered"),
            ("limits.max_v_m_s", "string", json!("fast"), "type double"),
        ] {
            let r = peer.param_call("set_parameters", param(name, ty, v));
            metric(&format!("refused {name} {ty}"), &r["results"][0]["reason"]);
            assert_eq!(r["results"][0]["successful"], false, "{r}");
            let reason = r["results"][0]["reason"].as_str().unwrap_or("");
            assert!(reason.contains(why), "{name}: {reason}");
        }
        let got = peer.param_call("get_parameters", json!({"names": ["limits.max_v_m_s"]}));
        assert_eq!(f(&got["values"][0], "/double_value"), configured, "unchanged: {got}");

        // A /cmd_vel of 0.8 m/s first drives at 0.8.
        let from = peer.events.len();
        let (_, t1) = drive(&mut peer, "rt/cmd_vel", 0.8, 3.0);
        let v_before = mean_v(&odoms(&peer, "rt/odom", from), t1 - 0.7, t1);
        metric("v_before_m_s", format!("{v_before:.3}"));
        assert!((v_before - 0.8).abs() < 0.1, "v {v_before} before the set");
        peer.collect(Duration::from_secs(3));

        // Accepted: limits.max_v_m_s = 0.3 (an integer would be taken as a double too).
        let from = peer.events.len();
        let r = peer.param_call("set_parameters", param("limits.max_v_m_s", "double", json!(0.3)));
        assert_eq!(r["results"][0]["successful"], true, "{r}");
        // The event may come before the reply or after it.
        let changed = |peer: &Peer| {
            peer.samples("rt/parameter_events", from)
                .into_iter()
                .map(|(_, m)| m)
                .find(|m| m["changed_parameters"].as_array().is_some_and(|c| !c.is_empty()))
        };
        let deadline = Instant::now() + Duration::from_secs(5);
        while changed(&peer).is_none() && Instant::now() < deadline {
            peer.collect(Duration::from_millis(100));
        }
        let ev = changed(&peer).expect("no /parameter_events with the change");
        assert_eq!(ev["node"], "/rmp", "{ev}");
        assert_eq!(ev["changed_parameters"][0]["name"], "limits.max_v_m_s", "{ev}");
        assert_eq!(f(&ev["changed_parameters"][0], "/value/double_value"), 0.3, "{ev}");
        let got = peer.param_call("get_parameters", json!({"names": ["limits.max_v_m_s"]}));
        assert_eq!(f(&got["values"][0], "/double_value"), 0.3, "{got}");

        // The same /cmd_vel now drives at 0.3 at most.
        let from = peer.events.len();
        let (t0, t1) = drive(&mut peer, "rt/cmd_vel", 0.8, 3.0);
        let od = odoms(&peer, "rt/odom", from);
        cover_drive(&od, t0, t1, "capped drive");
        let v_after = mean_v(&od, t1 - 0.7, t1);
        let v_max = od.iter().filter(|o| o.t >= t0 && o.t <= t1).map(|o| o.v).fold(0.0, f64::max);
        metric("v_after_m_s", format!("{v_after:.3}"));
        metric("v_after_max_m_s", format!("{v_max:.3}"));
        assert!((v_after - 0.3).abs() < 0.05, "v {v_after} with limits.max_v_m_s 0.3");
        assert!(v_max < 0.36, "v reached {v_max} with limits.max_v_m_s 0.3");

        // The inversion is refused while the robot moves (it would reverse it at once).
        peer.publish("rt/cmd_vel", "geometry_msgs/Twist", twist(0.2, 0.0), 20.0, 2.0);
        peer.collect(Duration::from_millis(1200));
        let r = peer.param_call("set_parameters", param("ros2.invert_linear_vel_cmds", "bool", json!(true)));
        let reason = r["results"][0]["reason"].as_str().unwrap_or("").to_string();
        metric("invert_while_moving", reason.replace(' ', "_"));
        assert_eq!(r["results"][0]["successful"], false, "an inversion while moving answered {r}");
        assert!(reason.contains("only at rest"), "{r}");
        assert!(
            peer.wait_for(Duration::from_secs(10), |e| e["ev"] == "published" && e["topic"] == "rt/cmd_vel"),
            "publishing rt/cmd_vel ended"
        );

        // Atomically, at rest: the linear inversion and a 0.25 s hold (lowered: a hold above
        // the configured 0.5 s is refused); /cmd_vel +0.2 then drives backwards.
        peer.collect(Duration::from_secs(3));
        let r = peer.param_call(
            "set_parameters_atomically",
            json!({"parameters": [
                {"name": "ros2.invert_linear_vel_cmds", "type": "bool", "value": true},
                {"name": "ros2.motor_timeout_s", "type": "double", "value": 0.25}]}),
        );
        assert_eq!(r["result"]["successful"], true, "{r}");
        let got = peer.param_call(
            "get_parameters",
            json!({"names": ["ros2.invert_linear_vel_cmds", "ros2.motor_timeout_s"]}),
        );
        assert_eq!(got["values"][0]["bool_value"], true, "{got}");
        assert_eq!(f(&got["values"][1], "/double_value"), 0.25, "{got}");
        let from = peer.events.len();
        let (_, t1) = drive(&mut peer, "rt/cmd_vel", 0.2, 3.0);
        let v_inverted = mean_v(&odoms(&peer, "rt/odom", from), t1 - 0.7, t1);
        metric("v_inverted_m_s", format!("{v_inverted:.3}"));
        assert!((v_inverted + 0.2).abs() < 0.05, "v {v_inverted} on +0.2 inverted");

        let (r, _) = peer.call("rmp/stop");
        assert_eq!(r["success"], true, "{r}");
        let status = rmp.wait(Duration::from_secs(10));
        assert!(status.success(), "{status}");
        let events = log_events_with(&log, "parameter-set");
        metric("parameter_set_events", events.len());
        assert_eq!(events.len(), 3, "{events:?}");
        assert!(events[0].contains("limits.max_v_m_s = 0.3"), "{events:?}");
        assert!(events[1].contains("ros2.invert_linear_vel_cmds = 1"), "{events:?}");
        assert!(events[2].contains("motor_timeout_s = 0.25"), "{events:?}");
        // The phase lock (on by default) holds with the bridge running (issue 24 item 4).
        let data = rmp_log::read_log(&log).unwrap_or_else(|e| panic!("reading {}: {e}", log.display()));
        let lock = rmp_tests::phase::locked(&data).unwrap_or_else(|e| panic!("phase lock with --ros2: {e}"));
        metric("phase_locked_after_first_status_s", format!("{:.3}", lock.locked_at_s - lock.first_status_s));
        metric("phase_status_age_median_us", format!("{:.0}", lock.status_age_median_s * 1e6));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

ros2_test! {
    /// `~/reset_odometry` (std_srvs/Trigger) over DDS: driven about 0.6 m along x, the robot at
    /// rest, the call answers success; /odom then reads the initial pose (the origin) and
    /// continues from there when driven again (no jump back, the twist unchanged); the loop
    /// logs `odometry-reset` with the pose it left. A reset while a goal is driven to answers
    /// `success: false` with the loop's reason.
    fn reset_odometry_restarts_the_pose_at_the_origin() {
        let _turn = turn();
        let ns = netns();
        let dir = std::env::temp_dir().join(format!("rmp-ros2-reset-odom-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("log dir");
        let log = dir.join("run.mcap");
        let log_arg = log.to_string_lossy().to_string();
        let mut rmp = Rmp::start(&ns, "reset-odom", 0, "", &["--duration", "0", "--log", &log_arg]);
        std::thread::sleep(Duration::from_secs(1));
        let subs = consumer_subs("");
        let mut peer =
            Peer::start_with_clients(&ns, 0, &as_strs(&subs), &["rmp/reset_odometry"]);
        assert!(wait_samples(&mut peer, "rt/odom", 1, Duration::from_secs(20)), "no /odom");
        drive(&mut peer, "rt/cmd_vel", 0.4, 1.5);
        // at rest (the command times out, the robot stops)
        peer.collect(Duration::from_millis(1500));
        let before = odoms(&peer, "rt/odom", 0);
        let x_before = before.last().map_or(f64::NAN, |o| o.x);
        metric("reset_odometry_x_before_m", format!("{x_before:.3}"));
        assert!(x_before > 0.3, "driven only {x_before} m");
        let (r, latency) = peer.call("rmp/reset_odometry");
        metric("reset_odometry_call_latency_ms", format!("{:.1}", latency * 1e3));
        assert_eq!(r["success"], true, "{r}");
        peer.collect(Duration::from_millis(500));
        let from = peer.events.len();
        peer.collect(Duration::from_millis(300));
        let after = odoms(&peer, "rt/odom", from);
        let x_after = after.last().map_or(f64::NAN, |o| o.x);
        metric("reset_odometry_x_after_m", format!("{x_after:.4}"));
        assert!(x_after.abs() < 0.02, "x {x_after} m after the reset");
        // driven again: from the origin, not from where it was
        let from = peer.events.len();
        drive(&mut peer, "rt/cmd_vel", 0.4, 1.0);
        peer.collect(Duration::from_millis(1000));
        let again = odoms(&peer, "rt/odom", from);
        let x_again = again.last().map_or(f64::NAN, |o| o.x);
        metric("reset_odometry_x_driven_again_m", format!("{x_again:.3}"));
        assert!(x_again > 0.15 && x_again < x_before, "x {x_again} m driven again");
        assert!(rmp.is_running());
        // A reset while a goal is being driven to is refused by the loop (the goal is in the
        // odometry frame), and the call answers that verdict, not "queued".
        let here = odoms(&peer, "rt/odom", from).last().map_or((0.0, 0.0), |o| (o.x, o.y));
        peer.publish(
            "rt/goal_pose",
            "geometry_msgs/PoseStamped",
            json!({"header": {"frame_id": "odom"},
                   "pose": {"position": {"x": here.0 + 1.5, "y": here.1},
                            "orientation": {"z": 0.0, "w": 1.0}}}),
            0.0,
            0.0,
        );
        peer.collect(Duration::from_millis(400));
        let (r, _) = peer.call("rmp/reset_odometry");
        metric("reset_odometry_during_goal", r["message"].as_str().unwrap_or("").replace(' ', "_"));
        assert_eq!(r["success"], false, "a reset during a goal answered {r}");
        assert!(r["message"].as_str().is_some_and(|m| m.contains("goal")), "{r}");
        // On /events, read by the mcap library: once, with the pose it left.
        let (r, _) = peer.call("rmp/stop");
        assert_eq!(r["success"], true, "{r}");
        let status = rmp.wait(Duration::from_secs(10));
        assert!(status.success(), "{status}");
        let events = log_events_with(&log, "odometry-reset");
        assert_eq!(events.len(), 1, "{events:?}");
        assert!(events[0].contains("ros2: (0."), "{events:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
