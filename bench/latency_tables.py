#!/usr/bin/env python3
"""The markdown tables of docs/experiment.md and README from a sweep's runs.csv.

    occ-server experiment latency --preset full --seeds 4 --out DIR
    python3 bench/latency_tables.py DIR/runs.csv

Times are medians over the successful runs of a group (a failed run never counts as fast); every
other median is over all runs. Medians of an even count average the two middle values.
"""
import csv
import statistics
import sys
from collections import defaultdict

FIRST_USE = "skill, first use"
MODES = ["skill", FIRST_USE, "skill-dmp", "teleop", "teleop-predictive"]


def load(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in ("delay_s", "bandwidth_bps", "loss", "completion_time_s", "final_position_error_m",
                  "motion_end_position_error_m", "operator_inputs", "uplink_bytes", "downlink_bytes"):
            r[k] = float(r[k]) if r.get(k) not in (None, "", "null") else None
        r["success"] = r["success"].strip().lower() == "true"
        # A UDMP run whose upload was part of the task is its own row, never pooled with the
        # runs whose vehicle already held the skill.
        if r.get("upload") == "in task":
            r["mode"] = FIRST_USE
    return rows


def med(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def summary(group):
    ok = [r for r in group if r["success"]]
    return {
        "runs": len(group),
        "ok": len(ok),
        "time": med([r["completion_time_s"] for r in ok]),
        "up": med([r["uplink_bytes"] for r in group]),
        "down": med([r["downlink_bytes"] for r in group]),
        "err_mm": (med([r["final_position_error_m"] for r in group]) or 0.0) * 1e3,
        "inputs": med([r["operator_inputs"] for r in group]),
    }


def fmt_time(t):
    return "–" if t is None else f"{t:.1f}"


def main():
    rows = load(sys.argv[1] if len(sys.argv) > 1 else "runs.csv")
    delays = sorted({r["delay_s"] for r in rows})
    by = defaultdict(list)
    for r in rows:
        by[(r["mode"], r["delay_s"])].append(r)

    print("| mode | one-way delay (s) | runs | success | median time (s) | median uplink (B) | median downlink (B) | median error (mm) | median inputs |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    pooled = {}
    for m in MODES:
        for d in delays:
            g = by.get((m, d))
            if not g:
                continue
            s = summary(g)
            pooled[(m, d)] = s
            print(f"| {m} | {d:g} | {s['runs']} | {100 * s['ok'] / s['runs']:.0f} % | {fmt_time(s['time'])} | {s['up']:.0f} | {s['down']:.0f} | {s['err_mm']:.1f} | {s['inputs']:.0f} |")

    top = max(delays)
    print(f"\nAt {top:g} s one way, per link and current:\n")
    print("| mode | downlink (bit/s) | loss | current | success | median time (s) | median uplink (B) | median error (mm) |")
    print("|---|---:|---:|---|---:|---:|---:|---:|")
    cells = defaultdict(list)
    for r in rows:
        if r["delay_s"] == top:
            cells[(r["mode"], r["bandwidth_bps"], r["loss"], r["current"])].append(r)
    for key in sorted(cells, key=lambda k: (MODES.index(k[0]), k[1], k[2], k[3])):
        s = summary(cells[key])
        m, bw, loss, cur = key
        print(f"| {m} | {bw:.0e} | {loss:g} | {cur} | {100 * s['ok'] / s['runs']:.0f} % | {fmt_time(s['time'])} | {s['up']:.0f} | {s['err_mm']:.1f} |")

    for tele in ("teleop", "teleop-predictive"):
        grid = defaultdict(list)
        for r in rows:
            if r["mode"] == tele:
                grid[(r["bandwidth_bps"], r["current"], r["delay_s"])].append(r)
        if not grid:
            continue
        print(f"\n{tele}: success (successful / runs, median time of the successful ones) by downlink and current, loss pooled:\n")
        print("| downlink | current | " + " | ".join(f"{d:g} s" for d in delays) + " |")
        print("|---:|---|" + "---:|" * len(delays))
        for bw in sorted({k[0] for k in grid}):
            for cur in sorted({k[1] for k in grid}):
                cells_txt = []
                for d in delays:
                    s = summary(grid[(bw, cur, d)])
                    t = f" ({s['time']:.0f} s)" if s["time"] is not None else ""
                    cells_txt.append(f"{s['ok']}/{s['runs']}{t}")
                print(f"| {bw:.0e} | {cur} | " + " | ".join(cells_txt) + " |")

    # The product's goal against the predictive display: at 1 s and 3 s one way, the skill's
    # median time at most half of teleop-predictive's, at least 10x fewer uplink bytes, success
    # at least 98 %.
    for d in (1.0, 3.0):
        sk, tp = pooled.get(("skill", d)), pooled.get(("teleop-predictive", d))
        if not sk or not tp or sk["time"] is None or tp["time"] is None:
            continue
        ok = 100 * sk["ok"] / sk["runs"]
        met = sk["time"] <= 0.5 * tp["time"] and tp["up"] >= 10 * sk["up"] and ok >= 98
        print(f"\nProduct goal at {d:g} s: skill {sk['time']:.1f} s vs teleop-predictive {tp['time']:.1f} s"
              f" (ratio {sk['time'] / tp['time']:.2f}, goal <= 0.5); uplink {sk['up']:.0f} B vs {tp['up']:.0f} B"
              f" = {tp['up'] / sk['up']:.0f}x (goal >= 10x); skill success {ok:.0f} % (goal >= 98 %):"
              f" {'met' if met else 'NOT met'}")

    if ("skill", 0.0) not in pooled or ("teleop", 0.0) not in pooled:
        return
    sk0, sk3, tp0, tp3 = pooled[("skill", 0.0)], pooled[("skill", top)], pooled[("teleop", 0.0)], pooled[("teleop", top)]
    rtt = 2 * top
    print(f"\nGoals at {top:g} s: skill success {sk3['ok']}/{sk3['runs']} = {100 * sk3['ok'] / sk3['runs']:.0f} %;"
          f" skill median {sk3['time']:.1f} s vs 1.1 x ({sk0['time']:.1f} + {rtt:g}) = {1.1 * (sk0['time'] + rtt):.1f} s;"
          f" uplink {sk3['up']:.0f} B vs {tp3['up']:.0f} B = {tp3['up'] / sk3['up']:.0f}x;"
          f" teleop {tp3['time']:.1f} s vs {tp0['time']:.1f} s = {tp3['time'] / tp0['time']:.1f}x")

    # Per cell: each skill cell at the top delay against its own zero-delay cell, the slowest
    # successful run, and the runs that failed.
    for mode in ("skill", "skill-dmp"):
        ratios = []
        for (m, bw, loss, cur), g in sorted(cells.items()):
            if m != mode:
                continue
            zero = [r for r in rows if r["mode"] == m and r["delay_s"] == 0.0 and r["bandwidth_bps"] == bw and r["loss"] == loss and r["current"] == cur]
            s, z = summary(g), summary(zero)
            if s["time"] is not None and z["time"] is not None:
                ratios.append((s["time"], 1.1 * (z["time"] + rtt)))
        ok = [r["completion_time_s"] for r in rows if r["mode"] == mode and r["delay_s"] == top and r["success"]]
        failed = [r for r in rows if r["mode"] == mode and r["delay_s"] == top and not r["success"]]
        if not ratios:
            continue
        print(f"{mode} at {top:g} s: per cell median {min(a for a, _ in ratios):.1f}-{max(a for a, _ in ratios):.1f} s vs allowed "
              f"{min(b for _, b in ratios):.2f}-{max(b for _, b in ratios):.2f} s, every cell within: {all(a <= b for a, b in ratios)}; "
              f"slowest successful run {max(ok):.1f} s")
        for r in failed:
            print(f"  failed: {r['bandwidth_bps']:.0e} bit/s loss {r['loss']:g} {r['current']} seed {r['seed']}: "
                  f"{(r['final_position_error_m'] or 0) * 1e3:.1f} mm, {r['failure']}")
    # What a skill's first use costs on each link: the upload inside the task, against the same
    # cells with the skill already on board (both currents pooled).
    if any(r["mode"] == FIRST_USE for r in rows):
        print("\nA skill's first use (its upload in the task) against the skill already on board, per link "
              "(currents pooled; median time s, median uplink B):\n")
        print("| one-way delay (s) | downlink (bit/s) | loss | first use: success | time | uplink | on board: time | uplink |")
        print("|---:|---:|---:|---:|---:|---:|---:|---:|")
        links = defaultdict(lambda: defaultdict(list))
        for r in rows:
            if r["mode"] in ("skill", FIRST_USE):
                links[(r["delay_s"], r["bandwidth_bps"], r["loss"])][r["mode"]].append(r)
        for key in sorted(links):
            d, bw, loss = key
            f, b = summary(links[key][FIRST_USE]), summary(links[key]["skill"])
            print(f"| {d:g} | {bw:.0e} | {loss:g} | {100 * f['ok'] / f['runs']:.0f} % | {fmt_time(f['time'])} | {f['up']:.0f} "
                  f"| {fmt_time(b['time'])} | {b['up']:.0f} |")
    # The skills' own error: where the motion (the DMP) left the jaws, before terminal servoing
    # closed the rest. The final error cannot tell the two learning methods apart; this can.
    if any(r["motion_end_position_error_m"] is not None for r in rows):
        print("\nThe skill's own error when its motion ended, before terminal servoing (median, max; mm):\n")
        print("| mode | " + " | ".join(f"{d:g} s" for d in delays) + " |")
        print("|---|" + "---:|" * len(delays))
        for m in ("skill", FIRST_USE, "skill-dmp"):
            txt = []
            for d in delays:
                e = [r["motion_end_position_error_m"] for r in by.get((m, d), []) if r["motion_end_position_error_m"] is not None]
                txt.append(f"{1e3 * statistics.median(e):.1f}, {1e3 * max(e):.1f}" if e else "–")
            print(f"| {m} | " + " | ".join(txt) + " |")
    good = [r for r in rows if r["mode"] == "teleop" and r["bandwidth_bps"] == 1e6 and r["current"] == "moderate"]
    g0 = summary([r for r in good if r["delay_s"] == 0.0])
    g3 = summary([r for r in good if r["delay_s"] == top])
    if g0["time"] and g3["time"]:
        print(f"teleop at 1 Mbit/s, moderate current: {g0['ok']}/{g0['runs']} at 0 s ({g0['time']:.1f} s), "
              f"{g3['ok']}/{g3['runs']} at {top:g} s ({g3['time']:.1f} s): {g3['time'] / g0['time']:.1f}x")


if __name__ == "__main__":
    main()
