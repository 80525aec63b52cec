// Drives rmp's live server as the Foxglove Teleop panel does, with Foxglove's published client
// library (@foxglove/ws-protocol over `ws`, subprotocol "foxglove.sdk.v1"), and reports what the
// simulated robot did. Usage:
//   node teleop_envelope.mjs ws://127.0.0.1:PORT STEPS_JSON
// STEPS_JSON is a list of [seconds, linear_x_m_s, angular_z_rad_s] held in turn, /cmd_vel
// published at 20 Hz (the panel's rate); then it watches 3 s more. Subscribes to /sim/truth and
// /events and prints one JSON line: max |pitch|, min/max forward velocity, the forward
// displacement (min and final, from the first truth), the safe stops seen; exits 1 on an error
// or a timeout.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const url = process.argv[2];
const steps = JSON.parse(process.argv[3]);
const total_s = steps.reduce((a, s) => a + s[0], 0) + 3;
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const seen = {
  truths: 0,
  maxAbsPitch: 0,
  minV: 0,
  maxV: 0,
  x0: null,
  minDx: 0,
  maxDx: 0,
  finalDx: 0,
  safeStops: [],
  published: 0,
};
const subs = new Map();
const decoder = new TextDecoder();
let cmdVel = null;

const fail = (msg) => {
  console.error(`teleop_envelope: ${msg}`);
  process.exit(1);
};
setTimeout(() => fail("timed out"), (total_s + 20) * 1000);

const twist = (v, w) =>
  new TextEncoder().encode(
    JSON.stringify({ linear: { x: v, y: 0, z: 0 }, angular: { x: 0, y: 0, z: w } }),
  );

function drive() {
  const start = Date.now();
  const timer = setInterval(() => {
    const t = (Date.now() - start) / 1000;
    let acc = 0;
    for (const [dur, v, w] of steps) {
      if (t < acc + dur) {
        client.sendMessage(cmdVel, twist(v, w));
        seen.published += 1;
        return;
      }
      acc += dur;
    }
    clearInterval(timer);
    setTimeout(() => {
      console.log(JSON.stringify(seen));
      client.close();
      process.exit(0);
    }, 3000);
  }, 50);
}

client.on("error", (e) => fail(`client error: ${e}`));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    if (ch.topic === "/sim/truth" || ch.topic === "/events") {
      subs.set(client.subscribe(ch.id), ch.topic);
    }
  }
  if (cmdVel === null) {
    cmdVel = client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "geometry_msgs/Twist" });
    // Start once the first truth is in (the robot is armed before the test connects).
    const wait = setInterval(() => {
      if (seen.x0 !== null) {
        clearInterval(wait);
        drive();
      }
    }, 20);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = subs.get(subscriptionId);
  const msg = JSON.parse(decoder.decode(data));
  if (topic === "/sim/truth") {
    seen.truths += 1;
    if (seen.x0 === null) {
      seen.x0 = msg.x_m;
    }
    const dx = msg.x_m - seen.x0;
    seen.maxAbsPitch = Math.max(seen.maxAbsPitch, Math.abs(msg.pitch_rad));
    seen.minV = Math.min(seen.minV, msg.v_m_s);
    seen.maxV = Math.max(seen.maxV, msg.v_m_s);
    seen.minDx = Math.min(seen.minDx, dx);
    seen.maxDx = Math.max(seen.maxDx, dx);
    seen.finalDx = dx;
  } else if (topic === "/events" && msg.kind === "safe-stop") {
    seen.safeStops.push(msg);
  }
});
