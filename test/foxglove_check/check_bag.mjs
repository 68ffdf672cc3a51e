#!/usr/bin/env node
// Reads a uav_goal_comm bag (rosbag2 layout: metadata.yaml + MCAP) with the libraries Foxglove
// reads bags with: @mcap/core (indexed MCAP reader, CRCs checked), @foxglove/wasm-zstd (chunk
// decompression), @foxglove/rosmsg (ros2msg schema parser) and
// @foxglove/rosmsg2-serialization (CDR decoder). Every schema is parsed and every message is
// decoded; prints one JSON object: per topic the message count, schema name and encodings,
// the first/last position of pose-like messages, and the decoded messages of the topics given
// with --dump. Exit 0 when everything decoded, 1 on any failure (named: file, topic, message
// index), 2 on bad arguments.
//
// usage: node check_bag.mjs BAG_DIR_OR_MCAP [--dump TOPIC]... [--allow-trailing-bytes]

import { readdirSync, readFileSync, statSync } from 'node:fs';
import { open } from 'node:fs/promises';
import { basename, dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

import { McapIndexedReader } from '@mcap/core';
import { parse as parseMessageDefinition } from '@foxglove/rosmsg';
import { MessageReader } from '@foxglove/rosmsg2-serialization';
import zstd from '@foxglove/wasm-zstd';

const READERS = ['@mcap/core', '@foxglove/wasm-zstd', '@foxglove/rosmsg',
  '@foxglove/rosmsg2-serialization', '@foxglove/cdr'];

class CheckError extends Error {}

function usage(message) {
  process.stderr.write(`check_bag: ${message}\n` +
    'usage: node check_bag.mjs BAG_DIR_OR_MCAP [--dump TOPIC]... [--allow-trailing-bytes]\n');
  process.exit(2);
}

function parseArgs(argv) {
  const args = { path: undefined, dump: new Set(), allowTrailing: false };
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    if (arg === '--dump') {
      if (i + 1 >= argv.length) usage('--dump needs a topic name');
      args.dump.add(argv[++i]);
    } else if (arg === '--allow-trailing-bytes') {
      args.allowTrailing = true;
    } else if (arg.startsWith('-')) {
      usage(`unknown option ${arg}`);
    } else if (args.path === undefined) {
      args.path = arg;
    } else {
      usage(`one bag only (got ${args.path} and ${arg})`);
    }
  }
  if (args.path === undefined) usage('no bag given');
  return args;
}

/** The installed version of each reader package (from its own package.json). */
function readerVersions() {
  const here = dirname(fileURLToPath(import.meta.url));
  const versions = {};
  for (const name of READERS) {
    const file = join(here, 'node_modules', ...name.split('/'), 'package.json');
    versions[name] = JSON.parse(readFileSync(file, 'utf8')).version;
  }
  return versions;
}

/** The .mcap files of a bag directory (sorted), or the one file given. */
function mcapFiles(path) {
  let stat;
  try {
    stat = statSync(path);
  } catch (error) {
    throw new CheckError(`${path}: ${error.message}`);
  }
  if (!stat.isDirectory()) return [path];
  const files = readdirSync(path).filter((name) => name.endsWith('.mcap')).sort();
  if (files.length === 0) throw new CheckError(`${path}: no .mcap file in the bag directory`);
  return files.map((name) => join(path, name));
}

/** @mcap/core's IReadable over a file handle. */
function fileReadable(handle, size) {
  return {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buffer = new Uint8Array(Number(length));
      const { bytesRead } = await handle.read(buffer, 0, buffer.length, Number(offset));
      if (bytesRead !== buffer.length) {
        throw new CheckError(`short read at offset ${offset}: ${bytesRead} of ${length} bytes`);
      }
      return buffer;
    },
  };
}

/** A JSON-safe copy: bigint -> number (string when unsafe), typed arrays -> arrays. */
function plain(value) {
  if (typeof value === 'bigint') {
    return Number.isSafeInteger(Number(value)) ? Number(value) : value.toString();
  }
  if (ArrayBuffer.isView(value)) return Array.from(value, plain);
  if (Array.isArray(value)) return value.map(plain);
  if (value !== null && typeof value === 'object') {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

/** [x, y, z] of a PoseStamped / Odometry / Pose-like message, else undefined. */
function positionOf(message) {
  const pose = message?.pose?.pose ?? message?.pose;
  const p = pose?.position;
  if (p && typeof p.x === 'number' && typeof p.y === 'number' && typeof p.z === 'number') {
    return [p.x, p.y, p.z];
  }
  return undefined;
}

function decoderFor(channel, schema, file) {
  const where = `${file}: topic ${channel.topic}`;
  if (channel.messageEncoding !== 'cdr') {
    throw new CheckError(`${where}: message encoding ${channel.messageEncoding}, want cdr`);
  }
  if (schema === undefined) throw new CheckError(`${where}: no schema (id ${channel.schemaId})`);
  if (schema.encoding !== 'ros2msg') {
    throw new CheckError(`${where}: schema encoding ${schema.encoding}, want ros2msg`);
  }
  try {
    const text = new TextDecoder('utf-8', { fatal: true }).decode(schema.data);
    const definitions = parseMessageDefinition(text, { ros2: true });
    return new MessageReader(definitions);
  } catch (error) {
    throw new CheckError(`${where}: schema ${schema.name} does not parse: ${error.message}`);
  }
}

async function checkFile(file, args, result) {
  const handle = await open(file, 'r');
  try {
    const { size } = await handle.stat();
    let reader;
    try {
      reader = await McapIndexedReader.Initialize({
        readable: fileReadable(handle, size),
        decompressHandlers: {
          zstd: (buffer, decompressedSize) =>
            new Uint8Array(zstd.decompress(buffer, Number(decompressedSize))),
        },
      });
    } catch (error) {
      throw new CheckError(`${file}: not a readable indexed MCAP file: ${error.message}`);
    }
    result.profile = reader.header.profile;
    result.library = reader.header.library;
    const decoders = new Map();
    const topics = result.topics;
    for (const [id, channel] of reader.channelsById) {
      decoders.set(id, decoderFor(channel, reader.schemasById.get(channel.schemaId), file));
      const schema = reader.schemasById.get(channel.schemaId);
      topics[channel.topic] ??= {
        count: 0, schema: schema.name, schema_encoding: schema.encoding,
        message_encoding: channel.messageEncoding, trailing_bytes_messages: 0,
      };
    }
    const counted = new Map();
    let index = 0;
    let messages;
    try {
      messages = reader.readMessages({ validateCrcs: true });
    } catch (error) {
      throw new CheckError(`${file}: cannot read messages: ${error.message}`);
    }
    while (true) {
      let next;
      try {
        next = await messages.next();
      } catch (error) {
        throw new CheckError(`${file}: reading after message ${index}: ${error.message}`);
      }
      if (next.done) break;
      const record = next.value;
      const channel = reader.channelsById.get(record.channelId);
      if (channel === undefined) {
        throw new CheckError(`${file}: message ${index} on unknown channel ${record.channelId}`);
      }
      const topic = topics[channel.topic];
      const n = topic.count;
      const decoder = decoders.get(record.channelId);
      let message;
      try {
        message = decoder.readMessage(record.data);
      } catch (error) {
        throw new CheckError(`${file}: topic ${channel.topic} message ${n} ` +
          `(log_time ${record.logTime} ns) does not decode as ${topic.schema}: ${error.message}`);
      }
      if (decoder.lastReadHadTrailingBytes()) {
        topic.trailing_bytes_messages += 1;
        const extra = record.data.byteLength - decoder.lastReadByteLength();
        if (!args.allowTrailing && extra > 3) {
          throw new CheckError(`${file}: topic ${channel.topic} message ${n}: ${extra} bytes ` +
            `left after decoding ${topic.schema} (more than CDR's 0-3 bytes of padding)`);
        }
      }
      const position = positionOf(message);
      if (position !== undefined) {
        topic.first_position ??= position;
        topic.last_position = position;
      }
      if (args.dump.has(channel.topic)) {
        (result.messages[channel.topic] ??= []).push({
          log_time_ns: plain(record.logTime), message: plain(message),
        });
      }
      topic.count += 1;
      counted.set(record.channelId, (counted.get(record.channelId) ?? 0) + 1);
      index += 1;
    }
    result.message_count += index;
    // the Statistics record (what Foxglove shows as the topic's message count) must agree
    const stats = reader.statistics;
    if (stats === undefined) throw new CheckError(`${file}: no Statistics record`);
    if (Number(stats.messageCount) !== index) {
      throw new CheckError(`${file}: Statistics says ${stats.messageCount} messages, ` +
        `${index} read`);
    }
    for (const [id, channel] of reader.channelsById) {
      const want = Number(stats.channelMessageCounts.get(id) ?? 0n);
      const got = counted.get(id) ?? 0;
      if (want !== got) {
        throw new CheckError(`${file}: topic ${channel.topic}: Statistics says ${want} ` +
          `messages, ${got} read`);
      }
    }
  } finally {
    await handle.close();
  }
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  const result = {
    bag: args.path, files: [], readers: readerVersions(), profile: undefined,
    library: undefined, message_count: 0, topics: {}, messages: {},
  };
  try {
    await zstd.isLoaded;
    for (const file of mcapFiles(args.path)) {
      result.files.push(basename(file));
      await checkFile(file, args, result);
    }
    for (const topic of args.dump) {
      if (!(topic in result.topics)) throw new CheckError(`--dump ${topic}: no such topic`);
    }
  } catch (error) {
    process.stderr.write(`check_bag: FAILED: ${error.message}\n`);
    if (!(error instanceof CheckError)) process.stderr.write(`${error.stack}\n`);
    process.exit(1);
  }
  process.stdout.write(`${JSON.stringify(result)}\n`);
}

await main();
