// Checks rmp's live server with Foxglove's published client library, @foxglove/ws-protocol,
// over the `ws` WebSocket offering the subprotocol "foxglove.sdk.v1". Usage:
//   node ws_protocol_check.mjs ws://127.0.0.1:PORT
// Subscribes to /rmp/pose and /rmp/command, publishes /cmd_vel (geometry_msgs/Twist, JSON) at
// 20 Hz for 2 s, calls /rmp/rearm, and prints one JSON line with what it saw; exits 1 on an
// error or a timeout (10 s).
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const url = process.argv[2];
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const seen = {
  subprotocol: null,
  serverName: null,
  capabilities: [],
  channels: {},
  poses: 0,
  commands: 0,
  maxCommandV: 0,
  published: 0,
  services: [],
  rearm: null,
};
const subs = new Map();
const decoder = new TextDecoder();
let cmdVel = null;

const fail = (msg) => {
  console.error(`ws_protocol_check: ${msg}`);
  process.exit(1);
};
setTimeout(() => fail("timed out"), 10000);

client.on("error", (e) => fail(`client error: ${e}`));
client.on("open", () => {
  seen.subprotocol = ws.protocol;
});
client.on("serverInfo", (info) => {
  seen.serverName = info.name;
  seen.capabilities = info.capabilities;
});
client.on("advertise", (channels) => {
  for (const ch of channels) {
    seen.channels[ch.topic] = ch.schemaName;
    if (ch.topic === "/rmp/pose" || ch.topic === "/rmp/command") {
      subs.set(client.subscribe(ch.id), ch.topic);
    }
  }
  if (cmdVel === null) {
    cmdVel = client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "geometry_msgs/Twist" });
    const twist = new TextEncoder().encode(
      JSON.stringify({ linear: { x: 0.3, y: 0, z: 0 }, angular: { x: 0, y: 0, z: 0 } }),
    );
    const timer = setInterval(() => {
      client.sendMessage(cmdVel, twist);
      seen.published += 1;
      if (seen.published >= 40) {
        clearInterval(timer);
      }
    }, 50);
  }
});
client.on("advertiseServices", (services) => {
  for (const s of services) {
    seen.services.push(s.name);
    if (s.name === "/rmp/rearm") {
      client.sendServiceCallRequest({
        serviceId: s.id,
        callId: 7,
        encoding: "json",
        data: new DataView(new TextEncoder().encode("{}").buffer),
      });
    }
  }
});
client.on("serviceCallResponse", (r) => {
  seen.rearm = JSON.parse(decoder.decode(r.data));
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = subs.get(subscriptionId);
  const msg = JSON.parse(decoder.decode(data));
  if (topic === "/rmp/pose") {
    seen.poses += 1;
  } else if (topic === "/rmp/command") {
    seen.commands += 1;
    seen.maxCommandV = Math.max(seen.maxCommandV, msg.v_cmd_m_s);
  }
  if (seen.published >= 40 && seen.maxCommandV > 0.25 && seen.rearm !== null) {
    console.log(JSON.stringify(seen));
    client.close();
    process.exit(0);
  }
});
