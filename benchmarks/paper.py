"""Wall time of the paper's two sweeps at the paper's size, with --jobs 2.

    python benchmarks/paper.py [--jobs 2] [--out DIR]

Fig. 2: n_t = 3, 5, 10, 20 at rate 1e-2; Fig. 3: rates 1e-3 ... 1e-1 at n_t = 10;
16^3 box, configs/paper-fig2.toml and paper-fig3.toml. Runs `fibernet sweep ... --force`
into a fresh directory and prints each sweep's wall time and the total against
the 5-minute target.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

SWEEPS = [
    ("Fig. 2 (length)", ["length", "configs/paper-fig2.toml", "--values", "3,5,10,20"]),
    ("Fig. 3 (rate)", ["rate", "configs/paper-fig3.toml", "--values", "1e-3,3e-3,1e-2,3e-2,1e-1"]),
]


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--out", default=None, help="directory for the sweep outputs (default: a temporary one)"
    )
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="fibernet-paper-")
    total = 0.0
    rows = []
    for name, args in SWEEPS:
        d = os.path.join(out, args[0])
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "fibernet",
                "sweep",
                *args,
                "--out",
                d,
                "--jobs",
                str(a.jobs),
                "--force",
                "-q",
            ],
            check=True,
        )
        dt = time.perf_counter() - t0
        total += dt
        rows.append((name, dt))
    for name, dt in rows:
        print(f"{name:18s} {dt:8.1f} s")
    print(
        f"{'total':18s} {total:8.1f} s   ({total / 300:.2f} of the 5-minute target; --jobs {a.jobs}; output {out})"
    )


if __name__ == "__main__":
    main()
