//! `rmp bench realtime --live-clients N`: what the live Foxglove server costs the loop, and how
//! fast a client's command reaches the bus.
//!
//! Three simulated real-time runs, each with the live server on (`127.0.0.1:<free port>`, as
//! `rmp run --sim --live` serves it) and the MCAP log written:
//!
//! 1. **0 clients** and 2. **N clients**, with the bench's controller: the loop's CPU time per
//!    cycle. N WebSocket clients (subprotocol `foxglove.sdk.v1`, the bench's own threads)
//!    subscribe to every channel the server advertises — also those advertised later — and
//!    keep reading, each message's header parsed and its JSON payload decoded, so the server
//!    does the work of real viewers. The measure is the control thread's CPU time
//!    (`CLOCK_THREAD_CPUTIME_ID`) from each wake-up to the next wait, read by a wrapper of the
//!    clock (`CpuClock`): the whole cycle (read, estimate, control, write, and handing the
//!    records to the log and the live tap), without the sleep and the busy-wait. The
//!    executor's own `compute` (wall time from the wake-up to the 0x413 written, which leaves
//!    out the records' hand-off and counts any preemption) is reported beside it.
//! 3. **Latency**, controller `external` in balance mode, the same N clients: client 0
//!    advertises `/cmd_vel` (`geometry_msgs/Twist`, JSON) and, once `/rmp/command` shows the
//!    controller in charge (armed), publishes velocity steps — distinct values, alternately up
//!    and down by ~0.2 m/s, 60–110 ms apart. A wrapper of the simulator's bus (`StampBus`)
//!    stamps every 0x413 written with `CLOCK_MONOTONIC` as `try_send` returns and keeps its
//!    velocity counts; the client stamps each message on the same clock just before sending
//!    it. A step's latency is the time to the first 0x413 written after it whose velocity
//!    moved from the last one before it in the step's direction (the safety filter ramps at
//!    `limits.max_accel_m_s2`, so the first such frame shows the new command; steps alternate,
//!    so the previous step's ramp always moves the other way). Steps with no such frame
//!    before the next step in the same direction are counted as unmatched.
//!
//! The wrappers record into arrays allocated before the run (atomics, no lock, no allocation
//! on the control thread); the clients live on their own threads.

use std::collections::HashMap;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rmp_can::{CommandSlots, RawFrame, id};
use serde::Serialize;
use serde_json::{Value, json};

use super::run::{BusChoice, RunError, RunOptions, build_sim, check_controller_mode, drive};
use crate::config::Config;
use rmp_live::LiveError;
use rmp_log::thread_cpu_ns;
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::bus::{Bus, BusEvent, RecvError, SendError, Truth};
use rmp_runtime::clock::{Clock, MonotonicClock, Nanos, monotonic_now_ns};

/// The subprotocol the clients offer.
const SUBPROTOCOL: &str = "foxglove.sdk.v1";
/// How long a client keeps trying to reach the server.
const CONNECT_WITHIN: Duration = Duration::from_secs(10);
/// A client's read timeout: how often it looks at its stop flag and its send schedule.
const READ_TIMEOUT: Duration = Duration::from_millis(2);
/// Cycles after arming left out of the CPU figures (the controller's first cycles).
const SETTLE_CYCLES: u64 = 10;
/// Target: loop CPU per cycle with the clients, over the run without, µs (the goal).
pub const TARGET_CPU_DELTA_US: f64 = 2.0;
/// Target: client publish → 0x413 latency p99 beyond one period, ms.
pub const TARGET_LATENCY_MARGIN_MS: f64 = 2.0;

/// Per-cycle samples written by the control thread into storage allocated before the run.
#[derive(Debug)]
struct Samples {
    values: Box<[AtomicU64]>,
    extra: Box<[AtomicI32]>,
    dropped: AtomicU64,
}

impl Samples {
    fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Self {
            values: (0..capacity).map(|_| AtomicU64::new(0)).collect(),
            extra: (0..capacity).map(|_| AtomicI32::new(0)).collect(),
            dropped: AtomicU64::new(0),
        })
    }

    /// Stores sample `i` (one writer, counting its own index); beyond the capacity it counts.
    fn put(&self, i: usize, value: u64, extra: i32) {
        match (self.values.get(i), self.extra.get(i)) {
            (Some(v), Some(e)) => {
                v.store(value, Ordering::Relaxed);
                e.store(extra, Ordering::Relaxed);
            }
            _ => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The first `n` samples (read after the run, by the thread that ran it).
    fn take(&self, n: usize) -> Vec<(u64, i32)> {
        self.values
            .iter()
            .zip(self.extra.iter())
            .take(n)
            .map(|(v, e)| (v.load(Ordering::Relaxed), e.load(Ordering::Relaxed)))
            .collect()
    }
}

/// A clock that measures the control thread's CPU time of each cycle: from the return of one
/// `wait_until` (the wake-up) to the call of the next (the cycle is done).
struct CpuClock<C> {
    inner: C,
    samples: Arc<Samples>,
    count: Arc<AtomicU64>,
    n: usize,
    woke_cpu_ns: Option<u64>,
}

impl<C: Clock> Clock for CpuClock<C> {
    fn now_ns(&mut self) -> Nanos {
        self.inner.now_ns()
    }

    fn wait_until(&mut self, deadline_ns: Nanos) -> Nanos {
        let done = thread_cpu_ns();
        if let Some(woke) = self.woke_cpu_ns {
            self.samples.put(self.n, done.saturating_sub(woke), 0);
            self.n += 1;
            self.count.store(self.n as u64, Ordering::Relaxed);
        }
        let t = self.inner.wait_until(deadline_ns);
        self.woke_cpu_ns = Some(thread_cpu_ns());
        t
    }

    fn is_virtual(&self) -> bool {
        self.inner.is_virtual()
    }
}

/// The simulator's bus, every 0x413 written stamped (`CLOCK_MONOTONIC` as `try_send`
/// returns) with its velocity counts.
struct StampBus<B> {
    inner: B,
    samples: Arc<Samples>,
    count: Arc<AtomicU64>,
    n: usize,
}

impl<B: Bus> Bus for StampBus<B> {
    fn describe(&self) -> &str {
        self.inner.describe()
    }
    fn sync(&mut self, t_s: f64) {
        self.inner.sync(t_s)
    }
    fn try_recv(&mut self) -> Result<Option<BusEvent>, RecvError> {
        self.inner.try_recv()
    }
    fn try_send(&mut self, frame: &RawFrame) -> Result<(), SendError> {
        let r = self.inner.try_send(frame);
        if r.is_ok() && frame.id() == id::COMMAND {
            let at = monotonic_now_ns();
            let slots = CommandSlots::from_payload(frame.payload());
            self.samples
                .put(self.n, at, i32::from(slots.velocity_counts));
            self.n += 1;
            self.count.store(self.n as u64, Ordering::Relaxed);
        }
        r
    }
    fn last_receive_time(&self) -> Option<std::time::SystemTime> {
        self.inner.last_receive_time()
    }
    fn wait_readable(&mut self, timeout: Duration) -> bool {
        self.inner.wait_readable(timeout)
    }
    fn truth(&self) -> Option<Truth> {
        self.inner.truth()
    }
}

/// What one client saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ClientStats {
    /// The handshake completed with subprotocol `foxglove.sdk.v1`.
    pub connected: bool,
    /// Channels subscribed.
    pub channels: u64,
    /// Messages received and decoded (binary message data, JSON payload parsed).
    pub messages: u64,
    /// Payload bytes of those.
    pub bytes: u64,
    /// Payloads that did not parse as JSON, and binary messages too short for their header.
    pub decode_errors: u64,
    /// Why the client stopped early, if it did.
    pub error: Option<String>,
}

/// One velocity step the publishing client sent.
#[derive(Debug, Clone, Copy)]
struct Step {
    sent_ns: u64,
    up: bool,
}

/// What a client thread hands back.
struct ClientResult {
    stats: ClientStats,
    steps: Vec<Step>,
}

/// The publishing client's plan.
struct Publish {
    /// No step is sent after this.
    end: Instant,
}

/// A WebSocket client of the live server on its own thread.
struct Client {
    ws: tungstenite::WebSocket<TcpStream>,
    stats: ClientStats,
    subscribed: HashMap<u64, String>,
    /// Subscription id → topic.
    topics: HashMap<u64, String>,
    next_subscription: u64,
    armed: bool,
}

/// The client's own channel id for `/cmd_vel`.
const CMD_VEL_CHANNEL: u32 = 1;

impl Client {
    fn connect(addr: SocketAddr, stop: &AtomicBool) -> Result<Self, String> {
        use tungstenite::client::IntoClientRequest;
        let deadline = Instant::now() + CONNECT_WITHIN;
        let stream = loop {
            match TcpStream::connect_timeout(&addr, Duration::from_millis(200)) {
                Ok(s) => break s,
                Err(e) if Instant::now() > deadline || stop.load(Ordering::Relaxed) => {
                    return Err(format!("connect to {addr}: {e}"));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        };
        stream.set_nodelay(true).ok();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .map_err(|e| format!("socket: {e}"))?;
        let mut req = format!("ws://{addr}/")
            .into_client_request()
            .map_err(|e| format!("request: {e}"))?;
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
        );
        let (ws, response) =
            tungstenite::client::client(req, stream).map_err(|e| format!("handshake: {e}"))?;
        let chosen = response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        if chosen != SUBPROTOCOL {
            return Err(format!("the server chose subprotocol '{chosen}'"));
        }
        ws.get_ref()
            .set_read_timeout(Some(READ_TIMEOUT))
            .map_err(|e| format!("socket: {e}"))?;
        Ok(Self {
            ws,
            stats: ClientStats {
                connected: true,
                ..ClientStats::default()
            },
            subscribed: HashMap::new(),
            topics: HashMap::new(),
            next_subscription: 1,
            armed: false,
        })
    }

    fn send_text(&mut self, text: String) -> Result<(), String> {
        self.ws
            .send(tungstenite::Message::text(text))
            .map_err(|e| format!("send: {e}"))
    }

    /// `advertise`: subscribes to every channel not yet subscribed.
    fn on_text(&mut self, text: &str, publish: bool) -> Result<(), String> {
        let Ok(v) = serde_json::from_str::<Value>(text) else {
            self.stats.decode_errors += 1;
            return Ok(());
        };
        match v["op"].as_str() {
            Some("serverInfo") if publish => {
                let ch = json!({ "id": CMD_VEL_CHANNEL, "topic": "/cmd_vel", "encoding": "json",
                                 "schemaName": "geometry_msgs/Twist" });
                self.send_text(json!({ "op": "advertise", "channels": [ch] }).to_string())
            }
            Some("advertise") => {
                let mut subs = Vec::new();
                for c in v["channels"].as_array().into_iter().flatten() {
                    let (Some(channel), Some(topic)) = (c["id"].as_u64(), c["topic"].as_str())
                    else {
                        self.stats.decode_errors += 1;
                        continue;
                    };
                    if self.subscribed.contains_key(&channel) {
                        continue;
                    }
                    let sub = self.next_subscription;
                    self.next_subscription += 1;
                    self.subscribed.insert(channel, topic.to_string());
                    self.topics.insert(sub, topic.to_string());
                    subs.push(json!({ "id": sub, "channelId": channel }));
                }
                if subs.is_empty() {
                    return Ok(());
                }
                self.stats.channels += subs.len() as u64;
                self.send_text(json!({ "op": "subscribe", "subscriptions": subs }).to_string())
            }
            _ => Ok(()),
        }
    }

    /// Binary message data (opcode 0x01: subscription id u32 LE, receive time u64 LE, payload):
    /// the payload decoded as JSON. The publisher also looks for the controller taking over.
    fn on_binary(&mut self, b: &[u8]) {
        if b.first() != Some(&0x01) {
            return;
        }
        let (Some(sub), Some(payload)) = (b.get(1..5), b.get(13..)) else {
            self.stats.decode_errors += 1;
            return;
        };
        let sub = u64::from(u32::from_le_bytes([sub[0], sub[1], sub[2], sub[3]]));
        match serde_json::from_slice::<Value>(payload) {
            Ok(v) => {
                self.stats.messages += 1;
                self.stats.bytes += payload.len() as u64;
                if !self.armed
                    && self.topics.get(&sub).map(String::as_str) == Some("/rmp/command")
                    && v["source"] == "controller"
                {
                    self.armed = true;
                }
            }
            Err(_) => self.stats.decode_errors += 1,
        }
    }

    /// Reads (and, for the publisher, sends its steps) until `stop` or the server goes away.
    fn run(mut self, stop: &AtomicBool, publish: Option<Publish>) -> ClientResult {
        let mut steps = Vec::new();
        let mut rng: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next_at: Option<Instant> = None;
        while !stop.load(Ordering::Relaxed) {
            if let (Some(p), true) = (&publish, self.armed) {
                let now = Instant::now();
                let due = *next_at.get_or_insert(now);
                if now >= due && now < p.end {
                    let i = steps.len();
                    let up = i % 2 == 0;
                    // Distinct values, alternately ~0.2 m/s up and down.
                    let v = if up { 0.4 } else { 0.2 } + 0.0005 * i as f64;
                    let payload = json!({ "linear": { "x": v, "y": 0.0, "z": 0.0 },
                                          "angular": { "x": 0.0, "y": 0.0, "z": 0.0 } })
                    .to_string();
                    let mut msg = Vec::with_capacity(5 + payload.len());
                    msg.push(0x01);
                    msg.extend_from_slice(&CMD_VEL_CHANNEL.to_le_bytes());
                    msg.extend_from_slice(payload.as_bytes());
                    let sent_ns = monotonic_now_ns();
                    if let Err(e) = self.ws.send(tungstenite::Message::binary(msg)) {
                        self.stats.error = Some(format!("publish: {e}"));
                        break;
                    }
                    steps.push(Step { sent_ns, up });
                    // 60–110 ms to the next step, in µs from the last due time (a fixed LCG):
                    // the send times fall anywhere in the cycle, not just after the records
                    // arrive, and the steps stay reproducible.
                    rng = rng
                        .wrapping_mul(6_364_136_223_846_793_005)
                        .wrapping_add(1_442_695_040_888_963_407);
                    let gap_us = 60_000 + (rng >> 33) % 50_001;
                    // A stalled client does not make up for lost steps in a burst.
                    next_at = Some(
                        (due + Duration::from_micros(gap_us)).max(now + Duration::from_millis(30)),
                    );
                }
                // Wake for the next step on time, not at the next message.
                let wait = next_at
                    .map_or(READ_TIMEOUT, |t| {
                        t.saturating_duration_since(Instant::now())
                    })
                    .clamp(Duration::from_micros(50), READ_TIMEOUT);
                let _ = self.ws.get_ref().set_read_timeout(Some(wait));
            }
            match self.ws.read() {
                Ok(tungstenite::Message::Text(t)) => {
                    if let Err(e) = self.on_text(t.as_str(), publish.is_some()) {
                        self.stats.error = Some(e);
                        break;
                    }
                }
                Ok(tungstenite::Message::Binary(b)) => self.on_binary(&b),
                Ok(tungstenite::Message::Close(_)) => break,
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                // The server closes (or, stopping, drops) its sockets when the run ends.
                Err(
                    tungstenite::Error::ConnectionClosed
                    | tungstenite::Error::AlreadyClosed
                    | tungstenite::Error::Protocol(
                        tungstenite::error::ProtocolError::ResetWithoutClosingHandshake,
                    ),
                ) => break,
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionReset | std::io::ErrorKind::BrokenPipe
                    ) =>
                {
                    break;
                }
                Err(e) => {
                    self.stats.error = Some(format!("read: {e}"));
                    break;
                }
            }
        }
        ClientResult {
            stats: self.stats,
            steps,
        }
    }
}

fn spawn_client(
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    publish: Option<Publish>,
    index: usize,
) -> Result<JoinHandle<ClientResult>, RunError> {
    std::thread::Builder::new()
        .name(format!("rmp-bench-ws{index}"))
        .spawn(move || match Client::connect(addr, &stop) {
            Ok(c) => c.run(&stop, publish),
            Err(e) => ClientResult {
                stats: ClientStats {
                    error: Some(e),
                    ..ClientStats::default()
                },
                steps: Vec::new(),
            },
        })
        .map_err(|e| RunError::Live(LiveError::Thread(e)))
}

/// This thread's involuntary context switches so far (`getrusage(RUSAGE_THREAD)`; 0 if it
/// fails).
fn involuntary_switches() -> u64 {
    // SAFETY: an all-zero rusage is a valid value of the plain C struct.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage for the duration of the call.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
    if rc == 0 {
        u64::try_from(ru.ru_nivcsw).unwrap_or(0)
    } else {
        0
    }
}

/// A loopback port free now (the live server binds it a moment later).
fn free_port() -> Result<u16, RunError> {
    let fail = |e: std::io::Error| {
        RunError::Live(LiveError::Start {
            address: SocketAddr::from(([127, 0, 0, 1], 0)),
            message: format!("no free port: {e}"),
        })
    };
    let l = TcpListener::bind("127.0.0.1:0").map_err(fail)?;
    Ok(l.local_addr().map_err(fail)?.port())
}

/// Median, p99 and max of a sample, in the sample's unit ([`rmp_log::quantile`]: nearest rank).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Stats {
    /// Samples.
    pub count: u64,
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            return Self::default();
        }
        Self {
            count: n as u64,
            median: rmp_log::quantile::of_sorted(&v, 0.5),
            p99: rmp_log::quantile::of_sorted(&v, 0.99),
            max: v[n - 1],
        }
    }
}

/// One run of the live bench.
#[derive(Debug, Clone, Serialize)]
pub struct LivePhase {
    /// Controller.
    pub controller: String,
    /// Mode.
    pub mode: String,
    /// WebSocket clients attached.
    pub clients: usize,
    /// Cycles run (the controlled stop after the duration included).
    pub cycles: u64,
    /// Control-thread CPU time per cycle, µs, over the armed cycles up to the duration's
    /// end (the first few after arming left out).
    pub loop_cpu_us: Stats,
    /// The executor's `compute` (wall time wake-up → 0x413 written), µs, whole run.
    pub compute_median_us: f64,
    /// p99, µs.
    pub compute_p99_us: f64,
    /// Wake-up jitter p99, µs.
    pub jitter_p99_us: f64,
    /// Overruns.
    pub overruns: u64,
    /// Involuntary context switches of the control thread during the run (preemptions: each
    /// costs the cycle it hits the refill of its caches).
    pub control_thread_preemptions: u64,
    /// Log records dropped.
    pub log_dropped: u64,
    /// Safe stops.
    pub safe_stops: u64,
    /// Clients that completed the handshake.
    pub clients_connected: usize,
    /// Messages all clients received and decoded.
    pub messages_received: u64,
    /// Their payload bytes.
    pub bytes_received: u64,
    /// Undecodable messages.
    pub decode_errors: u64,
    /// Per client.
    pub per_client: Vec<ClientStats>,
}

/// Client publish → 0x413 on the bus.
#[derive(Debug, Clone, Serialize)]
pub struct LiveLatency {
    /// The run.
    pub run: LivePhase,
    /// Velocity steps published.
    pub steps_sent: u64,
    /// Steps matched to a 0x413 that reflects them.
    pub samples: u64,
    /// Steps with no such frame.
    pub unmatched: u64,
    /// Samples whose frame was not the first 0x413 written after the send: a cycle started
    /// after the send and still did not have the command (the server's hop or the loop's
    /// wake-up was late). The rest waited only for the next cycle.
    pub shown_a_frame_late: u64,
    /// Latency median, ms.
    pub median_ms: f64,
    /// p99, ms (nearest rank).
    pub p99_ms: f64,
    /// Max, ms.
    pub max_ms: f64,
    /// Target p99: one period plus 2 ms, ms.
    pub target_p99_ms: f64,
    /// p99 / target (≤ 1 meets it).
    pub ratio_to_target: f64,
}

/// The report of `rmp bench realtime --live-clients N`.
#[derive(Debug, Clone, Serialize)]
pub struct LiveReport {
    /// Robot (= wall) time of each run, s.
    pub duration_s: f64,
    /// N.
    pub clients: usize,
    /// What `loop_cpu_us` measures.
    pub loop_cpu_measure: &'static str,
    /// The run with the server on and no client.
    pub without_clients: LivePhase,
    /// The run with N subscribed clients.
    pub with_clients: LivePhase,
    /// Loop CPU median with the clients minus without, µs.
    pub loop_cpu_median_delta_us: f64,
    /// Same for the p99, µs.
    pub loop_cpu_p99_delta_us: f64,
    /// Target of the median difference, µs.
    pub target_loop_cpu_delta_us: f64,
    /// Median difference / target (≤ 1 meets it).
    pub ratio_to_target: f64,
    /// Client publish → 0x413 latency.
    pub latency: LiveLatency,
}

/// What a phase produced besides its summary.
struct PhaseRun {
    phase: LivePhase,
    steps: Vec<Step>,
    /// (write time, velocity counts) of every 0x413.
    frames: Vec<(u64, i32)>,
}

fn run_phase(
    cfg: &Config,
    duration: f64,
    clients: usize,
    publish: bool,
) -> Result<PhaseRun, RunError> {
    check_controller_mode(&cfg.run.controller, cfg.run.mode)?;
    let port = free_port()?;
    let addr = SocketAddr::from(([127, 0, 0, 1], port));
    let settings = rmp_live::LiveSettings {
        address: addr.to_string(),
        ..cfg.live.clone()
    };
    let period = cfg.executor.period_s;
    // Every cycle of the duration, its controlled stop and margin; beyond it samples are
    // counted as dropped, never stored by allocating.
    let capacity = (duration / period).ceil() as usize + 2000;
    let cpu = Samples::new(capacity);
    let cpu_n = Arc::new(AtomicU64::new(0));
    let tx = Samples::new(capacity);
    let tx_n = Arc::new(AtomicU64::new(0));
    let path = std::env::temp_dir().join(format!(
        "rmp-bench-live-{}-{clients}-{publish}.mcap",
        std::process::id()
    ));
    let opts = RunOptions {
        bus: BusChoice::Sim,
        realtime: true,
        log_path: Some(path.clone()),
        overwrite_log: true,
        progress: false,
        signals: false,
        duration_s: Some(duration),
        live: Some(settings),
        wait_for_robot: false,
    };
    let stop = Arc::new(AtomicBool::new(false));
    // The publisher stops half a second before the duration ends (the controlled stop's ramp
    // would otherwise look like a step down).
    let end = Instant::now() + Duration::from_secs_f64((duration - 0.5).max(0.0));
    let mut threads = Vec::with_capacity(clients);
    for i in 0..clients {
        let plan = (publish && i == 0).then_some(Publish { end });
        match spawn_client(addr, Arc::clone(&stop), plan, i) {
            Ok(t) => threads.push(t),
            Err(e) => {
                stop.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
    }
    let bus = StampBus {
        inner: SimBus::new(build_sim(cfg)?),
        samples: Arc::clone(&tx),
        count: Arc::clone(&tx_n),
        n: 0,
    };
    let clock = CpuClock {
        inner: MonotonicClock::with_spin(cfg.executor.spin_us * 1000),
        samples: Arc::clone(&cpu),
        count: Arc::clone(&cpu_n),
        n: 0,
        woke_cpu_ns: None,
    };
    let preempted0 = involuntary_switches();
    let out = drive(bus, clock, cfg, &opts, "realtime");
    let preemptions = involuntary_switches().saturating_sub(preempted0);
    stop.store(true, Ordering::Relaxed);
    let results: Vec<ClientResult> = threads
        .into_iter()
        .map(|t| {
            t.join().unwrap_or_else(|_| ClientResult {
                stats: ClientStats {
                    error: Some("client thread panicked".into()),
                    ..ClientStats::default()
                },
                steps: Vec::new(),
            })
        })
        .collect();
    let _ = std::fs::remove_file(&path);
    let out = out?;
    let r = &out.report;
    let armed_cycle = r
        .armed_at_s
        .map_or(u64::MAX, |s| (s / period).round() as u64);
    let end_cycle = (duration / period).round() as u64;
    let n = usize::try_from(cpu_n.load(Ordering::Relaxed)).unwrap_or(usize::MAX);
    let loop_cpu: Vec<f64> = cpu
        .take(n)
        .into_iter()
        .enumerate()
        .filter(|(k, _)| {
            let k = *k as u64;
            k >= armed_cycle.saturating_add(SETTLE_CYCLES) && k < end_cycle
        })
        .map(|(_, (ns, _))| ns as f64 * 1e-3)
        .collect();
    let tn = usize::try_from(tx_n.load(Ordering::Relaxed)).unwrap_or(usize::MAX);
    let frames = tx.take(tn);
    let mut steps = Vec::new();
    let mut per_client = Vec::new();
    for c in results {
        steps.extend(c.steps);
        per_client.push(c.stats);
    }
    let t = &r.timing;
    let phase = LivePhase {
        controller: cfg.run.controller.clone(),
        mode: cfg.run.mode.as_str().into(),
        clients,
        cycles: t.cycles,
        loop_cpu_us: Stats::of(loop_cpu),
        compute_median_us: t.compute.median_s * 1e6,
        compute_p99_us: t.compute.p99_s * 1e6,
        jitter_p99_us: t.wake_jitter.p99_s * 1e6,
        overruns: t.overruns,
        control_thread_preemptions: preemptions,
        log_dropped: out.log.as_ref().map_or(0, |(_, s)| s.dropped),
        safe_stops: r.counters.safe_stops,
        clients_connected: per_client.iter().filter(|c| c.connected).count(),
        messages_received: per_client.iter().map(|c| c.messages).sum(),
        bytes_received: per_client.iter().map(|c| c.bytes).sum(),
        decode_errors: per_client.iter().map(|c| c.decode_errors).sum(),
        per_client,
    };
    Ok(PhaseRun {
        phase,
        steps,
        frames,
    })
}

/// A step matched to its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Matched {
    /// Send → frame written, ms.
    latency_ms: f64,
    /// 0x413 frames written between the send and that frame (0: the very next one showed it;
    /// more: the command reached the loop only after a cycle that had not started yet when it
    /// was sent — the server's hop, or a late wake-up).
    frames_between: usize,
}

/// Each step matched to the first 0x413 written after it whose velocity moved from the frame
/// before it in the step's direction (steps alternate, so a ramp still under way from the
/// previous step moves the other way), looked for up to the next step in the same direction.
/// Returns the matches and the count of steps without one.
fn match_steps(steps: &[Step], frames: &[(u64, i32)]) -> (Vec<Matched>, u64) {
    let mut matched = Vec::new();
    let mut unmatched = 0;
    for (i, s) in steps.iter().enumerate() {
        let after = frames.partition_point(|&(t, _)| t <= s.sent_ns);
        let first = after.max(1);
        let until = steps.get(i + 2).map_or(u64::MAX, |n| n.sent_ns);
        let hit = frames
            .windows(2)
            .enumerate()
            .skip(first - 1)
            .take_while(|(_, w)| w[1].0 < until)
            .find(|(_, w)| {
                if s.up {
                    w[1].1 > w[0].1
                } else {
                    w[1].1 < w[0].1
                }
            });
        match hit {
            Some((j, w)) => matched.push(Matched {
                latency_ms: (w[1].0 - s.sent_ns) as f64 * 1e-6,
                frames_between: j + 1 - after,
            }),
            None => unmatched += 1,
        }
    }
    (matched, unmatched)
}

/// Runs the three phases: `cfg` for the CPU runs, `latency_cfg` (external, balance) for the
/// latency run.
pub fn live_bench(
    cfg: &Config,
    latency_cfg: &Config,
    duration: f64,
    clients: usize,
) -> Result<LiveReport, RunError> {
    let without = run_phase(cfg, duration, 0, false)?.phase;
    let with = run_phase(cfg, duration, clients, false)?.phase;
    let lat = run_phase(latency_cfg, duration, clients, true)?;
    let (matched, unmatched) = match_steps(&lat.steps, &lat.frames);
    let l = Stats::of(matched.iter().map(|m| m.latency_ms).collect());
    let late = matched.iter().filter(|m| m.frames_between > 0).count() as u64;
    let target_p99_ms = latency_cfg.executor.period_s * 1e3 + TARGET_LATENCY_MARGIN_MS;
    let median_delta = with.loop_cpu_us.median - without.loop_cpu_us.median;
    Ok(LiveReport {
        duration_s: duration,
        clients,
        loop_cpu_measure: "control-thread CPU time (CLOCK_THREAD_CPUTIME_ID) from each wake-up \
                           to the next wait: the whole cycle, sleep and busy-wait excluded",
        loop_cpu_median_delta_us: median_delta,
        loop_cpu_p99_delta_us: with.loop_cpu_us.p99 - without.loop_cpu_us.p99,
        target_loop_cpu_delta_us: TARGET_CPU_DELTA_US,
        ratio_to_target: median_delta / TARGET_CPU_DELTA_US,
        without_clients: without,
        with_clients: with,
        latency: LiveLatency {
            steps_sent: lat.steps.len() as u64,
            samples: l.count,
            unmatched,
            shown_a_frame_late: late,
            median_ms: l.median,
            p99_ms: l.p99,
            max_ms: l.max,
            target_p99_ms,
            ratio_to_target: l.p99 / target_p99_ms,
            run: lat.phase,
        },
    })
}

impl LiveReport {
    /// The text form.
    pub fn text(&self) -> String {
        let mut s = String::new();
        for p in [&self.without_clients, &self.with_clients, &self.latency.run] {
            s.push_str(&format!(
                "{} ({}), {} clients ({} connected, {} messages decoded, {:.1} MB, {} errors): {} cycles; loop CPU per cycle median {:.2} µs, p99 {:.2} µs, max {:.1} µs ({} cycles); compute (wall) median {:.0} µs, p99 {:.0} µs; jitter p99 {:.0} µs; overruns {}; control thread preempted {} times; log drops {}\n",
                p.controller,
                p.mode,
                p.clients,
                p.clients_connected,
                p.messages_received,
                p.bytes_received as f64 / 1e6,
                p.decode_errors,
                p.cycles,
                p.loop_cpu_us.median,
                p.loop_cpu_us.p99,
                p.loop_cpu_us.max,
                p.loop_cpu_us.count,
                p.compute_median_us,
                p.compute_p99_us,
                p.jitter_p99_us,
                p.overruns,
                p.control_thread_preemptions,
                p.log_dropped
            ));
        }
        s.push_str(&format!(
            "loop CPU with {} clients: median {:+.2} µs, p99 {:+.2} µs (target ≤ +{:.0} µs, ratio {:.2})\n",
            self.clients,
            self.loop_cpu_median_delta_us,
            self.loop_cpu_p99_delta_us,
            self.target_loop_cpu_delta_us,
            self.ratio_to_target
        ));
        let l = &self.latency;
        s.push_str(&format!(
            "client publish → 0x413 on the bus: {} of {} steps ({} unmatched, {} shown a frame late), median {:.2} ms, p99 {:.2} ms (target ≤ {:.0} ms, ratio {:.2}), max {:.2} ms\n",
            l.samples,
            l.steps_sent,
            l.unmatched,
            l.shown_a_frame_late,
            l.median_ms,
            l.p99_ms,
            l.target_p99_ms,
            l.ratio_to_target,
            l.max_ms
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_matched_to_the_first_frame_moving_its_way() {
        // (write ns, counts): a down-ramp still under way when the up step is sent at 25.
        let frames = [(10, 100), (20, 90), (30, 80), (40, 85), (50, 95)];
        let steps = [Step {
            sent_ns: 25,
            up: true,
        }];
        let (lat, unmatched) = match_steps(&steps, &frames);
        // 30 continues the old ramp (80 < 90); 40 turns up (85 > 80): the step's frame, one
        // frame after the first written after the send.
        assert_eq!(unmatched, 0);
        assert_eq!(
            lat,
            vec![Matched {
                latency_ms: (40 - 25) as f64 * 1e-6,
                frames_between: 1
            }]
        );
    }

    #[test]
    fn a_step_with_no_reflecting_frame_before_the_next_same_way_step_is_unmatched() {
        let frames = [(10, 100), (20, 100), (30, 100), (40, 120)];
        let steps = [
            Step {
                sent_ns: 15,
                up: true,
            },
            Step {
                sent_ns: 22,
                up: false,
            },
            Step {
                sent_ns: 35,
                up: true,
            },
        ];
        let (lat, unmatched) = match_steps(&steps, &frames);
        // Step 0 looks only before step 2 (35): no frame above 100 there. Step 1: nothing
        // below 100. Step 2: the frame at 40, the first after it.
        assert_eq!(unmatched, 2);
        assert_eq!(
            lat,
            vec![Matched {
                latency_ms: (40 - 35) as f64 * 1e-6,
                frames_between: 0
            }]
        );
    }

    #[test]
    fn stats_are_nearest_rank() {
        // np.quantile(np.arange(1.0, 201.0), [0.5, 0.99], method="inverted_cdf") == [100, 198]
        let s = Stats::of((1..=200).map(f64::from).collect());
        assert_eq!(
            (s.count, s.median, s.p99, s.max),
            (200, 100.0, 198.0, 200.0)
        );
        assert_eq!(Stats::of(Vec::new()).count, 0);
    }
}
