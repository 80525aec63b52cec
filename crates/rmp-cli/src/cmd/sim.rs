//! `rmp sim --bus IFACE`: the virtual RMP of rmp-sim as a separate process on a CAN
//! interface, paced in real time, so the runtime (`rmp run --bus IFACE`) can be tested against
//! it through the kernel's CAN stack. It sends each status frame at its emission time, feeds
//! every frame it receives to the firmware at the time it arrives, and turns its bus
//! conditions (a `bus-off` fault) into CAN error frames on the interface.
//!
//! `rmp sim --usb pty|PATH` puts it on the RMP's USB link instead ([`super::sim_usb`]): its first
//! line on stdout is `rmp sim: USB on /dev/pts/N` (the tty for `rmp run --bus usb:…`), and
//! `--fault usb-…` adds the link's byte-level faults ([`rmp_sim::link`]). USB has no error
//! frames: a `bus-off` fault's conditions are logged, not sent.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use rmp_can::RawFrame;
use rmp_sim::{BusCondition, TxItem};

use super::run::{Args as RunArgs, RunError, prepare_config};
use super::sim_usb::{RobotPort, SimUsbError};
use rmp_log::{
    CanFrameRecord, EventKind, EventLevel, EventRecord, LogOptions, LogRecord, LogWriter,
    RunMetadata, SimTruthRecord,
};
use rmp_runtime::bus::socketcan::SocketCanBus;
use rmp_runtime::bus::{Bus, BusEvent, SendError, error_class};
use rmp_runtime::clock::monotonic_now_ns;
use rmp_runtime::executor::RunSignals;

/// Arguments of `rmp sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The CAN interface to put the virtual robot on.
    #[arg(
        long,
        value_name = "IFACE",
        required_unless_present = "usb",
        conflicts_with = "usb"
    )]
    pub bus: Option<String>,
    /// Serve the robot's USB link instead: `pty` (a new pseudo-terminal; its path is the first
    /// line printed) or the path of an existing tty.
    #[arg(long, value_name = "pty|PATH")]
    pub usb: Option<String>,
    /// Configuration file (its `[sim]`, `[robot]`, `[platform]` and `run.seed` / `run.x0`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Initial pose and pitch: `x,y,theta[,pitch]`.
    #[arg(long, value_name = "x,y,theta[,pitch]", allow_hyphen_values = true)]
    pub x0: Option<String>,
    /// Seed of the random streams.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Sensor noise: a multiple of the nominal profile.
    #[arg(long, value_name = "K")]
    pub noise: Option<f64>,
    /// A fault in rmp-sim's grammar (repeatable); times count from the start of `rmp sim`.
    /// With `--usb`, also the link's `usb-garbage`, `usb-bad-frame`, `usb-checksum`,
    /// `usb-drop-byte`, `usb-stall`.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Write the simulator's ground truth and frames to this MCAP log.
    #[arg(long, value_name = "PATH")]
    pub log: Option<PathBuf>,
    /// Longest sleep between two looks at the bus, µs (commands are also read as they
    /// arrive).
    #[arg(long, value_name = "US", default_value_t = 1000)]
    pub tick_us: u64,
    /// No summary on stdout.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Counters of an `rmp sim` session.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct SimCounters {
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames dropped because the interface's queue was full.
    pub tx_queue_full: u64,
    /// Error frames sent for bus conditions.
    pub error_frames_sent: u64,
    /// Frames received and handed to the firmware.
    pub frames_received: u64,
    /// Error or foreign frames seen (ignored).
    pub ignored: u64,
    /// Write failures other than a full queue.
    pub send_failures: u64,
}

/// Why `rmp sim` could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// As for `rmp run` (configuration, CAN interface, log, signals).
    #[error(transparent)]
    Run(#[from] RunError),
    /// The USB side could not be opened.
    #[error(transparent)]
    Usb(#[from] SimUsbError),
    /// A link fault does not parse, or was given without `--usb`.
    #[error("--fault: {0}")]
    LinkFault(String),
}

/// Where the virtual robot's frames go.
enum Port {
    Can(SocketCanBus),
    Usb(Box<RobotPort>),
}

impl Port {
    fn describe(&self) -> String {
        match self {
            Port::Can(b) => b.describe().to_string(),
            Port::Usb(p) => format!("usb:{}", p.path().display()),
        }
    }

    /// Every frame waiting from the host; `on_frame(None)` for something ignored.
    fn recv_all(&mut self, mut on_frame: impl FnMut(Option<RawFrame>)) {
        match self {
            Port::Can(bus) => {
                while let Ok(Some(ev)) = bus.try_recv() {
                    match ev {
                        BusEvent::Frame(f) => on_frame(Some(f)),
                        _ => on_frame(None),
                    }
                }
            }
            Port::Usb(p) => {
                let _ = p.recv_all(|f| on_frame(Some(f)));
            }
        }
    }

    fn send(&mut self, now_ns: u64, f: &RawFrame) -> Result<(), SendError> {
        match self {
            Port::Can(bus) => bus.try_send(f),
            Port::Usb(p) => p.send(now_ns, f).map_err(|e| {
                SendError::Io(std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    e.to_string(),
                ))
            }),
        }
    }

    /// A bus condition as an error frame (CAN); `false` where the link has none (USB).
    fn bus_condition(&mut self, class: u32) -> Result<bool, SendError> {
        match self {
            Port::Can(bus) => bus.send_error_frame(class, &[0; 8]).map(|()| true),
            Port::Usb(_) => Ok(false),
        }
    }

    fn idle(&mut self, now_ns: u64) {
        if let Port::Usb(p) = self {
            p.idle(now_ns);
        }
    }

    fn wait(&self, d: Duration) {
        match self {
            Port::Can(bus) => {
                bus.poll_readable(d);
            }
            Port::Usb(p) => p.wait(d),
        }
    }
}

/// Opens the port `--bus` / `--usb` names; link faults only with `--usb`.
fn open_port(args: &Args, link: Vec<&str>, seed: u64) -> Result<Port, SimError> {
    let faults = rmp_sim::link::LinkFaults::parse(&link, seed)
        .map_err(|e| SimError::LinkFault(e.to_string()))?;
    match (&args.usb, &args.bus) {
        (Some(u), _) => {
            let port = if u == "pty" {
                RobotPort::pty(faults)?
            } else {
                RobotPort::open(std::path::Path::new(u), faults)?
            };
            Ok(Port::Usb(Box::new(port)))
        }
        (None, Some(iface)) => {
            if let Some(f) = link.first() {
                return Err(SimError::LinkFault(format!(
                    "{f:?} is a USB link fault: it needs --usb"
                )));
            }
            let mut bus = SocketCanBus::open(iface).map_err(RunError::from)?;
            bus.drain();
            Ok(Port::Can(bus))
        }
        (None, None) => Err(SimError::LinkFault(
            "neither --bus nor --usb given".to_string(),
        )),
    }
}

/// Runs `rmp sim`.
pub fn run(args: Args) -> Result<ExitCode, SimError> {
    let (link, robot): (Vec<&str>, Vec<&str>) = args
        .faults
        .iter()
        .map(String::as_str)
        .partition(|f| rmp_sim::link::is_link_fault(f));
    let run_args = RunArgs {
        config: args.config.clone(),
        x0: args.x0.clone(),
        seed: args.seed,
        noise: args.noise,
        faults: robot.iter().map(|s| s.to_string()).collect(),
        ..RunArgs::default()
    };
    let cfg = prepare_config(&run_args)?;
    let mut sim = super::run::build_sim(&cfg)?;
    let mut bus = open_port(&args, link, cfg.run.seed)?;
    if let Port::Usb(p) = &bus {
        // the first line: where the runtime finds the robot
        super::print_stdout(&format!("rmp sim: USB on {}\n", p.path().display()));
    }
    let bus_name = bus.describe();
    let signals = RunSignals::new();
    rmp_runtime::executor::signals::install(&signals).map_err(RunError::Signals)?;

    let (mut log, handle) = match &args.log {
        Some(p) => {
            let mut m = RunMetadata::for_this_build();
            m.config_toml = toml::to_string(&cfg).unwrap_or_default();
            m.bus = bus_name.clone();
            m.clock = "realtime".into();
            m.seed = Some(cfg.run.seed);
            m.mode = "sim".into();
            let (s, h) =
                LogWriter::create(p, LogOptions::new().with_metadata(m)).map_err(RunError::from)?;
            (Some(s), Some(h))
        }
        None => (None, None),
    };
    let mut counters = SimCounters::default();
    // The CU's clock (drift, phase) against this process's: identity by default.
    let cu = sim.config().cu_clock();
    let start = monotonic_now_ns();
    let tick = Duration::from_micros(args.tick_us.clamp(50, 100_000));
    let end_ns = args.duration.map(|d| (d.max(0.0) * 1e9) as u64);
    let mut sets = 0u64;
    let mut last_truth_set = u64::MAX;
    if !args.quiet {
        eprintln!(
            "rmp sim: virtual RMP on {} (seed {}); SIGINT to stop",
            bus_name, cfg.run.seed
        );
    }
    loop {
        if signals.stops.load(Ordering::Relaxed) > 0 {
            break;
        }
        let now = monotonic_now_ns().saturating_sub(start);
        if end_ns.is_some_and(|e| now >= e) {
            break;
        }
        // frames in first: they act at the present time
        bus.recv_all(|ev| match ev {
            Some(f) => {
                let _ = sim.advance_to_ns(cu.sim_ns(monotonic_now_ns().saturating_sub(start)));
                let _ = sim.receive(&f);
                counters.frames_received += 1;
                if let Some(l) = log.as_mut() {
                    let t = monotonic_now_ns().saturating_sub(start);
                    l.try_send(LogRecord::CanRx(CanFrameRecord::new(
                        sets,
                        t,
                        f.id(),
                        f.dlc(),
                        f.data(),
                    )));
                }
            }
            None => counters.ignored += 1,
        });
        let now = monotonic_now_ns().saturating_sub(start);
        let _ = sim.advance_to_ns(cu.sim_ns(now));
        while let Some(tx) = sim.poll_transmit() {
            match tx.item {
                TxItem::Frame(f) => {
                    if f.id() == rmp_can::id::SET_START {
                        sets += 1;
                    }
                    match bus.send(tx.at_ns, &f) {
                        Ok(()) => counters.frames_sent += 1,
                        Err(SendError::QueueFull(_)) => counters.tx_queue_full += 1,
                        Err(SendError::Io(_)) => counters.send_failures += 1,
                    }
                    if let Some(l) = log.as_mut() {
                        // Stamped when written, not when due: a simulator that was not
                        // scheduled shows the pause in its own log (the USB suite's retry
                        // rule tells such a pause from the runtime's own).
                        let written = monotonic_now_ns().saturating_sub(start);
                        l.try_send(LogRecord::CanTx(CanFrameRecord::new(
                            sets,
                            written,
                            f.id(),
                            f.dlc(),
                            f.data(),
                        )));
                    }
                }
                TxItem::BusError(c) => {
                    let class = match c {
                        BusCondition::BusOff => error_class::BUS_OFF,
                        BusCondition::Restarted => error_class::RESTARTED,
                    };
                    let what = match bus.bus_condition(class) {
                        Ok(true) => {
                            counters.error_frames_sent += 1;
                            "simulated bus condition sent as a CAN error frame"
                        }
                        Ok(false) => "simulated bus condition: the USB link has no error frames",
                        Err(_) => {
                            counters.send_failures += 1;
                            "simulated bus condition: the error frame could not be sent"
                        }
                    };
                    if let Some(l) = log.as_mut() {
                        l.try_send(
                            EventRecord::new(
                                sets,
                                tx.at_ns,
                                EventLevel::Warning,
                                EventKind::BusCondition,
                                what,
                            )
                            .with_detail(format_args!("{c:?}")),
                        );
                    }
                }
            }
        }
        if let Some(l) = log.as_mut()
            && sets != last_truth_set
        {
            last_truth_set = sets;
            let t = sim.truth();
            l.try_send(SimTruthRecord {
                cycle: sets,
                t_ns: t.time_ns,
                x_m: t.pose.x_m,
                y_m: t.pose.y_m,
                theta_rad: t.pose.theta_rad,
                pitch_rad: t.pitch_rad,
                pitch_rate_rad_s: t.pitch_rate_rad_s,
                v_m_s: t.velocity_m_s,
                omega_rad_s: t.yaw_rate_rad_s,
            });
        }
        // sleep until the next frame is due (at most one tick), waking early for a command
        let now = monotonic_now_ns().saturating_sub(start);
        bus.idle(now);
        let due = sim
            .next_transmit_ns()
            .unwrap_or_else(|| sim.next_status_ns());
        let next = Duration::from_nanos(cu.host_ns(due).saturating_sub(now)).min(tick);
        if !next.is_zero() {
            bus.wait(next);
        }
    }
    drop(log.take());
    if let Some(h) = handle {
        h.finish().map_err(RunError::from)?;
    }
    if !args.quiet {
        let st = sim.stats();
        super::print_stdout(&format!(
            "rmp sim: {:.2} s, {} status sets, {} frames sent ({} dropped: queue full), {} received, {} commands applied, {} error frames sent\n",
            monotonic_now_ns().saturating_sub(start) as f64 * 1e-9,
            st.status_sets_sent,
            counters.frames_sent,
            counters.tx_queue_full,
            counters.frames_received,
            st.commands,
            counters.error_frames_sent
        ));
        if let Port::Usb(p) = &bus {
            let c = p.counters();
            let f = p.fault_stats();
            super::print_stdout(&format!(
                "rmp sim: USB: {} host frames, {} resyncs, {} bytes lost (tty full); link faults: {} garbage bursts ({} bytes), {} bad frames, {} corrupted, {} bytes dropped, {} stalls\n",
                c.frames_in,
                c.resyncs,
                c.bytes_lost,
                f.garbage_bursts,
                f.garbage_bytes,
                f.bad_frames,
                f.corrupted_frames,
                f.dropped_bytes,
                f.stalls
            ));
        }
    }
    Ok(ExitCode::SUCCESS)
}
