//! The live view: `rmp run --live [ADDR]`, a Foxglove WebSocket server (Foxglove's own SDK,
//! the `foxglove` crate, subprotocol `foxglove.sdk.v1`) that shows the run as it happens and
//! takes commands from its clients.
//!
//! ```text
//!  control loop ─LogSender─▶ record ring ─▶ publisher ─┬─▶ MCAP sink ──▶ run.mcap
//!   (typed records)                                    └─▶ LiveTap ring ──▶ "rmp-live" feed ──▶ foxglove channels ──▶ SDK server
//!                                                (CAN batches, /tf,      (tokio "rmp-live-ws"  (internal
//!                                                 /scene, /diagnostics)   threads)            127.a.b.c)
//!                                                                                                │
//!  clients ◀──────────────── guard on ADDR (Origin/Host, caps, timeouts, frame limits) ◀────────┘
//!  clients ─/cmd_vel, /goal_pose, /rmp/stop, /rmp/rearm─▶ guard ─▶ SDK ─▶ ClientTraffic ─▶ Inbox ─▶ loop
//!           (malformed or refused: counted, reported on /events)
//! ```
//!
//! - Channels: every channel of the MCAP log, same topics, schema names and schemas, the same
//!   message bytes and log times (ns since the run's start), plus `/tf` and `/scene`
//!   ([`rmp_log::tf`]), which the log has too — a layout made on a log works live.
//! - The server is one of the publisher's sinks ([`rmp_log::LiveTap`]): on the publisher
//!   thread it encodes each typed record's JSON (the bytes the log writes) into its own
//!   lock-free ring; a full ring drops and counts. Encoding for the wire, sockets and per-client queues (the SDK's
//!   `message_backlog_size`: a slow client loses its oldest messages) live on the server's
//!   threads.
//! - Client publish (`clientPublish`, JSON): `/cmd_vel` as `geometry_msgs/Twist` (`linear.x`,
//!   `angular.z`), `/goal_pose` as `geometry_msgs/PoseStamped` (frame `odom`); services
//!   `/rmp/stop` and `/rmp/rearm`; read-only parameters (controller, mode, platform, limits).
//!   See the `client` module.
//! - Security: the default address is 127.0.0.1; any other prints a warning. The [`guard`]
//!   listens there and relays what it admits to the SDK on an internal loopback address: web
//!   origins other than loopback and `allowed_origins` are refused, as are foreign `Host`
//!   names, connections beyond `max_connections`, requests slower than
//!   `handshake_timeout_s`, frames beyond `max_frame_bytes` and clients that stop reading.
//!   Malformed traffic and refusals are counted per kind and reported on `/events` by the
//!   loop (a [`rmp_runtime::inbox`] notice); the server's health is on `/diagnostics` and in the
//!   run's summary ([`health`]); nothing a client sends can panic the server or reach the
//!   loop other than as an inbox entry.

#![warn(missing_docs)]

mod client;
pub mod episodes;
mod feed;
pub mod frames;
pub mod guard;
pub mod health;
mod sdk_events;
mod settings;

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

pub use client::{ClientTraffic, RejectionCounters};
pub use health::HealthReport;
pub use settings::LiveSettings;

use rmp_log::LiveTap;
use rmp_log::tf::RobotGeometry;
use rmp_runtime::inbox::CommandSender;

/// Why the live server could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address is not `host:port` with a numeric host.
    #[error("--live: '{address}' is not an IP address and port (e.g. 127.0.0.1:8765): {reason}")]
    Address {
        /// The text given.
        address: String,
        /// What is wrong.
        reason: String,
    },
    /// The server did not start (address in use, permission).
    #[error("live server on {address}: {message}")]
    Start {
        /// The address.
        address: SocketAddr,
        /// The SDK's error.
        message: String,
    },
    /// A thread could not be started.
    #[error("live server: cannot start its threads: {0}")]
    Thread(std::io::Error),
}

/// What the server publishes as read-only parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// Controller name.
    pub controller: String,
    /// Drive mode.
    pub mode: String,
    /// Platform profile name.
    pub platform: String,
    /// The safety filter's limits.
    pub limits: rmp_control::CommandLimits,
    /// The simulated robot (true) or a real bus.
    pub simulated: bool,
}

/// Parses `host:port` (IPv4 or bracketed IPv6).
pub fn parse_address(text: &str) -> Result<SocketAddr, LiveError> {
    text.trim()
        .parse::<SocketAddr>()
        .map_err(|e| LiveError::Address {
            address: text.to_string(),
            reason: e.to_string(),
        })
}

/// The warning printed for an address that is not loopback (None for loopback).
pub fn exposure_warning(addr: &SocketAddr) -> Option<String> {
    let loopback = match addr.ip() {
        IpAddr::V4(ip) => ip.is_loopback(),
        IpAddr::V6(ip) => ip.is_loopback(),
    };
    (!loopback).then(|| {
        format!(
            "rmp run: WARNING: the live server listens on {addr}, not on the loopback interface: \
             anyone who can reach that network can watch the robot, drive it (/cmd_vel, \
             /goal_pose) and stop or re-arm it. There is no authentication."
        )
    })
}

/// A running live server. Dropping it (or [`LiveServer::stop`]) shuts it down.
pub struct LiveServer {
    address: SocketAddr,
    url: String,
    stop: Arc<AtomicBool>,
    feed: Option<JoinHandle<()>>,
    server: Option<foxglove::WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    traffic: Arc<RejectionCounters>,
    health: Arc<health::Health>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("address", &self.address)
            .finish()
    }
}

impl LiveServer {
    /// Starts the server on `settings.address` (port 0: any free port) and its feed thread.
    /// Returns the server and its sink, to attach to the loop's log sender
    /// ([`rmp_log::LogSender::attach_sink`], or [`rmp_log::LogSender::detached`]).
    pub fn start(
        settings: &LiveSettings,
        info: RunInfo,
        geometry: RobotGeometry,
        commands: CommandSender,
    ) -> Result<(Self, LiveTap), LiveError> {
        let address = parse_address(&settings.address)?;
        let traffic = Arc::new(RejectionCounters::default());
        sdk_events::install(Arc::clone(&traffic));
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(settings.server_threads.max(1))
            .thread_name("rmp-live-ws")
            .enable_all()
            .build()
            .map_err(LiveError::Thread)?;
        // The guard's listener first: its address is the one the user gave.
        let listener = std::net::TcpListener::bind(address)
            .and_then(|l| l.set_nonblocking(true).map(|()| l))
            .map_err(|e| LiveError::Start {
                address,
                message: e.to_string(),
            })?;
        let bound = listener.local_addr().map_err(|e| LiveError::Start {
            address,
            message: e.to_string(),
        })?;
        let context = foxglove::Context::new();
        let channels = feed::Channels::advertise(&context, info.simulated);
        let traffic_handler = Arc::new(ClientTraffic::new(
            settings,
            commands.clone(),
            Arc::clone(&traffic),
        ));
        let (handle, upstream) = start_sdk(&runtime, |ip| {
            client::build_server(
                &context,
                settings,
                &info,
                Arc::clone(&traffic_handler),
                &commands,
            )
            .bind(ip.to_string(), 0)
            .tokio_runtime(runtime.handle())
        })
        .map_err(|message| LiveError::Start { address, message })?;
        let health = Arc::new(health::Health::default());
        let shared = Arc::new(guard::Shared::new(
            settings,
            bound.port(),
            upstream,
            Arc::clone(&health),
            Arc::clone(&traffic),
        ));
        {
            let _enter = runtime.enter();
            let listener =
                tokio::net::TcpListener::from_std(listener).map_err(|e| LiveError::Start {
                    address,
                    message: e.to_string(),
                })?;
            runtime.spawn(guard::run(listener, shared));
            runtime.spawn(flush_episodes());
        }
        let url = format!("ws://{bound}");
        let (tap, reader) = LiveTap::new(settings.tap_bytes);
        let tap = tap.with_geometry(geometry);
        let stop = Arc::new(AtomicBool::new(false));
        let feed = feed::Feed::new(
            context,
            channels,
            reader,
            commands,
            Arc::clone(&traffic),
            Arc::clone(&health),
        );
        let stop_feed = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("rmp-live".into())
            .spawn(move || feed.run(&stop_feed))
            .map_err(LiveError::Thread)?;
        Ok((
            Self {
                address: bound,
                url,
                stop,
                feed: Some(thread),
                server: Some(handle),
                runtime: Some(runtime),
                traffic,
                health,
            },
            tap,
        ))
    }

    /// The address it listens on (the real port when 0 was asked for).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// `ws://host:port`, what to open in Foxglove.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Malformed client traffic refused so far, per kind.
    pub fn rejections(&self) -> &RejectionCounters {
        &self.traffic
    }

    /// The server's health now: connections, refusals per cause, accept errors.
    pub fn health(&self) -> HealthReport {
        self.health.report(&self.traffic)
    }

    /// Stops the feed (after it forwarded what the loop queued) and the server; the health
    /// at the end.
    pub fn stop(mut self) -> HealthReport {
        self.shutdown();
        self.health()
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.feed.take() {
            let _ = t.join();
        }
        if let Some(s) = self.server.take() {
            s.stop().detach_all();
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_millis(500));
        }
        episodes::global().flush(std::time::Instant::now(), true);
    }
}

/// A random address of 127.0.0.0/8 (not 127.0.0.1, not .0 or .255 in the last byte): where
/// the SDK listens behind the guard, hard for a web page to guess with its random port.
fn internal_ip() -> Ipv4Addr {
    use std::hash::BuildHasher;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let r = std::collections::hash_map::RandomState::new().hash_one((nanos, std::process::id()));
    let b = r.to_le_bytes();
    Ipv4Addr::new(127, 1 + b[0] % 254, b[1], 1 + b[2] % 254)
}

/// Starts the SDK's server (built by `build` for an IP) on a random internal loopback
/// address, or 127.0.0.1 if that cannot be bound; the handle and the address.
fn start_sdk(
    runtime: &tokio::runtime::Runtime,
    build: impl Fn(Ipv4Addr) -> foxglove::WebSocketServer,
) -> Result<(foxglove::WebSocketServerHandle, SocketAddr), String> {
    let first = internal_ip();
    match runtime.block_on(build(first).start()) {
        Ok(h) => {
            let port = h.port();
            Ok((h, SocketAddr::new(first.into(), port)))
        }
        Err(_) => {
            let h = runtime
                .block_on(build(Ipv4Addr::LOCALHOST).start())
                .map_err(|e| format!("internal server: {e}"))?;
            let port = h.port();
            Ok((h, SocketAddr::new(Ipv4Addr::LOCALHOST.into(), port)))
        }
    }
}

/// Ends quiet log episodes ([`episodes`]) twice a second.
async fn flush_episodes() {
    let mut tick = tokio::time::interval(episodes::QUIET / 2);
    loop {
        tick.tick().await;
        episodes::global().flush(std::time::Instant::now(), false);
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}
