#!/usr/bin/env python3
"""How well PLANNER_STATUS's expected duration predicted the end of the layers, from a log.

usage: scripts/log-to-csv LOG PLANNER_STATUS utime phase remaining_length_mm expected_duration_s \\
           | tools/expected_duration_check.py [TIP_SPEED_MM_S]

For every status of the layer phase (from 30 s after it began to 30 s before it ended), the
expected duration is compared with the time the layers actually took from there, and so is what
is left divided by the tip speed limit (default 5 mm/s: the lower bound the status gave before).
Prints the median and 90th percentile of the absolute error and the error where 90, 75, 50, 25
and 10 % of the layers' first path were left.
"""
import csv
import sys

PHASE_LAYERS = 1


def fail(message):
    sys.exit(f"expected_duration_check: {message}")


def main():
    try:
        tip_speed = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    except ValueError:
        fail(f"TIP_SPEED_MM_S must be a number, got '{sys.argv[1]}'")
    if not tip_speed > 0:  # also rejects nan
        fail(f"TIP_SPEED_MM_S must be > 0, got {sys.argv[1]}")
    reader = csv.DictReader(sys.stdin)
    needed = ("utime", "phase", "remaining_length_mm", "expected_duration_s")
    missing = [n for n in needed if n not in (reader.fieldnames or [])]
    if missing:
        sys.exit(f"expected_duration_check: stdin has no column {', '.join(missing)} "
                 "(see the usage line)")
    try:
        rows = [r for r in reader if int(r["phase"]) == PHASE_LAYERS]
        layers = [(int(r["utime"]) * 1e-6, float(r["remaining_length_mm"]),
                   float(r["expected_duration_s"])) for r in rows]
    except (TypeError, ValueError) as e:  # a short row gives None
        fail(f"stdin line {reader.line_num}: not a number ({e})")
    if not layers:
        fail("no PLANNER_STATUS of the layer phase on stdin")
    begin, end = layers[0][0], layers[-1][0]
    errors = {"expected": [], "limit": []}
    for t, left_mm, expected_s in layers:
        took = end - t
        if t - begin < 30.0 or took < 30.0:
            continue
        errors["expected"].append(expected_s / took - 1.0)
        errors["limit"].append(left_mm / tip_speed / took - 1.0)
    if not errors["expected"]:
        fail(f"the layer phase lasted only {end - begin:.1f} s of robot time: the check needs "
             "statuses at least 30 s from both of its ends")
    print(f"layers from {begin:.1f} to {end:.1f} s of robot time")
    for name, e in errors.items():
        a = sorted(abs(x) for x in e)
        print(f"{name:8s}: median |error| {100 * a[len(a) // 2]:5.1f} %, "
              f"90th percentile {100 * a[int(0.9 * len(a))]:5.1f} %, mean {100 * sum(e) / len(e):+5.1f} %")
    first_mm = layers[0][1]
    for fraction in (0.9, 0.75, 0.5, 0.25, 0.1):
        k = next((i for i, l in enumerate(layers) if l[1] <= fraction * first_mm), None)
        if k is None or layers[k][0] >= end:  # reached only by the last status: nothing to time
            continue
        t, left_mm, expected_s = layers[k]
        took = end - t
        limit_s = left_mm / tip_speed
        print(f"{100 * fraction:3.0f} % left at {t:6.1f} s: took {took:5.0f} s, expected "
              f"{expected_s:5.0f} s ({100 * (expected_s / took - 1):+4.0f} %), at the speed limit "
              f"{limit_s:5.0f} s ({100 * (limit_s / took - 1):+4.0f} %)")


if __name__ == "__main__":
    main()
