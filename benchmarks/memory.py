"""Peak memory of a run against its strand count: the constants of fibernet.limits.

    python benchmarks/memory.py [--sizes 8,16,32,48,64] [--threads 0] [--set KEY=VALUE]

Each size is one ``fibernet run configs/paper.toml --set box.L=L`` in its own process,
shortened (relax.t_max = 0.2, a fast press) but with everything a full run does: the
build with its contact search, both stages, samples, the five default snapshots and
the stage-end checkpoints. Its peak resident set size comes from
``os.wait4`` (the child's ``ru_maxrss``). A second process per size only builds the
network (``build_network``), to show whether the build's contact search sets the peak.
The strand count is the build's, F + 2 N_c (= strand_density L^3).

Output: one row per size and the least-squares line peak RSS = base + per_strand x
strands over the sizes given, which ``fibernet/limits.py`` takes as its constants.
"""

import argparse
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A full run in what it holds, in few steps: the default compression to d/d0 = 0.3 with
# the default snapshots (relaxed, 0.9, 0.7, 0.5, final; checkpoints read them back from
# the output, so a run no longer holds them), pressed fast (rate 1, dt 2e-3: 301 steps).
# `--set compress.d_final=0.98` leaves only the relaxed and final snapshots.
SHORT = [
    "relax.t_max=0.2",
    "relax.t_min=0.1",
    "relax.sample_dt=0.1",
    "compress.rate=1",
    "numerics.dt=0.002",
    "compress.sample_dlnd=0.01",
    "output.checkpoint_every=0",
]
BUILD_ONLY = (
    "import sys; from fibernet.config import load_config; "
    "from fibernet.build import build_network; "
    "build_network(load_config(sys.argv[1], sys.argv[2:]))"
)


def peak_rss(argv) -> int:
    """Peak RSS in bytes of one child process (Linux: ru_maxrss is in KiB)."""
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if proc.returncode != 0:
        sys.exit(f"{' '.join(argv)} failed ({proc.returncode}): {err}")
    return usage.ru_maxrss * 1024


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default="8,16,32,48,64")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--set", dest="extra", action="append", default=[], help="KEY=VALUE")
    a = ap.parse_args()
    sys.path.insert(0, ROOT)
    from fibernet.config import load_config
    from fibernet.limits import estimate

    paper = os.path.join(ROOT, "configs", "paper.toml")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for L in a.sizes.split(","):
            sets = [f"box.L={L}", f"numerics.threads={a.threads}"] + SHORT + a.extra
            strands = estimate(load_config(paper, sets)).strands
            out = os.path.join(tmp, f"L{L}.h5")
            run = peak_rss(
                [sys.executable, "-m", "fibernet", "run", paper, "-o", out, "-q", "--overwrite"]
                + [x for s in sets for x in ("--set", s)]
            )
            build = peak_rss([sys.executable, "-c", BUILD_ONLY, paper] + sets)
            rows.append((float(L), strands, run, build))
            print(
                f"L={L}: {strands} strands, run peak {run / 2**20:.0f} MiB, build peak "
                f"{build / 2**20:.0f} MiB",
                file=sys.stderr,
            )
    print(
        f"{'L':>4} {'strands':>9} {'run MiB':>8} {'B/strand':>9} {'build MiB':>10} {'B/strand':>9}"
    )
    for L, s, run, build in rows:
        print(
            f"{L:4g} {s:9d} {run / 2**20:8.0f} {run / s:9.0f} {build / 2**20:10.0f} {build / s:9.0f}"
        )
    n = len(rows)
    if n >= 2:
        xs = [r[1] for r in rows]
        ys = [r[2] for r in rows]
        mx, my = sum(xs) / n, sum(ys) / n
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
        print(f"fit: peak RSS = {my - slope * mx:.3g} B + {slope:.0f} B/strand x strands")


if __name__ == "__main__":
    main()
