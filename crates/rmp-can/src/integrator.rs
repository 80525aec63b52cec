//! The CU's 32-bit integrated positions wrap; these helpers take wrap-safe differences and
//! accumulate them into an i64 that never wraps in practice.

/// `now - before` for a wrapping i32 counter: correct whenever the true change is within
/// `-2^31..2^31`, including across a wrap in either direction.
#[inline]
pub const fn wrapping_delta(before: i32, now: i32) -> i32 {
    now.wrapping_sub(before)
}

/// Unwraps a wrapping i32 counter into an i64 total.
///
/// The first sample sets the total to its own value; each later sample adds the wrapping
/// difference to the previous one, so the total equals the raw value plus a whole number of
/// 2^32 turns. A reset of the CU's integrator (configuration command 50) therefore shows as a
/// step back to the reset value; call [`Unwrapper::reset`] after commanding one to start afresh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Unwrapper {
    last: Option<i32>,
    total: i64,
}

impl Unwrapper {
    /// An accumulator that has seen no sample.
    pub const fn new() -> Self {
        Self {
            last: None,
            total: 0,
        }
    }

    /// Feeds a raw counter value; returns the unwrapped total.
    #[inline]
    pub fn update(&mut self, raw: i32) -> i64 {
        self.total = match self.last {
            None => i64::from(raw),
            Some(before) => self
                .total
                .wrapping_add(i64::from(wrapping_delta(before, raw))),
        };
        self.last = Some(raw);
        self.total
    }

    /// The unwrapped total so far (0 before the first sample).
    pub const fn total(&self) -> i64 {
        self.total
    }

    /// The last raw value fed, if any.
    pub const fn last_raw(&self) -> Option<i32> {
        self.last
    }

    /// Forgets the history: the next sample starts the total afresh.
    pub fn reset(&mut self) {
        *self = Self::new();
    }
}
