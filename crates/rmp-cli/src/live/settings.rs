//! The `[live]` table of the config.

use serde::{Deserialize, Serialize};

/// Settings of the live server (`[live]`; `rmp run --live [ADDR]` turns it on and may give the
/// address).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveSettings {
    /// `host:port` to listen on. Default `127.0.0.1:8765` (loopback only; any other address
    /// prints a warning: anyone on that network can drive the robot). Port 0: any free port.
    pub address: String,
    /// Messages queued per client before its oldest are dropped (the SDK's backlog).
    pub client_queue_messages: usize,
    /// Largest client message taken, bytes; a larger one is refused and counted.
    pub max_message_bytes: usize,
    /// Client messages a second taken per client (token bucket); more are refused and
    /// counted as a flood.
    pub max_messages_per_s: f64,
    /// Burst of client messages allowed above that rate.
    pub burst_messages: f64,
    /// Service calls a second taken per client (token bucket; `/rmp/rearm` — `/rmp/stop` is
    /// never limited nor refused); more are answered `success: false` and counted as a
    /// service flood.
    pub max_service_calls_per_s: f64,
    /// Burst of service calls allowed above that rate.
    pub burst_service_calls: f64,
    /// Largest |linear.x| of a `/cmd_vel` accepted, m/s (the controller clips to its limits;
    /// beyond this a message is refused as out of range).
    pub max_abs_velocity_m_s: f64,
    /// Largest |angular.z| accepted, rad/s.
    pub max_abs_turn_rate_rad_s: f64,
    /// Largest |x|, |y| of a `/goal_pose` accepted, m.
    pub max_goal_distance_m: f64,
    /// Bytes of the ring from the loop to the server (a full ring drops records, counted).
    pub tap_bytes: usize,
    /// Worker threads of the server's tokio runtime.
    pub server_threads: usize,
}

impl Default for LiveSettings {
    fn default() -> Self {
        Self {
            address: "127.0.0.1:8765".into(),
            client_queue_messages: 1024,
            max_message_bytes: 64 * 1024,
            max_messages_per_s: 200.0,
            burst_messages: 50.0,
            max_service_calls_per_s: 5.0,
            burst_service_calls: 10.0,
            max_abs_velocity_m_s: 10.0,
            max_abs_turn_rate_rad_s: 10.0,
            max_goal_distance_m: 1000.0,
            tap_bytes: 1 << 20,
            server_threads: 1,
        }
    }
}

impl LiveSettings {
    /// Each field within its bounds: `(dotted field, message)` of the first that is not.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if let Err(e) = super::parse_address(&self.address) {
            return Err(("live.address", e.to_string()));
        }
        let counts: [(&'static str, usize, usize, usize); 4] = [
            (
                "live.client_queue_messages",
                self.client_queue_messages,
                1,
                1 << 20,
            ),
            (
                "live.max_message_bytes",
                self.max_message_bytes,
                64,
                16 << 20,
            ),
            ("live.tap_bytes", self.tap_bytes, 64 << 10, 256 << 20),
            ("live.server_threads", self.server_threads, 1, 16),
        ];
        for (f, v, lo, hi) in counts {
            if !(lo..=hi).contains(&v) {
                return Err((f, format!("must be within {lo}..={hi}, got {v}")));
            }
        }
        let reals: [(&'static str, f64, f64, f64); 7] = [
            (
                "live.max_messages_per_s",
                self.max_messages_per_s,
                1.0,
                100_000.0,
            ),
            ("live.burst_messages", self.burst_messages, 1.0, 100_000.0),
            (
                "live.max_service_calls_per_s",
                self.max_service_calls_per_s,
                0.01,
                10_000.0,
            ),
            (
                "live.burst_service_calls",
                self.burst_service_calls,
                1.0,
                10_000.0,
            ),
            (
                "live.max_abs_velocity_m_s",
                self.max_abs_velocity_m_s,
                0.01,
                100.0,
            ),
            (
                "live.max_abs_turn_rate_rad_s",
                self.max_abs_turn_rate_rad_s,
                0.01,
                100.0,
            ),
            (
                "live.max_goal_distance_m",
                self.max_goal_distance_m,
                0.1,
                1.0e6,
            ),
        ];
        for (f, v, lo, hi) in reals {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((f, format!("must be within {lo}..={hi}, got {v}")));
            }
        }
        Ok(())
    }
}
