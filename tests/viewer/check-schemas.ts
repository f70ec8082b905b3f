// Read every channel of an MCAP file with Lichtblick's own channel parser (what its player does
// when it opens a file) and decode the first message of each with it. It needs a Lichtblick
// checkout with its dependencies installed (README "Seen in Lichtblick"): run from there,
//   node_modules/.bin/ts-node-transpile-only -O '{"module":"commonjs","esModuleInterop":true}' \
//     PATH/TO/check-schemas.ts FILE.mcap
// Prints one line per channel; exits 1 when a channel cannot be read.
import { McapStreamReader } from "@mcap/core";
import { parseChannel, loadDecompressHandlers } from "@lichtblick/mcap-support";
import { readFileSync } from "fs";

async function main() {
  const reader = new McapStreamReader({ decompressHandlers: await loadDecompressHandlers() });
  reader.append(readFileSync(process.argv[2]!));
  const schemas = new Map<number, { name: string; encoding: string; data: Uint8Array }>();
  const channels = new Map<number, { topic: string; messageEncoding: string; schemaId: number }>();
  const firsts = new Map<number, Uint8Array>();
  for (let r; (r = reader.nextRecord()); ) {
    if (r.type === "Schema") schemas.set(r.id, r);
    if (r.type === "Channel") channels.set(r.id, r);
    if (r.type === "Message" && !firsts.has(r.channelId)) firsts.set(r.channelId, r.data);
  }
  let bad = 0;
  for (const [id, ch] of channels) {
    const schema = schemas.get(ch.schemaId);
    try {
      const parsed = parseChannel({ messageEncoding: ch.messageEncoding, schema });
      const data = firsts.get(id);
      const first = data ? JSON.stringify(parsed.deserialize(data)).slice(0, 70) : "(no message)";
      console.log(`ok   ${ch.topic} (${schema?.name}): ${parsed.datatypes.size} types; first: ${first}`);
    } catch (e) {
      bad++;
      console.log(`FAIL ${ch.topic} (${schema?.name}): ${(e as Error).message}`);
    }
  }
  process.exit(bad === 0 ? 0 : 1);
}
void main();
