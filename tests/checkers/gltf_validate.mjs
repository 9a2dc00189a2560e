// Validates glTF/GLB files with the Khronos glTF-Validator (npm `gltf-validator`) and prints a JSON array,
// one report per file: {file, validator, errors, warnings, infos, hints, messages (errors and warnings),
// animations}.
//
// Usage: node gltf_validate.mjs FILE...
// The package is found in $MOCAPD_CHECKERS/node (installed by .ci/install-checkers). External resources
// (a .gltf's .bin files, images) are read relative to the file.
import { createRequire } from "node:module";
import { readFile } from "node:fs/promises";
import path from "node:path";

const checkers = process.env.MOCAPD_CHECKERS;
if (!checkers) throw new Error("MOCAPD_CHECKERS is not set");
const require = createRequire(path.join(checkers, "node", "package.json"));
const validator = require("gltf-validator");

const out = [];
for (const file of process.argv.slice(2)) {
  const bytes = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(bytes, {
    uri: file,
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: (uri) =>
      readFile(path.resolve(path.dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
  });
  out.push({
    file,
    validator: report.validatorVersion,
    errors: report.issues.numErrors,
    warnings: report.issues.numWarnings,
    infos: report.issues.numInfos,
    hints: report.issues.numHints,
    messages: report.issues.messages
      .filter((m) => m.severity <= 1)
      .map((m) => `${m.severity === 0 ? "error" : "warning"} ${m.code} ${m.pointer ?? ""}: ${m.message}`),
    animations: report.info?.animationCount ?? 0,
  });
}
console.log(JSON.stringify(out));
