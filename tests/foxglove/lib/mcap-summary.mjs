// Minimal reader of an MCAP file's summary section (no decompression needed):
// statistics (first/last message time), channels, chunk indexes and the per-channel
// message indexes that follow each chunk. Enough to know the time range and the
// log times of a topic's messages. Spec: https://mcap.dev/spec
import fs from "node:fs";

const MAGIC = Buffer.from([0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a]);
const OP = { FOOTER: 0x02, SCHEMA: 0x03, CHANNEL: 0x04, MESSAGE_INDEX: 0x07, CHUNK_INDEX: 0x08, STATISTICS: 0x0b };

class Cursor {
  constructor(buf, off = 0) {
    this.buf = buf;
    this.off = off;
  }
  u8() { return this.buf.readUInt8(this.off++); }
  u16() { const v = this.buf.readUInt16LE(this.off); this.off += 2; return v; }
  u32() { const v = this.buf.readUInt32LE(this.off); this.off += 4; return v; }
  u64() { const v = this.buf.readBigUInt64LE(this.off); this.off += 8; return v; }
  str() { const n = this.u32(); const s = this.buf.toString("utf8", this.off, this.off + n); this.off += n; return s; }
  skipMapOrArray() { const n = this.u32(); this.off += n; }
}

function readAt(fd, pos, len) {
  const buf = Buffer.alloc(len);
  let got = 0;
  while (got < len) {
    const n = fs.readSync(fd, buf, got, len - got, pos + got);
    if (n === 0) throw new Error(`unexpected end of file at ${pos + got}`);
    got += n;
  }
  return buf;
}

/** Reads the summary of an MCAP file. Times are BigInt nanoseconds. */
export function readMcapSummary(path) {
  const fd = fs.openSync(path, "r");
  try {
    const size = fs.fstatSync(fd).size;
    const head = readAt(fd, 0, 8);
    if (!head.equals(MAGIC)) throw new Error(`${path}: not an MCAP file`);
    const tail = readAt(fd, size - 8 - 29, 29 + 8);
    if (!tail.subarray(29).equals(MAGIC) || tail[0] !== OP.FOOTER) throw new Error(`${path}: bad footer`);
    const fc = new Cursor(tail, 9);
    const summaryStart = Number(fc.u64());
    const summaryOffsetStart = Number(fc.u64());
    if (summaryStart === 0) throw new Error(`${path}: no summary section`);
    const summaryEnd = summaryOffsetStart !== 0 ? summaryOffsetStart : size - 8 - 29;
    const buf = readAt(fd, summaryStart, summaryEnd - summaryStart);
    const out = { size, channels: new Map(), chunkIndexes: [], statistics: undefined };
    const c = new Cursor(buf);
    while (c.off < buf.length) {
      const op = c.u8();
      const len = Number(c.u64());
      const end = c.off + len;
      const r = new Cursor(buf, c.off);
      if (op === OP.CHANNEL) {
        const id = r.u16();
        const schemaId = r.u16();
        const topic = r.str();
        const messageEncoding = r.str();
        out.channels.set(id, { id, schemaId, topic, messageEncoding });
      } else if (op === OP.STATISTICS) {
        const messageCount = r.u64();
        r.u16(); r.u32(); r.u32(); r.u32();
        const chunkCount = r.u32();
        const messageStartTime = r.u64();
        const messageEndTime = r.u64();
        out.statistics = { messageCount, chunkCount, messageStartTime, messageEndTime };
      } else if (op === OP.CHUNK_INDEX) {
        const messageStartTime = r.u64();
        const messageEndTime = r.u64();
        const chunkStartOffset = r.u64();
        const chunkLength = r.u64();
        const n = r.u32();
        const messageIndexOffsets = new Map();
        const stop = r.off + n;
        while (r.off < stop) {
          const ch = r.u16();
          messageIndexOffsets.set(ch, r.u64());
        }
        const messageIndexLength = r.u64();
        const compression = r.str();
        out.chunkIndexes.push({ messageStartTime, messageEndTime, chunkStartOffset, chunkLength, messageIndexOffsets, messageIndexLength, compression });
      }
      c.off = end;
    }
    // Log times of every message, per topic, from the message index records.
    out.topicTimes = new Map();
    for (const ci of out.chunkIndexes) {
      for (const [chId, off] of ci.messageIndexOffsets) {
        const hdr = readAt(fd, Number(off), 9);
        if (hdr[0] !== OP.MESSAGE_INDEX) continue;
        const len = Number(hdr.readBigUInt64LE(1));
        const rec = new Cursor(readAt(fd, Number(off) + 9, len));
        rec.u16();
        const n = rec.u32();
        const topic = out.channels.get(chId)?.topic ?? `#${chId}`;
        const list = out.topicTimes.get(topic) ?? [];
        for (let i = 0; i < n / 16; i++) {
          list.push(rec.u64());
          rec.u64();
        }
        out.topicTimes.set(topic, list);
      }
    }
    for (const list of out.topicTimes.values()) list.sort((a, b) => (a < b ? -1 : a > b ? 1 : 0));
    out.emptyChunks = out.chunkIndexes.filter((ci) => ci.messageIndexOffsets.size === 0).length;
    return out;
  } finally {
    fs.closeSync(fd);
  }
}

/** Nanoseconds (BigInt) → "sec.nsec" as Foxglove's SEC time format shows it. */
export function formatSec(ns) {
  const s = ns / 1_000_000_000n;
  const n = ns % 1_000_000_000n;
  return `${s}.${n.toString().padStart(9, "0")}`;
}

/** Nanoseconds (BigInt) → RFC 3339 with nanoseconds, UTC (for the deep link's time=). */
export function toRfc3339(ns) {
  const ms = Number(ns / 1_000_000n);
  const iso = new Date(ms).toISOString(); // ...T..:..:..mmmZ
  const nanos = (ns % 1_000_000_000n).toString().padStart(9, "0");
  return iso.replace(/\.\d{3}Z$/, `.${nanos}Z`);
}
