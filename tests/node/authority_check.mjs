// Command authority, from two clients of Foxglove's published client library
// (@foxglove/ws-protocol over `ws`, subprotocol "foxglove.sdk.v1"). Usage:
//   node authority_check.mjs ws://127.0.0.1:PORT handover|flood
// Prints one JSON line with what it measured; exits 1 on an error or a timeout (60 s).
//
// handover (the run has a safe stop at ~12 s: --fault drop-status@12+0.3):
//   A sends a goal; B's /cmd_vel (higher priority) takes over; A's next goal is refused while B
//   sends; then A streams /cmd_vel and B's /cmd_vel and re-arm are refused; after the safe stop
//   B's re-arm is refused while A streams; once A is quiet B's re-arm is taken, and the robot
//   stands still until B sends a fresh command.
// flood: A floods /rmp/rearm while B calls /rmp/stop 128 times.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const url = process.argv[2];
const scenario = process.argv[3];
const enc = new TextEncoder();
const dec = new TextDecoder();
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const fail = (msg) => {
  console.error(`authority_check: ${msg}`);
  process.exit(1);
};
setTimeout(() => fail("timed out"), 60000);

/** One client: its services by name, the /events and /rmp/command it saw, its call answers. */
function connect(name, subscribe) {
  return new Promise((resolve) => {
    const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
    const client = new FoxgloveClient({ ws });
    const c = { name, client, services: {}, events: [], commands: [], answers: new Map(), subs: new Map() };
    let channels = false;
    let services = false;
    const ready = () => channels && services && resolve(c);
    client.on("error", (e) => fail(`${name}: client error: ${e}`));
    client.on("advertise", (chs) => {
      for (const ch of chs) {
        if (subscribe && (ch.topic === "/events" || ch.topic === "/rmp/command")) {
          c.subs.set(client.subscribe(ch.id), ch.topic);
        }
      }
      channels = true;
      ready();
    });
    client.on("advertiseServices", (ss) => {
      for (const s of ss) c.services[s.name] = s.id;
      services = true;
      ready();
    });
    client.on("message", ({ subscriptionId, data }) => {
      const topic = c.subs.get(subscriptionId);
      const msg = JSON.parse(dec.decode(data));
      const at = Date.now();
      if (topic === "/events") c.events.push({ at, ...msg });
      else if (topic === "/rmp/command") c.commands.push({ at, v: msg.v_cmd_m_s });
    });
    client.on("serviceCallResponse", (r) => c.answers.set(r.callId, JSON.parse(dec.decode(r.data))));
    client.on("serviceCallFailure", (r) => c.answers.set(r.callId, { success: false, message: r.message }));
  });
}

let nextCall = 1;
/** Sends a Trigger call; returns its call id. */
function request(c, service) {
  const callId = nextCall++;
  c.client.sendServiceCallRequest({
    serviceId: c.services[service],
    callId,
    encoding: "json",
    data: new DataView(enc.encode("{}").buffer),
  });
  return callId;
}
/** Calls a Trigger service and waits for the answer. */
async function call(c, service) {
  const id = request(c, service);
  for (let i = 0; i < 500 && !c.answers.has(id); i++) await sleep(10);
  return c.answers.get(id) ?? { success: null, message: "no answer" };
}
async function waitEvent(c, pred, ms) {
  for (let i = 0; i < ms / 20; i++) {
    if (c.events.some(pred)) return true;
    await sleep(20);
  }
  return false;
}
const twist = (v) => enc.encode(JSON.stringify({ linear: { x: v, y: 0, z: 0 }, angular: { x: 0, y: 0, z: 0 } }));
const pose = (x) =>
  enc.encode(JSON.stringify({ header: { frame_id: "odom" }, pose: { position: { x, y: 0, z: 0 }, orientation: { x: 0, y: 0, z: 0, w: 1 } } }));
/** Publishes `v` on `ch` at 20 Hz for `ms`. */
async function stream(c, ch, v, ms) {
  for (let t = 0; t < ms; t += 50) {
    c.client.sendMessage(ch, twist(v));
    await sleep(50);
  }
}
const refusedFrom = (c, what, since) =>
  c.events.filter((e) => e.at >= since && e.kind === "command-refused" && String(e.detail).startsWith(what)).length;
const vmax = (c, from, to) => Math.max(0, ...c.commands.filter((m) => m.at >= from && m.at <= to).map((m) => Math.abs(m.v)));

async function handover() {
  const A = await connect("A", true);
  const B = await connect("B", false);
  const aVel = A.client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "geometry_msgs/Twist" });
  const aGoal = A.client.advertise({ topic: "/goal_pose", encoding: "json", schemaName: "geometry_msgs/PoseStamped" });
  const bVel = B.client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "geometry_msgs/Twist" });
  const out = {};
  await sleep(300);
  // priorities: A's goal (live_goal 20) is taken over at once by B's teleop (live_cmd_vel 30)
  A.client.sendMessage(aGoal, pose(0.4));
  await sleep(500);
  const t0 = Date.now();
  const bStream = stream(B, bVel, 0.2, 1500);
  await sleep(500);
  A.client.sendMessage(aGoal, pose(0.8));
  await bStream;
  await sleep(400);
  out.authorityEvents = A.events.filter((e) => e.kind === "authority").map((e) => e.detail);
  out.aGoalRefused = refusedFrom(A, "not-owner: command", t0);
  // A streams; B is refused until A is quiet
  await sleep(700);
  let aStreaming = true;
  const aStream = (async () => {
    while (aStreaming) {
      A.client.sendMessage(aVel, twist(0.3));
      await sleep(50);
    }
  })();
  await sleep(800);
  const t1 = Date.now();
  await stream(B, bVel, -0.3, 500);
  out.bRearmWhileArmed = await call(B, "/rmp/rearm");
  out.aRearmWhileArmed = await call(A, "/rmp/rearm");
  await sleep(300);
  out.bDriveRefused = refusedFrom(A, "not-owner: command", t1);
  out.vDuringB = vmax(A, t1 + 200, Date.now());
  out.minVDuringB = Math.min(...A.commands.filter((m) => m.at >= t1 + 200).map((m) => m.v));
  // the safe stop (the run's --fault), while A goes on streaming
  out.safeStop = await waitEvent(A, (e) => e.kind === "safe-stop", 20000);
  await sleep(300);
  const t2 = Date.now();
  out.bRearmWhileAStreams = await call(B, "/rmp/rearm");
  await sleep(1500);
  out.vAfterRefusedRearm = vmax(A, t2, Date.now());
  // A goes quiet; after motor_timeout_s B may re-arm
  aStreaming = false;
  await aStream;
  await sleep(1200);
  const t3 = Date.now();
  out.bRearmAfterQuiet = await call(B, "/rmp/rearm");
  out.rearmed = await waitEvent(A, (e) => e.kind === "armed" && e.at >= t3, 10000);
  const t4 = Date.now();
  await sleep(1500);
  out.vAfterRearm = vmax(A, t4, Date.now());
  const t5 = Date.now();
  await stream(B, bVel, 0.2, 1000);
  await sleep(200);
  out.vFresh = vmax(A, t5, Date.now());
  out.refusalEvents = A.events.filter((e) => e.kind.startsWith("command-refused")).length;
  return out;
}

async function flood() {
  const A = await connect("A", false);
  const B = await connect("B", true);
  const bIds = [];
  const aIds = [];
  // A: 4000 re-arm calls as fast as the socket takes them; B: one stop every 30 of them
  for (let i = 0; i < 4000; i++) {
    aIds.push(request(A, "/rmp/rearm"));
    if (i % 30 === 0 && bIds.length < 128) bIds.push(request(B, "/rmp/stop"));
  }
  while (bIds.length < 128) bIds.push(request(B, "/rmp/stop"));
  for (let i = 0; i < 1000 && bIds.some((id) => !B.answers.has(id)); i++) await sleep(10);
  const bAnswers = bIds.map((id) => B.answers.get(id));
  await waitEvent(B, (e) => e.kind === "stopping", 5000);
  await waitEvent(B, (e) => e.kind === "live-rejected" && String(e.detail).startsWith("service-flood"), 3000);
  const aAnswers = aIds.map((id) => A.answers.get(id)).filter((a) => a);
  return {
    bCalls: bIds.length,
    bAnswered: bAnswers.filter((a) => a).length,
    bSuccess: bAnswers.filter((a) => a && a.success === true).length,
    bMessages: [...new Set(bAnswers.filter((a) => a).map((a) => a.message))],
    aAnswered: aAnswers.length,
    aRateLimited: aAnswers.filter((a) => /rate limit/.test(a.message)).length,
    aMessages: [...new Set(aAnswers.map((a) => a.message))],
    stopping: B.events.some((e) => e.kind === "stopping"),
    serviceFloodLogged: B.events
      .filter((e) => e.kind === "live-rejected" && String(e.detail).startsWith("service-flood"))
      .reduce((n, e) => n + (e.values?.[0] ?? 0), 0),
  };
}

const run = { handover, flood }[scenario];
if (!run) fail(`unknown scenario ${scenario}`);
run().then(
  (out) => {
    console.log(JSON.stringify(out));
    process.exit(0);
  },
  (e) => fail(String(e)),
);
