// Validates JSON documents (one per line on stdin) against @foxglove/schemas' FrameTransforms JSON schema (ajv):
// node ajv_validate.mjs < lines. Prints {"valid": N, "invalid": N, "errors": [...]}.
import { createRequire } from "node:module";
import { readFileSync } from "node:fs";
const require = createRequire(process.env.MOCAPD_CHECKERS + "/foxglove-node/");
const { FrameTransforms } = require("@foxglove/schemas/jsonschema");
const Ajv = require("ajv");
const validate = new Ajv({ strict: false, allErrors: true }).compile(FrameTransforms);
let valid = 0, invalid = 0; const errors = [];
for (const line of readFileSync(0, "utf8").split("\n")) {
  if (!line.trim()) continue;
  if (validate(JSON.parse(line))) valid++; else { invalid++; if (errors.length < 3) errors.push(validate.errors); }
}
console.log(JSON.stringify({ valid, invalid, errors }));
