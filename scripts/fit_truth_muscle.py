#!/usr/bin/env python3
"""Fits the truth plant's Tondu-Lopez muscle ([sim.truth.tondu] of assets/arm.toml) to data-sheet
and measured points of the DMSP-10 (docs/control.md, "Truth plant"), never to the nominal fit.

Model, P gauge in Pa, κ contraction (fraction), s = stretch in %:
  κ ≥ 0: F = S·P·((1 − ε κ)² − β) − k_r·κ
  κ < 0: F = S·P·((1 − ε κ)² − β) + k_1·s + k_2·s²
β = b/a = 1/(3 cos² α0) follows from the braid angle at rest α0, an assumption (20°, typical of braided
muscles; the data below do not pin it: left free, the fit drives β below its physical floor of 1/3).
For a fixed ε the model is linear in (S, k_r, k_1, k_2): least squares on a grid of ε.
Prints the parameters and every residual. Pure Python (no numpy): `python3 scripts/fit_truth_muscle.py`.
"""

import math

# Martens & Boblan's measured DMSP-10-250 map at 6.2 bar (κ in %, F in N), its contraction mapped
# to the 150 mm muscle by Hunt et al.'s κ_max at 620 kPa (14.9 % at 153 mm) over the map's own
# zero-force contraction (20.8 %): force at a given *relative* contraction does not depend on the
# length in Tondu's model, only the end effects (ε) do.
MAP_250 = [(0.0, 516.0), (6.4, 261.0), (12.4, 143.0), (18.4, 35.0), (20.8, 0.0)]
KAPPA_150_PER_250 = 14.9 / 20.8
# Festo's figures for the 10 mm muscle in stretch: at 6 bar, and unpressurised.
STRETCH_6BAR = [(1.0, 539.0), (2.0, 629.0)]
PASSIVE_0BAR = [(1.0, 54.0), (2.0, 128.0), (3.0, 232.0)]
# An assumption, not data: the muscle's free contraction falls with pressure (the fan of Festo's
# force/contraction curves); at 3 bar it is taken as 60 % of the 6.2 bar value. Without it the
# single-pressure data leave the bladder term k_r at ≈ 0 and κ_max independent of pressure.
ASSUMED_ZERO_FORCE = [(3.0e5, 0.6 * 14.9, 0.0)]


def points():
    pts = []  # (P Pa, κ fraction, F N)
    for k, f in MAP_250:
        pts.append((6.2e5, k * KAPPA_150_PER_250 / 100.0, f))
    for s, f in STRETCH_6BAR:
        pts.append((6.0e5, -s / 100.0, f))
    for s, f in PASSIVE_0BAR:
        pts.append((0.0, -s / 100.0, f))
    for p, k, f in ASSUMED_ZERO_FORCE:
        pts.append((p, k / 100.0, f))
    return pts


BRAID_ANGLE_DEG = 20.0
BETA = 1.0 / (3.0 * math.cos(math.radians(BRAID_ANGLE_DEG)) ** 2)


def row(p, kappa, eps):
    g = (1.0 - eps * kappa) ** 2 - BETA
    if kappa >= 0.0:
        return [p * g, -kappa, 0.0, 0.0]
    s = -100.0 * kappa
    return [p * g, 0.0, s, s * s]


def solve(a, b):
    n = len(b)
    m = [r[:] + [v] for r, v in zip(a, b)]
    for c in range(n):
        piv = max(range(c, n), key=lambda r: abs(m[r][c]))
        m[c], m[piv] = m[piv], m[c]
        for r in range(n):
            if r != c:
                f = m[r][c] / m[c][c]
                m[r] = [x - f * y for x, y in zip(m[r], m[c])]
    return [m[i][n] / m[i][i] for i in range(n)]


NCOL = 4


def fit(eps, pts):
    rows = [row(p, k, eps) for p, k, _ in pts]
    # Columns scaled so the normal equations are well conditioned.
    scale = [max(abs(r[j]) for r in rows) or 1.0 for j in range(NCOL)]
    rs = [[r[j] / scale[j] for j in range(NCOL)] for r in rows]
    ata = [[sum(r[i] * r[j] for r in rs) for j in range(NCOL)] for i in range(NCOL)]
    atb = [sum(r[i] * f for r, (_, _, f) in zip(rs, pts)) for i in range(NCOL)]
    x = [v / s for v, s in zip(solve(ata, atb), scale)]
    res = [sum(c * v for c, v in zip(r, x)) - f for r, (_, _, f) in zip(rows, pts)]
    return x, res


def main():
    pts = points()
    best = None
    for i in range(1000, 6001):
        eps = i / 1000.0
        x, res = fit(eps, pts)
        rss = sum(r * r for r in res)
        if x[1] >= 0.0 and (best is None or rss < best[0]):
            best = (rss, eps, x, res)
    rss, eps, (s, k_r, k_1, k_2), res = best
    beta = BETA
    print(f"epsilon = {eps:.4f}")
    print(f"area_m2 (S = A0·a) = {s:.6e}")
    print(f"beta (b/a, braid angle {BRAID_ANGLE_DEG}°) = {beta:.6f}")
    print(f"kappa_max = {(1 - math.sqrt(beta)) / eps:.4f} (rubber term aside)")
    print(f"rubber_n (k_r, N per unit contraction) = {k_r:.3f}")
    print(f"stretch_n_per_pct (k_1) = {k_1:.4f}")
    print(f"stretch_n_per_pct2 (k_2) = {k_2:.4f}")
    print(f"RMS residual {((rss / len(pts)) ** 0.5):.2f} N over {len(pts)} points")
    for (p, k, f), r in zip(pts, res):
        print(f"  P {p / 1e5:.1f} bar  κ {100 * k:7.3f} %  data {f:6.1f} N  model {f + r:7.1f} N  residual {r:+6.1f} N")


if __name__ == "__main__":
    main()
