//! The checks of `rmp doctor`: each a pure function of the [`Facts`] collected from the host
//! (`facts.rs`), so a prepared failure (a missing device, an interface down, a wrong bit rate,
//! bus-off, a full disk) is a unit test.

use serde::Serialize;

use super::facts::{CanLink, ClockFacts, DiskFacts, Facts, NetInterface, UsbFacts};

/// How a check came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Level {
    /// Ready.
    Pass,
    /// A run works, but worse than it could (jitter, stale timestamps, little disk).
    Warn,
    /// A run fails or is unsafe until fixed.
    Fail,
}

impl Level {
    /// `PASS`, `WARN`, `FAIL`.
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Pass => "PASS",
            Level::Warn => "WARN",
            Level::Fail => "FAIL",
        }
    }
}

/// One check's verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    /// Dotted name (`can.up`, `rt.rtprio`).
    pub name: &'static str,
    /// The verdict.
    pub level: Level,
    /// What was found.
    pub detail: String,
    /// What to type or change (`None` on a pass).
    pub fix: Option<String>,
}

impl Check {
    fn pass(name: &'static str, detail: impl Into<String>) -> Self {
        Self {
            name,
            level: Level::Pass,
            detail: detail.into(),
            fix: None,
        }
    }
    fn warn(name: &'static str, detail: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            name,
            level: Level::Warn,
            detail: detail.into(),
            fix: Some(fix.into()),
        }
    }
    fn fail(name: &'static str, detail: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            name,
            level: Level::Fail,
            detail: detail.into(),
            fix: Some(fix.into()),
        }
    }
}

/// The RMP's CAN bit rate.
pub const RMP_BITRATE: u64 = 500_000;

/// A day of real-time logging, and the free disk below which doctor fails: the numbers
/// `rmp run`'s up-front disk check uses too (rmp-log's retention module).
pub use rmp_log::retention::{DISK_FULL_BYTES as DISK_FAIL_BYTES, LOG_BYTES_PER_DAY};

/// Every check, in the order printed.
pub fn all(f: &Facts) -> Vec<Check> {
    let mut out = Vec::new();
    match (&f.can_iface, &f.usb) {
        (Some(iface), _) => out.extend(can(iface, &f.can_link)),
        (None, Some(usb)) => out.extend(usb_device(usb)),
        (None, None) => out.push(Check::pass("bus", "simulator: no bus to check")),
    }
    out.push(rtprio(f.rtprio_soft, f.cap_sys_nice, f.fifo_priority));
    out.push(memlock(f.memlock_soft, f.cap_ipc_lock, f.lock_memory));
    out.push(governor(&f.governors));
    out.push(preempt_rt(f.realtime_flag, &f.kernel_version));
    out.push(disk(&f.disk));
    out.push(clock(&f.clock));
    out.push(config(&f.config));
    if f.ros2_enabled || f.ros_domain_env.is_some() {
        out.push(ros2_domain(f.ros2_domain.as_ref()));
        out.push(dds_interfaces(&f.interfaces));
    }
    out
}

/// The CAN interface: exists, is CAN, is up, at 500 kbit/s, not bus-off.
pub fn can(iface: &str, link: &Result<Option<CanLink>, String>) -> Vec<Check> {
    let link = match link {
        Err(e) => {
            return vec![Check::fail(
                "can.exists",
                format!("cannot ask the kernel about {iface}: {e}"),
                "install iproute2 (`sudo apt-get install iproute2`)",
            )];
        }
        Ok(None) => {
            return vec![Check::fail(
                "can.exists",
                format!("no network interface {iface}"),
                format!(
                    "plug in the CAN adapter (driver: `sudo modprobe gs_usb` or peak_usb), then `sudo ip link set {iface} type can bitrate 500000 restart-ms 100 && sudo ip link set {iface} up`; or name another with --bus"
                ),
            )];
        }
        Ok(Some(l)) => l,
    };
    let mut out = Vec::new();
    let is_vcan = link.kind.as_deref() == Some("vcan");
    match link.kind.as_deref() {
        Some("can") | Some("vcan") => out.push(Check::pass(
            "can.exists",
            format!("{iface} ({})", link.kind.as_deref().unwrap_or("")),
        )),
        other => {
            out.push(Check::fail(
                "can.exists",
                format!(
                    "{iface} is not a CAN interface (kind {})",
                    other.unwrap_or("none")
                ),
                "name the CAN interface with --bus (`ip -details link` lists them)",
            ));
            return out;
        }
    }
    out.push(if link.up {
        Check::pass("can.up", format!("{iface} is up"))
    } else {
        Check::fail(
            "can.up",
            format!("{iface} is down"),
            format!("sudo ip link set {iface} up"),
        )
    });
    out.push(match (is_vcan, link.bitrate) {
        (true, _) => Check::pass("can.bitrate", "vcan: no bit rate (a virtual bus)"),
        (false, Some(RMP_BITRATE)) => Check::pass("can.bitrate", "500 kbit/s"),
        (false, b) => Check::fail(
            "can.bitrate",
            match b {
                Some(b) => format!("{iface} runs at {} kbit/s; the RMP talks at 500", b / 1000),
                None => format!("{iface} has no bit rate set"),
            },
            format!(
                "sudo ip link set {iface} down && sudo ip link set {iface} type can bitrate 500000 restart-ms 100 && sudo ip link set {iface} up"
            ),
        ),
    });
    out.push(can_state(iface, link.state.as_deref(), is_vcan));
    out
}

fn can_state(iface: &str, state: Option<&str>, is_vcan: bool) -> Check {
    match state {
        _ if is_vcan => Check::pass("can.state", "vcan: no controller state"),
        Some("ERROR-ACTIVE") => Check::pass("can.state", "error-active"),
        Some("BUS-OFF") => Check::fail(
            "can.state",
            format!("{iface} is bus-off: the controller stopped after too many errors"),
            format!(
                "check the wiring, the 120 Ω termination and the bit rate, then `sudo ip link set {iface} type can restart` (or set restart-ms 100 for automatic recovery)"
            ),
        ),
        Some(s @ ("ERROR-WARNING" | "ERROR-PASSIVE")) => Check::warn(
            "can.state",
            format!("{iface} is {}: frames are failing", s.to_lowercase()),
            "check the wiring and termination; is the robot powered and at 500 kbit/s?",
        ),
        Some("STOPPED") => Check::fail(
            "can.state",
            format!("{iface}'s controller is stopped"),
            format!("sudo ip link set {iface} up"),
        ),
        Some(s) => Check::warn(
            "can.state",
            format!("{iface} reports state {s}"),
            "see `ip -details link show` and the adapter's documentation",
        ),
        None => Check::warn(
            "can.state",
            format!("{iface} reports no controller state"),
            "see `ip -details link show`",
        ),
    }
}

/// The robot's USB serial device: present, ours to open, held by no one else, its FTDI latency
/// timer at 1 ms.
pub fn usb_device(u: &UsbFacts) -> Vec<Check> {
    let dev = u.path.display();
    if !u.exists {
        return vec![Check::fail(
            "usb.exists",
            format!("{dev} does not exist"),
            "plug in the robot's USB cable and power it; install the udev rule (/lib/udev/rules.d/99-segway-rmp.rules, in the Debian package) for /dev/rmp",
        )];
    }
    let mut out = vec![Check::pass("usb.exists", format!("{dev}"))];
    out.push(if u.read_write {
        Check::pass("usb.permissions", "readable and writable")
    } else {
        Check::fail(
            "usb.permissions",
            format!("{dev} is not readable and writable by this user"),
            "sudo usermod -aG dialout $USER (then log in again); the service's user `rmp` is in dialout",
        )
    });
    out.push(if u.holders.is_empty() {
        Check::pass("usb.exclusive", "no other process has it open")
    } else {
        Check::fail(
            "usb.exclusive",
            format!("held open by {}", u.holders.join(", ")),
            "stop the other program (a second rmp, ModemManager: `sudo systemctl stop ModemManager`)",
        )
    });
    out.push(match u.latency_timer_ms {
        Some(1) => Check::pass("usb.latency_timer", "FTDI latency timer 1 ms"),
        Some(ms) => Check::warn(
            "usb.latency_timer",
            format!("FTDI latency timer {ms} ms: status sets arrive late and in bursts"),
            "install the udev rule (it sets 1 ms at plug-in), or `echo 1 | sudo tee /sys/bus/usb-serial/devices/<tty>/latency_timer`",
        ),
        None => Check::pass("usb.latency_timer", "not an FTDI usb-serial device (no latency timer)"),
    });
    out
}

/// SCHED_FIFO allowed: the soft RLIMIT_RTPRIO covers the priority, or CAP_SYS_NICE.
pub fn rtprio(soft: u64, cap_sys_nice: bool, wanted: Option<u8>) -> Check {
    let need = u64::from(wanted.unwrap_or(80));
    let fix = "in the unit: LimitRTPRIO=95 or AmbientCapabilities=CAP_SYS_NICE (packaging/rmp.service has both); from a shell: `@dialout - rtprio 95` in /etc/security/limits.d/rmp.conf";
    if cap_sys_nice || soft >= need {
        Check::pass(
            "rt.rtprio",
            format!(
                "SCHED_FIFO {need} allowed (RLIMIT_RTPRIO {soft}{})",
                if cap_sys_nice { ", CAP_SYS_NICE" } else { "" }
            ),
        )
    } else if wanted.is_some() {
        Check::fail(
            "rt.rtprio",
            format!(
                "the config asks for SCHED_FIFO {need}; RLIMIT_RTPRIO is {soft} and no CAP_SYS_NICE"
            ),
            fix,
        )
    } else {
        Check::warn(
            "rt.rtprio",
            format!("RLIMIT_RTPRIO {soft}, no CAP_SYS_NICE: --rt-priority would be refused"),
            fix,
        )
    }
}

/// mlockall allowed: RLIMIT_MEMLOCK unlimited (or large), or CAP_IPC_LOCK.
pub fn memlock(soft: Option<u64>, cap_ipc_lock: bool, wanted: bool) -> Check {
    const ENOUGH: u64 = 1 << 30;
    let fix = "in the unit: LimitMEMLOCK=infinity (packaging/rmp.service has it); from a shell: `@dialout - memlock unlimited` in /etc/security/limits.d/rmp.conf";
    let shown = soft.map_or("unlimited".to_string(), |b| format!("{} KiB", b / 1024));
    if cap_ipc_lock || soft.is_none_or(|b| b >= ENOUGH) {
        Check::pass(
            "rt.memlock",
            format!(
                "mlockall allowed (RLIMIT_MEMLOCK {shown}{})",
                if cap_ipc_lock { ", CAP_IPC_LOCK" } else { "" }
            ),
        )
    } else if wanted {
        Check::fail(
            "rt.memlock",
            format!("the config locks memory; RLIMIT_MEMLOCK is {shown}"),
            fix,
        )
    } else {
        Check::warn(
            "rt.memlock",
            format!("RLIMIT_MEMLOCK {shown}: --lock-memory would fail"),
            fix,
        )
    }
}

/// Every CPU's frequency governor is `performance` (no ramp-up latency on a wake-up).
pub fn governor(governors: &[(usize, String)]) -> Check {
    if governors.is_empty() {
        return Check::pass(
            "cpu.governor",
            "no CPU frequency scaling (no cpufreq in sysfs)",
        );
    }
    let slow: Vec<String> = governors
        .iter()
        .filter(|(_, g)| g != "performance")
        .map(|(c, g)| format!("cpu{c} {g}"))
        .collect();
    if slow.is_empty() {
        Check::pass(
            "cpu.governor",
            format!("performance on {} CPUs", governors.len()),
        )
    } else {
        Check::warn(
            "cpu.governor",
            format!("not performance: {}", slow.join(", ")),
            "echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor (or `sudo cpupower frequency-set -g performance`)",
        )
    }
}

/// A PREEMPT_RT kernel (`/sys/kernel/realtime` is 1, or `uname -v` says PREEMPT_RT).
pub fn preempt_rt(realtime_flag: Option<bool>, kernel_version: &str) -> Check {
    if realtime_flag == Some(true) || kernel_version.contains("PREEMPT_RT") {
        Check::pass("kernel.preempt_rt", "PREEMPT_RT kernel")
    } else {
        Check::warn(
            "kernel.preempt_rt",
            format!(
                "not a PREEMPT_RT kernel ({kernel_version}): wake-ups can be late by 0.1-0.5 ms (executor.spin_us absorbs most)"
            ),
            "sudo apt-get install linux-image-rt-amd64 and boot it",
        )
    }
}

/// Free space in the log directory against what the logs may grow to: with `run.log_keep_gb`,
/// the quota's room not yet used by rmp's logs (and one more part); without, a day of
/// logging. WARN below that, FAIL below it and under 1 GiB (`rmp run` reports the same
/// verdict before it starts: [`rmp_log::retention::disk_verdict`]).
pub fn disk(d: &Result<DiskFacts, String>) -> Check {
    use rmp_log::retention::{DiskVerdict, disk_verdict};
    let d = match d {
        Ok(d) => d,
        Err(e) => {
            return Check::fail(
                "disk.free",
                format!("log directory: {e}"),
                "create the log directory (run.log_dir) writable by the user that runs rmp",
            );
        }
    };
    let dir = d.dir.display();
    let gib = d.free_bytes as f64 / f64::from(1u32 << 30);
    let hours = d.free_bytes as f64 / (LOG_BYTES_PER_DAY as f64 / 24.0);
    if !d.writable {
        return Check::fail(
            "disk.free",
            format!("{dir} is not writable by this user"),
            "sudo chown rmp: the log directory (the package's is /var/lib/rmp/runs), or set run.log_dir",
        );
    }
    let detail = format!("{gib:.1} GiB free in {dir} (~{hours:.0} h of real-time logging)");
    let fix = if d.retention.keep_bytes > 0 {
        "lower run.log_keep_gb below the free space, or set run.log_dir to a larger disk"
    } else {
        "set run.log_keep_gb (and run.log_split_minutes) so rmp deletes its oldest runs, move old runs away, or set run.log_dir to a larger disk"
    };
    match disk_verdict(d.free_bytes, d.own_bytes, &d.retention) {
        DiskVerdict::Full(what) => Check::fail("disk.free", format!("{detail}: {what}"), fix),
        DiskVerdict::Low(what) => Check::warn("disk.free", format!("{detail}: {what}"), fix),
        DiskVerdict::Enough => Check::pass("disk.free", detail),
    }
}

/// The wall clock is NTP-synchronised (log timestamps, ROS 2 stamps).
pub fn clock(c: &Result<ClockFacts, String>) -> Check {
    match c {
        Ok(ClockFacts {
            synchronised: true, ..
        }) => Check::pass("clock.ntp", "the system clock is NTP-synchronised"),
        Ok(ClockFacts { max_error_us, .. }) => Check::warn(
            "clock.ntp",
            format!(
                "the system clock is not synchronised (kernel max error {max_error_us} µs): log and ROS 2 stamps may be off (control uses the monotonic clock)"
            ),
            "sudo timedatectl set-ntp true (or install chrony)",
        ),
        Err(e) => Check::warn(
            "clock.ntp",
            format!("cannot read the clock's state: {e}"),
            "check `timedatectl`",
        ),
    }
}

/// The config file parses and validates (what `rmp config check` does).
pub fn config(c: &Option<(String, Result<(), String>)>) -> Check {
    match c {
        None => Check::pass("config", "no --config: the defaults"),
        Some((path, Ok(()))) => Check::pass("config", format!("{path}: ok")),
        Some((path, Err(e))) => Check::fail(
            "config",
            format!("{path}: {e}"),
            "fix the file (`rmp config print-default` lists every setting)",
        ),
    }
}

/// The DDS domain the ROS 2 bridge would join.
pub fn ros2_domain(d: Option<&Result<u16, String>>) -> Check {
    match d {
        Some(Ok(id)) => Check::pass("ros2.domain", format!("DDS domain {id}")),
        Some(Err(e)) => Check::fail(
            "ros2.domain",
            e.clone(),
            "set ROS_DOMAIN_ID to 0..=232 (0..=101 avoids the ephemeral port range) or [ros2] domain_id",
        ),
        None => Check::pass("ros2.domain", "DDS domain 0"),
    }
}

/// The interfaces DDS discovery would use: up, multicast, with an IPv4 address, beyond `lo`.
pub fn dds_interfaces(ifaces: &Result<Vec<NetInterface>, String>) -> Check {
    let ifaces = match ifaces {
        Ok(i) => i,
        Err(e) => {
            return Check::warn(
                "ros2.interfaces",
                format!("cannot list interfaces: {e}"),
                "install iproute2",
            );
        }
    };
    let usable: Vec<String> = ifaces
        .iter()
        .filter(|i| i.up && i.multicast && !i.loopback && !i.ipv4.is_empty())
        .map(|i| format!("{} {}", i.name, i.ipv4.join(",")))
        .collect();
    if usable.is_empty() {
        Check::warn(
            "ros2.interfaces",
            "no interface beyond lo is up with multicast and IPv4: ROS 2 peers on other hosts will not discover rmp",
            "bring up the robot's network (`ip -br addr`), or keep ROS 2 on this host",
        )
    } else {
        Check::pass(
            "ros2.interfaces",
            format!("DDS multicast on {}", usable.join("; ")),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn link(up: bool, bitrate: Option<u64>, state: &str) -> Result<Option<CanLink>, String> {
        Ok(Some(CanLink {
            kind: Some("can".into()),
            up,
            bitrate,
            state: Some(state.into()),
        }))
    }

    fn level(checks: &[Check], name: &str) -> Level {
        checks
            .iter()
            .find(|c| c.name == name)
            .map(|c| c.level)
            .unwrap()
    }

    #[test]
    fn a_ready_can_interface_passes() {
        let c = can("can0", &link(true, Some(500_000), "ERROR-ACTIVE"));
        assert!(c.iter().all(|c| c.level == Level::Pass), "{c:?}");
        assert_eq!(c.len(), 4);
    }

    #[test]
    fn a_missing_interface_fails_with_the_fix() {
        let c = can("can0", &Ok(None));
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].level, Level::Fail);
        assert!(c[0].fix.as_deref().unwrap().contains("bitrate 500000"));
    }

    #[test]
    fn down_wrong_bitrate_and_bus_off_fail() {
        let c = can("can0", &link(false, Some(250_000), "BUS-OFF"));
        assert_eq!(level(&c, "can.up"), Level::Fail);
        assert_eq!(level(&c, "can.bitrate"), Level::Fail);
        assert_eq!(level(&c, "can.state"), Level::Fail);
        assert!(c[2].detail.contains("250 kbit/s"), "{c:?}");
        assert!(c[1].fix.as_deref().unwrap().contains("ip link set can0 up"));
    }

    #[test]
    fn error_passive_warns_and_a_vcan_has_no_bitrate() {
        let c = can("can0", &link(true, Some(500_000), "ERROR-PASSIVE"));
        assert_eq!(level(&c, "can.state"), Level::Warn);
        let v = can(
            "vcan0",
            &Ok(Some(CanLink {
                kind: Some("vcan".into()),
                up: true,
                bitrate: None,
                state: None,
            })),
        );
        assert!(v.iter().all(|c| c.level == Level::Pass), "{v:?}");
        let eth = can(
            "eth0",
            &Ok(Some(CanLink {
                kind: None,
                up: true,
                bitrate: None,
                state: None,
            })),
        );
        assert_eq!(eth[0].level, Level::Fail);
    }

    fn usb(exists: bool, rw: bool, holders: Vec<String>, lt: Option<u32>) -> UsbFacts {
        UsbFacts {
            path: PathBuf::from("/dev/ttyUSB0"),
            exists,
            read_write: rw,
            holders,
            latency_timer_ms: lt,
        }
    }

    #[test]
    fn usb_missing_unwritable_held_and_slow_are_reported() {
        let c = usb_device(&usb(false, false, vec![], None));
        assert_eq!((c.len(), c[0].level), (1, Level::Fail));
        let c = usb_device(&usb(true, false, vec!["pid 42 (minicom)".into()], Some(16)));
        assert_eq!(level(&c, "usb.permissions"), Level::Fail);
        assert_eq!(level(&c, "usb.exclusive"), Level::Fail);
        assert_eq!(level(&c, "usb.latency_timer"), Level::Warn);
        let c = usb_device(&usb(true, true, vec![], Some(1)));
        assert!(c.iter().all(|c| c.level == Level::Pass), "{c:?}");
    }

    #[test]
    fn real_time_limits() {
        assert_eq!(rtprio(0, false, None).level, Level::Warn);
        assert_eq!(rtprio(0, false, Some(80)).level, Level::Fail);
        assert_eq!(rtprio(95, false, Some(80)).level, Level::Pass);
        assert_eq!(rtprio(0, true, Some(99)).level, Level::Pass);
        assert_eq!(memlock(Some(64 << 10), false, false).level, Level::Warn);
        assert_eq!(memlock(Some(64 << 10), false, true).level, Level::Fail);
        assert_eq!(memlock(None, false, true).level, Level::Pass);
    }

    #[test]
    fn governor_and_kernel() {
        assert_eq!(governor(&[]).level, Level::Pass);
        assert_eq!(governor(&[(0, "performance".into())]).level, Level::Pass);
        let g = governor(&[(0, "performance".into()), (1, "powersave".into())]);
        assert_eq!(g.level, Level::Warn);
        assert!(g.detail.contains("cpu1 powersave"));
        assert_eq!(preempt_rt(Some(true), "").level, Level::Pass);
        assert_eq!(
            preempt_rt(None, "#1 SMP PREEMPT_RT Debian").level,
            Level::Pass
        );
        assert_eq!(
            preempt_rt(Some(false), "#1 SMP PREEMPT_DYNAMIC").level,
            Level::Warn
        );
    }

    fn free(bytes: u64) -> Result<DiskFacts, String> {
        Ok(DiskFacts {
            dir: PathBuf::from("runs"),
            free_bytes: bytes,
            writable: true,
            own_bytes: 0,
            retention: Default::default(),
        })
    }

    #[test]
    fn a_full_disk_fails_a_small_one_warns() {
        assert_eq!(disk(&free(100 << 20)).level, Level::Fail);
        assert_eq!(disk(&free(3 << 30)).level, Level::Warn);
        assert_eq!(disk(&free(50 << 30)).level, Level::Pass);
        let ro = Ok(DiskFacts {
            dir: PathBuf::from("/"),
            free_bytes: 50 << 30,
            writable: false,
            own_bytes: 0,
            retention: Default::default(),
        });
        assert_eq!(disk(&ro).level, Level::Fail);
        assert_eq!(disk(&Err("no such dir".into())).level, Level::Fail);
    }

    #[test]
    fn the_disk_check_follows_the_retention_quota() {
        let with = |free_bytes: u64, own_bytes: u64, keep_gb: f64| {
            disk(&Ok(DiskFacts {
                dir: PathBuf::from("runs"),
                free_bytes,
                writable: true,
                own_bytes,
                retention: rmp_log::retention::Retention {
                    keep_bytes: (keep_gb * 1e9) as u64,
                    ..Default::default()
                },
            }))
            .level
        };
        // 3 GiB free: less than a day without a quota, room for a 2 GB quota.
        assert_eq!(with(3 << 30, 0, 0.0), Level::Warn);
        assert_eq!(with(3 << 30, 0, 2.0), Level::Pass);
        // A 100 GB quota on 50 GiB free: the disk fills before retention deletes.
        assert_eq!(with(50 << 30, 0, 100.0), Level::Warn);
        // ... unless rmp's logs already use most of it.
        assert_eq!(with(50 << 30, 80_000_000_000, 100.0), Level::Pass);
        assert_eq!(with(100 << 20, 0, 100.0), Level::Fail);
    }

    #[test]
    fn clock_config_and_ros2() {
        assert_eq!(
            clock(&Ok(ClockFacts {
                synchronised: true,
                max_error_us: 0
            }))
            .level,
            Level::Pass
        );
        assert_eq!(
            clock(&Ok(ClockFacts {
                synchronised: false,
                max_error_us: 16_000_000
            }))
            .level,
            Level::Warn
        );
        assert_eq!(
            config(&Some(("x.toml".into(), Err("line 3: bad".into())))).level,
            Level::Fail
        );
        assert_eq!(
            ros2_domain(Some(&Err("ROS_DOMAIN_ID='300'".into()))).level,
            Level::Fail
        );
        let lo = NetInterface {
            name: "lo".into(),
            up: true,
            multicast: false,
            loopback: true,
            ipv4: vec!["127.0.0.1".into()],
        };
        assert_eq!(dds_interfaces(&Ok(vec![lo.clone()])).level, Level::Warn);
        let eth = NetInterface {
            name: "eth0".into(),
            up: true,
            multicast: true,
            loopback: false,
            ipv4: vec!["10.0.0.2".into()],
        };
        assert_eq!(dds_interfaces(&Ok(vec![lo, eth])).level, Level::Pass);
    }
}
