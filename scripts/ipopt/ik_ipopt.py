"""The peer of `pneumarm bench ik`: the same barrier problem solved by casadi + IPOPT.

For every target of `optimum_random.csv` (x, y, f_best, q1..q6) it solves, from q = 0,
    min  sum_i s_i^2 - ln(1 - s_i^2),  s_i = q_i / q_max,i
    s.t. the tool of the 6 x 0.1 m chain (base angle 0) is at (x, y),  -q_max < q < q_max,
times each solver call (the problem is built once), and prints one JSON line: the median and
p99 time per solve in µs, the share of targets reached (|tool - target| < 1e-6 m, inside the
limits) and the share at the best-known optimum (relative cost gap <= --gap). The chain and the
limits come from params.json beside the CSV, the data set's own description.
"""

import argparse
import csv
import json
import math
import pathlib
import time

import casadi


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="tests/data", help="folder with optimum_random.csv, params.json")
    ap.add_argument("--repeat", type=int, default=1, help="timed passes over the targets")
    ap.add_argument("--gap", type=float, default=1e-6,
                    help="relative cost gap that counts as the best optimum (IPOPT's default tol is 1e-8)")
    args = ap.parse_args()
    data = pathlib.Path(args.data)
    params = json.loads((data / "params.json").read_text())
    links, qmax = params["L"], params["qmax"]
    n = len(links)
    with open(data / "optimum_random.csv", newline="") as f:
        rows = [[float(v) for v in r] for r in list(csv.reader(f))[1:]]

    q = casadi.SX.sym("q", n)
    target = casadi.SX.sym("x", 2)
    phi, tool = 0, casadi.SX.zeros(2)
    for i in range(n):
        phi = phi + q[i]
        tool = tool + links[i] * casadi.vertcat(casadi.cos(phi), casadi.sin(phi))
    s = casadi.vertcat(*[q[i] / qmax[i] for i in range(n)])
    cost = casadi.sum1(s * s - casadi.log(1 - s * s))
    # bound_relax_factor 0: IPOPT never tries a point on or beyond the bounds, where the barrier
    # cost is undefined (NaN).
    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.bound_relax_factor": 0.0, "print_time": False}
    solver = casadi.nlpsol("ik", "ipopt", {"x": q, "p": target, "f": cost, "g": tool - target}, opts)
    fk = casadi.Function("fk", [q], [tool])
    bounds = {"lbx": [-v for v in qmax], "ubx": list(qmax), "lbg": 0, "ubg": 0, "x0": [0.0] * n}

    reached = at_best = 0
    times_us = []
    for rep in range(max(args.repeat, 1)):
        for x, y, f_best, *_ in rows:
            t = time.perf_counter()
            sol = solver(p=[x, y], **bounds)
            times_us.append((time.perf_counter() - t) * 1e6)
            if rep == 0:
                qs = [float(v) for v in sol["x"].full().ravel()]
                px, py = (float(v) for v in fk(qs).full().ravel())
                if math.hypot(px - x, py - y) < 1e-6 and all(abs(a) < m for a, m in zip(qs, qmax)):
                    reached += 1
                    if (float(sol["f"]) - f_best) / abs(f_best) <= args.gap:
                        at_best += 1
    times_us.sort()
    pick = lambda p: times_us[min(len(times_us) - 1, int(p * len(times_us)))]
    print(json.dumps({
        "solver": f"casadi {casadi.__version__} + IPOPT",
        "targets": len(rows),
        "median_us": pick(0.5),
        "p99_us": pick(0.99),
        "reached_pct": 100.0 * reached / len(rows),
        "at_best_pct": 100.0 * at_best / len(rows),
        "gap": args.gap,
    }))


if __name__ == "__main__":
    main()
