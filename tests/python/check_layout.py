"""Check deploy/foxglove-layout.json against a recording with the Python `mcap` reader.

usage: check_layout.py LAYOUT.json FILE.mcap

Every message path a Plot panel draws (`/topic.field[i].sub`) must name a channel of the
recording whose messages have that field, a number, in the recording's last message of the
channel; every topic the 3D panel shows must be a channel whose schema is one of Foxglove's
well-known ones (foxglove.*), and the frame it follows must be a child frame of the recorded
transforms whose z axis points up in `world` (the panel draws the scene in that frame: following
the vehicle's FRD base_link drew it upside down). Prints {"plots": N, "paths": N, "problems": [...]} and exits 1 on a problem.
"""

import json
import re
import sys

from mcap.reader import make_reader


def resolve(msg, path):
    """The value at `field[i].sub` in msg, or raise KeyError/IndexError/TypeError."""
    v = msg
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", path):
        if part.startswith("["):
            v = v[int(part[1:-1])]
        else:
            v = v[part]
    return v


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def z_up(transforms, frame):
    """World's z component of `frame`'s z axis, composing the transforms up to `world`."""
    parent = {t["child_frame_id"]: t for t in transforms}
    q = (0.0, 0.0, 0.0, 1.0)
    while frame != "world":
        t = parent[frame]
        r = t["rotation"]
        q = qmul((r["x"], r["y"], r["z"], r["w"]), q)
        frame = t["parent_frame_id"]
    x, y, z, w = q
    return 1.0 - 2.0 * (x * x + y * y)


def main() -> int:
    layout = json.load(open(sys.argv[1]))
    last, schema = {}, {}
    with open(sys.argv[2], "rb") as f:
        for sc, ch, msg in make_reader(f).iter_messages():
            last[ch.topic] = json.loads(msg.data)
            schema[ch.topic] = sc.name
    problems, plots, paths = [], 0, 0
    for pid, cfg in layout["configById"].items():
        if pid.startswith("Plot!"):
            plots += 1
            for p in cfg["paths"]:
                paths += 1
                topic, _, field = p["value"].partition(".")
                if topic not in last:
                    problems.append(f"{pid}: no channel {topic}")
                    continue
                try:
                    v = resolve(last[topic], field)
                    if not isinstance(v, (int, float)):
                        problems.append(f"{pid}: {p['value']} is not a number: {v!r}")
                except (KeyError, IndexError, TypeError) as e:
                    problems.append(f"{pid}: {p['value']}: no such field ({e!r})")
        elif pid.startswith("3D!"):
            for topic in cfg["topics"]:
                if topic not in schema:
                    problems.append(f"{pid}: no channel {topic}")
                elif not schema[topic].startswith("foxglove."):
                    problems.append(f"{pid}: {topic} has schema {schema[topic]}")
            frames = {
                t["child_frame_id"]
                for t in last.get("/view/tf", {}).get("transforms", [])
            }
            if cfg.get("followTf") not in frames:
                problems.append(f"{pid}: follows {cfg.get('followTf')}, not in {frames}")
            else:
                up = z_up(last["/view/tf"]["transforms"], cfg["followTf"])
                if up < 0.99:
                    problems.append(f"{pid}: follows {cfg['followTf']}, whose z is {up:+.2f} up")
    # Every panel the layout places is configured, and every configured one placed.
    placed = set(re.findall(r'"((?:Plot|3D)![^"]+)"', json.dumps(layout["layout"])))
    if placed != set(layout["configById"]):
        problems.append(f"placed {sorted(placed)} != configured {sorted(layout['configById'])}")
    print(json.dumps({"plots": plots, "paths": paths, "problems": problems}))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
