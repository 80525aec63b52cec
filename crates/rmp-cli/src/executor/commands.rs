//! The executor's end of the command path ([`crate::inbox`]): once a cycle, before the
//! supervisor decides, take what outside sources queued.
//!
//! - The last velocity or goal goes to the controller ([`rmp_control::Controller::command`]);
//!   only the `external` controller follows it, and its output then passes the supervisor and
//!   the `SafetyFilter` like any controller's. A built-in controller refuses it (logged once).
//! - Stop and re-arm become the supervisor's own request inputs (`stop_requested`,
//!   `rearm_requested`), the same as SIGINT and SIGUSR1: the supervisor's rules decide.
//! - Refused client traffic reported by the live server is logged on `/events`
//!   (`live-rejected`), refused input and DDS failures of the ROS 2 bridge as `ros2-rejected`.
//!
//! Allocation-free: the inbox entries are `Copy`, the events use the log's fixed buffers.

use rmp_control::VelocityCommand;
use rmp_control::external::ExternalCommand;
use rmp_model::Pose;

use super::{Executor, t_s_ns};
use crate::bus::Bus;
use crate::clock::Clock;
use crate::inbox::{Command, Entry, Inbox, Rejection};
use crate::log::{EventLevel, EventRecord};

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
    stop_latched: bool,
    refusal_logged: bool,
}

impl<B: Bus, C: Clock> Executor<B, C> {
    /// Attaches the inbox that outside sources (the live server, a library user) push commands
    /// into; the loop drains it once a cycle.
    pub fn attach_inbox(&mut self, inbox: Inbox) {
        self.commands.inbox = Some(inbox);
    }

    /// Where on the run's time line a command received at `received_ns` (`CLOCK_MONOTONIC`)
    /// falls: never after this cycle's time; in virtual time, this cycle's time.
    fn received_s(&mut self, received_ns: u64, t_s: f64) -> f64 {
        if self.clock.is_virtual() {
            return t_s;
        }
        let s = received_ns.saturating_sub(self.start_ns) as f64 * 1e-9;
        s.min(t_s)
    }

    /// Drains the inbox (see the module docs).
    pub(super) fn take_commands(&mut self, k: u64, t_s: f64) -> Requests {
        let Some(d) = self.commands.inbox.as_ref().map(Inbox::drain) else {
            return Requests::default();
        };
        let t_ns = t_s_ns(t_s);
        if let Some(m) = d.motion {
            self.hand_to_controller(k, t_s, &m);
        }
        if let Some(origin) = d.stop
            && !self.commands.stop_latched
        {
            self.commands.stop_latched = true;
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                "stop-requested",
                "controlled stop requested from outside",
            )
            .with_detail(format_args!(
                "{} client {}",
                origin.as_str(),
                origin.client()
            ));
            self.event(e);
        }
        if let Some(origin) = d.rearm {
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                "rearm-requested",
                "re-arm requested from outside (the supervisor decides)",
            )
            .with_detail(format_args!(
                "{} client {}",
                origin.as_str(),
                origin.client()
            ));
            self.event(e);
        }
        for what in Rejection::ALL {
            let (count, client) = d.rejected[what.index()];
            if count > 0 {
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    "live-rejected",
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
                    "ros2-rejected",
                    "ROS 2 input refused or DDS degraded (the robot is not stopped for it)",
                )
                .with_detail(format_args!("{}", what.as_str()))
                .with_value(f64::from(count));
                self.event(e);
            }
        }
        Requests {
            stop: self.commands.stop_latched,
            rearm: d.rearm.is_some(),
        }
    }

    fn hand_to_controller(&mut self, k: u64, t_s: f64, m: &Entry) {
        let cmd = match m.command {
            Command::Velocity { v_m_s, omega_rad_s } => ExternalCommand::Velocity {
                command: VelocityCommand::new(v_m_s, omega_rad_s),
                received_s: self.received_s(m.received_ns, t_s),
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
                    "command-ignored",
                    "outside command ignored: the controller does not take them (use --controller external)",
                )
                .with_detail(format_args!("{name}; from {}", m.origin.as_str()));
                self.event(e);
            }
            return;
        }
        if let ExternalCommand::Goal { pose } = cmd {
            let e = EventRecord::new(k, t_ns, EventLevel::Info, "goal", "goal pose received")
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
