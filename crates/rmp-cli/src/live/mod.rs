//! The live view: `rmp run --live [ADDR]`, a Foxglove WebSocket server (Foxglove's own SDK,
//! the `foxglove` crate, subprotocol `foxglove.sdk.v1`) that shows the run as it happens and
//! takes commands from its clients.
//!
//! ```text
//!  control loop ─LogSender─┬─▶ log ring ──▶ "rmp-log" ──▶ run.mcap
//!   (one JSON encoding)    └─▶ LiveTap ring ──▶ "rmp-live" feed ──▶ foxglove channels ──▶ clients
//!                                                (CAN batches, /tf, /scene)   (tokio "rmp-live-ws"
//!                                                                              threads; bounded
//!  clients ─/cmd_vel, /goal_pose, /rmp/stop, /rmp/rearm─▶ ClientTraffic ─▶ Inbox ─▶ loop
//!           (malformed: counted, refused, reported on /events)
//! ```
//!
//! - Channels: every channel of the MCAP log, same topics, schema names and schemas, the same
//!   message bytes and log times (ns since the run's start), plus `/tf` and `/scene`
//!   ([`crate::log::tf`]), which the log has too — a layout made on a log works live.
//! - The loop hands records to the server as it hands them to the log writer: the entry bytes
//!   it encoded once go into a second lock-free ring ([`crate::log::LiveTap`]); a full ring
//!   drops and counts. Encoding for the wire, sockets and per-client queues (the SDK's
//!   `message_backlog_size`: a slow client loses its oldest messages) live on the server's
//!   threads.
//! - Client publish (`clientPublish`, JSON): `/cmd_vel` as `geometry_msgs/Twist` (`linear.x`,
//!   `angular.z`), `/goal_pose` as `geometry_msgs/PoseStamped` (frame `odom`); services
//!   `/rmp/stop` and `/rmp/rearm`; read-only parameters (controller, mode, platform, limits).
//!   See [`client`].
//! - Security: the default address is 127.0.0.1; any other prints a warning. Malformed
//!   traffic is counted per kind and reported on `/events` by the loop (a [`crate::inbox`]
//!   notice); nothing a client sends can panic the server or reach the loop other than as an
//!   inbox entry.

mod client;
mod feed;
mod sdk_events;
mod settings;

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

pub use client::{ClientTraffic, RejectionCounters};
pub use settings::LiveSettings;

use crate::inbox::CommandSender;
use crate::log::LiveTap;
use crate::log::tf::RobotGeometry;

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
    /// Returns the server and the tap the loop's log sender feeds.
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
        let context = foxglove::Context::new();
        let channels = feed::Channels::advertise(&context, info.simulated);
        let traffic_handler = ClientTraffic::new(settings, commands.clone(), Arc::clone(&traffic));
        let server = client::build_server(
            &context,
            settings,
            &info,
            Arc::new(traffic_handler),
            &commands,
        )
        .bind(address.ip().to_string(), address.port())
        .tokio_runtime(runtime.handle());
        let handle = runtime
            .block_on(server.start())
            .map_err(|e| LiveError::Start {
                address,
                message: e.to_string(),
            })?;
        let bound = SocketAddr::new(address.ip(), handle.port());
        let url = format!("ws://{bound}");
        let (tap, reader) = LiveTap::new(settings.tap_bytes);
        let stop = Arc::new(AtomicBool::new(false));
        let feed = feed::Feed::new(
            context,
            channels,
            reader,
            geometry,
            commands,
            Arc::clone(&traffic),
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

    /// Stops the feed (after it forwarded what the loop queued) and the server.
    pub fn stop(mut self) {
        self.shutdown();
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
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}
