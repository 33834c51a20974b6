"""Regenerate every command output and every run-dependent number in README.md and
docs/tutorial.md from the current code.

The pages mark what is generated with a pair of HTML comments (invisible once
rendered)::

    <!-- excerpt: NAME -->
    ...generated text...
    <!-- end excerpt -->

A pair on lines of its own is a *block* (a ```console session, a ```python snippet
with its printed output, a paragraph or a list whose numbers come from a run); a pair
inside a line is an *inline* excerpt (one number in a sentence). Everything between
the two comments belongs to this script: edit the recipe in :data:`EXCERPTS` (or the
prose around the markers), never the generated text.

Usage, from the repository root::

    python docs/make_excerpts.py            # run everything, rewrite the pages
    python docs/make_excerpts.py --fast     # only the cheap excerpts (seconds)
    python docs/make_excerpts.py --check    # compare only; exit 1 if something is stale
    python docs/make_excerpts.py quickstart-run paper-resume   # just these

``tests/test_docs_excerpts.py`` regenerates the cheap excerpts (the quickstart and
smaller, run once per module) and compares them with the pages; the ones that need
the paper's system (section 6 of the tutorial, ~20 s of simulation on 2 cores and more
on a busy machine) are compared by its ``@pytest.mark.slow`` test. Numbers of the
paper's sweeps (Fig. 2 and 3, minutes) are never rerun here: they are read from the
summaries shipped in ``docs/figures/*.csv``.

The commands run in a scratch directory holding a copy of ``configs/``, as a reader
would from the repository's root: ``fibernet ...`` in this process through click's
test runner on :data:`fibernet.cli.main` (stdout and stderr mixed as a terminal shows
them), except the run that is stopped with SIGTERM, which is a real process
(``python -m fibernet``). Each command's exit code is checked against the one the
page states.

**What is masked.** Whatever depends on the machine or the clock rather than on the
code is replaced by ``…`` (:func:`mask`), so that a page only changes when the code
does:

- wall-clock durations: ``wall time … s`` and its split ``(build: … s, compile and first
  steps: … s, run: … s)`` (``resume: … s`` and ``earlier pieces to the checkpoint: … s`` for a resumed
  run), the elapsed ``[…]`` of a progress log line
  and an ``ETA`` that is not ``--:--``;
- dates and times: ``written …`` of a checkpoint;
- the machine's memory: ``of … GiB available`` in ``fibernet validate``'s estimate;
- paths of the scratch directory (none are expected; one left would fail the run).

The first run on a machine (numba's cache empty for this code) prints
``compiling kernels, first run only, about N s``; whether a command is that first run
depends on what ran before it, not on the code, so the line is dropped (the tutorial
shows it in its prose).

Trailing spaces (pandas pads its header lines) are stripped, so that an editor that
trims them does not make a page stale.

A progress log line is written every ``output.progress_every`` seconds of wall time,
so how many a command prints depends on the machine: only the first of each command
is kept. Timings quoted in the prose (``~20 s on 2 cores``) are measured figures from
docs/performance.md, not excerpts, and are not checked. The moment a SIGTERM arrives
is the clock's too: the tutorial's ``sleep 10`` lands wherever the machine has got to
after 10 s, so this script stops the run at a fixed safe point instead
(``FIBERNET_PAUSE_AT``, :func:`fibernet.guard.pause_point`) and sends the signal there.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PAGES = ("README.md", "docs/tutorial.md")
FIGURES = REPO / "docs" / "figures"
REGENERATE = "python docs/make_excerpts.py"
MASK = "…"

MARKER = re.compile(r"<!-- excerpt: ([\w.-]+) -->(.*?)<!-- end excerpt -->", re.S)

# The safe point where the tutorial's paper.toml run is stopped (the K-th of its
# compression: one after each sample or snapshot, about half way in wall time).
PAPER_STOP = "compress@38"


# --------------------------------------------------------------------------
# masking
# --------------------------------------------------------------------------

_PROGRESS = re.compile(r"^\[[\d:]+\] ")
_FIRST_RUN = "compiling kernels, first run only, about "  # fibernet.compilation.note
_RULES = [
    (re.compile(r"wall time [\d.]+ s"), f"wall time {MASK} s"),
    (
        re.compile(r"\((build|resume): [\d.]+ s, compile and first steps: [\d.]+ s, run: [\d.]+ s"),
        rf"(\1: {MASK} s, compile and first steps: {MASK} s, run: {MASK} s",
    ),
    (
        re.compile(r", earlier pieces to the checkpoint: [\d.]+ s\)"),
        f", earlier pieces to the checkpoint: {MASK} s)",
    ),
    (re.compile(r"written \d{4}-\d\d-\d\dT[\d:.]+(?:[+-]\d\d:\d\d|Z)?"), f"written {MASK}"),
    (re.compile(r"of [\d.]+ [KMGTP]?i?B available"), f"of {MASK} GiB available"),
    (re.compile(r"ETA (?!--:--)[\d:]+"), f"ETA {MASK}"),
]


def mask(text: str, workdir: Path | None = None) -> str:
    """``text`` with wall-clock and machine-dependent values replaced by ``…`` and
    every progress log line but the first dropped (the rules of the module's
    docstring)."""
    if workdir is not None:
        text = text.replace(f"{workdir}{os.sep}", "").replace(str(workdir), ".")
    out, seen = [], False
    for line in text.splitlines():
        if line.startswith(_FIRST_RUN):
            continue
        if _PROGRESS.match(line):
            if seen:
                continue
            seen = True
            line = _PROGRESS.sub(f"[{MASK}] ", line)
        for rule, repl in _RULES:
            line = rule.sub(repl, line)
        out.append(line.rstrip())
    result = "\n".join(out)
    tmp = tempfile.gettempdir()
    if workdir is not None and (str(workdir) in result or f"{tmp}/" in result):
        raise RuntimeError(f"a scratch path is left in an excerpt:\n{result}")
    return result


# --------------------------------------------------------------------------
# running the commands
# --------------------------------------------------------------------------


@contextlib.contextmanager
def _cwd(path: Path):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


class Session:
    """A scratch directory laid out like the repository's root (``configs/``), the
    commands run there, and the runs that several excerpts share (each done once)."""

    def __init__(self, workdir: Path | str | None = None):
        if workdir is None:
            workdir = tempfile.mkdtemp(prefix="fibernet-excerpts-")
        self.dir = Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        shutil.copytree(REPO / "configs", self.dir / "configs", dirs_exist_ok=True)

    # -- one command -----------------------------------------------------------
    def fibernet(self, line: str, expect: int = 0) -> str:
        """``$ fibernet ...`` and what it prints, masked (in this process)."""
        from click.testing import CliRunner

        from fibernet import cli

        args = shlex.split(line)
        assert args[0] == "fibernet", line
        with _cwd(self.dir):
            res = CliRunner().invoke(cli.main, args[1:], prog_name="fibernet", terminal_width=80)
        if res.exception is not None and not isinstance(res.exception, SystemExit):
            raise RuntimeError(f"{line}: {res.exception!r}\n{res.output}") from res.exception
        if res.exit_code != expect:
            raise RuntimeError(f"{line}: exit {res.exit_code}, expected {expect}\n{res.output}")
        return f"$ {line}\n{mask(res.output, self.dir)}".rstrip("\n")

    def python(self, code: str) -> str:
        """What ``code`` prints, run in the scratch directory."""
        buf = io.StringIO()
        with _cwd(self.dir), contextlib.redirect_stdout(buf):
            exec(compile(code, "<excerpt>", "exec"), {"__name__": "__excerpt__"})
        return mask(buf.getvalue(), self.dir).rstrip("\n")

    # -- runs shared by several excerpts -----------------------------------------
    @cached_property
    def quickstart(self) -> dict:
        """``fibernet run`` (the quickstart), then what a second ``fibernet run`` says."""
        run = self.fibernet("fibernet run")
        return {"run": run, "refused": self.fibernet("fibernet run", expect=2)}

    @cached_property
    def quickstart_numbers(self) -> dict:
        return _summary_numbers(self.quickstart["run"])

    @cached_property
    def paper(self) -> dict:
        """The tutorial's section 6: configs/paper.toml stopped with SIGTERM half way,
        inspected, refused by a plain ``run``, resumed and inspected again."""
        shown = "fibernet run configs/paper.toml -o paper.h5 & sleep 10; kill -TERM $!"
        out = {"stopped": f"$ {shown}\n{self._stopped_run('configs/paper.toml', 'paper.h5')}"}
        out["inspect"] = self.fibernet("fibernet inspect paper.h5")
        out["refused"] = self.fibernet("fibernet run configs/paper.toml -o paper.h5", expect=2)
        out["resume"] = self.fibernet("fibernet resume paper.h5")
        out["inspect-after"] = self.fibernet("fibernet inspect paper.h5")
        return out

    def _stopped_run(self, config: str, output: str) -> str:
        """``fibernet run CONFIG -o OUTPUT`` as a process, paused at :data:`PAPER_STOP`
        and sent SIGTERM there; what it printed (exit 143 checked)."""
        marker = self.dir / "fibernet-paused"
        env = dict(
            os.environ,
            FIBERNET_PAUSE_AT=PAPER_STOP,
            FIBERNET_PAUSE_DIR=str(self.dir),
            OMP_WAIT_POLICY=os.environ.get("OMP_WAIT_POLICY", "PASSIVE"),
        )
        cmd = [sys.executable, "-m", "fibernet", "run", config, "-o", output]
        with tempfile.TemporaryFile("w+") as log:
            proc = subprocess.Popen(cmd, cwd=self.dir, env=env, stdout=log, stderr=log, text=True)
            t0 = time.monotonic()
            while not marker.exists():
                if proc.poll() is not None:
                    log.seek(0)
                    raise RuntimeError(f"the run ended before {PAPER_STOP}:\n{log.read()}")
                if time.monotonic() - t0 > 900:
                    proc.kill()
                    raise RuntimeError(f"no pause at {PAPER_STOP} in 900 s")
                time.sleep(0.02)
            proc.send_signal(signal.SIGTERM)
            rc = proc.wait(timeout=300)
            log.seek(0)
            text = log.read()
        if rc != 143:
            raise RuntimeError(f"the stopped run exited {rc}, expected 143:\n{text}")
        return mask(text, self.dir).rstrip("\n")

    @cached_property
    def fig2(self) -> Path:
        """docs/figures/fig2-summary.csv copied to where the Fig. 2 sweep writes its
        summary (the sweep itself takes minutes and is not rerun)."""
        d = self.dir / "paper-fig2-length"
        d.mkdir(exist_ok=True)
        return Path(shutil.copyfile(FIGURES / "fig2-summary.csv", d / "summary.csv"))


def _summary_numbers(text: str) -> dict:
    """The numbers of a ``fibernet run`` summary (the lines after ``finished``)."""
    pats = {
        "fibers": r"network   : (\d+) fibers",
        "contacts": r"(\d+) initial contacts",
        "D_c": r"\(D_c = ([\d.]+)\)",
        "relaxed_nodes": r"relaxed   : (\d+) slip-links",
        "relaxed_Z": r"relaxed   : \d+ slip-links, <Z> = ([\d.]+)",
        "relaxed_sigma": r"relaxed   : .*sigma_c = (-?[\d.e+-]+) after",
        "relax_t": r"after t = ([\d.]+)",
        "final_d": r"final     : d/d0 = ([\d.]+)",
        "final_sigma": r"final     : .*sigma_c = ([\d.]+),",
        "final_nodes": r"final     : .*, (\d+) slip-links",
        "final_Z": r"final     : .*<Z> = ([\d.]+)",
        "steps": r"run       : (\d+) steps",
        "samples": r"(\d+) samples",
        "snapshots": r"(\d+) snapshots",
        "n_avg": r"lengths   : number-average ([\d.]+)",
        "a_zz": r"a_zz = ([\d.]+)",
    }
    out = {}
    for key, pat in pats.items():
        m = re.search(pat, text)
        if m is None:
            raise RuntimeError(f"no {key} ({pat}) in the run's summary:\n{text}")
        out[key] = m.group(1)
    return out


def _grid(csv: Path):
    """sigma_c of a sweep summary as a table d/d0 x value (the end rows left out)."""
    import pandas as pd

    df = pd.read_csv(csv)
    df = df.assign(d=df.d_over_d0.round(2)).drop_duplicates(["value", "d"])
    return df.pivot(index="d", columns="value", values="sigma_c")


def _ratio_range(csv: str) -> tuple[float, float]:
    g = _grid(FIGURES / csv)
    r = g[g.columns.max()] / g[g.columns.min()]
    return float(r.min()), float(r.max())


def _ratio_at(csv: str, d: float) -> float:
    g = _grid(FIGURES / csv)
    return float(g.loc[round(d, 2), g.columns.max()] / g.loc[round(d, 2), g.columns.min()])


# --------------------------------------------------------------------------
# the excerpts
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Excerpt:
    name: str
    make: Callable[[Session], str]
    slow: bool = False  # needs the paper's system (checked by the slow test only)
    inline: bool = False  # one value inside a sentence, not a block
    lang: str = "console"  # the fence of a block ("" for markdown text)

    def render(self, s: Session) -> str:
        text = self.make(s)
        if self.inline:
            assert "\n" not in text, self.name
            return text
        if self.lang:
            text = f"```{self.lang}\n{text}\n```"
        return f"\n{text}\n"


def _validate(s: Session) -> str:
    """``fibernet validate`` with the middle of the config left out: the sections up to
    [model] whole, then [compress]'s rate and target, then the estimate."""
    lines = s.fibernet("fibernet validate").splitlines()
    keep, section, gap = [], "", False
    for line in lines:
        new_section = line.startswith("[") or line.startswith("# estimate")
        if line.startswith("["):
            section = line
        shown = (
            section in ("", "[box]", "[network]", "[model]")
            or (
                section == "[compress]"
                and line.split(" = ")[0] in ("[compress]", "rate", "d_final")
            )
            or line.startswith("# estimate")
        )
        if shown:
            if gap and new_section:  # "..." for what is left out after a section
                keep.append("...")
                gap = False
            keep.append(line)
        elif line.strip():
            gap = True
    if gap:
        keep.append("...")
    return "\n".join(keep)


def _quickstart_bullets(s: Session) -> str:
    from fibernet.config import load_config

    c = load_config(REPO / "configs" / "quickstart.toml")
    q = s.quickstart_numbers
    return f"""\
- **network**: the initial network, {q["fibers"]} random rods of length n_t = {float(q["n_avg"]):g} and their
  {q["contacts"]} contacts, each becoming a slip-link;
- **lengths**, **rods a2**: the fiber lengths as built (all equal here: `n_t_dist =
  "{c.network.n_t_dist}"`) and the rods' orientation tensor (isotropic: each diagonal component near
  1/3, a_zz = {q["a_zz"]});
- **relaxed**: after relaxing at d/d0 = 1 for t = {q["relax_t"]}, {q["relaxed_nodes"]} slip-links, ⟨Z⟩ =
  {float(q["relaxed_Z"]):.3g} slip-links per fiber, the stress near zero;
- **final**: at d/d0 = {float(q["final_d"]):g} the network carries σ_c = {float(q["final_sigma"]):.3g} (units k_e/(n0 r0))
  with ⟨Z⟩ = {float(q["final_Z"]):.2g}: slip-links were removed and created as the fibers slid;
- **run**: {q["steps"]} time steps of dt = {c.numerics.dt:g}, {q["samples"]} samples of the observables, {q["snapshots"]} network
  snapshots."""


def _quickstart_intro(s: Session) -> str:
    from fibernet.config import load_config

    c = load_config(REPO / "configs" / "quickstart.toml")
    q = s.quickstart_numbers
    return (
        "`fibernet run` without a config runs the quickstart built into the package (the\n"
        "same file as `configs/quickstart.toml`): the paper's model and parameters on a\n"
        f"{c.box.L:g}³ box with {q['fibers']} fibers, relaxed and then pressed at rate "
        f"{c.compress.rate:g} to d/d0 = {c.compress.d_final:g}."
    )


def _paper_intro(s: Session) -> str:
    from fibernet.config import load_config

    c = load_config(REPO / "configs" / "paper.toml")
    est = s.fibernet("fibernet validate configs/paper.toml")
    fibers = re.search(r"# estimate: (\d+) fibers", est).group(1)
    m = c.model
    return (
        f"`configs/paper.toml` is the paper's system: a {c.box.L:g}³ box, strand density "
        f"{c.network.strand_density:g},\n{fibers} fibers of n_t = {c.network.n_t:g}, "
        f"F_y = {m.F_y:g}, k_b = {m.k_b:g}, ζ_s = {m.zeta_s:g}, pressed at "
        f"ε̇_b = {c.compress.rate:.0e}".replace("e-0", "e-")
        + f" to\nd/d0 = {c.compress.d_final:g}."
    )


def _first_press_sigma(s: Session) -> str:
    s.quickstart  # noqa: B018 - the file
    import fibernet

    res = fibernet.load(s.dir / "quickstart.h5")
    press = res["sigma_c"][res["stage"] == 1]
    return f"{press[0]:.2g}"


PY_LOAD = """\
import fibernet

res = fibernet.load("quickstart.h5")
print(res)  # a summary of the run
sigma = res["sigma_c"]  # numpy array, one value per sample
df = res.to_pandas()  # every observable, one row per sample
press = df[df.stage == 1]  # 0 relax, 1 compress, 2 hold
print(press[["time", "d_over_d0", "sigma_c", "Z_mean"]].iloc[::15].round(4))
snap = res.snapshots[-1]  # the network at the end
print(snap, snap.strand_vectors().shape)"""

PY_FIG2 = """\
import pandas as pd

df = pd.read_csv("paper-fig2-length/summary.csv")
df["d_over_d0"] = df.d_over_d0.round(2)  # the end row's 0.29999999999999954 -> 0.3
grid = df.drop_duplicates(["value", "d_over_d0"])  # drop the end rows
print(
    grid.pivot(index="d_over_d0", columns="value", values="sigma_c")
    .loc[[0.9, 0.7, 0.5, 0.3]]
    .round(4)
)"""


def _on_quickstart(line: str, expect: int = 0) -> Callable[[Session], str]:
    """A command on the quickstart's file (the run made first, once)."""

    def make(s: Session) -> str:
        s.quickstart  # noqa: B018 - makes quickstart.h5
        return s.fibernet(line, expect)

    return make


def _resumed_line(s: Session) -> str:
    """``inspect``'s ``resumed`` line of the resumed paper run, spaces collapsed."""
    line = next(x for x in s.paper["inspect-after"].splitlines() if x.startswith("resumed"))
    return "`" + re.sub(r"\s+", " ", line) + "`"


def _snippet(code: str, needs: Callable[[Session], object]):
    def make(s: Session) -> str:
        needs(s)
        return f"```python\n{code}\n```\n\n```text\n{s.python(code)}\n```"

    return make


EXCERPTS: list[Excerpt] = [
    # section 1-2: the quickstart
    Excerpt("version", lambda s: s.fibernet("fibernet --version")),
    Excerpt("quickstart-intro", _quickstart_intro, lang=""),
    Excerpt("quickstart-run", lambda s: s.quickstart["run"]),
    Excerpt("quickstart-summary", _quickstart_bullets, lang=""),
    Excerpt("quickstart-refused", lambda s: s.quickstart["refused"]),
    # section 3-5
    Excerpt("quickstart-inspect", _on_quickstart("fibernet inspect quickstart.h5")),
    Excerpt("validate", _validate),
    Excerpt(
        "plot",
        _on_quickstart("fibernet plot quickstart.h5 -o quickstart.png"),
    ),
    Excerpt("quickstart-first-press-sigma", _first_press_sigma, inline=True),
    Excerpt(
        "quickstart-final-sigma",
        lambda s: f"{float(s.quickstart_numbers['final_sigma']):.3g}",
        inline=True,
    ),
    # section 6: the paper's system, stopped and resumed
    Excerpt("paper-intro", _paper_intro, lang=""),
    Excerpt("paper-stopped", lambda s: s.paper["stopped"], slow=True),
    Excerpt("paper-inspect-stopped", lambda s: s.paper["inspect"], slow=True),
    Excerpt("paper-refused", lambda s: s.paper["refused"], slow=True),
    Excerpt("paper-resume", lambda s: s.paper["resume"], slow=True),
    Excerpt(
        "paper-resumed-line",
        _resumed_line,
        slow=True,
        inline=True,
    ),
    # section 7: the figures (numbers from the shipped summaries)
    Excerpt(
        "fig3-literal-ratio",
        lambda s: "–".join(f"{v:.2f}" for v in _ratio_range("fig3-summary.csv")),
        inline=True,
    ),
    Excerpt(
        "fig3-soft-ratio-0.8",
        lambda s: f"{_ratio_at('fig3-soft-slide-summary.csv', 0.8):.0f}",
        inline=True,
    ),
    Excerpt(
        "fig3-soft-ratio-0.5",
        lambda s: f"{_ratio_at('fig3-soft-slide-summary.csv', 0.5):.0f}",
        inline=True,
    ),
    Excerpt(
        "fig2-list",
        lambda s: s.fibernet(
            "fibernet sweep length configs/paper-fig2.toml --values 3,5,10,20 --list"
        ),
    ),
    Excerpt("fig2-ratio-0.3", lambda s: f"{_ratio_at('fig2-summary.csv', 0.3):.0f}", inline=True),
    # section 8-9
    Excerpt("python-load", _snippet(PY_LOAD, lambda s: s.quickstart), lang=""),
    Excerpt("python-fig2", _snippet(PY_FIG2, lambda s: s.fig2), lang=""),
    Excerpt(
        "export-xdmf",
        _on_quickstart("fibernet export quickstart.h5 --format xdmf"),
    ),
    Excerpt(
        "export-csv",
        _on_quickstart("fibernet export quickstart.h5 --format csv"),
    ),
]
BY_NAME = {e.name: e for e in EXCERPTS}
CHEAP = [e.name for e in EXCERPTS if not e.slow]
SLOW = [e.name for e in EXCERPTS if e.slow]


# --------------------------------------------------------------------------
# the pages
# --------------------------------------------------------------------------


def read_pages() -> dict[str, str]:
    return {p: (REPO / p).read_text(encoding="utf-8") for p in PAGES}


def current() -> dict[str, str]:
    """Every excerpt as the pages hold it now (name -> text between the markers)."""
    out: dict[str, str] = {}
    for page, text in read_pages().items():
        for m in MARKER.finditer(text):
            if m.group(1) in out:
                raise ValueError(f"{page}: excerpt {m.group(1)!r} marked twice")
            out[m.group(1)] = m.group(2)
    return out


def source_digest() -> str:
    """Hash of the package's sources (every ``fibernet/**/*.py``)."""
    import hashlib

    h = hashlib.sha1()
    for p in sorted((REPO / "fibernet").rglob("*.py")):
        h.update(p.relative_to(REPO).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def generate(names=None, session: Session | None = None) -> dict[str, str]:
    """``name -> text`` for ``names`` (default: all), made from the current code.

    Refuses to return excerpts made while the sources changed (an edit in the middle
    of the run would mix two versions, and a resumed run would warn about it)."""
    before = source_digest()
    session = session or Session()
    out = {n: BY_NAME[n].render(session) for n in (names or list(BY_NAME))}
    if source_digest() != before:
        raise RuntimeError("fibernet's sources changed while the excerpts were made; run again")
    return out


def rewrite(new: dict[str, str]) -> list[str]:
    """Put ``new`` between the markers; returns the pages changed."""
    changed = []
    for page, text in read_pages().items():
        out = MARKER.sub(
            lambda m: (
                f"<!-- excerpt: {m.group(1)} -->{new[m.group(1)]}<!-- end excerpt -->"
                if m.group(1) in new
                else m.group(0)
            ),
            text,
        )
        if out != text:
            (REPO / page).write_text(out, encoding="utf-8")
            changed.append(page)
    return changed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    ap.add_argument("names", nargs="*", help="excerpts to make (default: all)")
    ap.add_argument("--fast", action="store_true", help="only the cheap excerpts")
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 if stale")
    ap.add_argument("--keep", metavar="DIR", help="run in DIR and keep it")
    a = ap.parse_args(argv)
    names = a.names or (CHEAP if a.fast else list(BY_NAME))
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        ap.error(f"no excerpt {', '.join(unknown)}; known: {', '.join(BY_NAME)}")
    have = current()
    missing = [n for n in names if n not in have]
    if missing:
        print(f"not marked in {' or '.join(PAGES)}: {', '.join(missing)}", file=sys.stderr)
        return 1
    if a.keep:
        new = generate(names, Session(a.keep))
    else:
        with tempfile.TemporaryDirectory(prefix="fibernet-excerpts-") as tmp:
            new = generate(names, Session(tmp))
    stale = [n for n in names if have[n] != new[n]]
    if a.check:
        for n in stale:
            print(f"stale: {n}", file=sys.stderr)
        return 1 if stale else 0
    changed = rewrite(new)
    print(
        f"{len(names)} excerpts, {len(stale)} changed"
        + (f" in {', '.join(changed)}" if changed else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
