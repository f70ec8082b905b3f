"""Recompute `aerograsp experiment wind-grasp-rate`'s rate.json from its sweeps, with tools we
did not write: scipy's Wilson interval (binomtest(...).proportion_ci(method="wilson")) and
numpy's percentiles and means.

usage: check_rate.py DIR

DIR holds rate.json and one sweep per policy (DIR/POLICY/sweep.json, one entry per seed and
arm). For every entry of rate.json (one per AF arm x policy) the runs of that arm in that
policy's sweep give: runs, successes (grasp_succeeded), success_rate, wilson95, the p50 and p90
of time_to_grasp_s over the successful runs, and the means over the runs of the grasp-window
figures (grasp_window.along_wind_mean_abs_m, .along_wind_std_abs_m, .yaw_mean_abs_rad,
.target_in_workspace_fraction). Prints {"entries": N, "problems": [...]} and exits 1 on a
problem.
"""

import json
import math
import sys

import numpy as np
from scipy.stats import binomtest

KEYS = ["af", "policy", "runs", "successes", "success_rate", "wilson95", "time_to_grasp_s",
        "along_wind_mean_abs_m", "along_wind_std_abs_m", "yaw_mean_abs_rad",
        "target_in_workspace_fraction"]
WINDOW = ["along_wind_mean_abs_m", "along_wind_std_abs_m", "yaw_mean_abs_rad",
          "target_in_workspace_fraction"]


def close(a, b, tol=1e-9):
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=tol, abs_tol=tol)


def main(d):
    rate = json.load(open(f"{d}/rate.json"))
    problems = []
    entries = rate["entries"]
    for e in entries:
        missing = [k for k in KEYS if k not in e]
        if missing:
            problems.append(f"{e.get('policy')}/{e.get('af')}: missing {missing}")
            continue
        sweep = json.load(open(f"{d}/{e['policy']}/sweep.json"))
        runs = [r for r in sweep["runs"] if r["ok"] and r["af"] == e["af"]]
        for r in runs:
            if r.get("grasp_policy") != e["policy"]:
                problems.append(f"seed {r['seed']} flew {r.get('grasp_policy')}, not {e['policy']}")
        k = sum(1 for r in runs if r["grasp_succeeded"])
        tag = f"{e['policy']}, AF {'on' if e['af'] else 'off'}"
        if not runs:
            problems.append(f"{tag}: no run of this arm flew")
            continue
        if (e["runs"], e["successes"]) != (len(runs), k):
            problems.append(f"{tag}: {e['successes']}/{e['runs']} against {k}/{len(runs)}")
            continue
        if not close(e["success_rate"], k / len(runs)):
            problems.append(f"{tag}: success_rate {e['success_rate']}")
        ci = binomtest(k, len(runs)).proportion_ci(confidence_level=0.95, method="wilson")
        if not (close(e["wilson95"][0], float(ci.low), 1e-7) and close(e["wilson95"][1], float(ci.high), 1e-7)):
            problems.append(f"{tag}: wilson95 {e['wilson95']} against scipy's [{ci.low}, {ci.high}]")
        times = [r["time_to_grasp_s"] for r in runs if r["grasp_succeeded"]]
        for q, key in [(50, "p50"), (90, "p90")]:
            want = float(np.percentile(times, q)) if times else None
            if not close(e["time_to_grasp_s"][key], want):
                problems.append(f"{tag}: time_to_grasp_s.{key} {e['time_to_grasp_s'][key]} against {want}")
        for key in WINDOW:
            vals = [r["grasp_window"][key] for r in runs if r["grasp_window"][key] is not None]
            want = float(np.mean(vals)) if vals else None
            if not close(e[key], want):
                problems.append(f"{tag}: {key} {e[key]} against {want}")
        failures = {}
        for r in runs:
            if not r["grasp_succeeded"]:
                why = r.get("grasp_fail_reason") or r.get("final_grasp_phase") or "unknown"
                failures[why] = failures.get(why, 0) + 1
        if e.get("failures") != failures:
            problems.append(f"{tag}: failures {e.get('failures')} against {failures}")
        if e.get("runs_not_completed") != sweep["failed_runs"]:
            problems.append(f"{tag}: runs_not_completed {e.get('runs_not_completed')} against the sweep's {sweep['failed_runs']}")
    print(json.dumps({"entries": len(entries), "problems": problems}))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
