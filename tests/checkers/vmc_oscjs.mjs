// VMC type-tag check with osc.js (npm `osc`, metadata: true): node vmc_oscjs.mjs PORT FRAMES.
// Prints "ready" once listening, then one JSON line: every distinct type-tag string per address, and the number of
// frames (T messages) and bone messages seen. Gives up after 30 s.
import { createRequire } from "node:module";
const require = createRequire(process.env.MOCAPD_CHECKERS + "/vmc-node/");
const osc = require("osc");
const [port, want] = [Number(process.argv[2]), Number(process.argv[3])];
const tags = {};
let frames = 0, bones = 0;
const udp = new osc.UDPPort({ localAddress: "127.0.0.1", localPort: port, metadata: true });
const done = () => {
  for (const k of Object.keys(tags)) tags[k] = [...tags[k]];
  console.log(JSON.stringify({ tags, frames, bones }));
  process.exit(0);
};
// "message" only: osc.js also fires "bundle" for bundled messages, which would count them twice.
udp.on("message", (m) => {
  (tags[m.address] ??= new Set()).add(m.args.map((a) => a.type).join(""));
  if (m.address === "/VMC/Ext/Bone/Pos") bones++;
  if (m.address === "/VMC/Ext/T" && ++frames >= want) done();
});
udp.on("ready", () => console.log("ready"));
udp.on("error", (e) => { console.error(String(e)); process.exit(1); });
setTimeout(done, 30000);
udp.open();
