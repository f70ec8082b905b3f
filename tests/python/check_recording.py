"""Check an aerograsp MCAP recording with the Python `mcap` reader (not our code).

usage: check_recording.py FILE.mcap SUMMARY.json

Prints one JSON object: the schema encoding and name of each channel, the message count per
channel, each channel's log-time span (s), the attachments and metadata, and the hover position-error RMS recomputed from the
recorded /ground_truth over the summary's hover window against the hover point of the attached
ensemble file. Exits 1 with a message on stderr when the file cannot be read.
"""

import json
import math
import sys
import tomllib

from mcap.reader import make_reader


def main() -> int:
    path, summary_path = sys.argv[1], sys.argv[2]
    summary = json.load(open(summary_path))
    counts = {}
    schemas = {}
    truth = []
    spans = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        info = reader.get_summary()
        for ch in info.channels.values():
            sc = info.schemas[ch.schema_id]
            json.loads(sc.data)  # every schema is JSON
            schemas[ch.topic] = {
                "schema_encoding": sc.encoding,
                "schema_name": sc.name,
                "message_encoding": ch.message_encoding,
            }
            counts.setdefault(ch.topic, 0)
        for sc, ch, msg in reader.iter_messages():
            counts[ch.topic] += 1
            lo, hi = spans.get(ch.topic, (msg.log_time, msg.log_time))
            spans[ch.topic] = (min(lo, msg.log_time), max(hi, msg.log_time))
            if ch.topic == "/ground_truth":
                m = json.loads(msg.data)
                assert m["header"]["t_sample_ns"] == msg.publish_time
                assert m["header"]["t_publish_ns"] == msg.log_time
                truth.append((m["header"]["t_sample_ns"], m["position_m"]))
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    ensemble = tomllib.loads(attachments["ensemble.toml"].decode())
    hover = ensemble["scenario"]["hover_point_m"]
    t0, t1 = summary["hover"]["window_s"]
    pts = [p for t, p in sorted(truth) if t0 <= t / 1e9 <= t1]
    n = max(len(pts), 1)
    sq = 0.0
    for p in pts:
        e = [p[k] - hover[k] for k in range(3)]
        sq += (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) / n
    print(
        json.dumps(
            {
                "profile": header.profile,
                "library": header.library,
                "channels": schemas,
                "counts": counts,
                "log_time_span_s": {t: [lo / 1e9, hi / 1e9] for t, (lo, hi) in spans.items()},
                "attachments": sorted(attachments),
                "attached_summary_equal": (
                    json.loads(attachments["summary.json"]) == summary
                    if "summary.json" in attachments
                    else None
                ),
                "metadata": metadata,
                "hover_points": len(pts),
                "hover_rms_m": math.sqrt(sq),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
