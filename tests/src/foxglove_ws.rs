//! A Foxglove WebSocket protocol client written from the published specification
//! (`foxglove/ws-protocol`, `docs/spec.md`, protocol v1, offered as subprotocol
//! `foxglove.sdk.v1`), independent of Foxglove's SDK that `rmp run --live` serves it with.
//! `tungstenite` is only the WebSocket transport; every protocol message here is built and
//! parsed from the spec's text.
//!
//! Server → client: JSON `serverInfo`, `status`, `advertise`, `unadvertise`,
//! `advertiseServices`, `parameterValues`, `serviceCallFailure`; binary 0x01 message data
//! (subscription id u32, receive time u64 ns, payload), 0x03 service call response (service id,
//! call id, encoding length, encoding, payload). Client → server: JSON `subscribe`,
//! `advertise`, `unadvertise`, `getParameters`; binary 0x01 client message data (channel id
//! u32, payload) and 0x02 service call request. Integers little-endian.
//!
//! Only for tests against 127.0.0.1.

use std::collections::HashMap;
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// The subprotocol rmp's server speaks.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// A channel the server advertised.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerChannel {
    /// Channel id.
    pub id: u32,
    /// Topic.
    pub topic: String,
    /// Message encoding.
    pub encoding: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema text.
    pub schema: String,
    /// Schema encoding, when given.
    pub schema_encoding: Option<String>,
}

/// A message received on a subscription.
#[derive(Debug, Clone, PartialEq)]
pub struct DataMessage {
    /// The topic (from the subscription's channel).
    pub topic: String,
    /// Receive timestamp, ns.
    pub t_ns: u64,
    /// Payload.
    pub payload: Vec<u8>,
}

impl DataMessage {
    /// The payload as JSON (panics if it is not).
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.payload).expect("JSON payload")
    }
}

/// Anything else the server sent.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerEvent {
    /// A subscription's message.
    Data(DataMessage),
    /// A status message: level (0 info, 1 warning, 2 error) and text.
    Status(u8, String),
    /// A service call response: call id, encoding, payload.
    ServiceResponse(u32, String, Vec<u8>),
    /// A service call failure: call id, message.
    ServiceFailure(u32, String),
    /// Parameter values (the JSON message).
    Parameters(Value),
}

/// Why the client failed.
#[derive(Debug)]
pub enum ClientError {
    /// Transport.
    Ws(tungstenite::Error),
    /// The server broke the protocol.
    Protocol(String),
    /// Nothing arrived in time.
    Timeout(&'static str),
}

impl From<tungstenite::Error> for ClientError {
    fn from(e: tungstenite::Error) -> Self {
        Self::Ws(e)
    }
}

impl std::fmt::Display for ClientError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Ws(e) => write!(f, "websocket: {e}"),
            Self::Protocol(s) => write!(f, "protocol: {s}"),
            Self::Timeout(what) => write!(f, "timed out waiting for {what}"),
        }
    }
}

/// One connection.
pub struct Client {
    ws: WebSocket<TcpStream>,
    /// The server's `serverInfo`.
    pub server_info: Value,
    /// Channels by id.
    pub channels: HashMap<u32, ServerChannel>,
    /// Services by name → id.
    pub services: HashMap<String, u32>,
    subscriptions: HashMap<u32, u32>,
    next_subscription: u32,
    next_call: u32,
    /// Events not yet taken.
    pub backlog: Vec<ServerEvent>,
}

fn u32_le(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

fn u64_le(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

impl Client {
    /// Connects to `addr` offering `foxglove.sdk.v1`, checks the server picked it, reads
    /// `serverInfo` and the first advertisements.
    pub fn connect(addr: SocketAddr) -> Result<Self, ClientError> {
        assert!(addr.ip().is_loopback(), "tests talk to loopback only");
        let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(5))
            .map_err(|e| ClientError::Ws(e.into()))?;
        stream.set_nodelay(true).ok();
        let mut req = format!("ws://{addr}/").into_client_request()?;
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            SUBPROTOCOL.parse().expect("header value"),
        );
        let (ws, response) = tungstenite::client::client(req, stream)
            .map_err(|e| ClientError::Protocol(format!("handshake: {e}")))?;
        let chosen = response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        if chosen != SUBPROTOCOL {
            return Err(ClientError::Protocol(format!(
                "server chose subprotocol '{chosen}'"
            )));
        }
        ws.get_ref()
            .set_read_timeout(Some(Duration::from_millis(20)))
            .ok();
        let mut c = Self {
            ws,
            server_info: Value::Null,
            channels: HashMap::new(),
            services: HashMap::new(),
            subscriptions: HashMap::new(),
            next_subscription: 1,
            next_call: 1,
            backlog: Vec::new(),
        };
        let deadline = Instant::now() + Duration::from_secs(5);
        while c.server_info.is_null() || c.channels.is_empty() {
            if Instant::now() > deadline {
                return Err(ClientError::Timeout("serverInfo and advertise"));
            }
            c.pump()?;
        }
        Ok(c)
    }

    /// Reads for up to ~20 ms (less when the server goes quiet), handling advertisements and
    /// queueing the rest.
    pub fn pump(&mut self) -> Result<usize, ClientError> {
        let mut n = 0;
        let until = Instant::now() + Duration::from_millis(20);
        loop {
            match self.ws.read() {
                Ok(Message::Text(t)) => {
                    n += 1;
                    self.on_text(t.as_str())?;
                }
                Ok(Message::Binary(b)) => {
                    n += 1;
                    self.on_binary(&b)?;
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::TimedOut =>
                {
                    return Ok(n);
                }
                Err(e) => return Err(e.into()),
            }
            if Instant::now() >= until {
                return Ok(n);
            }
        }
    }

    fn on_text(&mut self, text: &str) -> Result<(), ClientError> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| ClientError::Protocol(format!("text message is not JSON: {e}")))?;
        let op = v["op"].as_str().unwrap_or_default();
        match op {
            "serverInfo" => self.server_info = v,
            "advertise" => {
                for ch in v["channels"].as_array().into_iter().flatten() {
                    let id = ch["id"]
                        .as_u64()
                        .ok_or_else(|| ClientError::Protocol(format!("channel id in {ch}")))?
                        as u32;
                    let s = |k: &str| ch[k].as_str().unwrap_or_default().to_string();
                    self.channels.insert(
                        id,
                        ServerChannel {
                            id,
                            topic: s("topic"),
                            encoding: s("encoding"),
                            schema_name: s("schemaName"),
                            schema: s("schema"),
                            schema_encoding: ch["schemaEncoding"].as_str().map(str::to_string),
                        },
                    );
                }
            }
            "unadvertise" => {
                for id in v["channelIds"].as_array().into_iter().flatten() {
                    if let Some(id) = id.as_u64() {
                        self.channels.remove(&(id as u32));
                    }
                }
            }
            "advertiseServices" => {
                for s in v["services"].as_array().into_iter().flatten() {
                    if let (Some(name), Some(id)) = (s["name"].as_str(), s["id"].as_u64()) {
                        self.services.insert(name.to_string(), id as u32);
                    }
                }
            }
            "status" => {
                let level = v["level"].as_u64().unwrap_or(0) as u8;
                let msg = v["message"].as_str().unwrap_or_default().to_string();
                self.backlog.push(ServerEvent::Status(level, msg));
            }
            "parameterValues" => self.backlog.push(ServerEvent::Parameters(v)),
            "serviceCallFailure" => {
                let call = v["callId"].as_u64().unwrap_or(0) as u32;
                let msg = v["message"].as_str().unwrap_or_default().to_string();
                self.backlog.push(ServerEvent::ServiceFailure(call, msg));
            }
            _ => {}
        }
        Ok(())
    }

    fn on_binary(&mut self, b: &[u8]) -> Result<(), ClientError> {
        let bad = |what: &str| ClientError::Protocol(format!("short binary {what} message"));
        match b.first() {
            Some(0x01) => {
                let sub = u32_le(b, 1).ok_or_else(|| bad("data"))?;
                let t_ns = u64_le(b, 5).ok_or_else(|| bad("data"))?;
                let topic = self
                    .subscriptions
                    .get(&sub)
                    .and_then(|ch| self.channels.get(ch))
                    .map(|c| c.topic.clone())
                    .unwrap_or_default();
                self.backlog.push(ServerEvent::Data(DataMessage {
                    topic,
                    t_ns,
                    payload: b[13..].to_vec(),
                }));
            }
            Some(0x03) => {
                let call = u32_le(b, 5).ok_or_else(|| bad("service response"))?;
                let len = u32_le(b, 9).ok_or_else(|| bad("service response"))? as usize;
                let enc = b.get(13..13 + len).ok_or_else(|| bad("service response"))?;
                self.backlog.push(ServerEvent::ServiceResponse(
                    call,
                    String::from_utf8_lossy(enc).into_owned(),
                    b[13 + len..].to_vec(),
                ));
            }
            _ => {}
        }
        Ok(())
    }

    /// The id of the channel on `topic`.
    pub fn channel_id(&self, topic: &str) -> Option<u32> {
        self.channels
            .values()
            .find(|c| c.topic == topic)
            .map(|c| c.id)
    }

    /// Subscribes to `topics` (each must be advertised).
    pub fn subscribe(&mut self, topics: &[&str]) -> Result<(), ClientError> {
        let mut subs = Vec::new();
        for t in topics {
            let ch = self
                .channel_id(t)
                .ok_or_else(|| ClientError::Protocol(format!("no channel {t}")))?;
            let id = self.next_subscription;
            self.next_subscription += 1;
            self.subscriptions.insert(id, ch);
            subs.push(json!({ "id": id, "channelId": ch }));
        }
        self.send_text(&json!({ "op": "subscribe", "subscriptions": subs }).to_string())
    }

    /// Advertises a client channel (`encoding` json).
    pub fn advertise(
        &mut self,
        id: u32,
        topic: &str,
        schema_name: &str,
    ) -> Result<(), ClientError> {
        let ch = json!({ "id": id, "topic": topic, "encoding": "json", "schemaName": schema_name });
        self.send_text(&json!({ "op": "advertise", "channels": [ch] }).to_string())
    }

    /// Unadvertises client channels.
    pub fn unadvertise(&mut self, ids: &[u32]) -> Result<(), ClientError> {
        self.send_text(&json!({ "op": "unadvertise", "channelIds": ids }).to_string())
    }

    /// Publishes `payload` on client channel `id` (binary opcode 0x01).
    pub fn publish(&mut self, id: u32, payload: &[u8]) -> Result<(), ClientError> {
        let mut b = Vec::with_capacity(5 + payload.len());
        b.push(0x01);
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(payload);
        self.send_binary(b)
    }

    /// A `/cmd_vel` `geometry_msgs/Twist` JSON.
    pub fn twist(v_m_s: f64, omega_rad_s: f64) -> Vec<u8> {
        json!({ "linear": {"x": v_m_s, "y": 0.0, "z": 0.0},
                "angular": {"x": 0.0, "y": 0.0, "z": omega_rad_s} })
        .to_string()
        .into_bytes()
    }

    /// A `/goal_pose` `geometry_msgs/PoseStamped` JSON in the odometry frame.
    pub fn pose_stamped(x_m: f64, y_m: f64, theta_rad: f64) -> Vec<u8> {
        let (s, c) = (0.5 * theta_rad).sin_cos();
        json!({ "header": {"stamp": {"sec": 0, "nsec": 0}, "frame_id": "odom"},
                "pose": {"position": {"x": x_m, "y": y_m, "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": s, "w": c}} })
        .to_string()
        .into_bytes()
    }

    /// Calls service `name` with a JSON payload (binary opcode 0x02) and waits for its
    /// response payload.
    pub fn call(
        &mut self,
        name: &str,
        payload: &[u8],
        timeout: Duration,
    ) -> Result<Vec<u8>, ClientError> {
        let service = *self
            .services
            .get(name)
            .ok_or_else(|| ClientError::Protocol(format!("no service {name}")))?;
        let call = self.next_call;
        self.next_call += 1;
        let enc = b"json";
        let mut b = vec![0x02];
        b.extend_from_slice(&service.to_le_bytes());
        b.extend_from_slice(&call.to_le_bytes());
        b.extend_from_slice(&(enc.len() as u32).to_le_bytes());
        b.extend_from_slice(enc);
        b.extend_from_slice(payload);
        self.send_binary(b)?;
        let deadline = Instant::now() + timeout;
        loop {
            self.pump()?;
            let mut found = None;
            self.backlog.retain(|e| match e {
                ServerEvent::ServiceResponse(c, _, p) if *c == call => {
                    found = Some(Ok(p.clone()));
                    false
                }
                ServerEvent::ServiceFailure(c, m) if *c == call => {
                    found = Some(Err(ClientError::Protocol(format!("service failed: {m}"))));
                    false
                }
                _ => true,
            });
            if let Some(r) = found {
                return r;
            }
            if Instant::now() > deadline {
                return Err(ClientError::Timeout("service response"));
            }
        }
    }

    /// Asks for parameters (all when `names` is empty) and waits for the values.
    pub fn get_parameters(
        &mut self,
        names: &[&str],
        timeout: Duration,
    ) -> Result<Value, ClientError> {
        let msg = json!({ "op": "getParameters", "parameterNames": names, "id": "q1" });
        self.send_text(&msg.to_string())?;
        let deadline = Instant::now() + timeout;
        loop {
            self.pump()?;
            if let Some(i) = self
                .backlog
                .iter()
                .position(|e| matches!(e, ServerEvent::Parameters(_)))
                && let ServerEvent::Parameters(v) = self.backlog.remove(i)
            {
                return Ok(v);
            }
            if Instant::now() > deadline {
                return Err(ClientError::Timeout("parameterValues"));
            }
        }
    }

    /// Takes the data messages received so far.
    pub fn take_data(&mut self) -> Vec<DataMessage> {
        let mut out = Vec::new();
        self.backlog.retain(|e| match e {
            ServerEvent::Data(d) => {
                out.push(d.clone());
                false
            }
            _ => true,
        });
        out
    }

    /// Sends a raw text frame (for malformed-traffic tests).
    pub fn send_text(&mut self, text: &str) -> Result<(), ClientError> {
        self.ws.send(Message::text(text.to_string()))?;
        Ok(())
    }

    /// Sends a raw binary frame.
    pub fn send_binary(&mut self, bytes: Vec<u8>) -> Result<(), ClientError> {
        self.ws.send(Message::binary(bytes))?;
        Ok(())
    }

    /// The TCP stream under the WebSocket (for tests that then write raw frames or stop
    /// reading).
    pub fn into_tcp(self) -> TcpStream {
        self.ws.into_inner()
    }

    /// Drops the TCP connection without a close handshake (a client that vanishes).
    pub fn vanish(self) {
        let stream = self.ws.get_ref();
        let _ = stream.shutdown(std::net::Shutdown::Both);
    }
}
