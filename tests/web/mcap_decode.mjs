// Each episode file read by the mcap library's TypeScript readers (CRCs validated) and every
// message decoded as Foxglove decodes protobuf channels: protobufjs types built from the schema
// stored in the file (@mcap/support's protobufFromBinaryDescriptor). Prints JSON, one entry a file.
import { readFile, open } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers, protobufFromBinaryDescriptor } from "@mcap/support";

const decompressHandlers = await loadDecompressHandlers();
const out = [];
for (const path of process.argv.slice(2)) {
  // the stream reader over every record, chunk and data-section CRCs checked
  const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  stream.append(await readFile(path));
  const kinds = {};
  for (let r; (r = stream.nextRecord()); ) kinds[r.type] = (kinds[r.type] ?? 0) + 1;
  if (!stream.done()) throw new Error(`${path}: the stream reader stopped before the file's end`);
  // the indexed reader, through the summary, decoding each channel with its own schema
  const handle = await open(path, "r");
  const readable = new FileHandleReadable(handle);
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const types = new Map();
  for (const [id, channel] of reader.channelsById) {
    const schema = reader.schemasById.get(channel.schemaId);
    if (channel.messageEncoding !== "protobuf" || schema.encoding !== "protobuf") {
      throw new Error(`${path}: ${channel.topic} is not protobuf`);
    }
    const type = protobufFromBinaryDescriptor(schema.data).lookupType(schema.name);
    types.set(id, { topic: channel.topic, schema: schema.name, type });
  }
  const topics = {};
  for await (const m of reader.readMessages({ validateCrcs: true })) {
    const { topic, schema, type } = types.get(m.channelId);
    const msg = type.toObject(type.decode(m.data), { longs: Number, defaults: true });
    const t = (topics[topic] ??= { schema, messages: [] });
    if (["foxglove.RawImage", "foxglove.CompressedImage", "foxglove.Grid"].includes(schema)) {
      msg.data = msg.data.length; // the pixels' byte count, not the pixels
    }
    t.messages.push(msg);
  }
  await handle.close();
  out.push({ path, records: kinds, topics });
}
process.stdout.write(JSON.stringify(out));
