"""The numbers of docs/presses.md from fibernet runs at constant closing speed.

    python benchmarks/presses_study.py lit_v*.h5            # one reading's speed series
    python benchmarks/presses_study.py --pair A.h5 B.h5     # two runs side by side

For a speed series (files of one reading, differing in ``compress.speed``): the press
force F = sigma_c L_x L_y (observable ``press_force``, k_e r0/n0) at d/d0 = 0.8, 0.5,
0.3, interpolated between samples; the local index m = Delta ln F / Delta ln v between
neighbouring speeds and the least-squares slope of ln F against ln v over all speeds
with its standard error (from the residuals). At fixed d/d0 the cross-section is the
same for every speed, so m is also the index of sigma_c.

For a pair: sigma_c, the strain rate and a_zz at d/d0 = 0.9 ... 0.3.
"""

from __future__ import annotations

import argparse

import numpy as np

from fibernet import api

AT = (0.8, 0.5, 0.3)


def at(res, name, d_points, stage=1):
    obs = res.observables
    if name not in obs:  # a file written before the observable was recorded
        return [float("nan")] * len(d_points)
    comp = np.nonzero(obs["stage"] == stage)[0]
    d = np.asarray(obs["d_over_d0"], float)[comp]
    y = np.asarray(obs[name], float)[comp]
    if y.ndim == 3:
        y = y[:, 2, 2]
    return [float(np.interp(g, d[::-1], y[::-1])) for g in d_points]


def slope(x, y):
    """(least-squares slope, its standard error) of y against x."""
    if len(x) < 3:
        return float(np.polyfit(x, y, 1)[0]), float("nan")
    p, cov = np.polyfit(x, y, 1, cov=True)
    return float(p[0]), float(np.sqrt(cov[0, 0]))


def series(paths):
    runs = sorted((api.load(p).config.compress.speed, p) for p in paths)
    v = np.array([s for s, _ in runs])
    F = np.array([at(api.load(p), "press_force", AT) for _, p in runs])
    print("| speed v | " + " | ".join(f"F at d/d0 = {g}" for g in AT) + " |")
    print("|---" * (len(AT) + 1) + "|")
    for s, row in zip(v, F):
        print(f"| {s:g} | " + " | ".join(f"{x:.4g}" for x in row) + " |")
    print()
    print("| d/d0 | " + " | ".join(f"m {a:g}→{b:g}" for a, b in zip(v, v[1:])) + " | fit m ± se |")
    print("|---" * (len(v) + 1) + "|")
    for k, g in enumerate(AT):
        lf, lv = np.log(F[:, k]), np.log(v)
        local = np.diff(lf) / np.diff(lv)
        m, se = slope(lv, lf)
        print(f"| {g} | " + " | ".join(f"{x:.3f}" for x in local) + f" | {m:.3f} ± {se:.3f} |")


def pair(a, b):
    d_points = (0.9, 0.8, 0.7, 0.5, 0.3)
    ra, rb = api.load(a), api.load(b)
    print("| quantity | run | " + " | ".join(f"d/d0 = {g}" for g in d_points) + " |")
    print("|---" * (len(d_points) + 2) + "|")
    for name in ("sigma_c", "strain_rate", "orientation"):
        for path, r in ((a, ra), (b, rb)):
            vals = at(r, name, d_points)
            label = "a_zz" if name == "orientation" else name
            print(f"| {label} | {path} | " + " | ".join(f"{x:.4g}" for x in vals) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--pair", action="store_true", help="compare two runs")
    args = ap.parse_args()
    if args.pair:
        pair(*args.files)
    else:
        series(args.files)


if __name__ == "__main__":
    main()
