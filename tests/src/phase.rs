//! The phase lock (on by default, `[executor] phase_lock`) judged from a run's log, for every
//! transport's suite: the CAN bus (HIL), the USB pty, the live server and the ROS 2 bridge.
//!
//! A locked executor logs `phase-locked` soon after the status sets start and never
//! `phase-unlocked`, and acts on status sets that are fresh: the median status age (the set's
//! last frame arrived → the command written) is well under a period. A free grid acts on sets
//! of a random age in `[0, 10 ms)` — ~5 ms on average, ~6 ms at the phase the simulator's clock
//! tests set (`crates/rmp-cli/tests/phase_lock.rs`).

use rmp_log::LogData;

/// The median status age a locked executor stays under, s (locked: 0.6–0.7 ms in the debug
/// build, see README "Phase lock").
pub const LOCKED_STATUS_AGE_MEDIAN_MAX_S: f64 = 2.5e-3;

/// How long after the run's first status record the lock must be there, s (it locks within
/// 0.2 s of the first sets in every suite measured).
pub const LOCK_WITHIN_S: f64 = 3.0;

/// The least share of the run (from the first lock on) spent locked. A stall of the machine
/// (the emulated CI VM stops for ~20 ms now and then) loses the lock for a few periods, and it
/// locks again: that is the lock working, not failing.
pub const LOCKED_SHARE_MIN: f64 = 0.8;

/// Share of `[from_s, end_s]` between each `phase-locked` and the next `phase-unlocked`.
fn locked_share(kinds: &[(&str, f64)], from_s: f64, end_s: f64) -> f64 {
    let span = end_s - from_s;
    if span <= 0.0 {
        return 1.0;
    }
    let mut locked_since: Option<f64> = None;
    let mut locked = 0.0;
    for &(k, t) in kinds.iter().filter(|(_, t)| *t >= from_s) {
        match (k, locked_since) {
            ("phase-locked", None) => locked_since = Some(t),
            ("phase-unlocked", Some(t0)) => {
                locked += t - t0;
                locked_since = None;
            }
            _ => {}
        }
    }
    if let Some(t0) = locked_since {
        locked += end_s - t0;
    }
    locked / span
}

/// What the log says of the lock.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseLock {
    /// When `phase-locked` was logged, s since the start of the run.
    pub locked_at_s: f64,
    /// The first status set, s since the start of the run.
    pub first_status_s: f64,
    /// Share of the run from the first lock to the last cycle spent locked.
    pub locked_share: f64,
    /// Median status age over the cycles after the lock, s.
    pub status_age_median_s: f64,
    /// Cycles the median is taken over.
    pub cycles: usize,
}

/// The lock as `log` shows it, or what is wrong: no `phase-locked` event, one later than
/// [`LOCK_WITHIN_S`] after the first status set, less than [`LOCKED_SHARE_MIN`] of the run
/// locked after it, too few timed cycles after the lock, or a median status age above
/// [`LOCKED_STATUS_AGE_MEDIAN_MAX_S`].
pub fn locked(log: &LogData) -> Result<PhaseLock, String> {
    let kinds: Vec<(&str, f64)> = log
        .events
        .iter()
        .filter(|e| e.kind.starts_with("phase-"))
        .map(|e| (e.kind.as_str(), e.t_ns as f64 * 1e-9))
        .collect();
    let first_status_s = log
        .status
        .first()
        .map_or(f64::NAN, |s| s.t_ns as f64 * 1e-9);
    let Some(&(_, locked_at_s)) = kinds.iter().find(|(k, _)| *k == "phase-locked") else {
        return Err(format!("no phase-locked event (phase events: {kinds:?})"));
    };
    let within = (locked_at_s - first_status_s)
        .partial_cmp(&LOCK_WITHIN_S)
        .is_some_and(|o| o.is_le());
    if !within {
        return Err(format!(
            "locked at {locked_at_s:.3} s, more than {LOCK_WITHIN_S} s after the first status \
             set at {first_status_s:.3} s"
        ));
    }
    let end_s = log
        .timing
        .last()
        .map_or(locked_at_s, |t| t.t_ns as f64 * 1e-9);
    let share = locked_share(&kinds, locked_at_s, end_s);
    if share < LOCKED_SHARE_MIN {
        return Err(format!(
            "locked {:.0} % of the run after the first lock (at least {:.0} %): {kinds:?}",
            share * 100.0,
            LOCKED_SHARE_MIN * 100.0
        ));
    }
    let lock_ns = (locked_at_s * 1e9) as u64;
    let mut ages: Vec<f64> = log
        .timing
        .iter()
        .filter(|t| t.t_ns > lock_ns && t.status_age_s.is_finite())
        .map(|t| t.status_age_s)
        .collect();
    if ages.len() < 50 {
        return Err(format!(
            "only {} timed cycles with a status age after the lock",
            ages.len()
        ));
    }
    ages.sort_by(f64::total_cmp);
    let median = ages[ages.len() / 2];
    let lock = PhaseLock {
        locked_at_s,
        first_status_s,
        locked_share: share,
        status_age_median_s: median,
        cycles: ages.len(),
    };
    if median > LOCKED_STATUS_AGE_MEDIAN_MAX_S {
        return Err(format!(
            "median status age {:.0} µs after the lock (bound {:.0} µs): the free grid's, not \
             the lock's ({lock:?})",
            median * 1e6,
            LOCKED_STATUS_AGE_MEDIAN_MAX_S * 1e6
        ));
    }
    Ok(lock)
}
