//! The feed thread ("rmp-live"): the entries the live sink encoded ([`rmp_log::LiveTap`]) from
//! its ring to the Foxglove channels, as the log writer writes them to the file — the same topics, schemas, message
//! bytes and log times, `/tf` at every pose and `/scene` once a second (which the tap makes from
//! the typed records: the feed reads no record's JSON back for them) — plus the server's health
//! on `/diagnostics` ([`super::health`], live only) once a second; and every 100 ms the count of
//! refused client traffic into the inbox, for the loop's `/events`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};

use super::client::RejectionCounters;
use super::health::{self, Health};
use rmp_log::json;
use rmp_log::schema;
use rmp_log::tf;
use rmp_log::wire::{Entry, Kind};
use rmp_log::{TAP_CHUNK_BYTES, TapReader};
use rmp_runtime::inbox::{Command, CommandSender, Origin, Rejection};

/// How often refusals are reported to the loop.
const REPORT_INTERVAL: Duration = Duration::from_millis(100);
/// How often `/scene` is sent (a client that connects later gets it within this).
/// How often `/diagnostics` is sent.
const DIAGNOSTICS_INTERVAL: Duration = Duration::from_secs(1);
/// Sleep of an idle feed: a fifth of a 100 Hz cycle.
const IDLE_SLEEP: Duration = Duration::from_millis(2);

fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    (name, schema): (impl Into<String>, serde_json::Value),
) -> Option<Arc<RawChannel>> {
    let data = serde_json::to_vec(&schema).ok()?;
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding(schema::MESSAGE_ENCODING)
        .schema(Schema::new(name, schema::SCHEMA_ENCODING, data))
        .build_raw()
        .map_err(|e| eprintln!("rmp live server: channel {topic}: {e}"))
        .ok()
}

/// The server's channels (None where the SDK refused one: the rest still work).
pub(super) struct Channels {
    can_rx: Option<Arc<RawChannel>>,
    can_tx: Option<Arc<RawChannel>>,
    status: Option<Arc<RawChannel>>,
    pose: Option<Arc<RawChannel>>,
    command: Option<Arc<RawChannel>>,
    timing: Option<Arc<RawChannel>>,
    events: Option<Arc<RawChannel>>,
    sim_truth: Option<Arc<RawChannel>>,
    tf: Option<Arc<RawChannel>>,
    scene: Option<Arc<RawChannel>>,
    diagnostics: Option<Arc<RawChannel>>,
    control: Vec<(String, Arc<RawChannel>)>,
}

impl Channels {
    /// Advertises every fixed channel (the `/control/<name>` one comes with its first
    /// message, whose fields its schema names, as in the log).
    pub(super) fn advertise(ctx: &Arc<Context>, simulated: bool) -> Self {
        Self {
            can_rx: channel(ctx, schema::TOPIC_CAN_RX, schema::can_frame()),
            can_tx: channel(ctx, schema::TOPIC_CAN_TX, schema::can_frame()),
            status: channel(ctx, schema::TOPIC_STATUS, schema::status()),
            pose: channel(ctx, schema::TOPIC_POSE, schema::pose()),
            command: channel(ctx, schema::TOPIC_COMMAND, schema::command()),
            timing: channel(ctx, schema::TOPIC_TIMING, schema::timing()),
            events: channel(ctx, schema::TOPIC_EVENTS, schema::events()),
            sim_truth: simulated
                .then(|| channel(ctx, schema::TOPIC_SIM_TRUTH, schema::sim_truth()))
                .flatten(),
            tf: channel(ctx, tf::TOPIC_TF, schema::frame_transforms()),
            scene: channel(ctx, tf::TOPIC_SCENE, schema::scene_update()),
            diagnostics: channel(
                ctx,
                health::TOPIC_DIAGNOSTICS,
                (health::DIAGNOSTICS_SCHEMA, health::diagnostics_schema()),
            ),
            control: Vec::new(),
        }
    }
}

fn publish(ch: &Option<Arc<RawChannel>>, t_ns: u64, data: &[u8]) {
    if let Some(c) = ch {
        c.log_with_meta(
            data,
            PartialMetadata {
                log_time: Some(t_ns),
            },
        );
    }
}

/// A cycle's CAN frames of one direction, joined as the log joins them.
#[derive(Default)]
struct FrameBatch {
    tx: bool,
    cycle: u64,
    t_ns: u64,
    frames: usize,
    json: Vec<u8>,
}

/// The feed: see the module docs.
pub(super) struct Feed {
    tap: TapReader,
    out: Outputs,
    commands: CommandSender,
    traffic: Arc<RejectionCounters>,
    health: Arc<Health>,
    reported: [u64; Rejection::ALL.len()],
    last_report: Instant,
    last_diagnostics: Option<Instant>,
}

/// Where the feed's entries go: the channels, and the messages it makes from several
/// entries (a cycle's CAN batch, `/tf`, `/scene`).
struct Outputs {
    context: Arc<Context>,
    channels: Channels,
    batch: FrameBatch,
    /// The log time of the last entry forwarded, ns (the time `/diagnostics` carries).
    last_t_ns: u64,
}

impl Feed {
    pub(super) fn new(
        context: Arc<Context>,
        channels: Channels,
        tap: TapReader,
        commands: CommandSender,
        traffic: Arc<RejectionCounters>,
        health: Arc<Health>,
    ) -> Self {
        Self {
            tap,
            out: Outputs {
                context,
                channels,
                batch: FrameBatch {
                    json: Vec::with_capacity(64 * 96),
                    ..FrameBatch::default()
                },
                last_t_ns: 0,
            },
            commands: commands.with_origin(Origin::Live { client: 0 }),
            traffic,
            health,
            reported: [0; Rejection::ALL.len()],
            last_report: Instant::now(),
            last_diagnostics: None,
        }
    }

    /// Runs until `stop` is set and the ring is empty (or the live sink is gone and the ring
    /// empty).
    pub(super) fn run(mut self, stop: &AtomicBool) {
        loop {
            let n = self.drain();
            self.report_rejections();
            self.publish_diagnostics();
            if n == 0 {
                if stop.load(Ordering::Acquire) || self.tap.is_finished() {
                    break;
                }
                std::thread::sleep(IDLE_SLEEP);
            }
        }
        self.report_rejections_now();
    }

    /// Forwards what the ring holds; returns the bytes taken.
    fn drain(&mut self) -> usize {
        let out = &mut self.out;
        let n = self.tap.read(TAP_CHUNK_BYTES, |e| out.forward(e));
        if n > 0 {
            self.out.flush_frames();
        }
        n
    }

    fn report_rejections(&mut self) {
        if self.last_report.elapsed() >= REPORT_INTERVAL {
            self.report_rejections_now();
        }
    }

    /// `/diagnostics` once a second: the server's health.
    fn publish_diagnostics(&mut self) {
        if self
            .last_diagnostics
            .is_some_and(|t| t.elapsed() < DIAGNOSTICS_INTERVAL)
        {
            return;
        }
        self.last_diagnostics = Some(Instant::now());
        let t_ns = self.out.last_t_ns;
        let d = self.health.report(&self.traffic).diagnostics(t_ns);
        if let Ok(bytes) = serde_json::to_vec(&d) {
            publish(&self.out.channels.diagnostics, t_ns, &bytes);
        }
    }

    /// Sends the loop one notice per kind refused since the last report.
    fn report_rejections_now(&mut self) {
        self.last_report = Instant::now();
        for what in Rejection::ALL {
            let total = self.traffic.count(what);
            let new = total.saturating_sub(self.reported[what.index()]);
            if new == 0 {
                continue;
            }
            let origin = Origin::Live {
                client: self.traffic.last_client(what),
            };
            let notice = Command::Rejected {
                what,
                count: u32::try_from(new).unwrap_or(u32::MAX),
            };
            // A full inbox: report these next time.
            if self.commands.with_origin(origin).send(notice).is_ok() {
                self.reported[what.index()] = total;
            }
        }
    }
}

impl Outputs {
    fn flush_frames(&mut self) {
        if self.batch.frames == 0 {
            return;
        }
        self.batch.json.extend_from_slice(json::CAN_BATCH_CLOSE);
        let ch = if self.batch.tx {
            &self.channels.can_tx
        } else {
            &self.channels.can_rx
        };
        publish(ch, self.batch.t_ns, &self.batch.json);
        self.batch.json.clear();
        self.batch.frames = 0;
    }

    fn add_frame(&mut self, e: &Entry<'_>) {
        let tx = e.kind == Kind::CanTx;
        let b = &self.batch;
        if b.frames > 0 && (b.cycle != e.cycle || b.tx != tx || b.frames >= 64) {
            self.flush_frames();
        }
        let Some(frame) = e.can_frame() else { return };
        let b = &mut self.batch;
        if b.frames == 0 {
            b.tx = tx;
            b.cycle = e.cycle;
            b.t_ns = e.t_ns;
            json::can_batch_open(&mut b.json, e.t_ns, e.cycle);
        } else {
            b.json.push(b',');
        }
        json::can_frame(&mut b.json, &frame);
        b.frames += 1;
    }

    fn forward(&mut self, e: &Entry<'_>) {
        self.last_t_ns = self.last_t_ns.max(e.t_ns);
        if let Kind::CanRx | Kind::CanTx = e.kind {
            return self.add_frame(e);
        }
        self.flush_frames();
        let c = &self.channels;
        match e.kind {
            Kind::CanRx | Kind::CanTx => {}
            Kind::Status => publish(&c.status, e.t_ns, e.json),
            Kind::Pose => publish(&c.pose, e.t_ns, e.json),
            Kind::Command => publish(&c.command, e.t_ns, e.json),
            Kind::Timing => publish(&c.timing, e.t_ns, e.json),
            Kind::Event => publish(&c.events, e.t_ns, e.json),
            Kind::SimTruth => publish(&c.sim_truth, e.t_ns, e.json),
            Kind::Tf => publish(&c.tf, e.t_ns, e.json),
            Kind::Scene => publish(&c.scene, e.t_ns, e.json),
            Kind::Signals => {
                let ch = self.control_channel(e.controller, e.json);
                publish(&ch, e.t_ns, e.json);
            }
        }
    }

    fn control_channel(&mut self, controller: &str, json: &[u8]) -> Option<Arc<RawChannel>> {
        if let Some((_, ch)) = self.channels.control.iter().find(|(n, _)| n == controller) {
            return Some(Arc::clone(ch));
        }
        let fields: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(json).unwrap_or_default();
        let names = fields
            .keys()
            .map(String::as_str)
            .filter(|k| *k != "t_s" && *k != "cycle");
        let (name, sch) = schema::control(controller, names);
        let topic = format!("{}{}", schema::TOPIC_CONTROL_PREFIX, controller);
        let ch = channel(&self.context, &topic, (name, sch))?;
        self.channels
            .control
            .push((controller.to_string(), Arc::clone(&ch)));
        Some(ch)
    }
}
