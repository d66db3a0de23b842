"""Python reference for `rpl-record-bench`: writes the same messages with the `mcap` package's
writer (zstd or lz4 chunks of the same size, ros2 profile, ros2msg schemas) and times it.

Usage: python py_mcap_writer.py MESSAGES.bin MANIFEST.json OUT.mcap COMPRESSION
MANIFEST: {"channels": [{"topic", "type", "schema"}], "chunk_size"}. MESSAGES.bin: repeated
little-endian (u16 channel index, u64 log time, u64 publish time, u32 length, payload).
Prints one JSON line: {"seconds", "messages", "bytes"}.
"""

import json
import struct
import sys
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

msgs_path, manifest, out, compression = sys.argv[1], json.loads(Path(sys.argv[2]).read_text()), sys.argv[3], sys.argv[4]
blob = Path(msgs_path).read_bytes()
messages, off = [], 0
while off < len(blob):
    ch, log, pub, n = struct.unpack_from("<HQQI", blob, off)
    off += 22
    messages.append((ch, log, pub, blob[off:off + n]))
    off += n
kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
t0 = time.perf_counter()
with open(out, "wb") as f:
    w = Writer(f, chunk_size=manifest["chunk_size"], compression=kind)
    w.start(profile="ros2", library="python mcap")
    ids = []
    for c in manifest["channels"]:
        sid = w.register_schema(name=c["type"], encoding="ros2msg", data=c["schema"].encode())
        ids.append(w.register_channel(topic=c["topic"], message_encoding="cdr", schema_id=sid))
    seq = [0] * len(ids)
    for ch, log, pub, data in messages:
        seq[ch] += 1
        w.add_message(channel_id=ids[ch], log_time=log, publish_time=pub, data=data, sequence=seq[ch])
    w.finish()
seconds = time.perf_counter() - t0
print(json.dumps({"seconds": seconds, "messages": len(messages), "bytes": sum(len(m[3]) for m in messages)}))
