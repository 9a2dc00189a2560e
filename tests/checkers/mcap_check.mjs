// Reads an MCAP file with @mcap/core (+ @mcap/nodejs, @mcap/support) and prints what it saw as JSON.
//
// Usage: node mcap_check.mjs indexed|stream FILE
//   indexed  McapIndexedReader over a FileHandleReadable (needs the summary: a finished take)
//   stream   McapStreamReader with CRC checks, fed the whole file (recovers a killed take)
//
// The packages are found in $MOCAPD_CHECKERS/node (installed by .ci/install-checkers).
// Output matches tests/checkers/mcap_check.py, so tests/it/recording.rs compares both the same way.
import { createRequire } from "node:module";
import { open, readFile } from "node:fs/promises";
import path from "node:path";
import zlib from "node:zlib";

const checkers = process.env.MOCAPD_CHECKERS;
if (!checkers) throw new Error("MOCAPD_CHECKERS is not set");
const require = createRequire(path.join(checkers, "node", "package.json"));
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");
const coreVersion = JSON.parse(
  await readFile(path.join(checkers, "node", "node_modules", "@mcap", "core", "package.json"), "utf8"),
).version;

function topicReport(channel, schema, messages) {
  messages.sort((a, b) =>
    a.logTime !== b.logTime ? (a.logTime < b.logTime ? -1 : 1) : a.sequence - b.sequence,
  );
  let crc = 0;
  let bytes = 0;
  let jsonOk = 0;
  const text = new TextDecoder("utf-8", { fatal: true });
  for (const m of messages) {
    crc = zlib.crc32(m.data, crc);
    bytes += m.data.length;
    if (channel.messageEncoding === "json") {
      JSON.parse(text.decode(m.data));
      jsonOk += 1;
    }
  }
  return {
    count: messages.length,
    bytes,
    crc32: crc,
    json_ok: jsonOk,
    message_encoding: channel.messageEncoding,
    schema_name: schema ? schema.name : null,
    schema_encoding: schema ? schema.encoding : null,
    metadata: Object.fromEntries(channel.metadata),
  };
}

function topicsOf(channels, schemas, perChannel) {
  const topics = {};
  for (const [id, messages] of perChannel) {
    const channel = channels.get(id);
    topics[channel.topic] = topicReport(channel, schemas.get(channel.schemaId), messages);
  }
  return topics;
}

async function indexed(file, decompressHandlers) {
  const fh = await open(file, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(fh),
      decompressHandlers,
    });
    if (!reader.statistics) throw new Error(`no statistics in ${file}`);
    const perChannel = new Map();
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      if (!perChannel.has(m.channelId)) perChannel.set(m.channelId, []);
      perChannel.get(m.channelId).push(m);
    }
    const metadata = {};
    for await (const m of reader.readMetadata()) metadata[m.name] = Object.fromEntries(m.metadata);
    const s = reader.statistics;
    return {
      reader: `@mcap/core ${coreVersion}`,
      mode: "indexed",
      complete: true,
      profile: reader.header.profile,
      library: reader.header.library,
      statistics: {
        message_count: Number(s.messageCount),
        chunk_count: s.chunkCount,
        channel_count: s.channelCount,
      },
      chunk_compressions: [...new Set(reader.chunkIndexes.map((c) => c.compression))].sort(),
      channels: [...reader.channelsById.values()].map((c) => c.topic).sort(),
      metadata,
      topics: topicsOf(reader.channelsById, reader.schemasById, perChannel),
    };
  } finally {
    await fh.close();
  }
}

async function stream(file, decompressHandlers) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(file));
  const channels = new Map();
  const schemas = new Map();
  const perChannel = new Map();
  const metadata = {};
  let profile = null;
  let complete = false;
  for (let r; (r = reader.nextRecord()) !== undefined; ) {
    switch (r.type) {
      case "Header":
        profile = r.profile;
        break;
      case "Schema":
        schemas.set(r.id, r);
        break;
      case "Channel":
        channels.set(r.id, r);
        break;
      case "Message":
        if (!perChannel.has(r.channelId)) perChannel.set(r.channelId, []);
        perChannel.get(r.channelId).push(r);
        break;
      case "Metadata":
        metadata[r.name] = Object.fromEntries(r.metadata);
        break;
      case "Footer":
        complete = true;
        break;
    }
  }
  return {
    reader: `@mcap/core ${coreVersion}`,
    mode: "stream",
    complete: complete && reader.done(),
    profile,
    statistics: null,
    channels: [...channels.values()].map((c) => c.topic).sort(),
    metadata,
    topics: topicsOf(channels, schemas, perChannel),
  };
}

const [mode, file] = process.argv.slice(2);
if (!file || !["indexed", "stream"].includes(mode)) {
  console.error("usage: node mcap_check.mjs indexed|stream FILE");
  process.exit(2);
}
const decompressHandlers = await loadDecompressHandlers();
const report = await (mode === "indexed" ? indexed : stream)(file, decompressHandlers);
console.log(JSON.stringify(report));
