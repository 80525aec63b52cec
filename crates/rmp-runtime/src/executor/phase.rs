//! Phase lock of the cycle to the robot's status cadence (real time only).
//!
//! The RMP sends a status set every 10 ms of *its* clock; ours is another crystal (up to
//! ±500 ppm apart) started at an arbitrary phase. On a free grid the set a cycle acts on is
//! anything from 0 to one period old. [`PhaseLock`] estimates the cadence from the arrival
//! times of complete sets (the arrival of each set's last frame) and tells the schedule how
//! far to move the next deadline, so that each cycle starts `guard` after the expected
//! arrival:
//!
//! - Estimator: a second-order loop on the arrival error `e = arrival − predicted` (the
//!   prediction is advanced by whole periods to the one nearest the arrival, so a lost set is
//!   not an error): `next += period + KP·e`, `period += KI·e` (bounded to ±1000 ppm of
//!   nominal). `|e|` > `JITTER_GATE` is an outlier: not used, counted against the lock.
//! - States: free → acquiring (arrivals within the gate) → locked after `ACQUIRE_SETS`
//!   consecutive good arrivals with a mean |e| under `LOCK_JITTER`. Locked → free when no set
//!   arrived for `SILENCE_PERIODS` periods ("arrivals stopped") or the mean |e| exceeds
//!   `UNLOCK_JITTER` or `MAX_OUTLIERS` outliers come in a row ("jitter"): the grid then runs
//!   free from where it is (no jump), and locks again when arrivals are regular again.
//! - Correction: only while locked, at most `MAX_SLEW_NS` per cycle (5 % of the period),
//!   towards the target phase without ever moving the deadline across an expected arrival
//!   (the phase is taken in `(−window, period − window]` around it, window = the executor's
//!   wait for a set in flight): so each RMP period keeps exactly one command — crossing an
//!   arrival would give one period two commands (moving earlier) or none (moving later).
//! - Links whose receive times are read times (USB): a set found already waiting at the
//!   wake-up only says it arrived before the wake-up. Such a set is no measurement (except
//!   that it proves the cycle late, below); the target is then `guard` *before* the expected
//!   arrival, so the set lands while the cycle waits for it (`status_wait_us`) and its read
//!   time is its arrival.
//! - Search (read-time links, not locked): while sets keep being found waiting at the wake-up
//!   (`SEARCH_AFTER` in a row), each deadline moves earlier by half the wait window, until a
//!   set lands during the wait and is measured. Half the window per cycle cannot step over
//!   the arrival, and one period is swept in at most 2·period/window cycles (10 at the
//!   defaults: 0.1 s). Without it, a robot whose clock runs with the host's (the simulator
//!   over a pseudo-terminal; a robot within a few ppm) whose sets land outside the window
//!   would never be measured, and never locked. The search gives up after sweeping
//!   `SEARCH_PERIODS` periods without a measurement (a link whose sets never land in the
//!   wait), and starts again after the next measurement.
//!
//! Pure: times are ns on the run's clock handed in by the executor; no clock, no allocation.

/// Loop gain on the phase error.
const KP: f64 = 0.1;
/// Loop gain on the period (integral).
const KI: f64 = 0.005;
/// An arrival further than this from its prediction is an outlier, ns.
const JITTER_GATE_NS: f64 = 2.0e6;
/// Consecutive good arrivals before locking.
const ACQUIRE_SETS: u32 = 10;
/// Mean |error| below which acquiring becomes locked, ns.
const LOCK_JITTER_NS: f64 = 0.5e6;
/// Mean |error| above which a lock is lost, ns.
const UNLOCK_JITTER_NS: f64 = 1.0e6;
/// Outliers in a row that lose the lock.
const MAX_OUTLIERS: u32 = 3;
/// Periods without a set that lose the lock.
const SILENCE_PERIODS: u64 = 5;
/// Most the deadline moves per cycle, as a fraction of the period.
const MAX_SLEW_FRACTION: f64 = 0.05;
/// Bound of the period estimate around nominal (ppm).
const MAX_PERIOD_PPM: f64 = 1000.0;
/// Sets found waiting in a row before a read-time link searches for the arrival.
const SEARCH_AFTER: u32 = 2;
/// Periods a search sweeps before it gives up.
const SEARCH_PERIODS: f64 = 2.0;

/// Lock state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockState {
    /// No estimate (start, after a loss): the free grid.
    Free,
    /// Arrivals regular so far: estimating, not yet correcting.
    Acquiring,
    /// Correcting the grid.
    Locked,
}

/// Why a lock was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnlockReason {
    /// No set for `SILENCE_PERIODS` periods.
    ArrivalsStopped,
    /// Arrivals too irregular.
    Jitter,
}

impl UnlockReason {
    /// Kebab-case name (the event's detail).
    pub fn as_str(self) -> &'static str {
        match self {
            UnlockReason::ArrivalsStopped => "arrivals stopped",
            UnlockReason::Jitter => "arrivals jitter too much",
        }
    }
}

/// A change of lock state (logged on `/events`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LockEvent {
    /// Locked: the estimated RMP period (ns).
    Locked {
        /// Estimated period, ns.
        period_ns: f64,
    },
    /// Lost, back to the free grid.
    Unlocked(UnlockReason),
}

/// The estimator and the slew rule (see the module docs).
#[derive(Debug, Clone)]
pub struct PhaseLock {
    nominal_ns: f64,
    period_ns: f64,
    /// Predicted arrival of the next set, ns on the run's clock.
    next_ns: f64,
    state: LockState,
    good: u32,
    outliers: u32,
    mean_abs_err_ns: f64,
    last_arrival_ns: Option<u64>,
    guard_ns: f64,
    window_ns: f64,
    /// Sets found waiting at the wake-up since the last measured arrival.
    waiting_in_row: u32,
    /// How far the current search moved the deadlines, ns.
    searched_ns: f64,
}

impl PhaseLock {
    /// A lock for a nominal `period_ns`, a target `guard_ns` after the expected arrival, and
    /// the executor's wait for a set in flight `window_ns` (the half-open band before an
    /// arrival in which a deadline still catches the set).
    pub fn new(period_ns: u64, guard_ns: u64, window_ns: u64) -> Self {
        let p = period_ns as f64;
        Self {
            nominal_ns: p,
            period_ns: p,
            next_ns: 0.0,
            state: LockState::Free,
            good: 0,
            outliers: 0,
            mean_abs_err_ns: 0.0,
            last_arrival_ns: None,
            guard_ns: guard_ns as f64,
            window_ns: (window_ns as f64).min(0.25 * p),
            waiting_in_row: 0,
            searched_ns: 0.0,
        }
    }

    /// The state.
    pub fn state(&self) -> LockState {
        self.state
    }

    /// Estimated period of the robot's status sets, ns.
    pub fn period_ns(&self) -> f64 {
        self.period_ns
    }

    /// Predicted arrival of the next set, ns on the run's clock.
    pub fn next_arrival_ns(&self) -> f64 {
        self.next_ns
    }

    fn lose(&mut self, why: UnlockReason) -> Option<LockEvent> {
        let was_locked = self.state == LockState::Locked;
        self.state = LockState::Free;
        self.good = 0;
        self.outliers = 0;
        self.mean_abs_err_ns = 0.0;
        self.period_ns = self.nominal_ns;
        was_locked.then_some(LockEvent::Unlocked(why))
    }

    /// A complete set whose last frame arrived at `arrival_ns`.
    pub fn on_arrival(&mut self, arrival_ns: u64) -> Option<LockEvent> {
        self.waiting_in_row = 0;
        self.searched_ns = 0.0;
        self.measure(arrival_ns)
    }

    /// The estimator's step on an arrival at `arrival_ns`.
    fn measure(&mut self, arrival_ns: u64) -> Option<LockEvent> {
        let a = arrival_ns as f64;
        self.last_arrival_ns = Some(arrival_ns);
        if self.state == LockState::Free {
            self.next_ns = a + self.period_ns;
            self.state = LockState::Acquiring;
            self.good = 1;
            self.mean_abs_err_ns = 0.0;
            return None;
        }
        let m = ((a - self.next_ns) / self.period_ns).round();
        let predicted = self.next_ns + m * self.period_ns;
        let e = a - predicted;
        if e.abs() > JITTER_GATE_NS {
            self.outliers += 1;
            if self.outliers >= MAX_OUTLIERS {
                let ev = self.lose(UnlockReason::Jitter);
                // Start again from this arrival.
                self.next_ns = a + self.period_ns;
                self.state = LockState::Acquiring;
                self.good = 1;
                return ev;
            }
            self.next_ns = predicted + self.period_ns;
            return None;
        }
        self.outliers = 0;
        self.next_ns = predicted + self.period_ns + KP * e;
        let bound = self.nominal_ns * MAX_PERIOD_PPM * 1e-6;
        self.period_ns =
            (self.period_ns + KI * e).clamp(self.nominal_ns - bound, self.nominal_ns + bound);
        self.mean_abs_err_ns = 0.9 * self.mean_abs_err_ns + 0.1 * e.abs();
        match self.state {
            LockState::Acquiring => {
                self.good += 1;
                if self.good >= ACQUIRE_SETS && self.mean_abs_err_ns < LOCK_JITTER_NS {
                    self.state = LockState::Locked;
                    return Some(LockEvent::Locked {
                        period_ns: self.period_ns,
                    });
                }
                None
            }
            LockState::Locked if self.mean_abs_err_ns > UNLOCK_JITTER_NS => {
                self.lose(UnlockReason::Jitter)
            }
            _ => None,
        }
    }

    /// A set found waiting at the wake-up `woke_ns` on a link without arrival times: it came
    /// before `woke_ns`. If that is before the prediction, the cadence is earlier than
    /// estimated: the prediction moves towards it (the lower bound is all there is).
    pub fn on_arrival_before(&mut self, woke_ns: u64) -> Option<LockEvent> {
        self.waiting_in_row = self.waiting_in_row.saturating_add(1);
        if self.state == LockState::Free {
            return None;
        }
        self.last_arrival_ns = Some(woke_ns);
        let w = woke_ns as f64;
        let m = ((w - self.next_ns) / self.period_ns).round();
        let predicted = self.next_ns + m * self.period_ns;
        if w < predicted {
            return self.measure(woke_ns);
        }
        self.next_ns = predicted + self.period_ns;
        None
    }

    /// Once a cycle, at `now_ns`: loses the lock when sets stopped arriving.
    pub fn on_cycle(&mut self, now_ns: u64) -> Option<LockEvent> {
        let silent = self.last_arrival_ns.is_some_and(|t| {
            now_ns.saturating_sub(t) as f64 > SILENCE_PERIODS as f64 * self.period_ns
        });
        if silent && self.state != LockState::Free {
            return self.lose(UnlockReason::ArrivalsStopped);
        }
        None
    }

    /// The search's move of the next deadline (see the module docs): half the wait window
    /// earlier while sets keep being found waiting, 0 otherwise.
    fn search_step_ns(&mut self) -> i64 {
        let step = (0.5 * self.window_ns).min(MAX_SLEW_FRACTION * self.nominal_ns);
        if self.waiting_in_row < SEARCH_AFTER
            || step < 1.0
            || self.searched_ns >= SEARCH_PERIODS * self.nominal_ns
        {
            return 0;
        }
        self.searched_ns += step;
        -(step.round() as i64)
    }

    /// Whether the search has moved the deadlines (a read-time link looking for its arrival).
    pub fn searching(&self) -> bool {
        self.searched_ns > 0.0
    }

    /// How far to move a deadline at `deadline_ns` (ns, signed; 0 unless locked): towards
    /// `guard` after the expected arrival (`arrivals` true: the link stamps arrivals) or
    /// `guard` before it (read times), by at most 5 % of the period, never across an
    /// expected arrival.
    pub fn correction_ns(&mut self, deadline_ns: u64, arrivals: bool) -> i64 {
        if self.state != LockState::Locked {
            return if arrivals || self.state != LockState::Free {
                0
            } else {
                self.search_step_ns()
            };
        }
        let p = self.period_ns;
        // Phase of the deadline after the expected arrival, in (−window, p − window].
        let mut phi = (deadline_ns as f64 - self.next_ns).rem_euclid(p);
        if phi > p - self.window_ns {
            phi -= p;
        }
        let target = if arrivals {
            self.guard_ns
        } else {
            -self.guard_ns.min(self.window_ns * 0.5)
        };
        let max = MAX_SLEW_FRACTION * self.nominal_ns;
        (target - phi).clamp(-max, max).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 10_000_000;

    /// Arrivals of a cadence drifting by `ppm` from `phase_ns`.
    fn arrival(n: u64, ppm: f64, phase_ns: f64) -> u64 {
        (phase_ns + n as f64 * P as f64 / (1.0 + ppm * 1e-6)).round() as u64
    }

    /// Closed loop: a grid slewed by the lock against a drifting cadence. Returns the phase
    /// of each deadline after the latest arrival and the number of deadlines per RMP period.
    fn closed_loop(ppm: f64, phase_ns: f64, periods: u64) -> (Vec<f64>, Vec<u32>) {
        let mut lock = PhaseLock::new(P, 300_000, 2_000_000);
        let mut deadline: u64 = 0;
        let mut phases = Vec::new();
        let mut per_period = vec![0u32; periods as usize + 2];
        let mut n = 0;
        let mut next_arrival = arrival(0, ppm, phase_ns);
        for _ in 0..periods {
            // Every set that has arrived by the deadline (the wait catches one ≤ 2 ms after).
            while next_arrival <= deadline + 2_000_000 {
                lock.on_arrival(next_arrival);
                n += 1;
                next_arrival = arrival(n, ppm, phase_ns);
            }
            // The command of this deadline falls in the RMP period of the last arrival.
            if n > 0 {
                per_period[(n - 1) as usize] += 1;
                phases.push(deadline as f64 - arrival(n - 1, ppm, phase_ns) as f64);
            }
            lock.on_cycle(deadline);
            let c = lock.correction_ns(deadline + P, true);
            deadline = (deadline as i64 + P as i64 + c) as u64;
        }
        (phases, per_period)
    }

    #[test]
    fn locks_to_a_drifting_cadence_guard_after_each_arrival() {
        for (ppm, phase) in [
            (500.0, 7.3e6),
            (-500.0, 0.4e6),
            (0.0, 9.9e6),
            (250.0, 5.0e6),
        ] {
            let (phases, per_period) = closed_loop(ppm, phase, 3000);
            let tail = &phases[phases.len() - 1000..];
            for &ph in tail {
                assert!(
                    (ph - 300_000.0).abs() < 20_000.0,
                    "ppm {ppm} phase {phase}: deadline {ph} ns after the arrival"
                );
            }
            // After the first set: one command per RMP period, none doubled or skipped.
            let covered = &per_period[1..per_period.len() - 40];
            let bad: Vec<_> = covered
                .iter()
                .enumerate()
                .filter(|&(_, c)| *c != 1)
                .collect();
            assert!(
                bad.is_empty(),
                "ppm {ppm} phase {phase}: periods with ≠ 1 command {bad:?}"
            );
        }
    }

    #[test]
    fn correction_is_bounded_and_zero_unless_locked() {
        let mut lock = PhaseLock::new(P, 300_000, 2_000_000);
        assert_eq!(lock.correction_ns(5_000_000, true), 0);
        for n in 0..ACQUIRE_SETS as u64 {
            assert_ne!(lock.state(), LockState::Locked);
            lock.on_arrival(1_000_000 + n * P);
        }
        assert_eq!(lock.state(), LockState::Locked);
        // 5 ms from the target: 0.5 ms a cycle at most, towards it (earlier here).
        let c = lock.correction_ns(ACQUIRE_SETS as u64 * P + 6_300_000, true);
        assert_eq!(c, -500_000);
        // Just before an arrival (within the wait window): later, not a whole period earlier.
        let c = lock.correction_ns(ACQUIRE_SETS as u64 * P + 1_000_000 - 100_000, true);
        assert_eq!(c, 400_000);
        // Read-time links: the target is before the arrival.
        let c = lock.correction_ns(ACQUIRE_SETS as u64 * P + 1_000_000, false);
        assert_eq!(c, -300_000);
    }

    /// A read-time link whose sets are always found waiting: after two, each deadline moves
    /// half the wait window (here capped at 5 % of the period) earlier; a measured arrival
    /// ends the search; a search that swept two periods gives up; links with arrival stamps
    /// never search.
    #[test]
    fn read_time_links_search_for_the_arrival() {
        let mut lock = PhaseLock::new(P, 300_000, 2_000_000);
        lock.on_arrival_before(P);
        assert_eq!(lock.correction_ns(2 * P, false), 0);
        lock.on_arrival_before(2 * P);
        assert_eq!(lock.correction_ns(3 * P, true), 0);
        assert_eq!(lock.correction_ns(3 * P, false), -500_000);
        assert!(lock.searching());
        lock.on_arrival(3 * P - 400_000);
        assert!(!lock.searching());
        assert_eq!(lock.correction_ns(4 * P, false), 0);
        // Found waiting again and again (Free: the arrival above was one good set, then the
        // lock forgets it on the next loss); the search stops after two periods.
        let mut lock = PhaseLock::new(P, 300_000, 2_000_000);
        let mut moved = 0;
        for n in 1..200 {
            lock.on_arrival_before(n * P);
            moved -= lock.correction_ns(n * P, false);
        }
        assert_eq!(moved, 2 * P as i64);
        assert!(lock.searching());
    }

    #[test]
    fn silence_unlocks_and_arrivals_relock() {
        let mut lock = PhaseLock::new(P, 300_000, 2_000_000);
        for n in 0..20 {
            lock.on_arrival(n * P + 123);
        }
        assert_eq!(lock.state(), LockState::Locked);
        assert_eq!(lock.on_cycle(19 * P + 4 * P), None);
        assert_eq!(
            lock.on_cycle(19 * P + 6 * P),
            Some(LockEvent::Unlocked(UnlockReason::ArrivalsStopped))
        );
        assert_eq!(lock.state(), LockState::Free);
        assert_eq!(lock.correction_ns(30 * P, true), 0);
        let mut relocked = None;
        for n in 40..60 {
            if let Some(e) = lock.on_arrival(n * P + 123) {
                relocked = Some((n, e));
            }
        }
        let (n, e) = relocked.expect("relocks");
        assert_eq!(n, 40 + ACQUIRE_SETS as u64 - 1);
        assert!(matches!(e, LockEvent::Locked { period_ns } if (period_ns - P as f64).abs() < 1.0));
    }

    #[test]
    fn jitter_unlocks() {
        let mut lock = PhaseLock::new(P, 300_000, 2_000_000);
        for n in 0..20 {
            lock.on_arrival(n * P);
        }
        assert_eq!(lock.state(), LockState::Locked);
        let mut ev = None;
        for n in 20..40u64 {
            // ±3 ms: every arrival an outlier.
            let a = n * P + if n % 2 == 0 { 3_000_000 } else { 0 } + 3_000_000;
            ev = ev.or(lock.on_arrival(a));
        }
        assert_eq!(ev, Some(LockEvent::Unlocked(UnlockReason::Jitter)));
    }
}
