#!/usr/bin/env python3
"""How well a running `pneumarm serve` holds goals: POSTs each goal, waits until the mode is
`holding`, then polls /api/state every 50 ms for the rest of 16 s (skipping the first second of
the hold) and prints the tool's max / mean distance from the goal. It takes the operator lease
before each goal (docs/api.md, "The operator lease"). Standard library only.

    python3 scripts/hold.py http://127.0.0.1:8080 0.15,0.55 -0.1,0.57
"""
import json
import math
import sys
import time
import urllib.error
import urllib.request


def get(base, path):
    return json.load(urllib.request.urlopen(base + path, timeout=5))


def post(base, path, body, lease=None):
    headers = {"content-type": "application/json"}
    if lease:
        headers["x-pneumarm-lease"] = lease
    req = urllib.request.Request(base + path, data=json.dumps(body).encode(),
                                 headers=headers, method="POST")
    try:
        return json.load(urllib.request.urlopen(req, timeout=5))
    except urllib.error.HTTPError as e:
        return json.load(e)


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    base = argv[1].rstrip("/")
    goals = [tuple(float(v) for v in g.split(",")) for g in argv[2:]]
    for _ in range(100):
        try:
            if get(base, "/api/state")["mode"] in ("idle", "holding"):
                break
        except OSError:
            pass
        time.sleep(0.1)
    for gx, gy in goals:
        lease = post(base, "/api/lease/take", {"client": "hold.py"}).get("lease_id")
        print(f"goal ({gx}, {gy}):", post(base, "/api/goal", {"x_m": gx, "y_m": gy}, lease))
        t0, held_at, errs = time.time(), None, []
        while time.time() - t0 < 16:
            s = get(base, "/api/state")
            if s["mode"] not in ("moving", "holding"):
                print("  mode", s["mode"], s["faults"])
                break
            if held_at is None and s["mode"] == "holding":
                held_at = time.time()
            if held_at is not None and time.time() - held_at > 1.0:
                errs.append(math.hypot(s["tool_m"][0] - gx, s["tool_m"][1] - gy))
            time.sleep(0.05)
        if errs:
            print(f"  hold: {len(errs)} samples, max {max(errs) * 1e3:.2f} mm, "
                  f"mean {sum(errs) / len(errs) * 1e3:.2f} mm")


if __name__ == "__main__":
    main(sys.argv)
