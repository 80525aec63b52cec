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
//! An entry is a [`Command`] (velocity, goal pose, stop, re-arm — or a [`Rejection`] notice
//! from a source that refused malformed traffic, so the loop logs it on `/events`), its
//! [`Origin`] and its receive time (`CLOCK_MONOTONIC` ns, the clock of a real-time run).
//! Draining allocates nothing and never waits: the executor takes what is there each cycle,
//! keeps the *last* motion command (a velocity or a goal replaces any older one), and turns
//! stop and re-arm into the supervisor's own request inputs — so every command from outside
//! ends in the supervisor and the `SafetyFilter` like the built-in controllers' do.
//!
//! Library use:
//!
//! ```
//! use rmp_cli::inbox::{Inbox, Origin};
//! let (inbox, sender) = Inbox::new(64);
//! let api = sender.with_origin(Origin::Api);
//! api.velocity(0.3, 0.1).unwrap();
//! api.goal(1.0, 0.5, 0.0).unwrap();
//! let d = inbox.drain();
//! assert_eq!(d.received, 2);
//! assert!(matches!(d.motion.map(|m| m.command), Some(rmp_cli::inbox::Command::Goal { .. })));
//! ```
//! (`Executor::attach_inbox(inbox)` hands the inbox to a run; the sender may go to any thread.)

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_queue::ArrayQueue;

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
        }
    }

    /// Every kind, in a fixed order (for counters indexed by kind).
    pub const ALL: [Rejection; 8] = [
        Rejection::BadJson,
        Rejection::WrongSchema,
        Rejection::UnknownChannel,
        Rejection::TooLarge,
        Rejection::Flood,
        Rejection::OutOfRange,
        Rejection::InboxFull,
        Rejection::DdsError,
    ];

    /// Index into [`Rejection::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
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
    /// A source refused `count` messages of this kind since its last notice (the loop logs it
    /// on `/events`).
    Rejected {
        /// What was wrong.
        what: Rejection,
        /// How many.
        count: u32,
    },
}

/// Where a command came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Origin {
    /// A client of the live server (its connection id).
    Live {
        /// The server's client id.
        client: u32,
    },
    /// The ROS 2 bridge.
    Ros2,
    /// A program using rmp-cli as a library.
    Api,
}

impl Origin {
    /// Kebab-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Origin::Live { .. } => "live",
            Origin::Ros2 => "ros2",
            Origin::Api => "api",
        }
    }

    /// The live client id, or 0.
    pub fn client(self) -> u32 {
        match self {
            Origin::Live { client } => client,
            _ => 0,
        }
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
    /// A field is NaN or infinite.
    #[error("command field `{field}` is not finite: {value}")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

#[derive(Debug, Default)]
struct Counters {
    sent: AtomicU64,
    refused: AtomicU64,
}

/// The sending end (any thread; clone it freely). Never blocks.
#[derive(Debug, Clone)]
pub struct CommandSender {
    queue: Arc<ArrayQueue<Entry>>,
    counters: Arc<Counters>,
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

    /// Queues `command` received at `received_ns` (`CLOCK_MONOTONIC`).
    pub fn send_received_at(&self, command: Command, received_ns: Nanos) -> Result<(), SendError> {
        check_finite(&command)?;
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

    /// A controlled stop.
    pub fn stop(&self) -> Result<(), SendError> {
        self.send(Command::Stop)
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
    /// A stop was asked for (and by whom, first).
    pub stop: Option<Origin>,
    /// A re-arm was asked for (and by whom, first).
    pub rearm: Option<Origin>,
    /// Rejection notices of the live server, by [`Rejection::index`]: (count, last client).
    pub rejected: [(u32, u32); Rejection::ALL.len()],
    /// Rejection notices of the ROS 2 bridge, by [`Rejection::index`]: count.
    pub rejected_ros2: [u32; Rejection::ALL.len()],
}

/// The control thread's end. Drain it once a cycle.
#[derive(Debug)]
pub struct Inbox {
    queue: Arc<ArrayQueue<Entry>>,
    counters: Arc<Counters>,
}

impl Inbox {
    /// An inbox of `capacity` entries (≥ 1) and its first sender (origin [`Origin::Api`]).
    pub fn new(capacity: usize) -> (Self, CommandSender) {
        let queue = Arc::new(ArrayQueue::new(capacity.max(1)));
        let counters = Arc::new(Counters::default());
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
    /// cannot hold the loop): no allocation, no waiting.
    pub fn drain(&self) -> Drained {
        let mut d = Drained::default();
        for _ in 0..self.queue.capacity() {
            let Some(e) = self.queue.pop() else { break };
            d.received += 1;
            match e.command {
                Command::Velocity { .. } | Command::Goal { .. } => {
                    if d.motion.replace(e).is_some() {
                        d.superseded += 1;
                    }
                }
                Command::Stop => {
                    d.stop.get_or_insert(e.origin);
                }
                Command::Rearm => {
                    d.rearm.get_or_insert(e.origin);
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
        live.stop().unwrap();
        tx.rearm().unwrap();
        live.send(Command::Rejected {
            what: Rejection::BadJson,
            count: 3,
        })
        .unwrap();
        let d = inbox.drain();
        assert_eq!(d.received, 6);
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
            tx.stop().unwrap();
        }
        assert_eq!(tx.stop(), Err(SendError::Full { capacity: 4 }));
        assert_eq!(inbox.refused(), 1);
        assert_eq!(inbox.drain().received, 4);
        tx.stop().unwrap();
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
