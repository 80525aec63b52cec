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

/// What the log says of the lock.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseLock {
    /// When `phase-locked` was logged, s since the start of the run.
    pub locked_at_s: f64,
    /// The first status set, s since the start of the run.
    pub first_status_s: f64,
    /// Median status age over the cycles after the lock, s.
    pub status_age_median_s: f64,
    /// Cycles the median is taken over.
    pub cycles: usize,
}

/// The lock as `log` shows it, or what is wrong: no `phase-locked` event, one later than
/// [`LOCK_WITHIN_S`] after the first status set, a `phase-unlocked` event, too few timed cycles
/// after the lock, or a median status age above [`LOCKED_STATUS_AGE_MEDIAN_MAX_S`].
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
    if kinds.iter().any(|(k, _)| *k == "phase-unlocked") {
        return Err(format!("the lock was lost: {kinds:?}"));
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
