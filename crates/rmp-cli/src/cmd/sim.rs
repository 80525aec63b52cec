//! `rmp sim --bus IFACE`: the virtual RMP of rmp-sim as a separate process on a CAN
//! interface, paced in real time, so the runtime (`rmp run --bus IFACE`) can be tested against
//! it through the kernel's CAN stack. It sends each status frame at its emission time, feeds
//! every frame it receives to the firmware at the time it arrives, and turns its bus
//! conditions (a `bus-off` fault) into CAN error frames on the interface.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

use rmp_sim::{BusCondition, TxItem};

use super::run::{Args as RunArgs, RunError, prepare_config};
use crate::bus::socketcan::SocketCanBus;
use crate::bus::{Bus, BusEvent, SendError, error_class};
use crate::clock::monotonic_now_ns;
use crate::executor::RunSignals;
use crate::log::{
    CanFrameRecord, EventLevel, EventRecord, LogOptions, LogRecord, LogWriter, RunMetadata,
    SimTruthRecord,
};

/// Arguments of `rmp sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The CAN interface to put the virtual robot on.
    #[arg(long, value_name = "IFACE")]
    pub bus: String,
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

/// Runs `rmp sim`.
pub fn run(args: Args) -> Result<ExitCode, RunError> {
    let run_args = RunArgs {
        config: args.config.clone(),
        x0: args.x0.clone(),
        seed: args.seed,
        noise: args.noise,
        faults: args.faults.clone(),
        ..RunArgs::default()
    };
    let cfg = prepare_config(&run_args)?;
    let mut sim = super::run::build_sim(&cfg)?;
    let mut bus = SocketCanBus::open(&args.bus)?;
    bus.drain();
    let signals = RunSignals::new();
    crate::executor::signals::install(&signals).map_err(RunError::Signals)?;

    let (mut log, handle) = match &args.log {
        Some(p) => {
            let mut m = RunMetadata::for_this_build();
            m.config_toml = toml::to_string(&cfg).unwrap_or_default();
            m.bus = args.bus.clone();
            m.clock = "realtime".into();
            m.seed = Some(cfg.run.seed);
            m.mode = "sim".into();
            let (s, h) = LogWriter::create(p, LogOptions::new().with_metadata(m))?;
            (Some(s), Some(h))
        }
        None => (None, None),
    };
    let mut counters = SimCounters::default();
    let start = monotonic_now_ns();
    let tick = Duration::from_micros(args.tick_us.clamp(50, 100_000));
    let end_ns = args.duration.map(|d| (d.max(0.0) * 1e9) as u64);
    let mut sets = 0u64;
    let mut last_truth_set = u64::MAX;
    if !args.quiet {
        eprintln!(
            "rmp sim: virtual RMP on {} (seed {}); SIGINT to stop",
            args.bus, cfg.run.seed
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
        while let Ok(Some(ev)) = bus.try_recv() {
            match ev {
                BusEvent::Frame(f) => {
                    let _ = sim.advance_to_ns(monotonic_now_ns().saturating_sub(start));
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
                _ => counters.ignored += 1,
            }
        }
        let now = monotonic_now_ns().saturating_sub(start);
        let _ = sim.advance_to_ns(now);
        while let Some(tx) = sim.poll_transmit() {
            match tx.item {
                TxItem::Frame(f) => {
                    if f.id() == rmp_can::id::SET_START {
                        sets += 1;
                    }
                    match bus.try_send(&f) {
                        Ok(()) => counters.frames_sent += 1,
                        Err(SendError::QueueFull(_)) => counters.tx_queue_full += 1,
                        Err(SendError::Io(_)) => counters.send_failures += 1,
                    }
                    if let Some(l) = log.as_mut() {
                        l.try_send(LogRecord::CanTx(CanFrameRecord::new(
                            sets,
                            tx.at_ns,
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
                    match bus.send_error_frame(class, &[0; 8]) {
                        Ok(()) => counters.error_frames_sent += 1,
                        Err(_) => counters.send_failures += 1,
                    }
                    if let Some(l) = log.as_mut() {
                        l.try_send(
                            EventRecord::new(
                                sets,
                                tx.at_ns,
                                EventLevel::Warning,
                                "bus-condition",
                                "simulated bus condition sent as a CAN error frame",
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
        let next = sim
            .next_transmit_ns()
            .map_or(tick, |t| Duration::from_nanos(t.saturating_sub(now)))
            .min(tick);
        if !next.is_zero() {
            bus.poll_readable(next);
        }
    }
    drop(log.take());
    if let Some(h) = handle {
        h.finish()?;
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
    }
    Ok(ExitCode::SUCCESS)
}
