"""The numbers of docs/charges.md from a directory of fibernet runs.

    python benchmarks/charges_study.py DIR            # every DIR/*.h5, grouped by name

Files are named ``<reading>_<charge>_s<seed>.h5`` (seed replicas, averaged: mean and
standard error over seeds) or ``<reading>_<charge>_r<rate>.h5`` (one seed at another
rate). For each group it prints:

- the effective exponent n of Toll's form sigma_c = K (phi^n - phi0^n), phi/phi0 = d0/d,
  fitted by least squares over the compression samples with 0.3 <= d/d0 <= 0.9 (K by
  linear least squares at each n, n on a 0.001 grid), the exponent of a plain power
  law sigma_c ~ phi^n over the same range (least-squares slope of ln sigma_c against
  ln phi), and the local exponents
  d ln sigma_c / d ln phi between d/d0 = 0.9, 0.7, 0.5 and 0.3 (Toll's form has
  local exponent n phi^n / (phi^n - 1), which tends to n as phi grows);
- sigma_c at d/d0 = 0.9, 0.7, 0.5, 0.3 (interpolated between samples);
- a_zz at those d/d0 (observable ``orientation``) beside the affine prediction: the
  relaxed snapshot's strand vectors d mapped by the box, F d with F = diag(edges /
  edges at the relaxed snapshot), and a2 = sum r u u / sum r of the mapped vectors; and
  the fraction of the affine change of a_zz that the network did not follow,
  (a_zz - a_zz_affine) / (a_zz_relaxed - a_zz_affine) (0: affine, 1: no rotation);
- the realised length statistics of the build.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
from collections import defaultdict

import numpy as np

from fibernet import api

D_POINTS = (0.9, 0.7, 0.5, 0.3)


def toll_fit(d, sigma, lo=0.3, hi=0.9):
    """(n, K) of sigma = K (phi^n - 1), phi = 1/d, least squares over lo <= d <= hi."""
    m = (d >= lo - 1e-9) & (d <= hi + 1e-9)
    phi, y = 1.0 / d[m], sigma[m]
    best = (np.inf, np.nan, np.nan)
    for n in np.arange(0.001, 10.0, 0.001):
        x = phi**n - 1.0
        k = float(x @ y / (x @ x))
        r = float(np.sum((y - k * x) ** 2))
        if r < best[0]:
            best = (r, n, k)
    return best[1], best[2]


def affine_a2(snap, edges):
    """a2 of the snapshot's strand vectors mapped by F = diag(edges / snapshot edges)."""
    d = snap.strand_vectors() * (np.asarray(edges) / snap.edges)
    r = np.linalg.norm(d, axis=1)
    keep = r > 0
    d, r = d[keep], r[keep]
    return (d.T / r) @ d / r.sum()


def one_file(path):
    res = api.load(path)
    obs = res.observables
    comp = np.nonzero(obs["stage"] == 1)[0]
    d = np.asarray(obs["d_over_d0"], float)[comp]
    sig = np.asarray(obs["sigma_c"], float)[comp]
    azz = np.asarray(obs["orientation"], float)[comp][:, 2, 2]
    edges = np.asarray(obs["edges"], float)[comp]
    relaxed = res.snapshots[0]
    relaxed_azz = float(affine_a2(relaxed, relaxed.edges)[2, 2])
    m = (d >= 0.3 - 1e-9) & (d <= 0.9 + 1e-9)
    out = {
        "n": toll_fit(d, sig)[0],
        # the plain power law sigma_c ~ phi^n: the slope of ln sigma_c against ln phi
        "n_power": float(np.polyfit(np.log(1.0 / d[m]), np.log(sig[m]), 1)[0]),
        "a_zz_relaxed": relaxed_azz,
    }
    x = d[::-1]
    s_at = [float(np.interp(g, x, sig[::-1])) for g in D_POINTS]
    for (g1, s1), (g2, s2) in zip(zip(D_POINTS, s_at), zip(D_POINTS[1:], s_at[1:])):
        out[f"slope_{g1}-{g2}"] = np.log(s2 / s1) / np.log(g1 / g2)
    for g in D_POINTS:
        out[f"sigma_{g}"] = float(np.interp(g, x, sig[::-1]))
        out[f"azz_{g}"] = float(np.interp(g, x, azz[::-1]))
        k = int(np.argmin(np.abs(d - g)))
        aff = float(affine_a2(relaxed, edges[k])[2, 2])
        out[f"aff_{g}"] = aff
        # the sample nearest g (not interpolated): the same sample as the affine map
        out[f"kept_{g}"] = (azz[k] - aff) / (relaxed_azz - aff)
    lengths = res.attrs.get("lengths") or {}
    out["Lw"] = lengths.get("weight_average", np.nan)
    out["Ln"] = lengths.get("number_average", np.nan)
    return out


def mean_se(values):
    v = np.asarray(values, float)
    if v.size < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(v.std(ddof=1) / np.sqrt(v.size))


def fmt(values, digits=3):
    m, se = mean_se(values)
    return f"{m:.{digits}g}" if np.isnan(se) else f"{m:.{digits}g} ± {se:.1g}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    args = ap.parse_args()
    groups = defaultdict(list)
    for path in sorted(glob.glob(os.path.join(args.dir, "*.h5"))):
        name = os.path.basename(path)[:-3]
        if not api.load(path).complete:
            print(f"({name}: not complete, left out)")
            continue
        m = re.match(r"(.+)_s(\d+)$", name)
        groups[m.group(1) if m else name].append(one_file(path))
    slopes = [f"slope_{a}-{b}" for a, b in zip(D_POINTS, D_POINTS[1:])]
    cols = ["n", "n_power"] + slopes + [f"sigma_{g}" for g in D_POINTS]
    print(
        "| run | seeds | Toll n | power-law n | "
        + " | ".join(f"local n {c[6:]}" for c in slopes)
        + " | "
        + " | ".join(f"σ_c at {g}" for g in D_POINTS)
        + " | L_n | L_w |"
    )
    print("|---" * (len(cols) + 4) + "|")
    for key, rows in groups.items():
        cells = [fmt([r[c] for r in rows]) for c in cols]
        print(
            f"| {key} | {len(rows)} | "
            + " | ".join(cells)
            + f" | {fmt([r['Ln'] for r in rows])} | {fmt([r['Lw'] for r in rows])} |"
        )
    print()
    print(
        "| run | a_zz relaxed | "
        + " | ".join(f"a_zz at {g} (affine)" for g in D_POINTS)
        + " | not followed at 0.5 | at 0.3 |"
    )
    print("|---" * (len(D_POINTS) + 4) + "|")
    for key, rows in groups.items():
        cells = [
            f"{fmt([r[f'azz_{g}'] for r in rows])} ({fmt([r[f'aff_{g}'] for r in rows])})"
            for g in D_POINTS
        ]
        print(
            f"| {key} | {fmt([r['a_zz_relaxed'] for r in rows])} | "
            + " | ".join(cells)
            + f" | {fmt([r['kept_0.5'] for r in rows], 2)} | {fmt([r['kept_0.3'] for r in rows], 2)} |"
        )


if __name__ == "__main__":
    main()
