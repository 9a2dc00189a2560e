// Loads BVH files with three.js's BVHLoader and prints a JSON array, one report per file:
// {file, three, bones, tracks, times (keyframes per track), duration, problems}.
//
// Usage: node bvh_three.mjs FILE...
// BVHLoader reports problems with console.error/console.warn instead of throwing, so both are trapped and
// returned as `problems` (as are exceptions). three is found in $MOCAPD_CHECKERS/node.
import { readFile } from "node:fs/promises";
import path from "node:path";
import { pathToFileURL } from "node:url";

const checkers = process.env.MOCAPD_CHECKERS;
if (!checkers) throw new Error("MOCAPD_CHECKERS is not set");
const base = path.join(checkers, "node", "node_modules", "three");
const { BVHLoader } = await import(pathToFileURL(path.join(base, "examples", "jsm", "loaders", "BVHLoader.js")));
const version = JSON.parse(await readFile(path.join(base, "package.json"), "utf8")).version;

const out = [];
for (const file of process.argv.slice(2)) {
  const problems = [];
  const { error, warn } = console;
  console.error = (...a) => problems.push(a.join(" "));
  console.warn = (...a) => problems.push(a.join(" "));
  let r = { file, three: version, bones: 0, tracks: 0, times: [], duration: 0, problems };
  try {
    const text = await readFile(file, "utf8");
    const { skeleton, clip } = new BVHLoader().parse(text);
    r.bones = skeleton.bones.length;
    r.tracks = clip.tracks.length;
    r.times = [...new Set(clip.tracks.map((t) => t.times.length))];
    r.duration = clip.duration;
  } catch (e) {
    problems.push(String(e && e.stack ? e.stack : e));
  } finally {
    console.error = error;
    console.warn = warn;
  }
  out.push(r);
}
console.log(JSON.stringify(out));
