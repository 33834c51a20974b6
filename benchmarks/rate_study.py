"""The model study of issue 5: which reading carries the rate dependence of Fig. 3.

    python benchmarks/rate_study.py [--out study] [--L 10] [--replicas 2] [--jobs 2]
                                    [--fy 0,1e-3,1e-2,0.1,1] [--fys 0,1e-3,1e-2,0.1,1]
    python benchmarks/rate_study.py --report-only --out study     # tables and heat maps again

For every (model.F_y, model.F_y_slide) cell it runs, with `fibernet sweep` on the
paper's base configs (box.L reduced to --L for speed, compression to d/d0 = 0.5):
  rate sweep   1e-3, 1e-1 at n_t = 10     -> rate ratio sigma_c(1e-1)/sigma_c(1e-3) at d/d0 = 0.8, 0.5
  length sweep n_t = 3, 20 at rate 1e-2   -> length ratio sigma_c(20)/sigma_c(3) at d/d0 = 0.8, 0.5
each with --replicas seeds; ratios are formed per replica (same seed index) and reported
as mean +- standard error. Finished points are skipped, so the script resumes.
Writes OUT/study.csv, OUT/study.md (tables) and heat maps OUT/ratio_*.png.
"""

import argparse
import csv
import itertools
import math
import os
import subprocess
import sys

import numpy as np


def fmt(x):
    return "0" if x == 0 else f"{x:g}"


def cell_dir(out, fy, fys):
    return os.path.join(out, f"Fy{fmt(fy)}_Fys{fmt(fys)}")


def run_cell(out, fy, fys, L, replicas, jobs):
    common = [
        "--set",
        f"model.F_y={fy}",
        "--set",
        f"model.F_y_slide={fys}",
        "--set",
        f"box.L={L}",
        "--set",
        "compress.d_final=0.5",
        "--replicas",
        str(replicas),
        "--jobs",
        str(jobs),
        "-q",
    ]
    d = cell_dir(out, fy, fys)
    for kind, base, values in (
        ("rate", "configs/paper-fig3.toml", "1e-3,1e-1"),
        ("length", "configs/paper-fig2.toml", "3,20"),
    ):
        subprocess.run(
            [
                sys.executable,
                "-m",
                "fibernet",
                "sweep",
                kind,
                base,
                "--values",
                values,
                "--out",
                os.path.join(d, kind),
                *common,
            ],
            check=True,
        )


def read_summary(path):
    rows = list(csv.DictReader(open(path)))
    by = {}
    for r in rows:
        by.setdefault(float(r["value"]), {}).setdefault(int(r["seed"]), {})[
            round(float(r["d_over_d0"]), 6)
        ] = float(r["sigma_c"])
    return by


def ratios(summary, hi, lo, d):
    """Per-replica ratios sigma(hi)/sigma(lo) at d (replicas paired by seed order)."""
    a = [summary[hi][s][d] for s in sorted(summary[hi])]
    b = [summary[lo][s][d] for s in sorted(summary[lo])]
    return np.array([x / y if y > 0 else math.nan for x, y in zip(a, b)])


def report(out, fys_list, fy_list):
    rows = []
    for fy, fys in itertools.product(fy_list, fys_list):
        d = cell_dir(out, fy, fys)
        try:
            rs = read_summary(os.path.join(d, "rate", "summary.csv"))
            ls = read_summary(os.path.join(d, "length", "summary.csv"))
        except FileNotFoundError:
            continue
        row = {"F_y": fy, "F_y_slide": fys}
        for dd in (0.8, 0.5):
            for name, s, hi, lo in (("rate", rs, 0.1, 0.001), ("length", ls, 20.0, 3.0)):
                r = ratios(s, hi, lo, dd)
                row[f"{name}_{dd}"] = float(np.nanmean(r))
                row[f"{name}_{dd}_err"] = (
                    float(np.nanstd(r, ddof=1) / math.sqrt(len(r))) if len(r) > 1 else math.nan
                )
            row[f"sigma_slow_{dd}"] = float(np.mean([rs[0.001][s][dd] for s in rs[0.001]]))
            row[f"sigma_fast_{dd}"] = float(np.mean([rs[0.1][s][dd] for s in rs[0.1]]))
        rows.append(row)
    if not rows:
        print("no finished cells", file=sys.stderr)
        return
    cols = list(rows[0])
    with open(os.path.join(out, "study.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    lines = []
    for key, title in (
        ("rate_0.8", "rate ratio sigma_c(1e-1)/sigma_c(1e-3), d/d0 = 0.8"),
        ("rate_0.5", "rate ratio sigma_c(1e-1)/sigma_c(1e-3), d/d0 = 0.5"),
        ("length_0.8", "length ratio sigma_c(n_t=20)/sigma_c(n_t=3), rate 1e-2, d/d0 = 0.8"),
        ("length_0.5", "length ratio sigma_c(n_t=20)/sigma_c(n_t=3), rate 1e-2, d/d0 = 0.5"),
    ):
        lines.append(f"\n{title} (rows F_y, columns F_y_slide; mean ± s.e. over replicas)\n")
        lines.append("| F_y \\ F_y_slide | " + " | ".join(fmt(v) for v in fys_list) + " |")
        lines.append("|---" * (len(fys_list) + 1) + "|")
        for fy in fy_list:
            cells = []
            for fys in fys_list:
                r = next((r for r in rows if r["F_y"] == fy and r["F_y_slide"] == fys), None)
                cells.append("" if r is None else f"{r[key]:.3g} ± {r[key + '_err']:.2g}")
            lines.append(f"| {fmt(fy)} | " + " | ".join(cells) + " |")
    open(os.path.join(out, "study.md"), "w").write("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return
    for key, label in (
        ("rate_0.5", "σ_c(1e-1)/σ_c(1e-3) at d/d0 = 0.5"),
        ("length_0.5", "σ_c(n_t=20)/σ_c(n_t=3) at d/d0 = 0.5"),
    ):
        m = np.full((len(fy_list), len(fys_list)), np.nan)
        for r in rows:
            m[fy_list.index(r["F_y"]), fys_list.index(r["F_y_slide"])] = r[key]
        fig = Figure(figsize=(5.2, 4.2))
        ax = fig.add_subplot()
        im = ax.imshow(np.log10(m), origin="lower", cmap="viridis")
        for (i, j), v in np.ndenumerate(m):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
        ax.set_xticks(range(len(fys_list)), [fmt(v) for v in fys_list])
        ax.set_yticks(range(len(fy_list)), [fmt(v) for v in fy_list])
        ax.set_xlabel("model.F_y_slide")
        ax.set_ylabel("model.F_y")
        ax.set_title(label)
        fig.colorbar(im, ax=ax, label="log10 ratio")
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"ratio_{key.split('_')[0]}.png"), dpi=110)


def rate_shape(specs, out):
    """sigma_c(rate) at d/d0 = 0.8 and 0.5 from rate-sweep directories; label=dir[,dir...]."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4))
    ax = fig.add_subplot()
    table = {}
    for spec in specs:
        label, _, dirs = spec.partition("=")
        pts = {}
        for d in dirs.split(","):
            s = read_summary(os.path.join(d, "summary.csv"))
            for rate, by_seed in s.items():
                for dd in (0.8, 0.5):
                    # the high-rate directory (smaller dt) wins where both have a rate
                    pts.setdefault(dd, {})[rate] = np.mean([v[dd] for v in by_seed.values()])
        table[label] = pts
        for dd, mark in ((0.8, "o--"), (0.5, "s-")):
            r = sorted(pts[dd])
            ax.plot(r, [pts[dd][x] for x in r], mark, label=f"{label}, d/d0 = {dd}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Hencky biaxial rate")
    ax.set_ylabel("σ_c  [k_e/(n0 r0)]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "rate_shape.png"), dpi=110)
    rates = sorted(set().union(*[set(p[0.5]) for p in table.values()]))
    text = [
        "| reading, d/d0 | " + " | ".join(f"{r:g}" for r in rates) + " |",
        "|---" * (len(rates) + 1) + "|",
    ]
    for label, pts in table.items():
        for dd in (0.8, 0.5):
            text.append(
                f"| {label}, {dd} | "
                + " | ".join(f"{pts[dd][r]:.3g}" if r in pts[dd] else "" for r in rates)
                + " |"
            )
    print("\n".join(text))
    open(os.path.join(out, "rate_shape.md"), "w").write("\n".join(text) + "\n")


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default="study")
    ap.add_argument("--L", type=float, default=10.0)
    ap.add_argument("--replicas", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--fy", default="0,1e-3,1e-2,0.1,1")
    ap.add_argument("--fys", default="0,1e-3,1e-2,0.1,1")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument(
        "--rate-shape",
        nargs="+",
        metavar="LABEL=DIR[,DIR]",
        help="only plot sigma_c(rate) from rate-sweep directories",
    )
    a = ap.parse_args()
    if a.rate_shape:
        rate_shape(a.rate_shape, a.out)
        return
    fy_list = [float(x) for x in a.fy.split(",")]
    fys_list = [float(x) for x in a.fys.split(",")]
    if not a.report_only:
        for fy, fys in itertools.product(fy_list, fys_list):
            print(f"cell F_y = {fmt(fy)}, F_y_slide = {fmt(fys)}", file=sys.stderr, flush=True)
            run_cell(a.out, fy, fys, a.L, a.replicas, a.jobs)
    report(a.out, fys_list, fy_list)


if __name__ == "__main__":
    main()
