#!/usr/bin/env python3
"""A ground station written with Zenoh's own Python client (eclipse-zenoh), from the README's
"Ground link over Zenoh" alone: it connects to an ensemble's bridge as a client, subscribes
to everything under aerograsp/PREFIX/, queries the status, asks for a swap with a wrong token
and then with the right one, and waits for the run's summary.

Prints one JSON object: per key the messages received and, for the streams, their rate and
latency (receipt on CLOCK_MONOTONIC minus the sample's t_publish_ns, and minus the bridge's
bridge_put_ns: the same clock on one machine), the replies, and the summary as received.
Exit 0 when it could run the whole script; what the figures mean is the test's to judge.
"""

import argparse
import json
import statistics
import sys
import threading
import time

import zenoh


def percentile(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    i = min(len(xs) - 1, max(0, int(round(q / 100.0 * (len(xs) - 1)))))
    return xs[i]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--endpoint", required=True)
    ap.add_argument("--prefix", required=True)
    ap.add_argument("--token-file", required=True, help="the run's control token (hex)")
    ap.add_argument("--listen-s", type=float, default=4.0, help="how long to measure the streams")
    ap.add_argument("--swap-role", default="attitude")
    ap.add_argument("--swap-to", default="hinf-s60")
    ap.add_argument("--summary-timeout-s", type=float, default=60.0)
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([a.endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # The bridge starts with the run: try until it listens.
    deadline = time.monotonic() + 30.0
    session = None
    while session is None:
        try:
            session = zenoh.open(conf)
        except Exception as e:  # noqa: BLE001 (zenoh raises its own ZError)
            if time.monotonic() > deadline:
                print(f"could not connect to {a.endpoint}: {e}", file=sys.stderr)
                return 1
            time.sleep(0.2)

    root = f"aerograsp/{a.prefix}/"
    lock = threading.Lock()
    received = {}  # topic -> list of (monotonic_ns at receipt, decoded JSON)
    summary_seen = threading.Event()

    def on_sample(sample):
        now = time.monotonic_ns()
        key = str(sample.key_expr)
        topic = key[len(root):] if key.startswith(root) else key
        try:
            value = json.loads(sample.payload.to_string())
        except ValueError:
            value = None
        with lock:
            received.setdefault(topic, []).append((now, value, str(sample.encoding)))
        if topic == "summary":
            summary_seen.set()

    sub = session.declare_subscriber(root + "**", on_sample)
    t_listen = time.monotonic_ns()
    time.sleep(a.listen_s)
    t_end = time.monotonic_ns()

    def ask(key, payload=None, timeout=5.0):
        out = []
        for reply in session.get(key, payload=payload, timeout=timeout,
                                 target=zenoh.QueryTarget.ALL):
            if reply.ok is not None:
                out.append({"ok": json.loads(reply.ok.payload.to_string()),
                            "key": str(reply.ok.key_expr)})
            else:
                out.append({"err": reply.err.payload.to_string()})
        return out

    status_replies = ask(f"aerograsp/{a.prefix}/control/status")
    any_status = ask("aerograsp/*/control/status")
    token = open(a.token_file).read().strip()
    wrong = ("0" if token[0] != "0" else "1") + token[1:]
    bad_swap = ask(f"aerograsp/{a.prefix}/control/swap",
                   json.dumps({"role": a.swap_role, "to": a.swap_to, "token": wrong}))
    good_swap = ask(f"aerograsp/{a.prefix}/control/swap",
                    json.dumps({"role": a.swap_role, "to": a.swap_to, "token": token}),
                    timeout=40.0)
    # The committed swap's record arrives on .../swaps with the next status.
    time.sleep(1.5)
    got_summary = summary_seen.wait(a.summary_timeout_s)
    sub.undeclare()
    session.close()

    report = {"topics": {}, "status_replies": status_replies, "any_status": any_status,
              "bad_swap": bad_swap, "good_swap": good_swap, "summary_received": got_summary}
    with lock:
        for topic, msgs in received.items():
            entry = {"count": len(msgs), "encodings": sorted({m[2] for m in msgs})}
            in_window = [m for m in msgs if t_listen <= m[0] <= t_end]
            if topic in ("vehicle_state",):
                lat = [(m[0] - m[1]["header"]["t_publish_ns"]) / 1e6 for m in in_window]
                hop = [(m[0] - m[1]["bridge_put_ns"]) / 1e6 for m in in_window]
                seqs = [m[1]["header"]["sequence"] for m in in_window]
                entry.update({
                    "in_window": len(in_window),
                    "window_s": (t_end - t_listen) / 1e9,
                    "rate_hz": len(in_window) / ((t_end - t_listen) / 1e9),
                    "latency_ms": {"p50": percentile(lat, 50), "p99": percentile(lat, 99),
                                   "max": max(lat) if lat else None,
                                   "mean": statistics.fmean(lat) if lat else None},
                    "zenoh_hop_ms": {"p50": percentile(hop, 50), "p99": percentile(hop, 99)},
                    "sequence_increasing": all(b > x for x, b in zip(seqs, seqs[1:])),
                    "fields": sorted(msgs[0][1].keys()) if msgs else [],
                })
            if topic == "status":
                entry["last"] = msgs[-1][1]
            if topic in ("swaps", "failovers", "summary"):
                entry["messages"] = [m[1] for m in msgs]
            report["topics"][topic] = entry
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
