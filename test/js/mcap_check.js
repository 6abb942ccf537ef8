// An independent reader of an MCAP file: Foxglove's own TypeScript library (@mcap/core, the one
// Foxglove and Lichtblick read with), its indexed reader - which checks the summary CRC when it
// opens a file and each chunk's CRC as it reads - over every message. Prints one JSON line:
// {"ok": true, "messages": N, "channels": C, "counts": {topic: Statistics count}} or
// {"ok": false, "error": "..."}.
// Used by test/test_bag_check.py when node and these packages are installed (test/js/README.md).
"use strict";
const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
const { decompress } = require("fzstd");

async function main(path) {
  const bytes = fs.readFileSync(path);
  const readable = {
    size: async () => BigInt(bytes.length),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
  });
  let messages = 0;
  for await (const _ of reader.readMessages()) messages += 1;
  const counts = {};
  const stats = reader.statistics ? reader.statistics.channelMessageCounts : new Map();
  for (const [id, ch] of reader.channelsById) {
    counts[ch.topic] = stats.has(id) ? Number(stats.get(id)) : null;
  }
  return { ok: true, messages, channels: reader.channelsById.size, counts };
}

main(process.argv[2]).then(
  (r) => console.log(JSON.stringify(r)),
  (e) => console.log(JSON.stringify({ ok: false, error: String(e && e.message ? e.message : e) })),
);
