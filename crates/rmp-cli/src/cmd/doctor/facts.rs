//! What `rmp doctor` reads from the host: `ip -details -json link`, `ip -json addr`, sysfs,
//! getrlimit, /proc/self/status, statvfs, adjtimex. Collection is the only I/O of the doctor;
//! the JSON parsers here are pure (tested on `ip`'s own output shapes).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// A network interface as `ip -details -json link` shows it, for the CAN checks.
#[derive(Debug, Clone, PartialEq)]
pub struct CanLink {
    /// `linkinfo.info_kind` (`can`, `vcan`), `None` for a plain link.
    pub kind: Option<String>,
    /// The administrative `UP` flag.
    pub up: bool,
    /// `linkinfo.info_data.bittiming.bitrate`, bit/s.
    pub bitrate: Option<u64>,
    /// `linkinfo.info_data.state` (`ERROR-ACTIVE`, `BUS-OFF`, …).
    pub state: Option<String>,
}

/// The USB serial device of `--bus usb:PATH`.
#[derive(Debug, Clone, PartialEq)]
pub struct UsbFacts {
    /// The device path.
    pub path: PathBuf,
    /// It exists.
    pub exists: bool,
    /// This user may open it read-write.
    pub read_write: bool,
    /// Other processes holding it open (`pid N (comm)`; only those this user may inspect).
    pub holders: Vec<String>,
    /// The FTDI latency timer, ms (`None`: not an FTDI usb-serial device).
    pub latency_timer_ms: Option<u32>,
}

/// Free space where the logs go.
#[derive(Debug, Clone, PartialEq)]
pub struct DiskFacts {
    /// The log directory (or its nearest existing parent).
    pub dir: PathBuf,
    /// Bytes available to this user.
    pub free_bytes: u64,
    /// This user may create files there.
    pub writable: bool,
    /// Bytes of rmp's run logs already there (what `run.log_keep_gb` counts).
    pub own_bytes: u64,
    /// The configured retention (`run.log_keep_gb`, `run.log_keep_days`).
    pub retention: rmp_log::retention::Retention,
}

/// The kernel's view of the wall clock's synchronisation (adjtimex).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockFacts {
    /// An NTP daemon keeps the clock synchronised (STA_UNSYNC clear).
    pub synchronised: bool,
    /// The kernel's maximum error estimate, µs.
    pub max_error_us: i64,
}

/// A network interface for DDS discovery.
#[derive(Debug, Clone, PartialEq)]
pub struct NetInterface {
    /// Its name.
    pub name: String,
    /// `UP` flag.
    pub up: bool,
    /// `MULTICAST` flag.
    pub multicast: bool,
    /// `LOOPBACK` flag.
    pub loopback: bool,
    /// IPv4 addresses.
    pub ipv4: Vec<String>,
}

/// Everything the checks look at.
#[derive(Debug, Clone)]
pub struct Facts {
    /// The CAN interface to check (`None` for a USB or simulated bus).
    pub can_iface: Option<String>,
    /// That interface (`Ok(None)`: no such interface).
    pub can_link: Result<Option<CanLink>, String>,
    /// The USB device, for `--bus usb:PATH`.
    pub usb: Option<UsbFacts>,
    /// Soft RLIMIT_RTPRIO.
    pub rtprio_soft: u64,
    /// CAP_SYS_NICE in the effective set.
    pub cap_sys_nice: bool,
    /// The SCHED_FIFO priority the config asks for.
    pub fifo_priority: Option<u8>,
    /// Soft RLIMIT_MEMLOCK, bytes (`None`: unlimited).
    pub memlock_soft: Option<u64>,
    /// CAP_IPC_LOCK in the effective set.
    pub cap_ipc_lock: bool,
    /// The config locks memory.
    pub lock_memory: bool,
    /// Each CPU's cpufreq governor.
    pub governors: Vec<(usize, String)>,
    /// `/sys/kernel/realtime` (`None`: absent).
    pub realtime_flag: Option<bool>,
    /// `uname -v`.
    pub kernel_version: String,
    /// The log directory's free space.
    pub disk: Result<DiskFacts, String>,
    /// The clock.
    pub clock: Result<ClockFacts, String>,
    /// The config file and its check.
    pub config: Option<(String, Result<(), String>)>,
    /// `[ros2] enabled` in the config.
    pub ros2_enabled: bool,
    /// `ROS_DOMAIN_ID` from the environment.
    pub ros_domain_env: Option<String>,
    /// The domain the bridge would join (`None`: no ROS 2 settings to resolve).
    pub ros2_domain: Option<Result<u16, String>>,
    /// Interfaces and addresses.
    pub interfaces: Result<Vec<NetInterface>, String>,
}

/// Parses `ip -details -json link show` output: the entry named `iface`, if any.
pub fn parse_link(json: &str, iface: &str) -> Result<Option<CanLink>, String> {
    let v: Value = serde_json::from_str(json).map_err(|e| format!("ip's JSON: {e}"))?;
    let Some(entry) = v
        .as_array()
        .and_then(|a| a.iter().find(|e| e["ifname"].as_str() == Some(iface)))
    else {
        return Ok(None);
    };
    let flags = string_list(&entry["flags"]);
    let info = &entry["linkinfo"];
    Ok(Some(CanLink {
        kind: info["info_kind"].as_str().map(str::to_string),
        up: flags.iter().any(|f| f == "UP"),
        bitrate: info["info_data"]["bittiming"]["bitrate"].as_u64(),
        state: info["info_data"]["state"].as_str().map(str::to_string),
    }))
}

/// Parses `ip -json addr show` output.
pub fn parse_addrs(json: &str) -> Result<Vec<NetInterface>, String> {
    let v: Value = serde_json::from_str(json).map_err(|e| format!("ip's JSON: {e}"))?;
    let list = v.as_array().ok_or("ip's JSON is not a list")?;
    Ok(list
        .iter()
        .map(|e| {
            let flags = string_list(&e["flags"]);
            let has = |f: &str| flags.iter().any(|x| x == f);
            let ipv4 = e["addr_info"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter(|x| x["family"].as_str() == Some("inet"))
                        .filter_map(|x| x["local"].as_str().map(str::to_string))
                        .collect()
                })
                .unwrap_or_default();
            NetInterface {
                name: e["ifname"].as_str().unwrap_or("?").to_string(),
                up: has("UP"),
                multicast: has("MULTICAST"),
                loopback: has("LOOPBACK"),
                ipv4,
            }
        })
        .collect())
}

fn string_list(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|s| s.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

/// Runs `ip ARGS` and returns its stdout.
fn ip(args: &[&str]) -> Result<String, String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip`: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    String::from_utf8(out.stdout).map_err(|_| "ip printed non-UTF-8".to_string())
}

/// The CAN interface `iface` (`Ok(None)` when it does not exist).
pub fn can_link(iface: &str) -> Result<Option<CanLink>, String> {
    // The whole list, not `show dev X`: a missing interface is then an answer, not an error.
    parse_link(&ip(&["-details", "-json", "link", "show"])?, iface)
}

/// Interfaces and their addresses.
pub fn interfaces() -> Result<Vec<NetInterface>, String> {
    parse_addrs(&ip(&["-json", "addr", "show"])?)
}

/// The USB device at `path`.
pub fn usb(path: &Path) -> UsbFacts {
    let exists = path.exists();
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).ok();
    // SAFETY: access(2) on a NUL-terminated path; no memory is written.
    let read_write = c
        .as_ref()
        .is_some_and(|c| unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) } == 0);
    let real = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let tty = real.file_name().map(|n| n.to_string_lossy().into_owned());
    let latency_timer_ms = tty.and_then(|t| {
        std::fs::read_to_string(format!("/sys/bus/usb-serial/devices/{t}/latency_timer"))
            .ok()?
            .trim()
            .parse()
            .ok()
    });
    UsbFacts {
        path: path.to_path_buf(),
        exists,
        read_write,
        holders: if exists { holders(&real) } else { Vec::new() },
        latency_timer_ms,
    }
}

/// Processes other than this one with `dev` open (from /proc/*/fd; unreadable ones skipped).
fn holders(dev: &Path) -> Vec<String> {
    let me = std::process::id().to_string();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for p in procs.flatten() {
        let pid = p.file_name().to_string_lossy().into_owned();
        if pid == me || !pid.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        if fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|t| t == dev))
        {
            let comm = std::fs::read_to_string(p.path().join("comm")).unwrap_or_default();
            out.push(format!("pid {pid} ({})", comm.trim()));
        }
    }
    out
}

/// The soft limit of `resource` (`None`: unlimited).
pub fn rlimit_soft(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit into `r`.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return Some(0);
    }
    (r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// Whether capability `bit` is in this process's effective set (`CapEff` of /proc/self/status).
pub fn has_capability(bit: u32) -> bool {
    let Ok(s) = std::fs::read_to_string("/proc/self/status") else {
        return false;
    };
    s.lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        .is_some_and(|mask| mask & (1u64 << bit) != 0)
}

/// Each CPU's cpufreq governor.
pub fn governors() -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/sys/devices/system/cpu") else {
        return out;
    };
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(n) = name
            .strip_prefix("cpu")
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue;
        };
        if let Ok(g) = std::fs::read_to_string(e.path().join("cpufreq/scaling_governor")) {
            out.push((n, g.trim().to_string()));
        }
    }
    out.sort();
    out
}

/// `/sys/kernel/realtime` and `uname -v`.
pub fn kernel() -> (Option<bool>, String) {
    let flag = std::fs::read_to_string("/sys/kernel/realtime")
        .ok()
        .map(|s| s.trim() == "1");
    // SAFETY: uname fills the struct it is given.
    let version = unsafe {
        let mut u: libc::utsname = std::mem::zeroed();
        if libc::uname(&mut u) == 0 {
            std::ffi::CStr::from_ptr(u.version.as_ptr())
                .to_string_lossy()
                .into_owned()
        } else {
            String::new()
        }
    };
    (flag, version)
}

/// Free space and writability of `dir` (or its nearest existing parent, where it would be
/// made), and rmp's logs there under `retention`.
pub fn disk(dir: &Path, retention: rmp_log::retention::Retention) -> Result<DiskFacts, String> {
    let mut d = dir.to_path_buf();
    while !d.exists() {
        d = match d.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
    }
    let c = std::ffi::CString::new(d.as_os_str().as_encoded_bytes())
        .map_err(|_| format!("{}: a NUL in the path", d.display()))?;
    // SAFETY: statvfs writes one struct; access reads a NUL-terminated path.
    let (st, writable) = unsafe {
        let mut st: libc::statvfs = std::mem::zeroed();
        if libc::statvfs(c.as_ptr(), &mut st) != 0 {
            return Err(format!(
                "{}: statvfs: {}",
                d.display(),
                std::io::Error::last_os_error()
            ));
        }
        (st, libc::access(c.as_ptr(), libc::W_OK) == 0)
    };
    Ok(DiskFacts {
        own_bytes: rmp_log::retention::own_bytes(&d),
        dir: d,
        free_bytes: st.f_bavail * st.f_frsize,
        writable,
        retention,
    })
}

/// The kernel's clock synchronisation state (adjtimex with no modes: read only, unprivileged).
pub fn clock() -> Result<ClockFacts, String> {
    // SAFETY: adjtimex with modes 0 only reads into the struct.
    let (state, tx) = unsafe {
        let mut tx: libc::timex = std::mem::zeroed();
        (libc::adjtimex(&mut tx), tx)
    };
    if state < 0 {
        return Err(format!("adjtimex: {}", std::io::Error::last_os_error()));
    }
    Ok(ClockFacts {
        synchronised: state != libc::TIME_ERROR && tx.status & libc::STA_UNSYNC == 0,
        max_error_us: tx.maxerror,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ip -details -json link show` on a host with a real CAN adapter (bus-off) and a vcan,
    /// trimmed to the fields read.
    const LINKS: &str = r#"[
      {"ifindex":1,"ifname":"lo","flags":["LOOPBACK","UP","LOWER_UP"],"operstate":"UNKNOWN"},
      {"ifindex":4,"ifname":"can0","flags":["NOARP","UP","LOWER_UP","ECHO"],"operstate":"UP",
       "linkinfo":{"info_kind":"can","info_data":{"ctrlmode":[],"state":"BUS-OFF","berr_counter":{"tx":248,"rx":0},
       "restart_ms":0,"bittiming":{"bitrate":500000,"sample_point":"0.875"}}}},
      {"ifindex":5,"ifname":"vcan0","flags":["NOARP"],"operstate":"DOWN","linkinfo":{"info_kind":"vcan"}}
    ]"#;

    #[test]
    fn ip_link_json_is_read() {
        let can0 = parse_link(LINKS, "can0").unwrap().unwrap();
        assert_eq!(
            can0,
            CanLink {
                kind: Some("can".into()),
                up: true,
                bitrate: Some(500_000),
                state: Some("BUS-OFF".into())
            }
        );
        let vcan = parse_link(LINKS, "vcan0").unwrap().unwrap();
        assert!(!vcan.up && vcan.kind.as_deref() == Some("vcan") && vcan.bitrate.is_none());
        assert_eq!(parse_link(LINKS, "can1").unwrap(), None);
        assert!(parse_link("not json", "can0").is_err());
    }

    #[test]
    fn ip_addr_json_is_read() {
        let json = r#"[{"ifname":"lo","flags":["LOOPBACK","UP"],"addr_info":[{"family":"inet","local":"127.0.0.1"}]},
          {"ifname":"eth0","flags":["BROADCAST","MULTICAST","UP"],"addr_info":[{"family":"inet6","local":"fe80::1"},{"family":"inet","local":"10.0.0.2"}]}]"#;
        let a = parse_addrs(json).unwrap();
        assert_eq!(a.len(), 2);
        assert!(a[0].loopback && !a[0].multicast);
        assert_eq!(a[1].ipv4, vec!["10.0.0.2".to_string()]);
    }
}
