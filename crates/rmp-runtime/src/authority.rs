//! Command authority: one owner of the robot's motion at a time, as ROS's `twist_mux` does.
//!
//! Every motion command (a velocity or a goal) and every re-arm from outside the process comes
//! from an [`Origin`] — a live client (each client id its own source), the ROS 2 bridge, a
//! program using rmp-cli as a library. The [`Arbiter`] decides, on the control thread, once
//! per command, with the run's own times (virtual time too: it is clock-free):
//!
//! - **One owner.** The first source to send a motion command holds authority; it keeps it
//!   while it sends, and while a goal it sent is being driven to. Another source's command is
//!   refused ([`Refusal::NotOwner`]) until the owner has been quiet for `hold_s` (the external
//!   controller's `motor_timeout_s`: the time its last velocity is held) — unless the other
//!   source has a strictly higher priority ([`AuthoritySettings`]), which takes authority
//!   over at once (the operator's teleop over a goal, by default).
//! - **Stop always wins**, from anyone: it never reaches the arbiter (see
//!   [`crate::inbox`]: an atomic request that no flood can fill).
//! - **A safe stop drops what is held**: the goal hold ends and the executor empties the
//!   controller ([`rmp_control::Controller::drop_commands`]); while the robot is not armed
//!   every motion command is refused ([`Refusal::NotArmed`]); once (re-)armed, a command
//!   received before that moment is refused as [`Refusal::Stale`] — the robot stands still
//!   until a command *sent after the re-arm* arrives.
//! - **Re-arm clears only a latched safe stop**: while armed or starting it is refused
//!   ([`Refusal::RearmWhileArmed`], [`Refusal::RearmNotStopped`]), and from a source other
//!   than an active owner (of equal or higher priority) too ([`Refusal::NotOwner`]).
//!   SIGUSR1, the local operator's re-arm, does not pass here.
//!
//! A refusal is counted in [`RefusalEpisodes`]: one `/events` record when an episode of the
//! same reason from the same source begins, one with its count when it ends (`hold_s` without
//! another) — a flood of refused commands costs two log lines, not one per message.
//!
//! Allocation-free and `Copy` throughout (the control thread runs it).

use serde::{Deserialize, Serialize};

use crate::inbox::Origin;

/// Priorities of the command sources (`[executor.authority]`): a source with a strictly higher
/// priority takes authority from the owner at once; equal or lower waits until the owner is
/// quiet. Stop is not subject to them (it always wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthoritySettings {
    /// `/cmd_vel` of a live (Foxglove) client: the operator's teleop. Default 30.
    pub live_cmd_vel: u8,
    /// `/goal_pose` of a live client. Default 20 (teleop takes over a goal drive).
    pub live_goal: u8,
    /// `/cmd_vel` of the ROS 2 bridge. Default 30.
    pub ros2_cmd_vel: u8,
    /// `/goal_pose` of the ROS 2 bridge. Default 20.
    pub ros2_goal: u8,
    /// A program using rmp-cli as a library (it built the run). Default 50.
    pub api: u8,
}

impl Default for AuthoritySettings {
    fn default() -> Self {
        Self {
            live_cmd_vel: 30,
            live_goal: 20,
            ros2_cmd_vel: 30,
            ros2_goal: 20,
            api: 50,
        }
    }
}

impl AuthoritySettings {
    /// The priority of a motion command (`goal`: a goal pose) from `origin`; a re-arm counts
    /// as the origin's velocity command.
    pub fn priority(&self, origin: Origin, goal: bool) -> u8 {
        match (origin, goal) {
            (Origin::Live { .. }, false) => self.live_cmd_vel,
            (Origin::Live { .. }, true) => self.live_goal,
            (Origin::Ros2, false) => self.ros2_cmd_vel,
            (Origin::Ros2, true) => self.ros2_goal,
            (Origin::Api, _) => self.api,
        }
    }
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Another source holds authority (and is not quiet, and not of lower priority).
    NotOwner {
        /// Who holds it.
        owner: Origin,
    },
    /// A motion command while the robot is not armed (starting, safe stop, stopping).
    NotArmed,
    /// A motion command received before the robot was (re-)armed.
    Stale,
    /// A re-arm while the robot is armed (nothing to clear).
    RearmWhileArmed,
    /// A re-arm while the robot is neither armed nor in a latched safe stop (the handshake
    /// runs, or the run is stopping).
    RearmNotStopped,
}

impl Refusal {
    /// Kebab-case name (the `/events` detail starts with it).
    pub fn as_str(self) -> &'static str {
        match self {
            Refusal::NotOwner { .. } => "not-owner",
            Refusal::NotArmed => "not-armed",
            Refusal::Stale => "stale",
            Refusal::RearmWhileArmed => "rearm-while-armed",
            Refusal::RearmNotStopped => "rearm-not-stopped",
        }
    }

    /// The reason in words.
    pub fn text(self) -> &'static str {
        match self {
            Refusal::NotOwner { .. } => "another source holds command authority",
            Refusal::NotArmed => "the robot is not armed",
            Refusal::Stale => "received before the robot was (re-)armed",
            Refusal::RearmWhileArmed => "the robot is armed: re-arm only clears a safe stop",
            Refusal::RearmNotStopped => "no latched safe stop to clear",
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::NotOwner { owner } => write!(f, "{owner} holds command authority"),
            other => f.write_str(other.text()),
        }
    }
}

/// Where the robot is, as far as the arbiter cares (the supervisor's state, coarsely).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotPhase {
    /// The start-up handshake runs (at start or after a re-arm).
    Starting,
    /// Armed: commands are followed.
    Armed,
    /// A latched safe stop: zero until re-armed.
    SafeStop,
    /// Stopping, failed or finished: nothing more to follow.
    Ending,
}

/// The source holding authority.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Owner {
    /// Who.
    pub origin: Origin,
    /// The priority of its last command.
    pub priority: u8,
    /// When it last sent (the cycle time that took its last command), s.
    pub last_s: f64,
    /// A goal it sent is being driven to: it holds authority though it sends nothing.
    pub goal_active: bool,
}

/// A command the arbiter let through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Granted {
    /// Authority changed hands with this command: from whom (None: nobody held it).
    pub taken_from: Option<Option<Origin>>,
}

/// The arbiter (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct Arbiter {
    settings: AuthoritySettings,
    hold_s: f64,
    owner: Option<Owner>,
    armed_s: Option<f64>,
}

impl Arbiter {
    /// An arbiter with these priorities; an owner is quiet after `hold_s` without a command.
    pub fn new(settings: AuthoritySettings, hold_s: f64) -> Self {
        Self {
            settings,
            hold_s,
            owner: None,
            armed_s: None,
        }
    }

    /// The priorities.
    pub fn settings(&self) -> &AuthoritySettings {
        &self.settings
    }

    /// How long an owner keeps authority without sending, s.
    pub fn hold_s(&self) -> f64 {
        self.hold_s
    }

    /// Sets the hold time (the controller's command timeout changed at run time, a ROS 2
    /// parameter); a value not finite and > 0 is ignored.
    pub fn set_hold_s(&mut self, hold_s: f64) {
        if hold_s.is_finite() && hold_s > 0.0 {
            self.hold_s = hold_s;
        }
    }

    /// The owner at `t_s`, if one holds authority (not quiet).
    pub fn owner(&self, t_s: f64) -> Option<Owner> {
        self.owner.filter(|o| !self.is_quiet(o, t_s))
    }

    fn is_quiet(&self, o: &Owner, t_s: f64) -> bool {
        !o.goal_active && t_s - o.last_s > self.hold_s
    }

    /// Whether `origin` (at priority `p`) may act now, and who held authority if it changes
    /// hands: `Ok(None)` the origin already owns it; `Ok(Some(prev))` it takes it over.
    fn claim(&self, origin: Origin, p: u8, t_s: f64) -> Result<Option<Option<Origin>>, Refusal> {
        match self.owner {
            Some(o) if o.origin == origin => Ok(None),
            Some(o) if self.is_quiet(&o, t_s) => Ok(Some(Some(o.origin))),
            Some(o) if p > o.priority => Ok(Some(Some(o.origin))),
            Some(o) => Err(Refusal::NotOwner { owner: o.origin }),
            None => Ok(Some(None)),
        }
    }

    /// A motion command from `origin` (`goal`: a goal pose), received at `received_s`, taken
    /// by the cycle at `t_s` in `phase`. A source whose command is refused only because the
    /// robot is not armed, or because it was stale, still counts as sending: it keeps (or
    /// takes) authority, so another source cannot re-arm under its stream.
    pub fn motion(
        &mut self,
        origin: Origin,
        goal: bool,
        received_s: f64,
        t_s: f64,
        phase: RobotPhase,
    ) -> Result<Granted, Refusal> {
        let p = self.settings.priority(origin, goal);
        let taken_from = self.claim(origin, p, t_s)?;
        let held_goal = self
            .owner
            .is_some_and(|o| o.origin == origin && o.goal_active);
        let follow = match (phase, self.armed_s) {
            (RobotPhase::Armed, Some(armed_s)) if received_s >= armed_s => Ok(()),
            (RobotPhase::Armed, Some(_)) => Err(Refusal::Stale),
            _ => Err(Refusal::NotArmed),
        };
        self.owner = Some(Owner {
            origin,
            priority: p,
            last_s: t_s,
            // a new goal holds; a velocity ends the owner's goal; a refused command changes
            // nothing that is driven
            goal_active: if follow.is_ok() { goal } else { held_goal },
        });
        follow.map(|()| Granted { taken_from })
    }

    /// A re-arm from `origin` at `t_s` in `phase`.
    pub fn rearm(&mut self, origin: Origin, t_s: f64, phase: RobotPhase) -> Result<(), Refusal> {
        match phase {
            RobotPhase::Armed => return Err(Refusal::RearmWhileArmed),
            RobotPhase::Starting | RobotPhase::Ending => return Err(Refusal::RearmNotStopped),
            RobotPhase::SafeStop => {}
        }
        let p = self.settings.priority(origin, false);
        self.claim(origin, p, t_s).map(|_| ())
    }

    /// The robot was (re-)armed at `t_s`: commands received before are stale.
    pub fn armed(&mut self, t_s: f64) {
        self.armed_s = Some(t_s);
    }

    /// The robot stopped following commands (a safe stop, a controlled stop, a failure): what
    /// was held is dropped — the goal hold ends; the owner keeps authority only while it
    /// goes on sending.
    pub fn disarmed(&mut self) {
        self.armed_s = None;
        if let Some(o) = self.owner.as_mut() {
            o.goal_active = false;
        }
    }

    /// The goal being driven to was reached: its owner now holds authority like any sender,
    /// until quiet.
    pub fn goal_done(&mut self, t_s: f64) {
        if let Some(o) = self.owner.as_mut()
            && o.goal_active
        {
            o.goal_active = false;
            o.last_s = t_s;
        }
    }
}

/// The key of a refusal episode: the reason's kind and the refused source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeKey {
    /// Why.
    pub refusal: Refusal,
    /// Whose command.
    pub origin: Origin,
    /// `true`: a re-arm; `false`: a motion command.
    pub rearm: bool,
}

impl EpisodeKey {
    fn same_kind(&self, other: &EpisodeKey) -> bool {
        self.origin == other.origin
            && self.rearm == other.rearm
            && std::mem::discriminant(&self.refusal) == std::mem::discriminant(&other.refusal)
    }
}

/// One episode of refusals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// What was refused (the latest refusal's details).
    pub key: EpisodeKey,
    /// Refusals so far.
    pub count: u32,
    /// The last one, s.
    pub last_s: f64,
    /// Its beginning was logged.
    pub announced: bool,
}

/// Slots of concurrent episodes (more distinct sources at once are counted together in the
/// overflow).
pub const EPISODE_SLOTS: usize = 4;

/// Refusal episodes: what to log, and when (see the module docs).
#[derive(Debug, Clone, Copy, Default)]
pub struct RefusalEpisodes {
    slots: [Option<Episode>; EPISODE_SLOTS],
    /// Refusals that found no free slot (logged with the next ended episode).
    pub overflow: u32,
    /// Every refusal so far.
    pub total: u64,
}

/// What [`RefusalEpisodes::next_report`] asks to log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Report {
    /// An episode began (its first refusal).
    Began(Episode),
    /// An episode ended (`hold_s` without another refusal): its count.
    Ended(Episode),
}

impl RefusalEpisodes {
    /// Counts one refusal at `t_s`.
    pub fn note(&mut self, key: EpisodeKey, t_s: f64) {
        self.total += 1;
        if let Some(e) = self
            .slots
            .iter_mut()
            .flatten()
            .find(|e| e.key.same_kind(&key))
        {
            e.key = key;
            e.count = e.count.saturating_add(1);
            e.last_s = t_s;
            return;
        }
        match self.slots.iter_mut().find(|s| s.is_none()) {
            Some(slot) => {
                *slot = Some(Episode {
                    key,
                    count: 1,
                    last_s: t_s,
                    announced: false,
                })
            }
            None => self.overflow = self.overflow.saturating_add(1),
        }
    }

    /// The next thing to log at `t_s` (call until None): a new episode's beginning, or the
    /// end of one quiet for more than `hold_s` (`hold_s` < 0: end every episode, at the end
    /// of the run).
    pub fn next_report(&mut self, t_s: f64, hold_s: f64) -> Option<Report> {
        for slot in &mut self.slots {
            let Some(e) = slot.as_mut() else { continue };
            if !e.announced {
                e.announced = true;
                return Some(Report::Began(*e));
            }
            if hold_s < 0.0 || t_s - e.last_s > hold_s {
                let ended = *e;
                *slot = None;
                return Some(Report::Ended(ended));
            }
        }
        None
    }

    /// Episodes open now.
    pub fn open(&self) -> usize {
        self.slots.iter().flatten().count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const A: Origin = Origin::Live { client: 1 };
    const B: Origin = Origin::Live { client: 2 };
    const ARMED: RobotPhase = RobotPhase::Armed;

    fn armed_arbiter() -> Arbiter {
        let mut a = Arbiter::new(AuthoritySettings::default(), 0.5);
        a.armed(0.0);
        a
    }

    #[test]
    fn a_changed_hold_time_is_the_one_an_owner_keeps_authority_for() {
        let mut a = armed_arbiter();
        a.set_hold_s(2.0);
        a.set_hold_s(f64::NAN);
        a.set_hold_s(0.0);
        assert_eq!(a.hold_s(), 2.0);
        assert!(a.motion(A, false, 1.0, 1.0, ARMED).is_ok());
        assert!(a.motion(B, false, 2.9, 2.9, ARMED).is_err());
        assert!(a.motion(B, false, 3.1, 3.1, ARMED).is_ok());
    }

    #[test]
    fn the_first_sender_owns_until_quiet_for_the_hold_time() {
        let mut a = armed_arbiter();
        assert!(a.motion(A, false, 1.0, 1.0, ARMED).is_ok());
        assert_eq!(
            a.motion(B, false, 1.2, 1.2, ARMED),
            Err(Refusal::NotOwner { owner: A })
        );
        assert!(a.motion(A, false, 1.4, 1.4, ARMED).is_ok());
        assert!(a.motion(B, false, 1.85, 1.85, ARMED).is_err());
        // 0.5 s of silence later B takes over
        let g = a.motion(B, false, 1.95, 1.95, ARMED).unwrap();
        assert_eq!(g.taken_from, Some(Some(A)));
        assert_eq!(a.owner(1.95).map(|o| o.origin), Some(B));
    }

    #[test]
    fn a_higher_priority_takes_over_at_once_and_a_goal_holds_while_driven() {
        let mut a = armed_arbiter();
        let ros2 = Origin::Ros2;
        // a ROS 2 goal holds authority while it is driven to …
        assert!(a.motion(ros2, true, 1.0, 1.0, ARMED).is_ok());
        assert!(
            a.motion(Origin::Live { client: 9 }, true, 5.0, 5.0, ARMED)
                .is_err()
        );
        // … teleop (priority 30 > 20) takes over at once
        assert!(a.motion(B, false, 5.0, 5.0, ARMED).is_ok());
        assert!(a.motion(ros2, true, 5.1, 5.1, ARMED).is_err());
        // the API (50) over everyone
        assert!(a.motion(Origin::Api, false, 5.2, 5.2, ARMED).is_ok());
        // a reached goal holds like any sender: until quiet
        let mut a = armed_arbiter();
        assert!(a.motion(A, true, 1.0, 1.0, ARMED).is_ok());
        a.goal_done(3.0);
        assert!(
            a.motion(Origin::Live { client: 5 }, true, 3.4, 3.4, ARMED)
                .is_err()
        );
        assert!(
            a.motion(Origin::Live { client: 5 }, true, 3.6, 3.6, ARMED)
                .is_ok()
        );
    }

    #[test]
    fn rearm_only_in_a_safe_stop_and_only_from_the_owner_or_after_it_went_quiet() {
        let mut a = armed_arbiter();
        assert_eq!(a.rearm(A, 0.5, ARMED), Err(Refusal::RearmWhileArmed));
        assert_eq!(
            a.rearm(A, 0.5, RobotPhase::Starting),
            Err(Refusal::RearmNotStopped)
        );
        assert!(a.motion(A, false, 1.0, 1.0, ARMED).is_ok());
        a.disarmed();
        // A goes on streaming in the safe stop: refused, but it keeps authority
        assert_eq!(
            a.motion(A, false, 1.1, 1.1, RobotPhase::SafeStop),
            Err(Refusal::NotArmed)
        );
        assert_eq!(
            a.rearm(B, 1.2, RobotPhase::SafeStop),
            Err(Refusal::NotOwner { owner: A })
        );
        assert!(a.rearm(A, 1.2, RobotPhase::SafeStop).is_ok());
        assert!(a.rearm(B, 1.7, RobotPhase::SafeStop).is_ok());
    }

    #[test]
    fn after_a_rearm_only_commands_received_after_it_are_followed() {
        let mut a = armed_arbiter();
        assert!(a.motion(A, true, 1.0, 1.0, ARMED).is_ok());
        a.disarmed();
        assert!(
            a.owner(60.0).is_none(),
            "the goal hold ended with the safe stop"
        );
        a.armed(2.0);
        assert_eq!(a.motion(A, false, 1.99, 2.01, ARMED), Err(Refusal::Stale));
        assert!(a.motion(A, false, 2.0, 2.01, ARMED).is_ok());
    }

    #[test]
    fn episodes_log_twice_however_many_refusals() {
        let mut e = RefusalEpisodes::default();
        let key = EpisodeKey {
            refusal: Refusal::NotOwner { owner: A },
            origin: B,
            rearm: false,
        };
        let mut reports = Vec::new();
        for k in 0..1000 {
            let t = f64::from(k) * 0.001;
            e.note(key, t);
            while let Some(r) = e.next_report(t, 0.5) {
                reports.push(r);
            }
        }
        while let Some(r) = e.next_report(2.0, 0.5) {
            reports.push(r);
        }
        assert_eq!(reports.len(), 2, "{reports:?}");
        assert!(matches!(
            reports[0],
            Report::Began(Episode { count: 1, .. })
        ));
        assert!(matches!(
            reports[1],
            Report::Ended(Episode { count: 1000, .. })
        ));
        assert_eq!(e.total, 1000);
        assert_eq!(e.open(), 0);
    }

    fn origin() -> impl Strategy<Value = Origin> {
        prop_oneof![
            (0u32..4).prop_map(|client| Origin::Live { client }),
            Just(Origin::Ros2),
            Just(Origin::Api),
        ]
    }

    proptest! {
        /// Whatever the sources send, in whatever order: at most one source's commands are
        /// followed at any time — two different sources are followed within `hold_s` of
        /// each other only when the later one has a strictly higher priority, or the earlier
        /// one's goal ended; nothing is followed while not armed or before the arming.
        #[test]
        fn at_most_one_owner_and_nothing_followed_unarmed(
            steps in proptest::collection::vec((origin(), any::<bool>(), 0u8..4, 0u32..80), 1..200)
        ) {
            let mut a = Arbiter::new(AuthoritySettings::default(), 0.5);
            let mut t = 0.0;
            let mut phase = RobotPhase::Starting;
            let mut last: Option<(Origin, u8, f64)> = None;
            for (o, goal, event, dt_ms) in steps {
                t += f64::from(dt_ms) * 1e-3;
                match event {
                    0 => { phase = RobotPhase::Armed; a.armed(t); }
                    1 => { phase = RobotPhase::SafeStop; a.disarmed(); last = None; }
                    _ => {}
                }
                let p = a.settings().priority(o, goal);
                match a.motion(o, goal, t, t, phase) {
                    Ok(_) => {
                        prop_assert_eq!(phase, RobotPhase::Armed);
                        if let Some((lo, lp, lt)) = last
                            && lo != o
                            && t - lt <= 0.5
                        {
                            // a goal of the earlier one may hold longer, never shorter
                            prop_assert!(p > lp, "{:?} ({}) followed {:.3} s after {:?} ({})", o, p, t - lt, lo, lp);
                        }
                        last = Some((o, p, t));
                        if goal { a.goal_done(t); }
                    }
                    Err(Refusal::NotOwner { owner }) => prop_assert_ne!(owner, o),
                    Err(_) => prop_assert_ne!(phase, RobotPhase::Armed),
                }
                prop_assert!(a.owner(t).is_some());
            }
        }
    }
}
