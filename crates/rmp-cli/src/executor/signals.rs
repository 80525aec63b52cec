//! SIGINT/SIGTERM and SIGUSR1 into the executor's lock-free [`RunSignals`] flags.
//!
//! - first SIGINT/SIGTERM: controlled stop (ramp to zero, hold zero 0.5 s, finish the log);
//! - second: the loop leaves at its next wake-up after one zero command, the log is finished;
//! - third: the process terminates at once (default action), for a loop that no longer wakes;
//! - SIGUSR1: re-arm after a latched safe stop (the handshake runs again).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};

use super::RunSignals;

/// Installs the handlers. Call once per process.
pub fn install(signals: &Arc<RunSignals>) -> std::io::Result<()> {
    let hard = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so it sees the flag as it was before this signal's own count.
        signal_hook::flag::register_conditional_default(sig, Arc::clone(&hard))?;
        let s = Arc::clone(signals);
        let h = Arc::clone(&hard);
        // SAFETY: the action only touches atomics (async-signal-safe).
        unsafe {
            signal_hook::low_level::register(sig, move || {
                if s.stops.fetch_add(1, Ordering::SeqCst) >= 1 {
                    h.store(true, Ordering::SeqCst);
                }
            })?;
        }
    }
    let s = Arc::clone(signals);
    // SAFETY: as above.
    unsafe {
        signal_hook::low_level::register(SIGUSR1, move || {
            s.rearm.store(true, Ordering::SeqCst);
        })?;
    }
    Ok(())
}
