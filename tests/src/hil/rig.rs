//! A HIL rig: the bus monitor, `rmp sim --bus` and `rmp run --bus` as real processes on the
//! case's interface, and the paths of what they leave behind.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::Ctx;
use super::can::Monitor;
use super::procs::Proc;
use super::trace::Trace;

/// One case's processes and files.
pub struct Rig<'a> {
    ctx: &'a Ctx,
    rmp: PathBuf,
    monitor: Option<Monitor>,
}

impl<'a> Rig<'a> {
    /// Starts the bus monitor (before any process, so it sees every frame).
    pub fn new(ctx: &'a Ctx) -> Rig<'a> {
        let monitor = Monitor::start(ctx.bus())
            .unwrap_or_else(|e| panic!("cannot monitor {}: {e}", ctx.bus()));
        Rig {
            ctx,
            rmp: ctx.rmp_bin(),
            monitor: Some(monitor),
        }
    }

    /// The case's CAN interface.
    pub fn bus(&self) -> &str {
        self.ctx.bus()
    }

    /// The `rmp` binary under test.
    pub fn rmp(&self) -> &PathBuf {
        &self.rmp
    }

    /// Time on the monitor's base (what [`Trace`] times are measured against).
    pub fn now(&self) -> Duration {
        self.monitor.as_ref().map_or(Duration::ZERO, Monitor::now)
    }

    /// The monitor's start instant.
    pub fn t0(&self) -> Instant {
        self.monitor
            .as_ref()
            .map_or_else(Instant::now, Monitor::start_instant)
    }

    /// Where `rmp run` writes its MCAP log.
    pub fn run_log(&self) -> PathBuf {
        self.ctx.work_dir().join("run.mcap")
    }

    /// Where `rmp sim` writes its report.
    pub fn sim_log(&self) -> PathBuf {
        self.ctx.work_dir().join("sim.jsonl")
    }

    /// Starts `rmp sim --bus BUS` with `extra` arguments.
    pub fn sim(&self, extra: &[&str]) -> Proc {
        let mut args = vec!["sim".to_string(), "--bus".into(), self.ctx.bus().into()];
        args.extend(extra.iter().map(|s| s.to_string()));
        let sim = Proc::spawn(self.ctx.work_dir(), "sim", &self.rmp, &args);
        // The virtual robot is hard real-time too: where permitted, the same SCHED_FIFO class
        // as the runtime (just below it), so that neither starves the other inside the VM.
        // SAFETY: geteuid has no preconditions; sched_setscheduler reads the param we pass.
        if unsafe { libc::geteuid() } == 0 {
            let param = libc::sched_param { sched_priority: 70 };
            unsafe {
                libc::sched_setscheduler(sim.pid(), libc::SCHED_FIFO, &param);
            }
        }
        sim
    }

    /// Starts `rmp run --bus BUS --log run.mcap --overwrite --quiet` with `extra` arguments
    /// (`--overwrite`: a retried attempt replaces the last attempt's log).
    pub fn run(&self, extra: &[&str]) -> Proc {
        let mut args = vec![
            "run".to_string(),
            "--bus".into(),
            self.ctx.bus().into(),
            "--log".into(),
            self.run_log().to_string_lossy().into_owned(),
            "--overwrite".into(),
            "--quiet".into(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        Proc::spawn(self.ctx.work_dir(), "run", &self.rmp, &args)
    }

    /// Sleeps until `at` on the monitor's time base.
    pub fn sleep_until(&self, at: Duration) {
        let now = self.now();
        if at > now {
            std::thread::sleep(at - now);
        }
    }

    /// Stops the monitor and returns the trace.
    pub fn trace(&mut self) -> Trace {
        let seen = self.monitor.take().map(Monitor::finish).unwrap_or_default();
        Trace::new(seen)
    }
}

/// Waits until a 0x413 command with non-zero velocity or turn crosses `bus` (the runtime has
/// armed and is moving the robot), or `limit` passes. Returns whether it did.
pub fn wait_for_motion(bus: &str, limit: Duration) -> bool {
    let Ok(sock) = super::can::open(bus, false) else {
        return false;
    };
    let until = Instant::now() + limit;
    while Instant::now() < until {
        if let Ok(Some(f)) = super::can::read_within(&sock, Duration::from_millis(50)) {
            use socketcan::{EmbeddedFrame, Frame};
            let d = f.data();
            if f.raw_id() & 0x7FF == 0x413 && d.len() == 8 && d[..4] != [0, 0, 0, 0] {
                return true;
            }
        }
    }
    false
}
