"""MAVLink's own Python implementation (pymavlink) judging what aerograsp sends over MAVLink.

It stands on the wire between mavlink-bridge and mavlink-sim as a relay (the bridge sends to
--listen, the relay forwards to --to and back), decodes every frame in both directions with
pymavlink's common dialect (CRC checked), and also attaches to mavlink-sim as a ground station
of its own (system 255), as QGroundControl or MAVProxy would. It runs until SIGTERM, then
prints a JSON report: per direction and message type the count and rate, and `failures`, every
check that did not hold. Exit 1 if any failed.

    check_mavlink.py --listen 14561 --to 14560
"""

import argparse
import json
import math
import select
import signal
import socket
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

stop = False


def on_term(*_):
    global stop
    stop = True


class Side:
    """Every frame one side sent: decoded by pymavlink, with arrival times per type."""

    def __init__(self, name):
        self.name = name
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self.times = {}
        self.last = {}
        self.bad = 0
        self.senders = set()

    def take(self, data, now):
        try:
            msgs = self.parser.parse_buffer(data) or []
        except mav.MAVError:
            self.bad += 1
            return
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.bad += 1
                continue
            self.times.setdefault(kind, []).append(now)
            self.last[kind] = m
            self.senders.add((m.get_srcSystem(), m.get_srcComponent()))
            self.check_each(kind, m)

    def check_each(self, kind, m):
        # Checked on every message, not only the last: a single bad one is a failure.
        if kind == "SET_ATTITUDE_TARGET":
            norm = math.sqrt(sum(q * q for q in m.q))
            if abs(norm - 1.0) > 1e-3 or not 0.0 <= m.thrust <= 1.0:
                failures.append(f"{self.name}: SET_ATTITUDE_TARGET q {list(m.q)} thrust {m.thrust}")
            if setpoint_kind == "body_rate":
                # Attitude ignored (bit 7), every body rate given; a hover's rates are small.
                want_mask = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                rates = [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate]
                if not all(math.isfinite(r) and abs(r) < 3.0 for r in rates):
                    failures.append(f"{self.name}: SET_ATTITUDE_TARGET body rates {rates}")
            else:
                # The three body rates ignored (bits 0-2): the attitude flies.
                want_mask = 7
            if m.type_mask != want_mask or (m.target_system, m.target_component) != (1, 1):
                failures.append(
                    f"{self.name}: SET_ATTITUDE_TARGET type_mask {m.type_mask} "
                    f"target {m.target_system}/{m.target_component}"
                )
        elif kind == "HIGHRES_IMU":
            if m.fields_updated & 0x3F != 0x3F:
                failures.append(f"{self.name}: HIGHRES_IMU fields_updated {m.fields_updated:#x}")
            vals = [m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro]
            if not all(math.isfinite(v) for v in vals) or abs(m.zacc) > 50:
                failures.append(f"{self.name}: HIGHRES_IMU values {vals}")
        elif kind == "ODOMETRY":
            norm = math.sqrt(sum(q * q for q in m.q))
            if m.frame_id != mav.MAV_FRAME_LOCAL_NED or abs(norm - 1.0) > 1e-3:
                failures.append(f"{self.name}: ODOMETRY frame {m.frame_id} |q| {norm}")

    def rate(self, kind):
        t = self.times.get(kind, [])
        if len(t) < 3:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])

    def report(self):
        return {
            "bad_frames": self.bad,
            "senders": sorted([list(s) for s in self.senders]),
            "messages": {
                k: {"count": len(v), "rate_hz": round(self.rate(k), 2)}
                for k, v in sorted(self.times.items())
            },
        }


failures = []
setpoint_kind = "attitude"


def need_rate(side, kind, lo, hi):
    r = side.rate(kind)
    if not lo <= r <= hi:
        failures.append(f"{side.name}: {kind} at {r:.1f} Hz, expected {lo}-{hi} Hz")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--listen", type=int, required=True, help="port mavlink-bridge sends to (0: any; printed)")
    ap.add_argument("--to", type=int, required=True, help="mavlink-sim's port")
    ap.add_argument("--imu-hz", type=float, default=500.0)
    ap.add_argument("--pose-hz", type=float, default=100.0)
    ap.add_argument("--setpoint-hz", type=float, default=100.0)
    ap.add_argument(
        "--setpoint-kind",
        choices=["attitude", "body_rate"],
        default="attitude",
        help="what SET_ATTITUDE_TARGET must carry ([mavlink] setpoint)",
    )
    ap.add_argument(
        "--estimate-hz",
        type=float,
        default=50.0,
        help="ATTITUDE_QUATERNION and LOCAL_POSITION_NED rate ([mavlink_sim] estimate_rate_hz)",
    )
    ap.add_argument(
        "--drop-heartbeats-after",
        type=float,
        default=None,
        help="from this many seconds after the first frame, the autopilot's HEARTBEATs are not "
        "passed on to the bridge (everything else is): its link watchdog must act",
    )
    ap.add_argument(
        "--expect-disarmed-at-end",
        action="store_true",
        help="the flight ends in a fail-safe landing, after which the autopilot disarms",
    )
    args = ap.parse_args()
    global setpoint_kind
    setpoint_kind = args.setpoint_kind
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)

    bridge_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bridge_sock.bind(("127.0.0.1", args.listen))
    sim_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sim_sock.bind(("127.0.0.1", 0))
    sim_addr = ("127.0.0.1", args.to)
    bridge_addr = None
    first_frame = None
    dropped = 0
    from_bridge, from_sim = Side("bridge->autopilot"), Side("autopilot->bridge")

    # A ground station of its own: pymavlink's connection, its own heartbeat at 1 Hz.
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{args.to}", source_system=255, source_component=190, dialect="common"
    )
    gcs_seen = {}
    gcs_heartbeat = None
    next_gcs_heartbeat = 0.0
    print(f"relay ready {bridge_sock.getsockname()[1]}", file=sys.stderr, flush=True)

    while not stop:
        now = time.monotonic()
        if now >= next_gcs_heartbeat:
            gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_gcs_heartbeat = now + 1.0
        try:
            ready, _, _ = select.select([bridge_sock, sim_sock, gcs.port], [], [], 0.05)
        except InterruptedError:
            continue
        now = time.monotonic()
        for s in ready:
            if s is bridge_sock:
                data, bridge_addr = bridge_sock.recvfrom(4096)
                from_bridge.take(data, now)
                sim_sock.sendto(data, sim_addr)
            elif s is sim_sock:
                data, _ = sim_sock.recvfrom(4096)
                before = len(from_sim.times.get("HEARTBEAT", []))
                from_sim.take(data, now)
                first_frame = first_frame or now
                cut = args.drop_heartbeats_after
                if cut is not None and now - first_frame >= cut and len(from_sim.times.get("HEARTBEAT", [])) > before:
                    dropped += 1
                    continue
                if bridge_addr is not None:
                    bridge_sock.sendto(data, bridge_addr)
            else:
                while True:
                    m = gcs.recv_match(blocking=False)
                    if m is None:
                        break
                    kind = m.get_type()
                    gcs_seen[kind] = gcs_seen.get(kind, 0) + 1
                    if kind == "HEARTBEAT":
                        gcs_heartbeat = m

    # The bridge's side: our heartbeat and the setpoints, at their rates (a link cut on purpose
    # stops the setpoints: their rate is then the test's to judge).
    need_rate(from_bridge, "HEARTBEAT", 1.8, 2.5)
    if args.drop_heartbeats_after is None:
        need_rate(from_bridge, "SET_ATTITUDE_TARGET", 0.8 * args.setpoint_hz, 1.2 * args.setpoint_hz)
    hb = from_bridge.last.get("HEARTBEAT")
    if hb is None or hb.type != mav.MAV_TYPE_ONBOARD_CONTROLLER:
        failures.append(f"bridge HEARTBEAT type {getattr(hb, 'type', None)}")
    if from_bridge.senders != {(1, 191)}:
        failures.append(f"bridge senders {from_bridge.senders}")
    # The autopilot's side: the streams an offboard computer needs, at their rates.
    need_rate(from_sim, "HIGHRES_IMU", 0.8 * args.imu_hz, 1.2 * args.imu_hz)
    need_rate(from_sim, "ODOMETRY", 0.8 * args.pose_hz, 1.2 * args.pose_hz)
    need_rate(from_sim, "HEARTBEAT", 4.5, 5.5)
    need_rate(from_sim, "ATTITUDE_QUATERNION", 0.8 * args.estimate_hz, 1.2 * args.estimate_hz)
    need_rate(from_sim, "LOCAL_POSITION_NED", 0.8 * args.estimate_hz, 1.2 * args.estimate_hz)
    if "SYS_STATUS" not in from_sim.times:
        failures.append("autopilot sent no SYS_STATUS")
    imu = from_sim.last.get("HIGHRES_IMU")
    if imu is not None and not -11.5 < imu.zacc < -8.0:
        failures.append(f"hovering, HIGHRES_IMU zacc {imu.zacc} is not about -g")
    for side in (from_bridge, from_sim):
        if side.bad:
            failures.append(f"{side.name}: {side.bad} frames pymavlink could not decode")
    # The ground station saw the vehicle: a hexarotor PX4, armed, and where it is.
    if gcs_heartbeat is None:
        failures.append("the ground station saw no HEARTBEAT")
    else:
        if gcs_heartbeat.type != mav.MAV_TYPE_HEXAROTOR or gcs_heartbeat.autopilot != mav.MAV_AUTOPILOT_PX4:
            failures.append(f"ground station: vehicle type {gcs_heartbeat.type} autopilot {gcs_heartbeat.autopilot}")
        armed = bool(gcs_heartbeat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        if armed == args.expect_disarmed_at_end:
            failures.append(f"ground station: the vehicle's last HEARTBEAT says armed={armed}")
    for kind in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU"):
        if gcs_seen.get(kind, 0) < 10:
            failures.append(f"ground station: {gcs_seen.get(kind, 0)} {kind}")
    lp = from_sim.last.get("LOCAL_POSITION_NED")
    setpoint_times = from_bridge.times.get("SET_ATTITUDE_TARGET", [])
    report = {
        "heartbeats_dropped": dropped,
        "setpoints_span_s": [setpoint_times[0] - first_frame, setpoint_times[-1] - first_frame]
        if setpoint_times and first_frame
        else None,
        "bridge_to_autopilot": from_bridge.report(),
        "autopilot_to_bridge": from_sim.report(),
        "ground_station": {
            "messages": gcs_seen,
            "vehicle_type": getattr(gcs_heartbeat, "type", None),
            "autopilot": getattr(gcs_heartbeat, "autopilot", None),
            "armed": bool(gcs_heartbeat and gcs_heartbeat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
            "last_position_ned": [lp.x, lp.y, lp.z] if lp else None,
        },
        "failures": failures,
    }
    print(json.dumps(report, indent=2))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
