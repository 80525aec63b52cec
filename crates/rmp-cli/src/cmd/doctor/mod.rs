//! `rmp doctor`: checks the host before a run, one line per check, `PASS`/`WARN`/`FAIL` with the
//! fix. `--json` prints the same as one object (schema: `assets/doctor.schema.json`). Exit 1 when
//! any check fails.
//!
//! The facts are collected once (`facts`: the only I/O), then each check is a pure function of
//! them (`checks`), so prepared failures are unit tests.

pub mod checks;
pub mod facts;

use std::path::PathBuf;
use std::process::ExitCode;

use serde::Serialize;

use crate::config::Config;
use checks::{Check, Level};
use facts::Facts;

/// The JSON Schema of `rmp doctor --json` (installed as /usr/share/rmp/doctor.schema.json).
pub const SCHEMA: &str = include_str!("../../../assets/doctor.schema.json");

/// Arguments of `rmp doctor`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The bus the run will use: a CAN interface, `usb:PATH`, or `sim` (no bus checks).
    #[arg(long, value_name = "IFACE|usb:PATH|sim", default_value = "can0")]
    pub bus: String,
    /// The config file the run will use (checked as `rmp config check` does; its log directory,
    /// real-time and ROS 2 settings are what the other checks look at).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The report `--json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Every check, in order.
    pub checks: Vec<Check>,
    /// Counts by level.
    pub pass: usize,
    /// Warnings.
    pub warn: usize,
    /// Failures.
    pub fail: usize,
}

impl Report {
    /// The report of `checks`.
    pub fn new(checks: Vec<Check>) -> Self {
        let n = |l| checks.iter().filter(|c| c.level == l).count();
        Self {
            pass: n(Level::Pass),
            warn: n(Level::Warn),
            fail: n(Level::Fail),
            checks,
        }
    }

    /// One line per check: `LEVEL name: detail — fix: …`, then the counts.
    pub fn text(&self) -> String {
        let mut o = String::new();
        for c in &self.checks {
            o.push_str(&format!("{} {}: {}", c.level.as_str(), c.name, c.detail));
            if let Some(f) = &c.fix {
                o.push_str(&format!(" — fix: {f}"));
            }
            o.push('\n');
        }
        o.push_str(&format!(
            "rmp doctor: {} passed, {} warnings, {} failed\n",
            self.pass, self.warn, self.fail
        ));
        o
    }
}

/// Collects the facts of this host for a run on `bus` with the config at `path`.
pub fn collect(bus: &str, path: Option<&std::path::Path>) -> Facts {
    let (cfg, config) = match path {
        None => (Config::default(), None),
        Some(p) => match Config::load(p) {
            Ok(c) => (c, Some((p.display().to_string(), Ok(())))),
            Err(e) => (
                Config::default(),
                Some((p.display().to_string(), Err(e.to_string()))),
            ),
        },
    };
    let (can_iface, usb) = match rmp_runtime::bus::usb::usb_path(bus) {
        Some(p) => (None, Some(facts::usb(p))),
        None if bus == "sim" => (None, None),
        None => (Some(bus.to_string()), None),
    };
    let can_link = match &can_iface {
        Some(i) => facts::can_link(i),
        None => Ok(None),
    };
    let ros_domain_env = std::env::var("ROS_DOMAIN_ID").ok();
    let (realtime_flag, kernel_version) = facts::kernel();
    Facts {
        can_iface,
        can_link,
        usb,
        rtprio_soft: facts::rlimit_soft(libc::RLIMIT_RTPRIO).unwrap_or(u64::MAX),
        cap_sys_nice: facts::has_capability(23),
        fifo_priority: cfg.executor.rt.fifo_priority,
        memlock_soft: facts::rlimit_soft(libc::RLIMIT_MEMLOCK),
        cap_ipc_lock: facts::has_capability(14),
        lock_memory: cfg.executor.rt.lock_memory,
        governors: facts::governors(),
        realtime_flag,
        kernel_version,
        disk: facts::disk(&cfg.run.log_dir, cfg.run.log_retention()),
        clock: facts::clock(),
        config,
        ros2_enabled: cfg.ros2.enabled,
        ros2_domain: Some(cfg.ros2.resolve_domain(ros_domain_env.as_deref())),
        ros_domain_env,
        interfaces: facts::interfaces(),
    }
}

/// Runs `rmp doctor`.
pub fn run(args: Args) -> Result<ExitCode, std::io::Error> {
    let f = collect(&args.bus, args.config.as_deref());
    let report = Report::new(checks::all(&f));
    if args.json {
        let text = serde_json::to_string_pretty(&report).map_err(std::io::Error::other)?;
        super::print_stdout(&format!("{text}\n"));
    } else {
        super::print_stdout(&report.text());
    }
    Ok(if report.fail > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
