// Writes cassette's MCAP conformance inputs: six record sets, each written with every valid
// combination of ten writer features (416 files), and beside each file a JSON of what it holds,
// which tests/mcap_conformance.rs checks cassette's reader against.
//
//   node tests/conformance/generate.mjs OUT_DIR NODE_DIR
//
// NODE_DIR holds node_modules with the pinned @mcap/core (scripts/deps.sh installs it there).
// Files are named <Set>/<Set>-<features sorted, joined by "-">.mcap, as the MCAP project's own
// conformance suite names them.
import fs from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";

const [outDir, nodeDir] = process.argv.slice(2);
if (!outDir || !nodeDir) {
  console.error("usage: node generate.mjs OUT_DIR NODE_DIR");
  process.exit(2);
}
const requireDep = createRequire(path.join(path.resolve(nodeDir), "package.json"));
const { McapRecordBuilder, McapChunkBuilder, Opcode } = requireDep("@mcap/core");
const { crc32, crc32Init, crc32Update, crc32Final } = requireDep("@foxglove/crc");

// Writer features, by the short name a file's name carries.
const CHUNKS = "ch";
const MESSAGE_INDEX = "mx";
const STATISTICS = "st";
const SUMMARY_SCHEMAS = "rsh";
const SUMMARY_CHANNELS = "rch";
const ATTACHMENT_INDEX = "ax";
const METADATA_INDEX = "mdx";
const CHUNK_INDEX = "chx";
const SUMMARY_OFFSETS = "sum";
const PADDING = "pad";
const FEATURES = [CHUNKS, MESSAGE_INDEX, STATISTICS, SUMMARY_SCHEMAS, SUMMARY_CHANNELS, ATTACHMENT_INDEX, METADATA_INDEX, CHUNK_INDEX, SUMMARY_OFFSETS, PADDING];

const bytes = (...b) => new Uint8Array(b);
const exampleSchema = { kind: "schema", id: 1, name: "Example", encoding: "c", data: bytes(4, 5, 6) };
const exampleChannel = { kind: "channel", id: 1, topic: "example", schemaId: 1, messageEncoding: "a", metadata: new Map([["foo", "bar"]]) };
const message = (logTime, sequence) => ({ kind: "message", channelId: 1, sequence, logTime, publishTime: logTime, data: bytes(1, 2, 3) });

// The record sets, in the order they are written.
const RECORD_SETS = {
  NoData: [],
  OneSchemalessMessage: [
    { kind: "channel", id: 1, topic: "example", schemaId: 0, messageEncoding: "text", metadata: new Map() },
    { ...message(2n, 10), publishTime: 1n },
  ],
  OneMessage: [exampleSchema, exampleChannel, { ...message(2n, 10), publishTime: 1n }],
  OneAttachment: [
    { kind: "attachment", name: "myFile", mediaType: "application/octet-stream", logTime: 2n, createTime: 1n, data: bytes(1, 2, 3) },
  ],
  OneMetadata: [{ kind: "metadata", name: "myMetadata", metadata: new Map([["foo", "bar"]]) }],
  // Log times out of order and repeated, so start and end are not simply the first and last.
  TenMessages: [exampleSchema, exampleChannel, ...[0n, 2n, 1n, 3n, 3n, 5n, 4n, 7n, 8n, 9n].map((t, seq) => message(t, seq))],
};

// A feature combination is written only where it means something for the records.
function makesSense(records, on) {
  const has = (kind) => records.some((r) => r.kind === kind);
  const inChunk = has("message") || has("channel") || has("schema");
  if (on.has(ATTACHMENT_INDEX) && !has("attachment")) return false;
  if (on.has(METADATA_INDEX) && !has("metadata")) return false;
  if (on.has(SUMMARY_SCHEMAS) && !has("schema")) return false;
  if (on.has(SUMMARY_CHANNELS) && !has("channel")) return false;
  if (!inChunk && [CHUNKS, CHUNK_INDEX, MESSAGE_INDEX].some((f) => on.has(f))) return false;
  if ((on.has(CHUNK_INDEX) || on.has(MESSAGE_INDEX)) && !on.has(CHUNKS)) return false;
  const summaryGroups = [CHUNK_INDEX, SUMMARY_SCHEMAS, SUMMARY_CHANNELS, METADATA_INDEX, ATTACHMENT_INDEX, STATISTICS];
  if (on.has(SUMMARY_OFFSETS) && !summaryGroups.some((f) => on.has(f))) return false;
  return true;
}

// Core field names, as @mcap/core's builder takes them.
const asSchema = (r) => ({ id: r.id, name: r.name, encoding: r.encoding, data: r.data });
const asChannel = (r) => ({ id: r.id, topic: r.topic, schemaId: r.schemaId, messageEncoding: r.messageEncoding, metadata: r.metadata });
const asMessage = (r) => ({ channelId: r.channelId, sequence: r.sequence, logTime: r.logTime, publishTime: r.publishTime, data: r.data });

function writeFile(records, on) {
  const out = new McapRecordBuilder({ padRecords: on.has(PADDING) });
  out.writeMagic();
  out.writeHeader({ profile: "", library: "" });
  const chunk = on.has(CHUNKS) ? new McapChunkBuilder({ useMessageIndex: on.has(MESSAGE_INDEX) }) : undefined;
  const stats = { messageCount: 0n, channelCount: 0, schemaCount: 0, attachmentCount: 0, metadataCount: 0, chunkCount: chunk ? 1 : 0, channelMessageCounts: new Map() };
  let [start, end] = [undefined, undefined];
  const attachmentIndexes = [];
  const metadataIndexes = [];

  for (const r of records) {
    if (r.kind === "schema") {
      stats.schemaCount++;
      chunk ? chunk.addSchema(asSchema(r)) : out.writeSchema(asSchema(r));
    } else if (r.kind === "channel") {
      stats.channelCount++;
      chunk ? chunk.addChannel(asChannel(r)) : out.writeChannel(asChannel(r));
    } else if (r.kind === "message") {
      stats.messageCount++;
      stats.channelMessageCounts.set(r.channelId, (stats.channelMessageCounts.get(r.channelId) ?? 0n) + 1n);
      start = start === undefined || r.logTime < start ? r.logTime : start;
      end = end === undefined || r.logTime > end ? r.logTime : end;
      chunk ? chunk.addMessage(asMessage(r)) : out.writeMessage(asMessage(r));
    } else if (r.kind === "attachment") {
      stats.attachmentCount++;
      const offset = BigInt(out.length);
      const attachment = { name: r.name, mediaType: r.mediaType, logTime: r.logTime, createTime: r.createTime, data: r.data };
      const length = out.writeAttachment(attachment);
      const { name, mediaType, logTime, createTime } = attachment;
      attachmentIndexes.push({ offset, length, logTime, createTime, dataSize: BigInt(r.data.byteLength), name, mediaType });
    } else if (r.kind === "metadata") {
      stats.metadataCount++;
      const offset = BigInt(out.length);
      const length = out.writeMetadata({ name: r.name, metadata: r.metadata });
      metadataIndexes.push({ name: r.name, offset, length });
    }
  }

  const chunkIndexes = [];
  if (chunk) {
    const chunkStartOffset = BigInt(out.length);
    const size = BigInt(chunk.buffer.byteLength);
    const timeRange = { messageStartTime: chunk.messageStartTime, messageEndTime: chunk.messageEndTime };
    const chunkLength = out.writeChunk({ ...timeRange, compression: "", uncompressedSize: size, uncompressedCrc: crc32(chunk.buffer), records: chunk.buffer });
    const messageIndexOffsets = new Map();
    let messageIndexLength = 0n;
    for (const index of chunk.indices) {
      messageIndexOffsets.set(index.channelId, BigInt(out.length));
      messageIndexLength += out.writeMessageIndex(index);
    }
    chunkIndexes.push({ ...timeRange, chunkStartOffset, chunkLength, messageIndexOffsets, messageIndexLength, compression: "", compressedSize: size, uncompressedSize: size });
  }
  out.writeDataEnd({ dataSectionCrc: crc32(out.buffer) });

  // The summary: each group is written when its feature is on, and located by a summary offset.
  const summaryStart = BigInt(out.length);
  const groups = [];
  const group = (opcode, write) => {
    const groupStart = BigInt(out.length);
    write();
    const groupLength = BigInt(out.length) - groupStart;
    if (groupLength > 0n) groups.push({ groupOpcode: opcode, groupStart, groupLength });
  };
  const kinds = (kind) => records.filter((r) => r.kind === kind);
  if (on.has(SUMMARY_SCHEMAS)) group(Opcode.SCHEMA, () => kinds("schema").forEach((r) => out.writeSchema(asSchema(r))));
  if (on.has(SUMMARY_CHANNELS)) group(Opcode.CHANNEL, () => kinds("channel").forEach((r) => out.writeChannel(asChannel(r))));
  const times = { messageStartTime: start ?? 0n, messageEndTime: end ?? 0n };
  if (on.has(STATISTICS)) group(Opcode.STATISTICS, () => out.writeStatistics({ ...stats, ...times }));
  if (on.has(METADATA_INDEX)) group(Opcode.METADATA_INDEX, () => metadataIndexes.forEach((ix) => out.writeMetadataIndex(ix)));
  if (on.has(ATTACHMENT_INDEX)) group(Opcode.ATTACHMENT_INDEX, () => attachmentIndexes.forEach((ix) => out.writeAttachmentIndex(ix)));
  if (on.has(CHUNK_INDEX)) group(Opcode.CHUNK_INDEX, () => chunkIndexes.forEach((ix) => out.writeChunkIndex(ix)));
  const hasSummary = BigInt(out.length) > summaryStart;
  let summaryOffsetStart = 0n;
  if (on.has(SUMMARY_OFFSETS)) {
    summaryOffsetStart = BigInt(out.length);
    groups.forEach((g) => out.writeSummaryOffset(g));
  }

  // The footer's CRC covers the summary and the footer's own fields before the CRC.
  const footer = { summaryStart: hasSummary ? summaryStart : 0n, summaryOffsetStart };
  const footerHead = new DataView(new ArrayBuffer(25));
  footerHead.setUint8(0, Opcode.FOOTER);
  footerHead.setBigUint64(1, 20n, true);
  footerHead.setBigUint64(9, footer.summaryStart, true);
  footerHead.setBigUint64(17, footer.summaryOffsetStart, true);
  const summary = out.buffer.subarray(Number(summaryStart));
  const summaryCrc = crc32Final(crc32Update(crc32Update(crc32Init(), summary), new Uint8Array(footerHead.buffer)));
  out.writeFooter({ ...footer, summaryCrc });
  out.writeMagic();
  return { data: out.buffer, stats, times };
}

// What a reader must report for the file: written from the records, not read back.
function truth(records, on, stats, times) {
  const schemas = new Map(records.filter((r) => r.kind === "schema").map((s) => [s.id, s]));
  const topics = records
    .filter((r) => r.kind === "channel")
    .map((c) => ({
      channel_id: c.id,
      topic: c.topic,
      message_encoding: c.messageEncoding,
      schema_name: schemas.get(c.schemaId)?.name ?? "",
      schema_encoding: schemas.get(c.schemaId)?.encoding ?? "",
      messages: Number(stats.channelMessageCounts.get(c.id) ?? 0n),
    }));
  const attachments = records
    .filter((r) => r.kind === "attachment")
    .map((a) => ({ name: a.name, media_type: a.mediaType, log_time: Number(a.logTime), create_time: Number(a.createTime), size: a.data.byteLength }));
  const metadata = records.filter((r) => r.kind === "metadata").map((m) => ({ name: m.name, entries: Object.fromEntries(m.metadata) }));
  const messages = Number(stats.messageCount);
  return {
    features: [...on].sort(),
    profile: "",
    library: "",
    messages,
    start_ns: Number(times.messageStartTime),
    end_ns: Number(times.messageEndTime),
    topics,
    schemas: [...schemas.values()].map((s) => ({ id: s.id, name: s.name, encoding: s.encoding })),
    attachments,
    metadata,
  };
}

// Every subset of FEATURES, each as a Set.
const subsets = (list) => list.reduce((acc, f) => acc.flatMap((s) => [s, new Set([...s, f])]), [new Set()]);

let written = 0;
for (const [setName, records] of Object.entries(RECORD_SETS)) {
  const dir = path.join(outDir, setName);
  fs.mkdirSync(dir, { recursive: true });
  for (const on of subsets(FEATURES)) {
    if (!makesSense(records, on)) continue;
    const name = [setName, ...[...on].sort()].join("-");
    const { data, stats, times } = writeFile(records, on);
    fs.writeFileSync(path.join(dir, `${name}.mcap`), data);
    fs.writeFileSync(path.join(dir, `${name}.json`), JSON.stringify(truth(records, on, stats, times), null, 1) + "\n");
    written++;
  }
}
console.log(`wrote ${written} MCAP files with their truth JSON under ${outDir}`);
