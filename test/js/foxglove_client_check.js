// A client of the live view that this project did not write: Foxglove's own FoxgloveClient
// (@foxglove/ws-protocol, the client older Foxglove Studio and Lichtblick and the tools built on
// it use) over the `ws` package, offering exactly FoxgloveClient.SUPPORTED_SUBPROTOCOL
// ("foxglove.websocket.v1" in 0.8.0). It subscribes to every advertised channel and counts the
// messages per topic until each of the topics given after the URL has at least N (or a timeout),
// then prints one JSON line: {"ok", "subprotocol", "server", "channels", "counts", "errors",
// "last"}. CDR channels are decoded as Foxglove decodes them: the advertised ros2msg text parsed
// by @foxglove/rosmsg, the bytes read by @foxglove/rosmsg2-serialization; "last" holds the last
// decoded message of each (its URDF, transforms, markers), JSON channels' parsed.
// Used by test/test_view.py when node and these packages are installed (test/js/README.md).
// Usage: node foxglove_client_check.js URL N SECONDS TOPIC...
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const WebSocket = require("ws");

const [url, n, seconds, ...wanted] = process.argv.slice(2);
const result = { ok: false, subprotocol: null, server: null, channels: {}, counts: {}, errors: [],
  last: {} };
const topics = new Map(); // subscription id -> topic
const readers = new Map(); // topic -> decode(bytes)
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });

function done(ok) {
  result.ok = ok;
  console.log(JSON.stringify(result, (_k, v) => (typeof v === "bigint" ? Number(v) : v)));
  client.close();
  process.exit(0);
}

const timer = setTimeout(() => done(false), Number(seconds) * 1000);
client.on("open", () => {
  result.subprotocol = ws.protocol;
});
client.on("error", (e) => result.errors.push(String(e && e.message ? e.message : e)));
client.on("close", () => {
  clearTimeout(timer);
  done(false);
});
client.on("serverInfo", (info) => {
  result.server = { name: info.name, capabilities: info.capabilities };
});
client.on("advertise", (channels) => {
  for (const ch of channels) {
    result.channels[ch.topic] = { encoding: ch.encoding, schemaName: ch.schemaName };
    result.counts[ch.topic] = 0;
    if (ch.encoding === "cdr" && ch.schemaEncoding === "ros2msg") {
      const reader = new MessageReader(parse(ch.schema, { ros2: true }));
      readers.set(ch.topic, (data) => reader.readMessage(data));
    } else if (ch.encoding === "json") {
      readers.set(ch.topic, (data) => JSON.parse(new TextDecoder().decode(data)));
    }
    topics.set(client.subscribe(ch.id), ch.topic);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = topics.get(subscriptionId);
  result.counts[topic] += 1;
  if (data.byteLength === 0) result.errors.push(`empty message on ${topic}`);
  const decode = readers.get(topic);
  if (decode) {
    try {
      result.last[topic] = decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
    } catch (e) {
      result.errors.push(`${topic}: ${String(e && e.message ? e.message : e)}`);
    }
  }
  if (wanted.every((t) => (result.counts[t] ?? 0) >= Number(n))) {
    clearTimeout(timer);
    done(true);
  }
});
