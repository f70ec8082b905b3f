"""A motion-capture host, written from README "Motion capture over UDP" alone (not from the
Rust code): sends aerograsp pose datagrams to mocap-udp, then one of each kind of bad datagram,
and prints JSON of what it sent, by kind.

    send_mocap.py --to 5005 --rate 100 --count 300 --latency-us 10000
"""

import argparse
import json
import math
import socket
import struct
import time


def datagram(body, seq, latency_us, pos, q, magic=b"AGMC", version=1):
    return magic + struct.pack("<HHQII3d4d", version, body, seq, latency_us, 0, *pos, *q)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--to", type=int, required=True)
    ap.add_argument("--body", type=int, default=1)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--latency-us", type=int, default=10000)
    args = ap.parse_args()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    # Another host (as far as mocap-udp's `from = "127.0.0.1"` can tell).
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.2", 0))
    to = ("127.0.0.1", args.to)
    still = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    sent = {"good": 0}
    period = 1.0 / args.rate
    t0 = time.monotonic()
    seq = 0
    for k in range(args.count):
        seq += 1
        s.sendto(datagram(args.body, seq, args.latency_us, *still), to)
        sent["good"] += 1
        # One bad datagram of each kind, spread through the stream (each between good ones).
        bad = {
            50: ("length", datagram(args.body, seq, args.latency_us, *still)[:79]),
            70: ("magic", datagram(args.body, seq + 1, args.latency_us, *still, magic=b"XGMC")),
            90: ("version", datagram(args.body, seq + 1, args.latency_us, *still, version=2)),
            110: ("values", datagram(args.body, seq + 1, args.latency_us, [math.nan, 0.0, 0.0], still[1])),
            130: ("values", datagram(args.body, seq + 1, args.latency_us, still[0], [2.0, 0.0, 0.0, 0.0])),
            150: ("other_body", datagram(args.body + 1, seq + 1, args.latency_us, *still)),
            170: ("sequence_regress", datagram(args.body, seq, args.latency_us, *still)),
            190: ("too_old", datagram(args.body, seq + 1, 500_000, *still)),
        }.get(k)
        if bad:
            kind, data = bad
            s.sendto(data, to)
            sent[kind] = sent.get(kind, 0) + 1
        if k == 210:
            stranger.sendto(datagram(args.body, seq + 1, args.latency_us, *still), to)
            sent["other_sender"] = sent.get("other_sender", 0) + 1
        next_t = t0 + (k + 1) * period
        time.sleep(max(0.0, next_t - time.monotonic()))
    print(json.dumps(sent))


if __name__ == "__main__":
    main()
