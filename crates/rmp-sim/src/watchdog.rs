//! The firmware's command watchdog (thesis 5.3.3): without a new 0x413 the last command is held
//! for 0.4 s, then velocity and turn rate are brought to zero. Its clock can be stopped by a
//! fault (then the last command never expires — the hazard a host supervisor must catch).

/// Command watchdog with its own clock, advanced by the firmware step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommandWatchdog {
    timeout_ns: u64,
    age_ns: u64,
    ever_fed: bool,
}

impl CommandWatchdog {
    /// A watchdog that expires `timeout_ns` after the last command. It starts expired (no
    /// command received yet).
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            age_ns: 0,
            ever_fed: false,
        }
    }

    /// A command arrived.
    pub fn feed(&mut self) {
        self.age_ns = 0;
        self.ever_fed = true;
    }

    /// Advances the watchdog's clock by `dt_ns` unless `stopped`.
    pub fn tick(&mut self, dt_ns: u64, stopped: bool) {
        if !stopped {
            self.age_ns = self.age_ns.saturating_add(dt_ns);
        }
    }

    /// Whether the held command has expired (or none ever arrived).
    pub fn expired(&self) -> bool {
        !self.ever_fed || self.age_ns > self.timeout_ns
    }

    /// Time since the last command on the watchdog's own clock, ns.
    pub fn age_ns(&self) -> u64 {
        self.age_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_then_expires_and_stops() {
        let mut w = CommandWatchdog::new(400_000_000);
        assert!(w.expired());
        w.feed();
        for _ in 0..400 {
            w.tick(1_000_000, false);
        }
        assert!(!w.expired());
        w.tick(1_000_000, false);
        assert!(w.expired());
        w.feed();
        for _ in 0..10_000 {
            w.tick(1_000_000, true);
        }
        assert!(!w.expired());
    }
}
