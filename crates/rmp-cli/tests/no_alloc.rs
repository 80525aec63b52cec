//! The control path allocates nothing after start-up: a counting global allocator counts every
//! allocation made on the control thread while the executor runs armed cycles (status
//! assembly, estimator, controller, safety filter, supervisor, encoding, the log's
//! `try_send`/`send_or_wait` into a real MCAP writer), for all eight controllers. Only the
//! simulator's own calls (the other side of the bus, not the control path) are excluded. The
//! MPCs' one documented allocation — inside clarabel 0.11's `solve`, one per QP solved — is
//! counted: their total must lie between the solver calls the log shows and that times the QPs
//! per step. The `external` controller runs with the live server attached: a WebSocket client
//! subscribed to every channel, commands pushed into the inbox from another thread, the loop's
//! records going to the server's tap.
//! A run that waits for its robot through a bus-off (waiting, the link's safe stop, the
//! handshake again, the held rejoin) allocates nothing either.

mod alloc_counter;
mod executor_common;

use std::sync::atomic::Ordering;

use executor_common::*;

/// Allocations counted in the armed window (1–5 s) and the cycles of that window in which the
/// controller called its QP solver (its `iterations` signal > 0), from the run's log.
struct Counted {
    allocations: u64,
    /// Cycles with a solver call, strictly inside the window (first and last cycle excluded).
    solver_cycles_inner: u64,
    /// Cycles with a solver call, the window widened by a cycle on each side.
    solver_cycles_outer: u64,
}

/// Whether the controller called its QP solver in this cycle: mpc-balance logs the interior-point
/// `iterations` (0 when the unconstrained shortcut served every QP), both MPCs the solver's
/// `solve_time_s`.
fn solver_called(s: &rmp_log::SignalsEntry) -> bool {
    s.get("iterations").is_some_and(|i| i > 0.0) || s.get("solve_time_s").is_some_and(|t| t > 0.0)
}

/// A WebSocket client (subprotocol `foxglove.sdk.v1`) subscribed to every channel the server
/// advertised, reading on its own thread until the server goes away.
fn subscribed_client(addr: std::net::SocketAddr) -> std::thread::JoinHandle<u64> {
    use tungstenite::client::IntoClientRequest;
    let stream = std::net::TcpStream::connect(addr).expect("connect");
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client::client(req, stream).expect("handshake");
    let mut ids = Vec::new();
    while ids.is_empty() {
        if let Ok(tungstenite::Message::Text(t)) = ws.read() {
            let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
            if v["op"] == "advertise" {
                ids = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter_map(|c| c["id"].as_u64())
                    .collect();
            }
        }
    }
    let subs: Vec<serde_json::Value> = ids
        .iter()
        .enumerate()
        .map(|(i, id)| serde_json::json!({ "id": i, "channelId": id }))
        .collect();
    let msg = serde_json::json!({ "op": "subscribe", "subscriptions": subs });
    ws.send(tungstenite::Message::text(msg.to_string()))
        .expect("subscribe");
    std::thread::spawn(move || {
        let mut n = 0;
        while let Ok(m) = ws.read() {
            if m.is_binary() {
                n += 1;
            }
        }
        n
    })
}

/// The live server, its subscribed client, an outside source pushing commands, and the inbox
/// for the executor.
type LiveParts = (
    rmp_live::LiveServer,
    std::thread::JoinHandle<u64>,
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    std::thread::JoinHandle<()>,
    Option<rmp_runtime::inbox::Inbox>,
    rmp_log::TapCounters,
);

fn start_live(cfg: &rmp_cli::config::Config, sender: &mut rmp_log::LogSender) -> LiveParts {
    let settings = rmp_live::LiveSettings {
        address: "127.0.0.1:0".into(),
        ..Default::default()
    };
    let (inbox, commands) = rmp_runtime::inbox::Inbox::new(64);
    let info = rmp_live::RunInfo {
        controller: cfg.run.controller.clone(),
        mode: cfg.run.mode.as_str().into(),
        platform: "rmp100".into(),
        limits: cfg.command_limits(),
        simulated: true,
    };
    let (server, tap) = rmp_live::LiveServer::start(
        &settings,
        info,
        rmp_log::tf::RobotGeometry::default(),
        commands.clone(),
    )
    .expect("live server");
    let tapped = tap.counters();
    sender.attach_sink(tap);
    let reader = subscribed_client(server.address());
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = std::sync::Arc::clone(&stop);
    // A source: velocity at ~1 kHz, a goal and a re-arm now and then; a second source that
    // the arbiter refuses (another holds authority: refusal episodes, their events).
    let other = commands.with_origin(rmp_runtime::inbox::Origin::Live { client: 7 });
    let source = std::thread::spawn(move || {
        let mut k = 0u64;
        while !stop2.load(Ordering::Relaxed) {
            let _ = commands.velocity(0.2, 0.1);
            if k.is_multiple_of(500) {
                let _ = commands.goal(0.5, 0.1, 0.2);
                let _ = commands.rearm();
            }
            if k.is_multiple_of(7) {
                let _ = other.velocity(-0.2, 0.0);
                let _ = other.rearm();
            }
            k += 1;
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    });
    (server, reader, stop, source, Some(inbox), tapped)
}

/// `controller` armed in `mode` for 6 s of virtual time; `solver_every_step` turns mpc-balance's
/// unconstrained shortcut off (near balance it otherwise never calls the solver).
fn allocations_in_armed_cycles(
    controller: &str,
    mode: rmp_runtime::supervisor::DriveMode,
    solver_every_step: bool,
) -> Counted {
    allocations_with(controller, mode, solver_every_step, false)
}

/// As [`allocations_in_armed_cycles`], with the live server and an outside source attached
/// when `live`.
fn allocations_with(
    controller: &str,
    mode: rmp_runtime::supervisor::DriveMode,
    solver_every_step: bool,
    live: bool,
) -> Counted {
    let mut cfg = config(6.0);
    cfg.run.controller = controller.to_string();
    cfg.run.mode = mode;
    if controller.starts_with("mpc") {
        // Tests must not depend on the machine's load: no solve may time out.
        let mut t = toml::Table::new();
        t.insert("max_solve_time_s".into(), toml::Value::Float(60.0));
        if solver_every_step {
            t.insert("unconstrained_shortcut".into(), toml::Value::Boolean(false));
        }
        cfg.controller.insert(controller.to_string(), t);
    }
    let dir = std::env::temp_dir().join(format!("rmp-noalloc-{}-{controller}", std::process::id()));
    let path = dir.join("run.mcap");
    // The writer creates no directories and replaces no file.
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let _ = std::fs::remove_file(&path);
    let (mut sender, handle) =
        rmp_log::LogWriter::create(&path, rmp_log::LogOptions::new()).expect("log");
    let mut live_parts = live.then(|| start_live(&cfg, &mut sender));
    let rig = sim_rig(&cfg);
    let bus = alloc_counter::Uncounted {
        inner: rig,
        from_s: 1.0,
        to_s: 5.0,
        // With a live client: at least 0.6 s of wall time for the 600 cycles, so the client
        // takes part in the run on any machine.
        pace: std::time::Duration::from_millis(if live { 1 } else { 0 }),
    };
    let (control, supervisor) = rmp_cli::cmd::run::build_control(&cfg).expect("control");
    let signals = rmp_runtime::executor::RunSignals::new();
    let mut exec = rmp_runtime::executor::Executor::new(
        bus,
        rmp_runtime::clock::VirtualClock::new(),
        cfg.platform().unwrap(),
        control,
        supervisor,
        Some(sender),
        cfg.executor.clone(),
        signals,
    );
    if let Some(inbox) = live_parts.as_mut().and_then(|p| p.4.take()) {
        exec.attach_inbox(inbox);
    }
    alloc_counter::reset();
    let report = exec.run(Some(cfg.run.duration_s));
    alloc_counter::set_counting(false);
    let n = alloc_counter::allocations();
    assert!(
        report.armed_at_s.is_some_and(|t| t < 1.0),
        "{:?}",
        report.armed_at_s
    );
    assert!(
        report.first_safe_stop.is_none(),
        "{:?}",
        report.first_safe_stop
    );
    assert!(report.counters.rx_frames > 3000);
    drop(exec.take_log());
    let stats = handle.finish().expect("log finished");
    assert!(stats.written > 10_000, "{stats:?}");
    if let Some((server, reader, stop, source, _, tapped)) = live_parts {
        let tap_offered = tapped.offered();
        stop.store(true, Ordering::Relaxed);
        source.join().unwrap();
        assert!(tap_offered > 10_000, "{tap_offered}");
        server.stop();
        let got = reader.join().unwrap();
        assert!(got > 100, "the client received {got} messages");
    }
    let log = rmp_log::read_log(&path).expect("read the log back");
    let solver_cycles = |from: u64, to: u64| {
        log.signals
            .iter()
            .filter(|s| s.cycle >= from && s.cycle < to && solver_called(s))
            .count() as u64
    };
    let counted = Counted {
        allocations: n,
        solver_cycles_inner: solver_cycles(101, 499),
        solver_cycles_outer: solver_cycles(99, 501),
    };
    let _ = std::fs::remove_dir_all(&dir);
    counted
}

#[test]
fn armed_cycles_allocate_nothing() {
    use rmp_runtime::supervisor::DriveMode;
    // the counter sees allocations on this thread (negative control)
    alloc_counter::reset();
    alloc_counter::set_counting(true);
    let v = std::hint::black_box(vec![1u8; 64]);
    alloc_counter::set_counting(false);
    drop(v);
    assert_eq!(alloc_counter::allocations(), 1);
    // counting runs in one test so the global counter is not shared between threads' tests
    let mut report = Vec::new();
    for (name, mode, solver_every_step) in [
        ("oriolo-tracker", DriveMode::Balance, false),
        ("oriolo-regulator", DriveMode::Balance, false),
        ("tanner-regulator", DriveMode::Balance, false),
        ("lqr-regulator", DriveMode::Tractor, false),
        ("lqr-tracker", DriveMode::Tractor, false),
        ("lqr-integral", DriveMode::Tractor, false),
        ("lqr-recovery", DriveMode::Tractor, false),
        ("mpc-balance", DriveMode::Tractor, false),
        ("mpc-balance", DriveMode::Tractor, true),
        ("mpc-tracker", DriveMode::Balance, false),
    ] {
        let c = allocations_in_armed_cycles(name, mode, solver_every_step);
        report.push(format!(
            "{name}{}: {} allocations, solver in {}–{} cycles",
            if solver_every_step {
                " (no shortcut)"
            } else {
                ""
            },
            c.allocations,
            c.solver_cycles_inner,
            c.solver_cycles_outer
        ));
        println!("{}", report[report.len() - 1]);
        // mpc-balance solves its fore/aft–pitch and yaw QPs separately (at most two solver
        // calls a step), mpc-tracker one QP; the other controllers never call a solver.
        let qps_per_step = match name {
            "mpc-balance" => 2,
            "mpc-tracker" => 1,
            _ => 0,
        };
        let (low, high) = (
            c.solver_cycles_inner
                .min(c.solver_cycles_inner * qps_per_step),
            qps_per_step * c.solver_cycles_outer,
        );
        assert!(
            (low..=high).contains(&c.allocations),
            "{name}: {} allocations in 400 armed cycles; clarabel's one per QP solved allows {low}–{high}",
            c.allocations
        );
    }
    println!("armed cycles 1–5 s: {}", report.join("; "));
    for mode in [DriveMode::Balance, DriveMode::Tractor] {
        let n = allocations_with("external", mode, false, true).allocations;
        assert_eq!(
            n, 0,
            "external ({mode:?}) with a live client and an outside source: {n} allocations"
        );
    }
    let n = allocations_waiting_and_rejoining();
    println!("wait for the robot, bus-off and rejoin in 1–5 s: {n} allocations");
    assert_eq!(
        n, 0,
        "waiting, a safe stop for the link and a rejoin: {n} allocations"
    );
}

/// A run that waits for its robot (`--wait-for-robot`) through a bus-off inside the counted
/// window (1–5 s): the error frame's safe stop, idle waiting cycles, the handshake again and
/// the held rejoin; the allocations on the control thread in the window.
fn allocations_waiting_and_rejoining() -> u64 {
    let mut cfg = config(6.0);
    cfg.run.controller = "oriolo-tracker".into();
    cfg.sim.faults.push("bus-off@2+0.3".into());
    let rig = sim_rig(&cfg);
    let bus = alloc_counter::Uncounted {
        inner: rig,
        from_s: 1.0,
        to_s: 5.0,
        pace: std::time::Duration::from_millis(0),
    };
    let (control, supervisor) = rmp_cli::cmd::run::build_control(&cfg).expect("control");
    let dir = std::env::temp_dir().join(format!("rmp-noalloc-{}-wait", std::process::id()));
    let path = dir.join("run.mcap");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let _ = std::fs::remove_file(&path);
    let (sender, handle) =
        rmp_log::LogWriter::create(&path, rmp_log::LogOptions::new()).expect("log");
    let mut exec = rmp_runtime::executor::Executor::new(
        bus,
        rmp_runtime::clock::VirtualClock::new(),
        cfg.platform().unwrap(),
        control,
        supervisor.with_wait_for_robot(true),
        Some(sender),
        cfg.executor.clone(),
        rmp_runtime::executor::RunSignals::new(),
    );
    alloc_counter::reset();
    let report = exec.run(Some(cfg.run.duration_s));
    alloc_counter::set_counting(false);
    let n = alloc_counter::allocations();
    drop(exec.take_log());
    handle.finish().expect("log finished");
    let log = rmp_log::read_log(&path).expect("read the log back");
    let kinds = |k: &str| log.events.iter().filter(|e| e.kind == k).count();
    assert!(report.first_safe_stop.is_some(), "no bus-off stop");
    assert_eq!(kinds("armed"), 2, "armed, then rejoined");
    assert!(kinds("waiting") >= 1);
    let _ = std::fs::remove_dir_all(&dir);
    n
}
