//! ROS 2 interop of `rmp run --ros2`, checked against an independent DDS implementation:
//! Eclipse Cyclone DDS through its Python binding (`cyclonedds` from PyPI, in the venv
//! `scripts/setup.sh` makes), playing a stock ROS 2 node (`tests/ros2/peer.py`, with the ROS type
//! names and QoS of `tests/ros2/rosmsg.py`).
//!
//! Network rule: every process of a case (`rmp`, the peer) runs inside a private network
//! namespace the case makes ([`rmp_tests::netns`]), whose only interface is a loopback with
//! multicast; nothing is sent on the machine's real interfaces. Without root the namespace
//! cannot be made and the cases fail, saying so: they never skip, and never fall back to the
//! host's network.
//!
//! Each case prints `@@RMP-ROS2 PASS <case>` when it passed (`.ci/run` counts them against the
//! `ros2_test!` cases here) and `@@RMP-ROS2 METRIC k=v` for what it measured.

use std::process::{Command, Output, Stdio};

use rmp_tests::netns::Netns;

/// A test case that reports its pass to CI's count (see the module documentation).
macro_rules! ros2_test {
    ($(#[$meta:meta])* fn $name:ident() $body:block) => {
        $(#[$meta])*
        #[test]
        fn $name() {
            $body
            println!("@@RMP-ROS2 PASS {}", stringify!($name));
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
