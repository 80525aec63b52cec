//! The command path: commands from outside the process into the control loop.
//!
//! ```text
//!  live server (Foxglove clients) ─┐
//!  ROS 2 bridge                    ├─ CommandSender::send ──▶ bounded lock-free queue ──▶ Inbox::drain
//!  a program using rmp-cli (API)  ─┘   (any thread, never      (crossbeam ArrayQueue,     (control thread,
//!                                       blocks; full: refused   fixed capacity, entries    once a cycle, at
//!                                       and counted)            are Copy)                  most `capacity`)
//! ```
//!
//! An entry is a [`Command`] (velocity, goal pose, re-arm — or a [`Rejection`] notice from a
//! source that refused malformed traffic, so the loop logs it on `/events`), its [`Origin`]
//! and its receive time (`CLOCK_MONOTONIC` ns, the clock of a real-time run). Draining
//! allocates nothing and never waits: the executor takes what is there each cycle, passes
//! every motion command and re-arm through the command arbiter ([`crate::authority`]: one
//! owner at a time, re-arm only of a safe stop), keeps the *last* motion command it let
//! through, and turns stop and re-arm into the supervisor's own request inputs — so every
//! command from outside ends in the supervisor and the `SafetyFilter` like the built-in
//! controllers' do.
//!
//! **Stop never queues.** [`CommandSender::stop`] sets one atomic request shared by every
//! sender (the first requester's origin), as a signal handler sets a flag: no flood of other
//! traffic can fill it, and it cannot be refused. The loop takes it with the queue each cycle.
//! A re-arm that the loop's last published view ([`Inbox::publish`]) already refuses is
//! refused at the sender ([`SendError::Refused`]), so a service can answer why.
//!
//! Library use:
//!
//! ```
//! use rmp_runtime::inbox::{Inbox, Origin};
//! let (inbox, sender) = Inbox::new(64);
//! let api = sender.with_origin(Origin::Api);
//! api.velocity(0.3, 0.1).unwrap();
//! api.goal(1.0, 0.5, 0.0).unwrap();
//! let d = inbox.drain();
//! assert_eq!(d.received, 2);
//! assert!(matches!(d.motion.map(|m| m.command), Some(rmp_runtime::inbox::Command::Goal { .. })));
//! ```
//! (`Executor::attach_inbox(inbox)` hands the inbox to a run; the sender may go to any thread.)

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};

use crossbeam_queue::ArrayQueue;

use crate::authority::{AuthoritySettings, Refusal, RobotPhase};
use crate::clock::{Nanos, monotonic_now_ns};

/// Default capacity of the inbox, entries: 1.3 s of a 100 Hz source per cycle drained, far
/// more than any legitimate source sends between two 10 ms cycles.
pub const DEFAULT_INBOX_CAPACITY: usize = 128;

/// What kind of malformed traffic a source refused (see [`Command::Rejected`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// Not JSON, or JSON without the fields the schema needs.
    BadJson,
    /// A topic or schema the server does not take (e.g. `/cmd_vel` with a schema other than
    /// `geometry_msgs/Twist`).
    WrongSchema,
    /// A message on a channel id the client never advertised.
    UnknownChannel,
    /// A message larger than the server's limit.
    TooLarge,
    /// More messages than the per-client rate limit allows.
    Flood,
    /// A numeric field that is NaN, infinite or beyond the physical bound.
    OutOfRange,
    /// The inbox was full (the loop did not keep up): the command was dropped.
    InboxFull,
    /// A DDS write or read of the ROS 2 bridge failed (its topics degrade; the robot is not
    /// stopped for it).
    DdsError,
    /// A DDS sample whose CDR does not decode (truncated, wrong layout).
    BadCdr,
    /// More service calls than the per-client rate limit allows (`/rmp/stop` is never
    /// limited).
    ServiceFlood,
    /// The live server's guard: a web page's `Origin` that is not allowed (403).
    ForeignOrigin,
    /// The guard: a `Host` that is not the server (DNS rebinding) (403).
    WrongHost,
    /// The guard: the connection cap was reached (503).
    TooManyConnections,
    /// The guard: no complete upgrade request within the handshake timeout (408).
    HandshakeTimeout,
    /// The guard: a malformed or oversized request head (400, 431).
    BadRequest,
    /// The guard: a WebSocket frame whose header announces more than the limit (closed).
    FrameTooLarge,
    /// The guard: a client that read nothing while data waited for it (dropped).
    SlowClient,
    /// The guard: a failed accept (e.g. no file descriptor left); the listener goes on.
    AcceptError,
    /// A stamped command (ROS 2 `geometry_msgs/TwistStamped`) whose header stamp is older than
    /// the command timeout by the receiver's clock: it would drive on a stale intent.
    Stale,
}

impl Rejection {
    /// Kebab-case name (the `/events` detail).
    pub fn as_str(self) -> &'static str {
        match self {
            Rejection::BadJson => "bad-json",
            Rejection::WrongSchema => "wrong-schema",
            Rejection::UnknownChannel => "unknown-channel",
            Rejection::TooLarge => "too-large",
            Rejection::Flood => "flood",
            Rejection::OutOfRange => "out-of-range",
            Rejection::InboxFull => "inbox-full",
            Rejection::DdsError => "dds-error",
            Rejection::BadCdr => "bad-cdr",
            Rejection::ServiceFlood => "service-flood",
            Rejection::ForeignOrigin => "foreign-origin",
            Rejection::WrongHost => "wrong-host",
            Rejection::TooManyConnections => "too-many-connections",
            Rejection::HandshakeTimeout => "handshake-timeout",
            Rejection::BadRequest => "bad-request",
            Rejection::FrameTooLarge => "frame-too-large",
            Rejection::SlowClient => "slow-client",
            Rejection::AcceptError => "accept-error",
            Rejection::Stale => "stale",
        }
    }

    /// Every kind, in a fixed order (for counters indexed by kind).
    pub const ALL: [Rejection; 19] = [
        Rejection::BadJson,
        Rejection::WrongSchema,
        Rejection::UnknownChannel,
        Rejection::TooLarge,
        Rejection::Flood,
        Rejection::OutOfRange,
        Rejection::InboxFull,
        Rejection::DdsError,
        Rejection::BadCdr,
        Rejection::ServiceFlood,
        Rejection::ForeignOrigin,
        Rejection::WrongHost,
        Rejection::TooManyConnections,
        Rejection::HandshakeTimeout,
        Rejection::BadRequest,
        Rejection::FrameTooLarge,
        Rejection::SlowClient,
        Rejection::AcceptError,
        Rejection::Stale,
    ];

    /// Index into [`Rejection::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A run-time setting change (a ROS 2 parameter set): only what makes the robot no less
/// safe. The sender checked it against the configuration's bounds; the loop applies it through
/// the safety filter and the controller, which check again and stay the authority.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setting {
    /// The safety filter's speed limits (each at most the configured one), m/s and rad/s.
    SpeedLimits {
        /// Largest |v|, m/s.
        max_v_m_s: f64,
        /// Largest |ω|, rad/s.
        max_omega_rad_s: f64,
    },
    /// The `external` controller's hold time of a velocity command, s.
    MotorTimeout(f64),
    /// A setting the sender applies itself (e.g. the ROS 2 bridge's invert flags), only
    /// logged by the loop: its name (static) and new value.
    Applied {
        /// The parameter's name.
        name: &'static str,
        /// The new value (a flag as 0 or 1).
        value: f64,
    },
}

/// One command from outside (SI units, odometry frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Drive at v (m/s) and ω (rad/s, counter-clockwise positive).
    Velocity {
        /// Forward velocity, m/s.
        v_m_s: f64,
        /// Yaw rate, rad/s.
        omega_rad_s: f64,
    },
    /// Go to (x, y, θ) in the odometry frame.
    Goal {
        /// m.
        x_m: f64,
        /// m.
        y_m: f64,
        /// rad.
        theta_rad: f64,
    },
    /// A controlled stop (the supervisor's stop request).
    Stop,
    /// Re-arm after a safe stop (the supervisor's re-arm request, as SIGUSR1).
    Rearm,
    /// A re-arm the sender refused already (the loop's published view said why): only
    /// counted and logged by the loop, as its own refusals are.
    RearmRefused {
        /// Why.
        why: Refusal,
    },
    /// Odometry restarts at the initial pose (`~/reset_odometry`; logged on `/events` as
    /// `odometry-reset`). Not a motion command: taken from any source, armed or not.
    ResetOdometry,
    /// A run-time setting change (logged on `/events` as `parameter-set`).
    Setting(Setting),
    /// A source refused `count` messages of this kind since its last notice (the loop logs it
    /// on `/events`).
    Rejected {
        /// What was wrong.
        what: Rejection,
        /// How many.
        count: u32,
    },
}

/// Where a command came from (defined in rmp-log, so events can carry it typed).
pub use rmp_log::Origin;

/// The message of the `command-refused` event that refuses a [`Command::ResetOdometry`] (its
/// origin names the caller): the caller's bridge matches on this constant, never on a copy.
pub const ODOMETRY_RESET_REFUSED: &str = "odometry reset refused";

/// An origin as one number for an atomic (never 0).
fn origin_code(origin: Origin) -> u64 {
    match origin {
        Origin::Live { client } => (1 << 32) | u64::from(client),
        Origin::Ros2 => 2 << 32,
        Origin::Api => 3 << 32,
    }
}

/// The origin of [`origin_code`]'s number (None: 0 or not a code).
fn origin_from_code(code: u64) -> Option<Origin> {
    match code >> 32 {
        1 => Some(Origin::Live {
            client: (code & 0xFFFF_FFFF) as u32,
        }),
        2 => Some(Origin::Ros2),
        3 => Some(Origin::Api),
        _ => None,
    }
}

/// One queued command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// The command.
    pub command: Command,
    /// Its source.
    pub origin: Origin,
    /// When the source received it, `CLOCK_MONOTONIC` ns.
    pub received_ns: Nanos,
}

/// Why a command was not queued.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SendError {
    /// The inbox is full (the loop has not drained it): the command was dropped and counted.
    #[error("command inbox full ({capacity} entries): command dropped")]
    Full {
        /// The inbox capacity.
        capacity: usize,
    },
    /// The loop's last decision refuses it (a re-arm while armed, or from a source other
    /// than the one holding command authority): see [`crate::authority`].
    #[error("refused: {0}")]
    Refused(Refusal),
    /// A field is NaN or infinite.
    #[error("command field `{field}` is not finite: {value}")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

/// What every sender and the loop share besides the queue.
#[derive(Debug, Default)]
struct Shared {
    sent: AtomicU64,
    refused: AtomicU64,
    /// The first pending stop request's origin ([`Origin::code`]), 0: none. A stop never
    /// enters the queue: like a signal, it sets this, and nothing can fill it.
    stop: AtomicU64,
    /// Stop requests so far.
    stops: AtomicU64,
    /// The loop's view for the senders' answers (see [`AuthorityView`]).
    view: AuthorityView,
}

/// What the loop decided last cycle, published for the senders (a service answers a re-arm
/// with it): the robot's phase, the source holding authority, the re-arm priorities. At most
/// one cycle old; the loop applies the same rules again to the request itself.
#[derive(Debug, Default)]
struct AuthorityView {
    /// 0 nothing published yet, else 1 + [`RobotPhase`] as listed.
    phase: AtomicU8,
    /// The active owner's [`Origin::code`] | its priority << 48; 0: nobody.
    owner: AtomicU64,
    /// Re-arm priorities of live, ROS 2 and API sources.
    priorities: [AtomicU8; 3],
}

impl AuthorityView {
    fn phase(&self) -> Option<RobotPhase> {
        match self.phase.load(Ordering::Acquire) {
            1 => Some(RobotPhase::Starting),
            2 => Some(RobotPhase::Armed),
            3 => Some(RobotPhase::SafeStop),
            4 => Some(RobotPhase::Ending),
            _ => None,
        }
    }

    fn priority(&self, origin: Origin) -> u8 {
        let i = match origin {
            Origin::Live { .. } => 0,
            Origin::Ros2 => 1,
            Origin::Api => 2,
        };
        self.priorities[i].load(Ordering::Relaxed)
    }

    /// Why a re-arm from `origin` would be refused now, if it would.
    fn rearm_refusal(&self, origin: Origin) -> Option<Refusal> {
        match self.phase()? {
            RobotPhase::Armed => return Some(Refusal::RearmWhileArmed),
            RobotPhase::Starting | RobotPhase::Ending => return Some(Refusal::RearmNotStopped),
            RobotPhase::SafeStop => {}
        }
        let owner = self.owner.load(Ordering::Acquire);
        let who = origin_from_code(owner & ((1 << 48) - 1))?;
        let p = (owner >> 48) as u8;
        (who != origin && self.priority(origin) <= p).then_some(Refusal::NotOwner { owner: who })
    }
}

/// The sending end (any thread; clone it freely). Never blocks.
#[derive(Debug, Clone)]
pub struct CommandSender {
    queue: Arc<ArrayQueue<Entry>>,
    counters: Arc<Shared>,
    origin: Origin,
}

impl CommandSender {
    /// The same inbox with another origin.
    pub fn with_origin(&self, origin: Origin) -> Self {
        Self {
            origin,
            ..self.clone()
        }
    }

    /// The origin this sender stamps.
    pub fn origin(&self) -> Origin {
        self.origin
    }

    /// Queues `command`, stamped now.
    pub fn send(&self, command: Command) -> Result<(), SendError> {
        self.send_received_at(command, monotonic_now_ns())
    }

    /// Queues `command` received at `received_ns` (`CLOCK_MONOTONIC`). A stop does not queue:
    /// it sets the shared stop request, which never fails; a re-arm the loop would refuse
    /// (see [`SendError::Refused`]) is refused here already.
    pub fn send_received_at(&self, command: Command, received_ns: Nanos) -> Result<(), SendError> {
        check_finite(&command)?;
        match command {
            Command::Stop => {
                let s = &self.counters;
                let _ = s.stop.compare_exchange(
                    0,
                    origin_code(self.origin),
                    Ordering::AcqRel,
                    Ordering::Relaxed,
                );
                s.stops.fetch_add(1, Ordering::Relaxed);
                s.sent.fetch_add(1, Ordering::Relaxed);
                return Ok(());
            }
            Command::Rearm => {
                if let Some(why) = self.counters.view.rearm_refusal(self.origin) {
                    // the loop logs it (best effort: a full queue only loses the log line)
                    let _ = self.queue.push(Entry {
                        command: Command::RearmRefused { why },
                        origin: self.origin,
                        received_ns,
                    });
                    return Err(SendError::Refused(why));
                }
            }
            _ => {}
        }
        let entry = Entry {
            command,
            origin: self.origin,
            received_ns,
        };
        match self.queue.push(entry) {
            Ok(()) => {
                self.counters.sent.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            Err(_) => {
                self.counters.refused.fetch_add(1, Ordering::Relaxed);
                Err(SendError::Full {
                    capacity: self.queue.capacity(),
                })
            }
        }
    }

    /// Drive at v (m/s), ω (rad/s).
    pub fn velocity(&self, v_m_s: f64, omega_rad_s: f64) -> Result<(), SendError> {
        self.send(Command::Velocity { v_m_s, omega_rad_s })
    }

    /// Go to (x, y, θ) in the odometry frame.
    pub fn goal(&self, x_m: f64, y_m: f64, theta_rad: f64) -> Result<(), SendError> {
        self.send(Command::Goal {
            x_m,
            y_m,
            theta_rad,
        })
    }

    /// A controlled stop. Never refused: no queue to fill, no authority to ask.
    pub fn stop(&self) {
        let _ = self.send(Command::Stop);
    }

    /// Re-arm after a safe stop.
    pub fn rearm(&self) -> Result<(), SendError> {
        self.send(Command::Rearm)
    }

    /// Commands queued so far by every sender of this inbox.
    pub fn sent(&self) -> u64 {
        self.counters.sent.load(Ordering::Relaxed)
    }

    /// Commands refused because the inbox was full.
    pub fn refused(&self) -> u64 {
        self.counters.refused.load(Ordering::Relaxed)
    }
}

/// Largest |‖q‖ − 1| of a goal's orientation quaternion that is taken. A goal with any other
/// quaternion is refused as out of range, not silently normalised (a scaled quaternion is a
/// sender's bug) nor read as zero yaw (the all-zero quaternion is no rotation at all). 0.01:
/// about the tolerance tf2 applies before it complains that a quaternion is not normalised;
/// float rounding of a unit quaternion is ~1e-16, an f32 one's ~1e-7.
pub const QUATERNION_NORM_TOLERANCE: f64 = 0.01;

/// The yaw (rotation about z of the z-y-x Euler angles, rad) of the quaternion (x, y, z, w),
/// or None when a component is not finite or its norm is not within
/// [`QUATERNION_NORM_TOLERANCE`] of 1.
pub fn unit_quaternion_yaw(x: f64, y: f64, z: f64, w: f64) -> Option<f64> {
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return None;
    }
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    yaw.is_finite().then_some(yaw)
}

fn check_finite(c: &Command) -> Result<(), SendError> {
    let fields: [(&'static str, f64); 3] = match *c {
        Command::Velocity { v_m_s, omega_rad_s } => {
            [("v_m_s", v_m_s), ("omega_rad_s", omega_rad_s), ("", 0.0)]
        }
        Command::Goal {
            x_m,
            y_m,
            theta_rad,
        } => [("x_m", x_m), ("y_m", y_m), ("theta_rad", theta_rad)],
        Command::Setting(Setting::SpeedLimits {
            max_v_m_s,
            max_omega_rad_s,
        }) => [
            ("max_v_m_s", max_v_m_s),
            ("max_omega_rad_s", max_omega_rad_s),
            ("", 0.0),
        ],
        Command::Setting(Setting::MotorTimeout(s)) => {
            [("motor_timeout_s", s), ("", 0.0), ("", 0.0)]
        }
        _ => return Ok(()),
    };
    match fields.iter().find(|(_, v)| !v.is_finite()) {
        Some(&(field, value)) => Err(SendError::NonFinite { field, value }),
        None => Ok(()),
    }
}

/// What one cycle took out of the inbox.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Drained {
    /// Entries taken.
    pub received: u32,
    /// The last velocity or goal (it replaces every older one).
    pub motion: Option<Entry>,
    /// Motion commands replaced within this cycle by a newer one.
    pub superseded: u32,
    /// A stop was asked for (and by whom, first) since the last drain.
    pub stop: Option<Origin>,
    /// A re-arm was asked for (and by whom, first).
    pub rearm: Option<Origin>,
    /// An odometry reset was asked for (and by whom, first).
    pub reset_odometry: Option<Origin>,
    /// Rejection notices of the live server, by [`Rejection::index`]: (count, last client).
    pub rejected: [(u32, u32); Rejection::ALL.len()],
    /// Rejection notices of the ROS 2 bridge, by [`Rejection::index`]: count.
    pub rejected_ros2: [u32; Rejection::ALL.len()],
    /// Setting changes, in the order sent (at most [`MAX_SETTINGS`] a drain; more are left
    /// for the next).
    pub settings: [Option<(Setting, Origin)>; MAX_SETTINGS],
}

/// Most setting changes taken in one drain.
pub const MAX_SETTINGS: usize = 8;

/// The control thread's end. Drain it once a cycle.
#[derive(Debug)]
pub struct Inbox {
    queue: Arc<ArrayQueue<Entry>>,
    counters: Arc<Shared>,
}

impl Inbox {
    /// An inbox of `capacity` entries (≥ 1) and its first sender (origin [`Origin::Api`]).
    pub fn new(capacity: usize) -> (Self, CommandSender) {
        let queue = Arc::new(ArrayQueue::new(capacity.max(1)));
        let counters = Arc::new(Shared::default());
        (
            Self {
                queue: Arc::clone(&queue),
                counters: Arc::clone(&counters),
            },
            CommandSender {
                queue,
                counters,
                origin: Origin::Api,
            },
        )
    }

    /// A new sender for this inbox.
    pub fn sender(&self, origin: Origin) -> CommandSender {
        CommandSender {
            queue: Arc::clone(&self.queue),
            counters: Arc::clone(&self.counters),
            origin,
        }
    }

    /// The capacity, entries.
    pub fn capacity(&self) -> usize {
        self.queue.capacity()
    }

    /// Takes what is queued now (at most `capacity` entries, so a source that keeps sending
    /// cannot hold the loop) and the stop request: no allocation, no waiting. `Drained::motion`
    /// is the last motion command, `rearm` the first re-arm.
    pub fn drain(&self) -> Drained {
        let mut last = None;
        let mut d = self.drain_with(|e| {
            if e.command == Command::Rearm {
                last.get_or_insert(e.origin);
            }
        });
        d.rearm = last;
        d
    }

    /// As [`Inbox::drain`], but every motion command and re-arm, in the order sent, goes to
    /// `each` too (the executor arbitrates them one by one, [`crate::authority`]).
    pub fn drain_with(&self, mut each: impl FnMut(&Entry)) -> Drained {
        let mut d = Drained::default();
        let stop = self.counters.stop.swap(0, Ordering::AcqRel);
        d.stop = origin_from_code(stop);
        let mut n_settings = 0;
        for _ in 0..self.queue.capacity() {
            if n_settings == MAX_SETTINGS {
                break;
            }
            let Some(e) = self.queue.pop() else { break };
            d.received += 1;
            match e.command {
                Command::Velocity { .. } | Command::Goal { .. } => {
                    each(&e);
                    if d.motion.replace(e).is_some() {
                        d.superseded += 1;
                    }
                }
                // (not queued: see `CommandSender::send_received_at`)
                Command::Stop => {
                    d.stop.get_or_insert(e.origin);
                }
                Command::Rearm | Command::RearmRefused { .. } => each(&e),
                Command::ResetOdometry => {
                    d.reset_odometry.get_or_insert(e.origin);
                }
                Command::Setting(set) => {
                    d.settings[n_settings] = Some((set, e.origin));
                    n_settings += 1;
                }
                Command::Rejected { what, count } if e.origin == Origin::Ros2 => {
                    let slot = &mut d.rejected_ros2[what.index()];
                    *slot = slot.saturating_add(count);
                }
                Command::Rejected { what, count } => {
                    let slot = &mut d.rejected[what.index()];
                    slot.0 = slot.0.saturating_add(count);
                    slot.1 = e.origin.client();
                }
            }
        }
        d
    }

    /// Commands refused so far because the inbox was full.
    pub fn refused(&self) -> u64 {
        self.counters.refused.load(Ordering::Relaxed)
    }

    /// Stop requests so far (every sender's, however many).
    pub fn stops(&self) -> u64 {
        self.counters.stops.load(Ordering::Relaxed)
    }

    /// Publishes the loop's view for the senders: the robot's `phase`, the active `owner`
    /// (origin, priority), the re-arm priorities of `settings`. Allocation-free.
    pub fn publish(
        &self,
        phase: RobotPhase,
        owner: Option<(Origin, u8)>,
        settings: &AuthoritySettings,
    ) {
        let v = &self.counters.view;
        let ps = [
            settings.priority(Origin::Live { client: 0 }, false),
            settings.priority(Origin::Ros2, false),
            settings.priority(Origin::Api, false),
        ];
        for (a, p) in v.priorities.iter().zip(ps) {
            a.store(p, Ordering::Relaxed);
        }
        let code = owner.map_or(0, |(o, p)| origin_code(o) | (u64::from(p) << 48));
        v.owner.store(code, Ordering::Release);
        let ph = match phase {
            RobotPhase::Starting => 1,
            RobotPhase::Armed => 2,
            RobotPhase::SafeStop => 3,
            RobotPhase::Ending => 4,
        };
        v.phase.store(ph, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_motion_command_wins_and_stop_rearm_are_flags() {
        let (inbox, tx) = Inbox::new(16);
        let live = tx.with_origin(Origin::Live { client: 7 });
        live.velocity(0.1, 0.0).unwrap();
        live.goal(1.0, 2.0, 0.5).unwrap();
        tx.velocity(0.2, -0.1).unwrap();
        live.stop();
        tx.rearm().unwrap();
        live.send(Command::Rejected {
            what: Rejection::BadJson,
            count: 3,
        })
        .unwrap();
        let d = inbox.drain();
        assert_eq!(d.received, 5, "the stop is not queued");
        assert_eq!(d.superseded, 2);
        let m = d.motion.unwrap();
        assert_eq!(
            m.command,
            Command::Velocity {
                v_m_s: 0.2,
                omega_rad_s: -0.1
            }
        );
        assert_eq!(m.origin, Origin::Api);
        assert_eq!(d.stop, Some(Origin::Live { client: 7 }));
        assert_eq!(d.rearm, Some(Origin::Api));
        assert_eq!(d.rejected[Rejection::BadJson.index()], (3, 7));
        assert_eq!(inbox.drain(), Drained::default());
    }

    #[test]
    fn ros2_notices_are_kept_apart_from_the_live_servers() {
        let (inbox, tx) = Inbox::new(8);
        let ros2 = tx.with_origin(Origin::Ros2);
        let notice = |what, count| Command::Rejected { what, count };
        ros2.send(notice(Rejection::DdsError, 2)).unwrap();
        ros2.send(notice(Rejection::DdsError, 3)).unwrap();
        tx.with_origin(Origin::Live { client: 4 })
            .send(notice(Rejection::OutOfRange, 1))
            .unwrap();
        let d = inbox.drain();
        assert_eq!(d.rejected_ros2[Rejection::DdsError.index()], 5);
        assert_eq!(d.rejected[Rejection::DdsError.index()], (0, 0));
        assert_eq!(d.rejected[Rejection::OutOfRange.index()], (1, 4));
        assert_eq!(Rejection::DdsError.as_str(), "dds-error");
    }

    #[test]
    fn a_full_inbox_refuses_and_counts_never_blocks() {
        let (inbox, tx) = Inbox::new(4);
        for _ in 0..4 {
            tx.rearm().unwrap();
        }
        assert_eq!(tx.rearm(), Err(SendError::Full { capacity: 4 }));
        assert_eq!(inbox.refused(), 1);
        assert_eq!(inbox.drain().received, 4);
        tx.rearm().unwrap();
    }

    #[test]
    fn stop_gets_through_a_full_inbox_from_any_sender_and_the_first_is_named() {
        let (inbox, tx) = Inbox::new(4);
        let flooder = tx.with_origin(Origin::Live { client: 1 });
        while flooder.velocity(0.3, 0.0).is_ok() {}
        let b = tx.with_origin(Origin::Live { client: 2 });
        for _ in 0..128 {
            b.stop();
            assert!(b.send(Command::Stop).is_ok());
        }
        flooder.stop();
        let d = inbox.drain();
        assert_eq!(d.stop, Some(Origin::Live { client: 2 }));
        assert_eq!(inbox.stops(), 257);
        assert_eq!(inbox.drain().stop, None, "taken once");
    }

    proptest::proptest! {
        /// Stop always gets through: whatever else any sender queues, in whatever amount
        /// (the queue full or not), a stop sent before a drain is in that drain, with the
        /// first stopper's origin, and never refused.
        #[test]
        fn stop_always_wins(
            before in proptest::collection::vec((0u32..4, 0u8..3), 0..64),
            stopper in 0u32..4,
            after in proptest::collection::vec((0u32..4, 0u8..3), 0..64),
        ) {
            let (inbox, tx) = Inbox::new(8);
            let send = |(client, what): (u32, u8)| {
                let s = tx.with_origin(Origin::Live { client });
                let _ = match what {
                    0 => s.velocity(0.1, 0.0),
                    1 => s.goal(1.0, 0.0, 0.0),
                    _ => s.rearm(),
                };
            };
            before.into_iter().for_each(send);
            let stop = tx.with_origin(Origin::Live { client: 100 + stopper });
            stop.stop();
            proptest::prop_assert!(stop.send(Command::Stop).is_ok());
            after.into_iter().for_each(send);
            let d = inbox.drain();
            proptest::prop_assert_eq!(d.stop, Some(Origin::Live { client: 100 + stopper }));
            proptest::prop_assert_eq!(inbox.drain().stop, None);
        }
    }

    #[test]
    fn a_rearm_the_loop_would_refuse_is_refused_at_the_sender_with_its_reason() {
        let (inbox, tx) = Inbox::new(8);
        let a = tx.with_origin(Origin::Live { client: 1 });
        let b = tx.with_origin(Origin::Live { client: 2 });
        let s = AuthoritySettings::default();
        // nothing published yet (no loop): queued, the loop decides
        assert!(b.rearm().is_ok());
        inbox.publish(RobotPhase::Armed, None, &s);
        let e = b.rearm().unwrap_err();
        assert_eq!(e, SendError::Refused(Refusal::RearmWhileArmed));
        assert!(e.to_string().contains("armed"), "{e}");
        inbox.publish(RobotPhase::SafeStop, Some((a.origin(), 30)), &s);
        let e = b.rearm().unwrap_err();
        assert!(e.to_string().contains("live client 1"), "{e}");
        assert!(a.rearm().is_ok(), "the owner may");
        assert!(tx.rearm().is_ok(), "the API (priority 50) may");
        inbox.publish(RobotPhase::SafeStop, None, &s);
        assert!(b.rearm().is_ok());
    }

    #[test]
    fn non_finite_fields_are_refused_with_their_name() {
        let (inbox, tx) = Inbox::new(4);
        assert!(matches!(
            tx.velocity(f64::NAN, 0.0),
            Err(SendError::NonFinite { field: "v_m_s", .. })
        ));
        let e = tx.goal(0.0, f64::INFINITY, 0.0).unwrap_err();
        assert!(e.to_string().contains("y_m"), "{e}");
        assert_eq!(inbox.drain().received, 0);
    }

    #[test]
    fn many_threads_send_at_once() {
        let (inbox, tx) = Inbox::new(DEFAULT_INBOX_CAPACITY);
        let threads: Vec<_> = (0..4)
            .map(|i| {
                let s = tx.with_origin(Origin::Live { client: i });
                std::thread::spawn(move || {
                    let mut ok = 0u32;
                    for k in 0..1000 {
                        if s.velocity(f64::from(k), 0.0).is_ok() {
                            ok += 1;
                        }
                    }
                    ok
                })
            })
            .collect();
        let mut got = 0u64;
        let mut sent = 0u64;
        loop {
            got += u64::from(inbox.drain().received);
            if threads.iter().all(|t| t.is_finished()) {
                break;
            }
        }
        for t in threads {
            sent += u64::from(t.join().unwrap());
        }
        got += u64::from(inbox.drain().received);
        assert_eq!(got, sent);
        assert_eq!(sent + inbox.refused(), 4000);
    }
}
