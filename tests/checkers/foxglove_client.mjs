// A real Foxglove WebSocket client (@foxglove/ws-protocol FoxgloveClient over `ws`) against mocapd's feed:
// node foxglove_client.mjs WS_URL MIN_TF MIN_STATUS. Subscribes to /tf, /status and every /device/*/sensors channel, validates
// every /tf payload against @foxglove/schemas' FrameTransforms JSON schema with ajv, and prints one JSON report
// once it has MIN_TF /tf messages, MIN_STATUS /status messages (the last with poses) and a sensors message (or
// after 60 s). With WS_URL `-` it prints "loaded" on stderr once its modules are loaded and reads the URL from
// stdin, so a test can start the server after the (slow, under load) start-up and connect at once.
import { createRequire } from "node:module";
const require = createRequire(process.env.MOCAPD_CHECKERS + "/foxglove-node/");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const { FrameTransforms } = require("@foxglove/schemas/jsonschema");
const Ajv = require("ajv");

const [url, minTf, minStatus] = [process.argv[2], Number(process.argv[3] || 10), Number(process.argv[4] || 1)];
const ajv = new Ajv({ strict: false, allErrors: true });
const validate = ajv.compile(FrameTransforms);
const report = {
  serverInfo: null, channels: [], tf: 0, tfInvalid: 0, tfErrors: [], tfChildren: [], tfParents: {},
  tfSchemaName: null, status: 0, lastStatus: null, sensors: {}, badFrames: 0,
};
function main(url) {
const subs = new Map();
const client = new FoxgloveClient({ ws: new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]) });
const dec = new TextDecoder();
const finish = code => { console.log(JSON.stringify(report)); process.exit(code); };
setTimeout(() => finish(0), 60000);
client.on("serverInfo", info => { report.serverInfo = info; });
client.on("error", e => { report.error = String(e && e.message || e); });
client.on("close", () => finish(0));
client.on("advertise", channels => {
  for (const ch of channels) {
    report.channels.push({ id: ch.id, topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding });
    if (ch.topic === "/tf" || ch.topic === "/status" || ch.topic.endsWith("/sensors")) {
      if (ch.topic === "/tf") report.tfSchemaName = ch.schemaName;
      subs.set(client.subscribe(ch.id), ch.topic);
    }
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = subs.get(subscriptionId);
  let msg;
  try { msg = JSON.parse(dec.decode(data)); } catch { report.badFrames++; return; }
  if (typeof timestamp !== "bigint" || timestamp <= 0n) report.badFrames++;
  if (topic === "/tf") {
    report.tf++;
    if (!validate(msg)) { report.tfInvalid++; if (report.tfErrors.length < 3) report.tfErrors.push(validate.errors); }
    const kids = msg.transforms.map(t => t.child_frame_id);
    for (const t of msg.transforms) report.tfParents[t.child_frame_id] = t.parent_frame_id;
    if (report.tfChildren.length === 0 || kids.length < report.tfChildren.length) report.tfChildren = kids;
  } else if (topic === "/status") {
    report.status++; report.lastStatus = msg;
  } else if (topic) {
    report.sensors[topic] = (report.sensors[topic] || 0) + 1;
    report.lastSensors = msg;
  }
  if (report.tf >= minTf && report.status >= minStatus && report.lastStatus.poses > 0 && Object.keys(report.sensors).length >= 1) finish(0);
});
}

if (url === "-") {
  let buf = "";
  process.stdin.setEncoding("utf8");
  process.stdin.on("data", d => {
    buf += d;
    const i = buf.indexOf("\n");
    if (i >= 0) { process.stdin.pause(); main(buf.slice(0, i).trim()); }
  });
  process.stderr.write("loaded\n");
} else {
  main(url);
}
