//! The executor's end of the command path ([`crate::inbox`]): once a cycle, before the
//! supervisor decides, take what outside sources queued.
//!
//! - Every velocity, goal and re-arm passes the command arbiter ([`crate::authority`]): one
//!   source holds command authority at a time, nothing is followed while the robot is not
//!   armed or that was received before it was (re-)armed, re-arm only clears a safe stop.
//!   Refusals are logged per episode (`command-refused` when one begins, `command-refused-total`
//!   with its count when it ends), a change of owner as `authority`.
//! - The last velocity or goal let through goes to the controller
//!   ([`rmp_control::Controller::command`]); only the `external` controller follows it, and its
//!   output then passes the supervisor and the `SafetyFilter` like any controller's. A
//!   built-in controller refuses it (logged once).
//! - Stop (an atomic request, never refused) and a re-arm let through become the supervisor's
//!   own request inputs (`stop_requested`, `rearm_requested`), the same as SIGINT and SIGUSR1.
//! - A safe stop or a controlled stop drops what the controller holds
//!   ([`rmp_control::Controller::drop_commands`]).
//! - Refused client traffic reported by the live server is logged on `/events`
//!   (`live-rejected`), refused input and DDS failures of the ROS 2 bridge as `ros2-rejected`.
//!
//! Allocation-free: the inbox entries are `Copy`, the events use the log's fixed buffers.

use rmp_control::VelocityCommand;
use rmp_control::external::ExternalCommand;
use rmp_model::Pose;

use super::{Executor, t_s_ns};
use crate::authority::{Arbiter, EpisodeKey, Granted, RefusalEpisodes, Report, RobotPhase};
use crate::bus::Bus;
use crate::clock::Clock;
use crate::inbox::{Command, Entry, Inbox, Origin, Rejection, Setting};
use crate::supervisor::State;
use rmp_log::{EventKind, EventLevel, EventRecord};

/// How long an owner keeps authority without sending when the controller holds no outside
/// commands (it follows none anyway), s: the `external` controller's default
/// `motor_timeout_s`.
const DEFAULT_HOLD_S: f64 = 0.5;

/// What the supervisor is asked this cycle by outside sources.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Requests {
    /// A controlled stop (latched: once asked, the run stops, as after SIGINT).
    pub stop: bool,
    /// A re-arm (this cycle only, as SIGUSR1).
    pub rearm: bool,
}

/// The command path's state in the executor.
#[derive(Debug, Default)]
pub(super) struct CommandPath {
    pub(super) inbox: Option<Inbox>,
    arbiter: Option<Arbiter>,
    episodes: RefusalEpisodes,
    stop_latched: bool,
    refusal_logged: bool,
}

impl CommandPath {
    /// The robot was (re-)armed at `t_s`.
    pub(super) fn armed(&mut self, t_s: f64) {
        if let Some(a) = self.arbiter.as_mut() {
            a.armed(t_s);
        }
    }

    /// The goal being driven to was reached at `t_s`.
    pub(super) fn goal_done(&mut self, t_s: f64) {
        if let Some(a) = self.arbiter.as_mut() {
            a.goal_done(t_s);
        }
    }

    /// Outside commands refused so far (every refusal of the arbiter).
    pub(super) fn refused(&self) -> u64 {
        self.episodes.total
    }
}

/// The supervisor's state as the arbiter sees it.
fn phase_of(s: State) -> RobotPhase {
    match s {
        State::Waiting | State::Starting(_) => RobotPhase::Starting,
        State::Running | State::Degraded => RobotPhase::Armed,
        State::SafeStop(_) => RobotPhase::SafeStop,
        State::Stopping | State::Failed(_) | State::Finished => RobotPhase::Ending,
    }
}

/// Where on the run's time line a command received at `received_ns` (`CLOCK_MONOTONIC`)
/// falls: never after this cycle's time; in virtual time, this cycle's time.
fn received_s(is_virtual: bool, start_ns: u64, received_ns: u64, t_s: f64) -> f64 {
    if is_virtual {
        return t_s;
    }
    let s = received_ns.saturating_sub(start_ns) as f64 * 1e-9;
    s.min(t_s)
}

impl<B: Bus, C: Clock> Executor<B, C> {
    /// Attaches the inbox that outside sources (the live server, a library user) push commands
    /// into; the loop drains it once a cycle. The arbiter takes the priorities of
    /// `executor.authority` and the controller's command timeout as its hold time.
    pub fn attach_inbox(&mut self, inbox: Inbox) {
        let hold_s = self
            .control
            .controller()
            .command_timeout_s()
            .unwrap_or(DEFAULT_HOLD_S);
        self.commands.arbiter = Some(Arbiter::new(self.settings.authority, hold_s));
        self.commands.inbox = Some(inbox);
    }

    /// Outside commands the arbiter refused so far (not-owner, not-armed, stale, re-arm).
    pub fn commands_refused(&self) -> u64 {
        self.commands.refused()
    }

    /// Drops what the controller holds and ends the goal hold (a safe stop, a controlled
    /// stop): after a re-arm only a new command moves the robot.
    pub(super) fn drop_held_commands(&mut self) {
        self.control.controller_mut().drop_commands();
        if let Some(a) = self.commands.arbiter.as_mut() {
            a.disarmed();
        }
    }

    /// Publishes the supervisor's phase and the active owner for the senders' answers.
    pub(super) fn publish_authority(&mut self, t_s: f64) {
        let phase = phase_of(self.supervisor.state());
        let (Some(inbox), Some(a)) = (self.commands.inbox.as_ref(), self.commands.arbiter.as_ref())
        else {
            return;
        };
        inbox.publish(
            phase,
            a.owner(t_s).map(|o| (o.origin, o.priority)),
            a.settings(),
        );
    }

    /// Drains the inbox through the arbiter: the last motion command let through, the first
    /// re-arm let through, the stop request and the notices; refusals counted per episode.
    fn arbitrate(&mut self, t_s: f64) -> Option<(crate::inbox::Drained, Option<(Entry, Granted)>)> {
        let phase = phase_of(self.supervisor.state());
        let (is_virtual, start_ns) = (self.clock.is_virtual(), self.start_ns);
        let CommandPath {
            inbox: Some(inbox),
            arbiter: Some(arbiter),
            episodes,
            ..
        } = &mut self.commands
        else {
            return None;
        };
        let mut motion = None;
        let mut rearm = None;
        let mut d = inbox.drain_with(|e| {
            let goal = matches!(e.command, Command::Goal { .. });
            let verdict = if let Command::RearmRefused { why } = e.command {
                Err(why)
            } else if e.command == Command::Rearm {
                arbiter.rearm(e.origin, t_s, phase).map(|()| {
                    rearm.get_or_insert(e.origin);
                })
            } else {
                let rx_s = received_s(is_virtual, start_ns, e.received_ns, t_s);
                arbiter
                    .motion(e.origin, goal, rx_s, t_s, phase)
                    .map(|g| motion = Some((*e, g)))
            };
            if let Err(refusal) = verdict {
                let key = EpisodeKey {
                    refusal,
                    origin: e.origin,
                    rearm: matches!(e.command, Command::Rearm | Command::RearmRefused { .. }),
                };
                episodes.note(key, t_s);
            }
        });
        d.rearm = rearm;
        Some((d, motion))
    }

    /// Logs refusal episodes that began, and those that ended (all of them when `all`).
    pub(super) fn report_refusals(&mut self, k: u64, t_s: f64, all: bool) {
        let Some(hold_s) = self.commands.arbiter.as_ref().map(Arbiter::hold_s) else {
            return;
        };
        let t_ns = t_s_ns(t_s);
        let hold = if all { -1.0 } else { hold_s };
        while let Some(r) = self.commands.episodes.next_report(t_s, hold) {
            let (kind, msg, ep) = match r {
                Report::Began(ep) => (
                    EventKind::CommandRefused,
                    "outside command refused (command authority; more of the same counted)",
                    ep,
                ),
                Report::Ended(ep) => (
                    EventKind::CommandRefusedTotal,
                    "refusals of one episode (same reason, same source)",
                    ep,
                ),
            };
            let what = if ep.key.rearm { "rearm" } else { "command" };
            let e = EventRecord::new(k, t_ns, EventLevel::Warning, kind, msg)
                .with_detail(format_args!(
                    "{}: {what} from {}{}",
                    ep.key.refusal.as_str(),
                    ep.key.origin,
                    OwnerNote(ep.key.refusal)
                ))
                .with_origin(ep.key.origin)
                .with_value(f64::from(ep.count));
            self.event(e);
        }
        let overflow = std::mem::take(&mut self.commands.episodes.overflow);
        if overflow > 0 {
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::CommandRefusedTotal,
                "refusals of one episode (same reason, same source)",
            )
            .with_detail(format_args!("more sources than episode slots"))
            .with_value(f64::from(overflow));
            self.event(e);
        }
    }

    /// Drains the inbox (see the module docs).
    pub(super) fn take_commands(&mut self, k: u64, t_s: f64) -> Requests {
        let Some((d, motion)) = self.arbitrate(t_s) else {
            return Requests::default();
        };
        let t_ns = t_s_ns(t_s);
        if let Some((m, granted)) = motion
            && d.stop.is_none()
        {
            if let Some(from) = granted.taken_from {
                self.log_authority(k, t_ns, &m, from);
            }
            self.hand_to_controller(k, t_s, &m);
        }
        self.report_refusals(k, t_s, false);
        if let Some(origin) = d.stop
            && !self.commands.stop_latched
        {
            self.commands.stop_latched = true;
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::StopRequested,
                "controlled stop requested from outside",
            )
            .with_detail(format_args!(
                "{} client {}",
                origin.as_str(),
                origin.client()
            ))
            .with_origin(origin);
            self.event(e);
        }
        if let Some(origin) = d.rearm {
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::RearmRequested,
                "re-arm of the safe stop requested from outside (authority checked)",
            )
            .with_detail(format_args!(
                "{} client {}",
                origin.as_str(),
                origin.client()
            ))
            .with_origin(origin);
            self.event(e);
        }
        for what in Rejection::ALL {
            let (count, client) = d.rejected[what.index()];
            if count > 0 {
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::LiveRejected,
                    "live client traffic refused",
                )
                .with_detail(format_args!("{} from client {client}", what.as_str()))
                .with_value(f64::from(count));
                self.event(e);
            }
        }
        for what in Rejection::ALL {
            let count = d.rejected_ros2[what.index()];
            if count > 0 {
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::Ros2Rejected,
                    "ROS 2 input refused or DDS degraded (the robot is not stopped for it)",
                )
                .with_detail(format_args!("{}", what.as_str()))
                .with_value(f64::from(count));
                self.event(e);
            }
        }
        for (set, origin) in d.settings.iter().flatten() {
            self.apply_setting(k, t_ns, *set, *origin);
        }
        if let Some(origin) = d.reset_odometry {
            match self.reset_refusal(origin, t_s) {
                None => self.reset_odometry(k, t_ns, origin),
                Some(why) => self.event(
                    EventRecord::new(
                        k,
                        t_ns,
                        EventLevel::Warning,
                        EventKind::CommandRefused,
                        crate::inbox::ODOMETRY_RESET_REFUSED,
                    )
                    .with_detail(format_args!("{origin}: {why}"))
                    .with_origin(origin),
                ),
            }
        }
        Requests {
            stop: self.commands.stop_latched,
            rearm: d.rearm.is_some(),
        }
    }

    /// Why an odometry reset from `origin` is refused now, if it is: a goal is being driven to
    /// (its target is in the odometry frame: a reset would move it under the robot), or another
    /// source holds command authority (it drives by this frame). Static texts: no allocation.
    fn reset_refusal(&self, origin: Origin, t_s: f64) -> Option<&'static str> {
        let owner = self.commands.arbiter.as_ref()?.owner(t_s)?;
        if owner.goal_active {
            Some("a goal is being driven to in the odometry frame")
        } else if owner.origin != origin {
            Some("another source holds command authority")
        } else {
            None
        }
    }

    /// `~/reset_odometry`: the pose estimate restarts at the initial pose (the next status set
    /// is the new baseline, so the pose moves once and the velocities do not jump), logged as
    /// `odometry-reset` with the pose it left.
    fn reset_odometry(&mut self, k: u64, t_ns: u64, origin: Origin) {
        let was = self.control.pose();
        self.control.reset_odometry();
        let to = self.control.initial_pose();
        let e = EventRecord::new(
            k,
            t_ns,
            EventLevel::Info,
            EventKind::OdometryReset,
            "odometry restarted at the initial pose",
        )
        .with_detail(format_args!(
            "{origin}: ({:.3}, {:.3}, {:.3}) -> ({:.2}, {:.2}, {:.2})",
            was.x_m, was.y_m, was.theta_rad, to.x_m, to.y_m, to.theta_rad
        ))
        .with_origin(origin)
        .with_value(was.x_m)
        .with_value(was.y_m)
        .with_value(was.theta_rad);
        self.event(e);
    }

    /// Applies a run-time setting through the safety filter or the controller (which check it
    /// again), logged as `parameter-set` (a warning when refused, with the reason).
    fn apply_setting(&mut self, k: u64, t_ns: u64, set: Setting, origin: Origin) {
        let (name, value, second, verdict): (&str, f64, Option<f64>, Result<(), &str>) = match set {
            Setting::SpeedLimits {
                max_v_m_s,
                max_omega_rad_s,
            } => {
                let r = self
                    .control
                    .filter_mut()
                    .set_speed_limits(max_v_m_s, max_omega_rad_s);
                ("limits.max_v_m_s", max_v_m_s, Some(max_omega_rad_s), r)
            }
            Setting::MotorTimeout(s) => {
                let ok = self.control.controller_mut().set_command_timeout_s(s);
                if ok && let Some(a) = self.commands.arbiter.as_mut() {
                    // The arbiter's hold is the controller's command timeout.
                    a.set_hold_s(s);
                }
                let r = if ok {
                    Ok(())
                } else {
                    Err(
                        "the controller takes no outside commands, or not finite, > 0 and at most the configured hold",
                    )
                };
                ("motor_timeout_s", s, None, r)
            }
            Setting::Applied { name, value } => (name, value, None, Ok(())),
        };
        let (level, msg) = match verdict {
            Ok(()) => (EventLevel::Info, "run-time setting changed"),
            Err(_) => (EventLevel::Warning, "run-time setting refused by the loop"),
        };
        let e = EventRecord::new(k, t_ns, level, EventKind::ParameterSet, msg)
            .with_detail(format_args!(
                "{name} = {value}{}{} from {origin}{}{}",
                if second.is_some() {
                    ", limits.max_omega_rad_s = "
                } else {
                    ""
                },
                OptValue(second),
                if verdict.is_err() { ": " } else { "" },
                verdict.err().unwrap_or("")
            ))
            .with_origin(origin)
            .with_value(value);
        let e = match second {
            Some(w) => e.with_value(w),
            None => e,
        };
        self.event(e);
    }

    /// Logs that command authority changed hands with `m` (from `from`: None, nobody).
    fn log_authority(&mut self, k: u64, t_ns: u64, m: &Entry, from: Option<crate::inbox::Origin>) {
        let e = EventRecord::new(
            k,
            t_ns,
            EventLevel::Info,
            EventKind::Authority,
            "command authority taken (others are refused until it is quiet)",
        );
        let e = match from {
            Some(f) => e.with_detail(format_args!("{} (from {f})", m.origin)),
            None => e.with_detail(format_args!("{}", m.origin)),
        }
        .with_origin(m.origin);
        self.event(e);
    }

    fn hand_to_controller(&mut self, k: u64, t_s: f64, m: &Entry) {
        let cmd = match m.command {
            Command::Velocity { v_m_s, omega_rad_s } => ExternalCommand::Velocity {
                command: VelocityCommand::new(v_m_s, omega_rad_s),
                received_s: received_s(self.clock.is_virtual(), self.start_ns, m.received_ns, t_s),
            },
            Command::Goal {
                x_m,
                y_m,
                theta_rad,
            } => ExternalCommand::Goal {
                pose: Pose::new(x_m, y_m, theta_rad),
            },
            _ => return,
        };
        let taken = self.control.controller_mut().command(&cmd);
        let t_ns = t_s_ns(t_s);
        if !taken {
            if !self.commands.refusal_logged {
                self.commands.refusal_logged = true;
                let name = self.control.controller().name();
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::CommandIgnored,
                    "outside command ignored: the controller does not take them (use --controller external)",
                )
                .with_detail(format_args!("{name}; from {}", m.origin.as_str()));
                self.event(e);
            }
            return;
        }
        if let ExternalCommand::Goal { pose } = cmd {
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::Goal,
                "goal pose received",
            )
            .with_detail(format_args!(
                "x {:.3} m, y {:.3} m, theta {:.3} rad from {} client {}",
                pose.x_m,
                pose.y_m,
                pose.theta_rad,
                m.origin.as_str(),
                m.origin.client()
            ))
            .with_value(pose.x_m)
            .with_value(pose.y_m)
            .with_value(pose.theta_rad);
            self.event(e);
        }
    }
}

/// A number, or nothing.
struct OptValue(Option<f64>);

impl std::fmt::Display for OptValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(v) => write!(f, "{v}"),
            None => Ok(()),
        }
    }
}

/// "; <owner> owns" after a not-owner refusal (nothing otherwise).
struct OwnerNote(crate::authority::Refusal);

impl std::fmt::Display for OwnerNote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            crate::authority::Refusal::NotOwner { owner } => write!(f, "; {owner} owns"),
            _ => Ok(()),
        }
    }
}
