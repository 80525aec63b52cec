//! The bridge's DDS participant and its thread ("rmp-ros2").
//!
//! Start-up (on the caller's thread, so a failure is a start-up error): the participant
//! (RustDDS, `[ros2] only_networks`), the node, every topic, publisher, subscription and
//! service. Then one thread owns them all and, every 2 ms or at once when a subscription or a
//! service has data (a mio poll on their readers):
//!
//! - takes `/cmd_vel`, `/goal_pose` (the newest of each batch; every sample is checked) and
//!   the service requests, and queues them in the inbox (origin `ros2`, stamped when taken);
//! - reads the loop's typed records from its ring ([`Ros2Sink`]) and publishes
//!   `/odom` + `/tf` (odom → base and base → each wheel) per pose, `/joint_states` + `/imu`
//!   per status set (`/robot_description` once, at start), the batteries and
//!   `/diagnostics` every `diagnostics_period_s` and on a change;
//! - reports refused input and DDS write failures to the loop (inbox notices → `/events`
//!   `ros2-rejected`), never anything that stops the robot.

use std::net::IpAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds;
use ros2_client::dds::{Context, Node, Publisher, Server, Subscription};
use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, ServiceTypeName};
use rustdds::mio1::{Events, Interest, Poll, Token};

use super::convert::{
    self, Battery, CommandOptions, DiagnosticsInput, Frames, OdomError, Resolution, SupervisorState,
};
use super::msg::builtin_interfaces::Time;
use super::msg::diagnostic_msgs::DiagnosticArray;
use super::msg::geometry_msgs::{PoseStamped, Twist, TwistStamped};
use super::msg::nav_msgs::Odometry;
use super::msg::sensor_msgs::{BatteryState, Imu, JointState};
use super::msg::std_msgs::StringMsg;
use super::msg::std_srvs::{TriggerRequest, TriggerResponse};
use super::msg::tf2_msgs::TFMessage;
use super::params::{Effect, ParamServices, Params};
use super::sink::{RecordReader, Ros2Sink, record_ring};
use super::{Qos, Ros2Settings, ServiceMapping, ServiceSpec, TopicSpec};
use rmp_log::{CommandRecord, EventKind, EventRecord, LogRecord, PoseRecord, StatusRecord};
use rmp_runtime::clock::monotonic_now_ns;
use rmp_runtime::inbox::{Command, CommandSender, Origin, Rejection, SendError, Setting};
use rmp_runtime::rate::TokenBucket;

/// Longest wait for DDS input or loop records.
const POLL_PERIOD: Duration = Duration::from_millis(2);
/// How often refusals and DDS failures are reported to the loop.
const REPORT_INTERVAL: Duration = Duration::from_millis(100);
/// Period of the battery messages.
const BATTERY_PERIOD: Duration = Duration::from_secs(1);
/// How often the discovered readers are looked through until `/odom` has one.
const DISCOVERY_CHECK: Duration = Duration::from_millis(10);

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    /// A setting the bridge cannot use.
    #[error("ros2: {0}")]
    Settings(String),
    /// The DDS participant, node, a topic, a reader or a writer could not be created.
    #[error("ros2: cannot create the DDS {what} (domain {domain}): {message}")]
    Dds {
        /// What was being created.
        what: String,
        /// The DDS domain.
        domain: u16,
        /// The middleware's error.
        message: String,
    },
    /// The thread could not be started.
    #[error("ros2: cannot start the bridge thread: {0}")]
    Thread(std::io::Error),
}

/// What the bridge needs to know about the run.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeInfo {
    /// The platform's scale table (the measurement resolution behind the covariances).
    pub resolution: Resolution,
    /// Wheel radius, m (wheel angles of `/joint_states`).
    pub wheel_radius_m: f64,
    /// `hardware_id` of the diagnostics (e.g. `segway-rmp100 sim`).
    pub hardware_id: String,
    /// How long the loop holds a velocity command, s (the `external` controller's
    /// `motor_timeout_s`): a stamped `/cmd_vel` older than this is refused as stale.
    pub command_timeout_s: f64,
    /// Half the track `L`, m (the wheel transforms of `/tf`).
    pub half_track_m: f64,
    /// The URDF published once on `/robot_description` (`rmp urdf`).
    pub robot_description: String,
    /// What the ROS 2 parameters show besides `[ros2]` (the limits in force,
    /// `[controller.external]`).
    pub parameters: super::params::ParamInfo,
}

/// The run's start on both clocks, set by [`Ros2Bridge::mark_run_start`] just before the loop
/// starts: record times (ns since the start) become ROS stamps (wall clock) and command
/// write times (`CLOCK_MONOTONIC`).
#[derive(Debug, Default)]
struct RunStart {
    monotonic_ns: AtomicU64,
    wall_ns: AtomicU64,
}

/// Latency from taking a `/cmd_vel` off DDS to the first 0x413 written after it (the
/// loop's command record), and the discovery time, measured by the bridge.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BridgeStats {
    /// `/cmd_vel` → 0x413 latencies, µs, sorted.
    pub cmd_latency_us: Vec<u64>,
    /// From the participant's creation to the first matched `/odom` reader, ms.
    pub first_odom_reader_ms: Option<f64>,
    /// Messages published.
    pub published: u64,
    /// Commands queued.
    pub commands: u64,
    /// Input refused (malformed, out of range, stale, inbox full).
    pub rejected: u64,
    /// Of those, stamped `/cmd_vel` refused as older than the command timeout.
    pub stale: u64,
    /// DDS writes or reads that failed.
    pub dds_errors: u64,
    /// Loop records lost on the way: dropped because the bridge's record ring was full.
    pub records_dropped: u64,
}

impl BridgeStats {
    /// The `q` quantile (0..=1) of the latencies, ms.
    pub fn latency_ms(&self, q: f64) -> Option<f64> {
        let n = self.cmd_latency_us.len();
        if n == 0 {
            return None;
        }
        let i = ((q * (n - 1) as f64).round() as usize).min(n - 1);
        Some(self.cmd_latency_us[i] as f64 / 1e3)
    }

    /// One line for the end of a run.
    pub fn summary(&self) -> String {
        let lat = match (
            self.latency_ms(0.5),
            self.latency_ms(0.99),
            self.latency_ms(1.0),
        ) {
            (Some(m), Some(p), Some(x)) => format!(
                "/cmd_vel → 0x413 median {m:.2} ms, p99 {p:.2} ms, max {x:.2} ms ({} commands)",
                self.cmd_latency_us.len()
            ),
            _ => "no /cmd_vel".to_string(),
        };
        let disc = self
            .first_odom_reader_ms
            .map_or("no /odom subscriber".to_string(), |ms| {
                format!("first /odom subscriber after {ms:.0} ms")
            });
        format!(
            "{lat}; {disc}; {} published, {} commands, {} refused ({} stale), {} DDS errors, {} \
             records lost",
            self.published,
            self.commands,
            self.rejected,
            self.stale,
            self.dds_errors,
            self.records_dropped
        )
    }
}

/// Most latency samples kept (8 MB; 2.8 h of 100 Hz `/cmd_vel`).
const MAX_LATENCY_SAMPLES: usize = 1 << 20;

/// A running bridge. [`Ros2Bridge::stop`] ends it and returns its measurements.
pub struct Ros2Bridge {
    stop: Arc<AtomicBool>,
    start: Arc<RunStart>,
    thread: Option<JoinHandle<BridgeStats>>,
    domain: u16,
    names: String,
}

impl std::fmt::Debug for Ros2Bridge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Bridge")
            .field("domain", &self.domain)
            .finish()
    }
}

fn qos_profile(q: Qos) -> QosProfile {
    let (reliable, depth) = q.reliable_depth();
    let durability = if q.transient_local() {
        Durability::TransientLocal
    } else {
        Durability::Volatile
    };
    let p = QosProfile::subscription_default()
        .durability(durability)
        .history(History::KeepLast {
            depth: depth as usize,
        });
    if reliable {
        p.reliability_reliable(WhenFull::Fail)
    } else {
        p.reliability_best_effort()
    }
}

/// The absolute ROS name of `relative` under `namespace`, as ros2-client's `Name`.
fn absolute_name(namespace: &str, relative: &str) -> Result<Name, String> {
    let abs = super::resolve(namespace, relative);
    let (prefix, base) = abs.rsplit_once('/').unwrap_or(("", abs.as_str()));
    let prefix = if prefix.is_empty() { "/" } else { prefix };
    Name::new(prefix, base).map_err(|e| format!("'{abs}' is not a ROS name: {e}"))
}

/// The `/cmd_vel` subscription, of the type `[ros2] cmd_vel_stamped` chose.
enum CmdVel {
    Plain(Subscription<Twist>),
    Stamped(Subscription<TwistStamped>),
}

struct Endpoints {
    /// Kept alive: dropping the node removes it from the ROS graph.
    _node: Node,
    cmd_vel: CmdVel,
    goal_pose: Subscription<PoseStamped>,
    odom: Publisher<Odometry>,
    tf: Option<Publisher<TFMessage>>,
    joint_states: Publisher<JointState>,
    imu: Publisher<Imu>,
    battery_base: Publisher<BatteryState>,
    battery_ui: Publisher<BatteryState>,
    diagnostics: Publisher<DiagnosticArray>,
    /// Kept alive: it holds the latched URDF for subscribers that join later.
    robot_description: Publisher<StringMsg>,
    stop: Server<TriggerRequest, TriggerResponse>,
    rearm: Server<TriggerRequest, TriggerResponse>,
    reset_odometry: Server<TriggerRequest, TriggerResponse>,
    params: ParamServices,
    context: Context,
}

fn create(settings: &Ros2Settings, domain: u16) -> Result<Endpoints, Ros2Error> {
    let dds = |what: &str, message: String| Ros2Error::Dds {
        what: what.to_string(),
        domain,
        message,
    };
    let local = local_interfaces();
    let mut addrs = Vec::new();
    for a in &settings.only_networks {
        let ip: IpAddr = a.parse().map_err(|_| {
            Ros2Error::Settings(format!("only_networks: '{a}' is not an IP address"))
        })?;
        if !local.iter().any(|i| i.1 == ip) {
            let have: Vec<String> = local
                .iter()
                .map(|(n, ip, _)| format!("{ip} ({n})"))
                .collect();
            return Err(Ros2Error::Settings(format!(
                "only_networks: {ip} is not an address of this machine's interfaces (they have: {})",
                if have.is_empty() {
                    "none".to_string()
                } else {
                    have.join(", ")
                }
            )));
        }
        addrs.push(ip);
    }
    if !local.iter().any(|i| i.2) {
        eprintln!(
            "rmp run: ros2: WARNING: no network interface is up (not even lo): no DDS peer can \
             reach the node"
        );
    }
    let mut builder = rustdds::DomainParticipantBuilder::new(domain);
    if !addrs.is_empty() {
        builder = builder.with_only_networks(addrs);
    }
    let participant = builder
        .build()
        .map_err(|e| dds("participant", format!("{e:?}")))?;
    let context =
        Context::from_domain_participant(participant).map_err(|e| dds("context", e.to_string()))?;
    let namespace = settings.ros_namespace();
    let node_name = NodeName::new(&namespace, &settings.node_name)
        .map_err(|e| Ros2Error::Settings(format!("node name: {e}")))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| dds("node", e.to_string()))?;
    let ns = namespace.as_str();
    let topic = |node: &Node, t: &TopicSpec| {
        let name = absolute_name(ns, t.name).map_err(Ros2Error::Settings)?;
        node.create_topic(
            &name,
            MessageTypeName::new(t.package, t.type_name),
            &qos_profile(t.qos),
        )
        .map_err(|e| dds(&format!("topic {}", t.name), e.to_string()))
    };
    macro_rules! publisher {
        ($spec:expr) => {{
            let t = topic(&node, &$spec)?;
            node.create_publisher(&t, None)
                .map_err(|e| dds(&format!("writer {}", $spec.name), e.to_string()))?
        }};
    }
    macro_rules! subscription {
        ($spec:expr) => {{
            let t = topic(&node, &$spec)?;
            node.create_subscription(&t, None)
                .map_err(|e| dds(&format!("reader {}", $spec.name), e.to_string()))?
        }};
    }
    let mapping = match settings.service_mapping {
        ServiceMapping::Enhanced => ros2_client::ServiceMapping::Enhanced,
        ServiceMapping::Cyclone => ros2_client::ServiceMapping::Cyclone,
    };
    let server = |node: &mut Node, s: &ServiceSpec| {
        let name = absolute_name(ns, &format!("{}/{}", settings.node_name, s.name))
            .map_err(Ros2Error::Settings)?;
        let q = qos_profile(Qos::Reliable);
        node.create_server::<TriggerRequest, TriggerResponse>(
            mapping,
            &name,
            &ServiceTypeName::new(s.package, s.type_name),
            q.clone(),
            q,
        )
        .map_err(|e| dds(&format!("service {}", s.name), e.to_string()))
    };
    let stop = server(&mut node, &super::STOP)?;
    let rearm = server(&mut node, &super::REARM)?;
    let reset_odometry = server(&mut node, &super::RESET_ODOMETRY)?;
    let fq_node = super::service_name(ns, &settings.node_name, "")
        .trim_end_matches('/')
        .to_string();
    let params = ParamServices::create(
        &mut node,
        mapping,
        &|svc| absolute_name(ns, &format!("{}/{svc}", settings.node_name)),
        qos_profile(Qos::Reliable),
        fq_node,
    )
    .map_err(|e| dds("parameter services", e))?;
    let cmd_vel = if settings.cmd_vel_stamped {
        CmdVel::Stamped(subscription!(super::CMD_VEL_STAMPED))
    } else {
        CmdVel::Plain(subscription!(super::CMD_VEL))
    };
    let goal_pose = subscription!(super::GOAL_POSE);
    let odom = publisher!(super::ODOM);
    let tf = if settings.broadcast_tf {
        Some(publisher!(super::TF))
    } else {
        None
    };
    let joint_states = publisher!(super::JOINT_STATES);
    let imu = publisher!(super::IMU);
    let battery_base = publisher!(super::BATTERY_POWERBASE);
    let battery_ui = publisher!(super::BATTERY_UI);
    let diagnostics = publisher!(super::DIAGNOSTICS);
    let robot_description = publisher!(super::ROBOT_DESCRIPTION);
    Ok(Endpoints {
        _node: node,
        cmd_vel,
        goal_pose,
        odom,
        tf,
        joint_states,
        imu,
        battery_base,
        battery_ui,
        diagnostics,
        robot_description,
        stop,
        rearm,
        reset_odometry,
        params,
        context,
    })
}

/// The addresses of this machine's interfaces: (name, address, up).
fn local_interfaces() -> Vec<(String, IpAddr, bool)> {
    let mut out = Vec::new();
    let mut head: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills `head` with a list it allocated, freed below with freeifaddrs;
    // each node and its sockaddr are read only while the list lives.
    unsafe {
        if libc::getifaddrs(&mut head) != 0 {
            return out;
        }
        let mut p = head;
        while !p.is_null() {
            let ifa = &*p;
            p = ifa.ifa_next;
            if ifa.ifa_addr.is_null() {
                continue;
            }
            let name = std::ffi::CStr::from_ptr(ifa.ifa_name)
                .to_string_lossy()
                .into_owned();
            let up = ifa.ifa_flags & libc::IFF_UP as u32 != 0;
            let ip = match i32::from((*ifa.ifa_addr).sa_family) {
                libc::AF_INET => {
                    let sa = &*(ifa.ifa_addr as *const libc::sockaddr_in);
                    IpAddr::from(u32::from_be(sa.sin_addr.s_addr).to_be_bytes())
                }
                libc::AF_INET6 => {
                    let sa = &*(ifa.ifa_addr as *const libc::sockaddr_in6);
                    IpAddr::from(sa.sin6_addr.s6_addr)
                }
                _ => continue,
            };
            out.push((name, ip, up));
        }
        libc::freeifaddrs(head);
    }
    out
}

impl Ros2Bridge {
    /// Creates the participant and every endpoint on domain `domain`, then starts the bridge
    /// thread. Returns the bridge and the sink to attach to the loop's log sender.
    pub fn start(
        settings: &Ros2Settings,
        domain: u16,
        info: BridgeInfo,
        commands: CommandSender,
    ) -> Result<(Self, Ros2Sink), Ros2Error> {
        let created = Instant::now();
        let mut endpoints = create(settings, domain)?;
        let description = StringMsg {
            data: info.robot_description.clone(),
        };
        endpoints
            .robot_description
            .publish(description)
            .map_err(|e| Ros2Error::Dds {
                what: "sample of /robot_description".into(),
                domain,
                message: format!("{e:?}"),
            })?;
        let poll = Poll::new().map_err(Ros2Error::Thread)?;
        let reg = poll.registry();
        let register = |r: std::io::Result<()>| {
            r.map_err(|e| Ros2Error::Dds {
                what: "reader poll".into(),
                domain,
                message: e.to_string(),
            })
        };
        register(match &mut endpoints.cmd_vel {
            CmdVel::Plain(s) => reg.register(s, Token(0), Interest::READABLE),
            CmdVel::Stamped(s) => reg.register(s, Token(0), Interest::READABLE),
        })?;
        register(reg.register(&mut endpoints.goal_pose, Token(1), Interest::READABLE))?;
        register(reg.register(&mut endpoints.stop, Token(2), Interest::READABLE))?;
        register(reg.register(&mut endpoints.rearm, Token(3), Interest::READABLE))?;
        register(reg.register(&mut endpoints.reset_odometry, Token(10), Interest::READABLE))?;
        register(endpoints.params.register(reg, 4))?;
        let params = Params::new(settings, &info.parameters);
        if !endpoints.params.announce(&params, wall_now_ns()) {
            eprintln!("rmp run: ros2: WARNING: the first /parameter_events could not be written");
        }
        let (tap, reader) = record_ring(settings.tap_bytes);
        let stop = Arc::new(AtomicBool::new(false));
        let start = Arc::new(RunStart::default());
        let worker = Worker {
            poll,
            tap: reader,
            relay: Relay {
                ep: endpoints,
                commands: commands.with_origin(Origin::Ros2),
                frames: Frames {
                    odom: settings.odom_frame.clone(),
                    base: settings.base_frame.clone(),
                },
                options: CommandOptions {
                    invert_linear: settings.invert_linear_vel_cmds,
                    invert_angular: settings.invert_angular_vel_cmds,
                    max_v: settings.max_abs_velocity_m_s,
                    max_w: settings.max_abs_turn_rate_rad_s,
                    max_goal: settings.max_goal_distance_m,
                },
                cmd_timeout_s: info.command_timeout_s,
                params,
                info,
                node_name: settings.node_name.clone(),
                diagnostics_period: Duration::from_secs_f64(settings.diagnostics_period_s),
                start: Arc::clone(&start),
                created,
                odom_topic: super::dds_topic(&settings.namespace, super::ODOM.name),
                last_discovery_check: created,
                odom_error: OdomError::default(),
                diag: DiagnosticsInput::default(),
                last_status: None,
                last_diag: None,
                last_battery: None,
                pending_cmd_ns: None,
                cmd_vel_rate: TokenBucket::new(settings.max_cmd_vel_per_s, settings.burst_cmd_vel),
                service_rate: TokenBucket::new(
                    settings.max_service_calls_per_s,
                    settings.burst_service_calls,
                ),
                service_rate_per_s: settings.max_service_calls_per_s,
                rejected: [0; Rejection::ALL.len()],
                reported: [0; Rejection::ALL.len()],
                last_report: Instant::now(),
                stats: BridgeStats::default(),
                ring_dropped: 0,
                pending_reset: None,
            },
        };
        let stop_worker = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("rmp-ros2".into())
            .spawn(move || worker.run(&stop_worker))
            .map_err(Ros2Error::Thread)?;
        let names = format!(
            "{} on domain {domain}",
            super::service_name(&settings.namespace, &settings.node_name, "").trim_end_matches('/')
        );
        Ok((
            Self {
                stop,
                start,
                thread: Some(thread),
                domain,
                names,
            },
            tap,
        ))
    }

    /// The DDS domain.
    pub fn domain(&self) -> u16 {
        self.domain
    }

    /// `/ns/node on domain D`, for the start-up line.
    pub fn describe(&self) -> &str {
        &self.names
    }

    /// Notes the run's start (call just before the loop starts): record times are relative
    /// to it.
    pub fn mark_run_start(&self) {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        self.start.wall_ns.store(wall, Ordering::Release);
        self.start
            .monotonic_ns
            .store(monotonic_now_ns(), Ordering::Release);
    }

    /// Stops the thread (after it published what the loop queued) and returns its
    /// measurements.
    pub fn stop(mut self) -> BridgeStats {
        self.shutdown().unwrap_or_default()
    }

    fn shutdown(&mut self) -> Option<BridgeStats> {
        self.stop.store(true, Ordering::Release);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl Drop for Ros2Bridge {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// The bridge thread: waits on DDS input, reads the loop's records from its ring, hands both
/// to its relay.
struct Worker {
    poll: Poll,
    tap: RecordReader,
    relay: Relay,
}

/// What the bridge thread's steps work on: the endpoints, the settings, and the state of
/// the messages and counters (everything but the poll and the record ring).
struct Relay {
    ep: Endpoints,
    commands: CommandSender,
    frames: Frames,
    options: CommandOptions,
    /// A stamped `/cmd_vel` older than this (s) is stale ([`BridgeInfo::command_timeout_s`]).
    cmd_timeout_s: f64,
    /// The ROS 2 parameters' values and rules.
    params: Params,
    info: BridgeInfo,
    node_name: String,
    diagnostics_period: Duration,
    start: Arc<RunStart>,
    created: Instant,
    odom_topic: String,
    last_discovery_check: Instant,
    odom_error: OdomError,
    diag: DiagnosticsInput,
    last_status: Option<StatusRecord>,
    last_diag: Option<(Instant, SupervisorState, u16, u16)>,
    last_battery: Option<Instant>,
    pending_cmd_ns: Option<u64>,
    cmd_vel_rate: TokenBucket,
    service_rate: TokenBucket,
    service_rate_per_s: f64,
    rejected: [u64; Rejection::ALL.len()],
    reported: [u64; Rejection::ALL.len()],
    last_report: Instant,
    stats: BridgeStats,
    /// Records the sink's ring dropped so far.
    ring_dropped: u64,
    /// A `~/reset_odometry` call queued to the loop and not yet answered: its request and
    /// when it was queued. It is answered with the loop's verdict (`odometry-reset`, or the
    /// `command-refused` that names the odometry reset), or after [`RESET_VERDICT_TIMEOUT`].
    pending_reset: Option<(ros2_client::RmwRequestId, Instant)>,
}

/// A wheel slower than this (m/s) is at rest, for the invert flags.
const AT_REST_M_S: f64 = 0.02;

/// Whether the last status set shows a wheel turning faster than [`AT_REST_M_S`].
fn robot_moves(s: &StatusRecord) -> bool {
    s.left_wheel_m_s.abs() > AT_REST_M_S || s.right_wheel_m_s.abs() > AT_REST_M_S
}

/// Whether an event concerns this bridge (its typed origin is ROS 2).
fn from_ros2(ev: &EventRecord) -> bool {
    ev.origin == Some(rmp_runtime::inbox::Origin::Ros2)
}

/// How long a `~/reset_odometry` call waits for the loop's verdict before it is answered as
/// failed (the loop takes it within a cycle or two; a loop that does not is not running).
const RESET_VERDICT_TIMEOUT: Duration = Duration::from_millis(500);

impl Worker {
    fn run(mut self, stop: &AtomicBool) -> BridgeStats {
        let mut events = Events::with_capacity(16);
        loop {
            // A failed poll (EINTR) only shortens this wait.
            let _ = self.poll.poll(&mut events, Some(POLL_PERIOD));
            self.relay.take_input();
            let n = self.drain();
            self.relay.periodic();
            self.relay.watch_discovery();
            if n == 0 && (stop.load(Ordering::Acquire) || self.tap.is_finished()) {
                break;
            }
        }
        self.relay.report_now();
        self.relay.stats.records_dropped += self.tap.dropped();
        self.relay.stats.cmd_latency_us.sort_unstable();
        self.relay.stats
    }

    /// Publishes what the ring holds (at most 4096 records); returns how many.
    fn drain(&mut self) -> usize {
        let n = self.tap.consumer.slots().min(4096);
        if n == 0 {
            return 0;
        }
        self.relay.ring_dropped = self.tap.dropped();
        let Ok(chunk) = self.tap.consumer.read_chunk(n) else {
            return 0;
        };
        let (a, b) = chunk.as_slices();
        for r in a.iter().chain(b) {
            self.relay.forward(r);
        }
        chunk.commit_all();
        n
    }
}

impl Relay {
    fn refuse(&mut self, what: Rejection) {
        self.rejected[what.index()] += 1;
        self.stats.rejected += 1;
        if what == Rejection::Stale {
            self.stats.stale += 1;
        }
        self.diag.rejected += 1;
    }

    fn dds_error(&mut self) {
        self.rejected[Rejection::DdsError.index()] += 1;
        self.stats.dds_errors += 1;
        self.diag.dds_errors += 1;
    }

    fn queue(&mut self, cmd: Command, received_ns: u64) {
        match self.commands.send_received_at(cmd, received_ns) {
            Ok(()) => self.stats.commands += 1,
            Err(_) => self.refuse(Rejection::InboxFull),
        }
    }

    /// Takes every sample and request that has arrived.
    fn take_input(&mut self) {
        let mut velocity = None;
        while let Some(taken) = self.take_cmd_vel() {
            match taken {
                // A sample whose CDR does not decode (truncated, another layout): counted, the
                // reader goes on.
                Err(Rejection::BadCdr) => self.refuse(Rejection::BadCdr),
                _ if !self.cmd_vel_rate.admit(Instant::now()) => self.refuse(Rejection::Flood),
                Ok(c) => velocity = Some(c),
                Err(w) => self.refuse(w),
            }
        }
        let mut goal = None;
        loop {
            match self.ep.goal_pose.take() {
                Ok(Some((p, _))) => match convert::goal_command(&p, &self.frames, &self.options) {
                    Ok(c) => goal = Some(c),
                    Err(w) => self.refuse(w),
                },
                Ok(None) => break,
                Err(_) => self.refuse(Rejection::BadCdr),
            }
        }
        let now = monotonic_now_ns();
        // The newest of each replaces the older ones in the loop anyway; a velocity taken in
        // the same batch as a goal is queued after it (the newer kind is unknown: velocity
        // wins, the safer of the two).
        if let Some(g) = goal {
            self.queue(g, now);
        }
        if let Some(v) = velocity {
            self.queue(v, now);
            if self.pending_cmd_ns.is_none() {
                self.pending_cmd_ns = Some(now);
            }
        }
        self.serve_parameters();
        for which in [Command::Stop, Command::Rearm, Command::ResetOdometry] {
            loop {
                let server = self.trigger_server(which);
                let req = match server.receive_request() {
                    Ok(Some((id, _))) => id,
                    Ok(None) => break,
                    Err(_) => {
                        self.refuse(Rejection::BadCdr);
                        break;
                    }
                };
                if which == Command::ResetOdometry && self.pending_reset.is_some() {
                    let message = "refused: an odometry reset is already waiting for the \
                                   control loop's verdict"
                        .to_string();
                    self.answer(which, req, false, message);
                    continue;
                }
                let (success, message) = self.service_call(which);
                if which == Command::ResetOdometry && success {
                    // Queued: the answer is the loop's verdict (it refuses a reset while a goal
                    // is driven to or another source holds command authority).
                    self.pending_reset = Some((req, Instant::now()));
                    continue;
                }
                self.answer(which, req, success, message);
            }
        }
    }

    /// Answers the parameter services; an accepted set goes to the loop as a setting (the
    /// safety filter and the controller apply it, the loop logs it on `/events`) and, for the
    /// invert flags, into this bridge's command conversion.
    fn serve_parameters(&mut self) {
        let commands = &self.commands;
        let options = &mut self.options;
        let cmd_timeout_s = &mut self.cmd_timeout_s;
        let service_rate = &mut self.service_rate;
        let rate_per_s = self.service_rate_per_s;
        let moving = self.last_status.as_ref().is_some_and(robot_moves);
        let mut flooded = 0u32;
        let mut apply = |name: &str, effect: Effect| -> Result<(), String> {
            // Parameter sets share the services' rate limit: a peer cannot flood the inbox
            // with settings any more than with re-arms.
            if !service_rate.admit(Instant::now()) {
                flooded += 1;
                return Err(format!(
                    "{name} refused: more than {rate_per_s} service calls and parameter sets a \
                     second (rate limit)"
                ));
            }
            // A flipped direction reverses a moving robot at once: only at rest.
            let flips = match effect {
                Effect::InvertLinear(b) => b != options.invert_linear,
                Effect::InvertAngular(b) => b != options.invert_angular,
                _ => false,
            };
            if flips && moving {
                return Err(format!(
                    "{name} refused while the robot moves: the invert flags change only at rest \
                     (wheels under {AT_REST_M_S} m/s)"
                ));
            }
            let static_name = match effect {
                Effect::InvertLinear(_) => "ros2.invert_linear_vel_cmds",
                _ => "ros2.invert_angular_vel_cmds",
            };
            let setting = match effect {
                Effect::SpeedLimits {
                    max_v_m_s,
                    max_omega_rad_s,
                } => Setting::SpeedLimits {
                    max_v_m_s,
                    max_omega_rad_s,
                },
                Effect::MotorTimeout(s) => Setting::MotorTimeout(s),
                Effect::InvertLinear(b) | Effect::InvertAngular(b) => Setting::Applied {
                    name: static_name,
                    value: f64::from(u8::from(b)),
                },
            };
            commands
                .send(Command::Setting(setting))
                .map_err(|e| format!("{name} not applied: {e}"))?;
            match effect {
                Effect::InvertLinear(b) => options.invert_linear = b,
                Effect::InvertAngular(b) => options.invert_angular = b,
                Effect::MotorTimeout(s) => *cmd_timeout_s = s,
                Effect::SpeedLimits { .. } => {}
            }
            Ok(())
        };
        let (dds, bad) = self
            .ep
            .params
            .serve(&mut self.params, &mut apply, &wall_now_ns);
        for _ in 0..dds {
            self.dds_error();
        }
        for _ in 0..bad {
            self.refuse(Rejection::BadCdr);
        }
        for _ in 0..flooded {
            self.refuse(Rejection::ServiceFlood);
        }
    }

    /// The next `/cmd_vel` sample's command or why it is refused (`BadCdr`: it did not
    /// decode); None when none is waiting. A stamped one is aged against the wall clock now.
    fn take_cmd_vel(&self) -> Option<Result<Command, Rejection>> {
        match &self.ep.cmd_vel {
            CmdVel::Plain(s) => match s.take() {
                Ok(Some((t, _))) => Some(convert::velocity_command(&t, &self.options)),
                Ok(None) => None,
                Err(_) => Some(Err(Rejection::BadCdr)),
            },
            CmdVel::Stamped(s) => match s.take() {
                Ok(Some((t, _))) => Some(convert::stamped_velocity_command(
                    &t,
                    wall_now_ns(),
                    self.cmd_timeout_s,
                    &self.options,
                )),
                Ok(None) => None,
                Err(_) => Some(Err(Rejection::BadCdr)),
            },
        }
    }

    /// Sends a Trigger service's answer.
    fn answer(
        &mut self,
        which: Command,
        req: ros2_client::RmwRequestId,
        success: bool,
        message: String,
    ) {
        let reply = TriggerResponse { success, message };
        if self
            .trigger_server(which)
            .send_response(req, reply)
            .is_err()
        {
            self.dds_error();
        }
    }

    /// Answers the pending `~/reset_odometry` call, if there is one.
    fn answer_reset(&mut self, success: bool, message: String) {
        if let Some((req, _)) = self.pending_reset.take() {
            self.answer(Command::ResetOdometry, req, success, message);
        }
    }

    /// The Trigger server of a service command (stop, re-arm, odometry reset).
    fn trigger_server(&self, which: Command) -> &Server<TriggerRequest, TriggerResponse> {
        match which {
            Command::Stop => &self.ep.stop,
            Command::ResetOdometry => &self.ep.reset_odometry,
            _ => &self.ep.rearm,
        }
    }

    /// Does a `~/stop` (never refused: the shared stop request), or queues a `~/rearm` or a
    /// `~/reset_odometry` (rate limited); the service's answer, or for a reset the queueing's.
    fn service_call(&mut self, which: Command) -> (bool, String) {
        if which == Command::Stop {
            self.commands.stop();
            return (true, "controlled stop requested".into());
        }
        if !self.service_rate.admit(Instant::now()) {
            self.refuse(Rejection::ServiceFlood);
            let rate = self.service_rate_per_s;
            return (
                false,
                format!("refused: more than {rate} service calls a second (rate limit)"),
            );
        }
        let what = if which == Command::ResetOdometry {
            "odometry reset"
        } else {
            "re-arm"
        };
        match self.commands.send(which) {
            Ok(()) if which == Command::ResetOdometry => (
                true,
                "odometry reset requested: the pose restarts at the initial pose".into(),
            ),
            Ok(()) => (true, "re-arm of the safe stop requested".into()),
            Err(e) => {
                if let SendError::Full { .. } = e {
                    self.refuse(Rejection::InboxFull);
                }
                (false, format!("{what} {e}"))
            }
        }
    }

    fn stamp(&self, t_ns: u64) -> Time {
        let wall = self.start.wall_ns.load(Ordering::Acquire);
        Time::from_ns(wall.saturating_add(t_ns))
    }

    fn forward(&mut self, r: &LogRecord) {
        match r {
            LogRecord::CanRx(_) => self.diag.can_rx_frames += 1,
            LogRecord::CanTx(_) => self.diag.can_tx_frames += 1,
            LogRecord::Pose(p) => self.pose(p),
            LogRecord::Status(s) => self.status(s),
            LogRecord::Command(c) => self.command(c),
            LogRecord::Timing(t) => {
                self.diag.timing_s = [t.period_s, t.wake_jitter_s, t.compute_s, t.latency_s];
                self.diag.overruns = t.overruns;
                self.diag.missed_cycles = t.missed_cycles;
            }
            LogRecord::Event(e) => self.event(e),
            LogRecord::Signals(_) | LogRecord::SimTruth(_) => {}
        }
    }

    fn pose(&mut self, p: &PoseRecord) {
        self.odom_error.observe(p.x_m, p.y_m, p.theta_rad);
        let stamp = self.stamp(p.t_ns);
        let odom = convert::odometry(
            p,
            stamp,
            &self.frames,
            &self.info.resolution,
            &self.odom_error,
        );
        let mut ok = send(&self.ep.odom, odom, &mut self.stats);
        if let Some(tf) = &self.ep.tf {
            let mut m = convert::tf(p, stamp, &self.frames);
            // The wheels at their latest angles, in the same message (one /tf per pose).
            if let Some(st) = &self.last_status {
                let (r, l) = (self.info.wheel_radius_m, self.info.half_track_m);
                let wheels = convert::wheel_tf(st, stamp, &self.frames, r, l);
                m.transforms.extend(wheels.transforms);
            }
            ok &= send(tf, m, &mut self.stats);
        }
        if !ok {
            self.dds_error();
        }
    }

    /// The first discovered reader of `/odom` (another participant's: the bridge has none):
    /// the discovery time against a peer.
    fn watch_discovery(&mut self) {
        if self.stats.first_odom_reader_ms.is_some()
            || self.last_discovery_check.elapsed() < DISCOVERY_CHECK
        {
            return;
        }
        self.last_discovery_check = Instant::now();
        let found = self
            .ep
            .context
            .domain_participant()
            .discovered_readers()
            .iter()
            .any(|r| *r.subscription_topic_data.topic_name() == self.odom_topic);
        if found {
            let ms = self.created.elapsed().as_secs_f64() * 1e3;
            self.stats.first_odom_reader_ms = Some(ms);
            eprintln!("rmp run: ros2: first /odom reader discovered {ms:.0} ms after start");
        }
    }

    fn status(&mut self, s: &StatusRecord) {
        let stamp = self.stamp(s.t_ns);
        let r = self.info.wheel_radius_m;
        let mut ok = send(
            &self.ep.joint_states,
            convert::joint_states(s, stamp, &self.frames, r),
            &mut self.stats,
        );
        ok &= send(
            &self.ep.imu,
            convert::imu(s, stamp, &self.frames, &self.info.resolution),
            &mut self.stats,
        );
        if self
            .last_battery
            .is_none_or(|t| t.elapsed() >= BATTERY_PERIOD)
        {
            self.last_battery = Some(Instant::now());
            ok &= send(
                &self.ep.battery_base,
                convert::battery(s, Battery::Powerbase, stamp, &self.frames),
                &mut self.stats,
            );
            ok &= send(
                &self.ep.battery_ui,
                convert::battery(s, Battery::Ui, stamp, &self.frames),
                &mut self.stats,
            );
        }
        if !ok {
            self.dds_error();
        }
        self.diag.status_word1 = s.status_word1;
        self.diag.status_word2 = s.status_word2;
        self.diag.operational_mode = s.operational_mode;
        self.last_status = Some(*s);
    }

    /// A 0x413 was written at `t_ns`: the latency of the oldest `/cmd_vel` not yet answered.
    fn command_written(&mut self, t_ns: u64) {
        let Some(received) = self.pending_cmd_ns else {
            return;
        };
        let start = self.start.monotonic_ns.load(Ordering::Acquire);
        if start == 0 {
            return;
        }
        let written = start.saturating_add(t_ns);
        if written >= received && self.stats.cmd_latency_us.len() < MAX_LATENCY_SAMPLES {
            self.stats.cmd_latency_us.push((written - received) / 1000);
            self.pending_cmd_ns = None;
        }
    }

    /// A command record: the supervisor's state of that cycle.
    fn command(&mut self, c: &CommandRecord) {
        if self.diag.state != SupervisorState::Running && c.supervisor == SupervisorState::Running {
            // Armed (the estimator restarts): odometry error counts from here.
            self.odom_error.reset();
        }
        self.diag.state = c.supervisor;
        self.command_written(c.t_ns);
    }

    fn event(&mut self, ev: &EventRecord) {
        match ev.kind {
            // Only a verdict on a reset from this bridge answers its call (the event's typed
            // origin): another source's reset, or its refusal, is not ours.
            EventKind::OdometryReset if from_ros2(ev) => self.answer_reset(
                true,
                "odometry reset: the pose restarts at the initial pose".into(),
            ),
            EventKind::CommandRefused
                if ev.message == rmp_runtime::inbox::ODOMETRY_RESET_REFUSED && from_ros2(ev) =>
            {
                let why = format!("odometry reset refused by the control loop: {}", ev.detail);
                self.answer_reset(false, why);
            }
            EventKind::SafeStop => self.diag.safe_stops += 1,
            // The run's last cycle writes no command: its state comes with the event.
            EventKind::Finished => self.diag.state = SupervisorState::Finished,
            // Waiting writes no command: its state, and the bus, come with the event.
            EventKind::Waiting => {
                self.diag.state = SupervisorState::Waiting;
                self.diag.waiting_on = ev.detail.to_string();
            }
            k if k.is_bus_trouble() => self.diag.bus_events += 1,
            _ => {}
        }
        if ev.kind.is_fault() {
            self.diag.last_fault = if ev.detail.is_empty() {
                format!("{}: {}", ev.kind, ev.message)
            } else {
                format!("{}: {} ({})", ev.kind, ev.message, ev.detail)
            };
        }
    }

    /// `/diagnostics` when due or changed; refusal reports; a reset call the loop never
    /// answered.
    fn periodic(&mut self) {
        if self
            .pending_reset
            .is_some_and(|(_, at)| at.elapsed() >= RESET_VERDICT_TIMEOUT)
        {
            let why = format!(
                "odometry reset: no verdict from the control loop within {} ms",
                RESET_VERDICT_TIMEOUT.as_millis()
            );
            self.answer_reset(false, why);
        }
        let d = &self.diag;
        let due = match self.last_diag {
            None => true,
            Some((t, state, w1, w2)) => {
                t.elapsed() >= self.diagnostics_period
                    || state != d.state
                    || w1 != d.status_word1
                    || w2 != d.status_word2
            }
        };
        let waiting = d.state == SupervisorState::Waiting;
        if due && (self.last_status.is_some() || self.last_diag.is_none() || waiting) {
            self.last_diag = Some((Instant::now(), d.state, d.status_word1, d.status_word2));
            let wall = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64);
            let mut input = self.diag.clone();
            input.records_dropped = self.stats.records_dropped + self.ring_dropped;
            input.rejected_kinds = rejected_kinds(&self.rejected);
            let msg = convert::diagnostics(
                &input,
                Time::from_ns(wall),
                &self.node_name,
                &self.info.hardware_id,
            );
            if !send(&self.ep.diagnostics, msg, &mut self.stats) {
                self.dds_error();
            }
        }
        if self.last_report.elapsed() >= REPORT_INTERVAL {
            self.report_now();
        }
    }

    /// One inbox notice per kind refused since the last report.
    fn report_now(&mut self) {
        self.last_report = Instant::now();
        for what in Rejection::ALL {
            let total = self.rejected[what.index()];
            let new = total.saturating_sub(self.reported[what.index()]);
            if new == 0 {
                continue;
            }
            let notice = Command::Rejected {
                what,
                count: u32::try_from(new).unwrap_or(u32::MAX),
            };
            // A full inbox: report these next time.
            if self.commands.send(notice).is_ok() {
                self.reported[what.index()] = total;
            }
        }
    }
}

/// `kind=count` of every kind refused so far, in [`Rejection::ALL`]'s order (`/diagnostics`).
fn rejected_kinds(counts: &[u64; Rejection::ALL.len()]) -> String {
    let mut s = String::new();
    for what in Rejection::ALL {
        let n = counts[what.index()];
        if n > 0 {
            if !s.is_empty() {
                s.push(' ');
            }
            s.push_str(what.as_str());
            s.push('=');
            s.push_str(&n.to_string());
        }
    }
    s
}

/// The wall clock, ns since the Unix epoch (the clock of ROS stamps).
fn wall_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Publishes `m` on `p`, counting it; false when DDS refused it.
fn send<M: serde::Serialize>(p: &Publisher<M>, m: M, stats: &mut BridgeStats) -> bool {
    match p.publish(m) {
        Ok(()) => {
            stats.published += 1;
            true
        }
        Err(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmp_log::{EventKind, EventLevel, Origin};

    fn reset(detail: &str) -> EventRecord {
        EventRecord::new(
            1,
            0,
            EventLevel::Info,
            EventKind::OdometryReset,
            "odometry restarted at the initial pose",
        )
        .with_detail(format_args!("{detail}"))
    }

    #[test]
    fn only_an_event_typed_as_from_ros2_answers_the_bridge() {
        assert!(from_ros2(
            &reset("ros2: (0.8, 0, 0) -> (0, 0, 0)").with_origin(Origin::Ros2)
        ));
        // A detail that reads like ROS 2's is no origin: only the typed field counts.
        assert!(!from_ros2(&reset("ros2: (0.8, 0, 0) -> (0, 0, 0)")));
        let live = Origin::Live { client: 3 };
        assert!(!from_ros2(&reset("ros2: spoofed").with_origin(live)));
        assert!(!from_ros2(
            &reset("live client 3: x").with_origin(Origin::Api)
        ));
    }
}
