"""Tests of fibernet.limits: what a config costs, and whether it may run (issue 11, items 5, 6).

Every refusal and warning here was first reproduced on the code before fibernet.limits
existed, where each one failed: ``box.L = 1000`` and ``strand_density = 1e12`` ended in a
42-line MemoryError traceback (exit 1, "Unable to allocate 22.4 GiB" / "2.13 PiB"), and
left an empty output file; ``box.L = 1, n_t = 20`` built 2 fibers with 19 contacts and
exited 0; ``numerics.dt = 1`` on configs/paper.toml exited 0 with sigma_c 29 % high at
d/d0 = 0.5 and 79 % at 0.3; a requested snapshot whose nearest compression step is step
0 or another snapshot's step was left out of the file without a word
(``test_skipped_snapshots_are_reported_and_really_skipped`` ran on that code and wrote
the same four snapshots, silently).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import h5py
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fibernet import limits, machine
from fibernet import sweep as sw
from fibernet.build import build_network
from fibernet.config import ConfigError, config_from_dict, load_config
from fibernet.output import is_complete, read
from fibernet.plan import compress_plan, compress_steps, snapshot_plan
from helpers import (
    REPO,
    TINY,
    all_text,
    assert_user_error,
    invoke,
    stderr_of,
    text_lines,
    tomllib,
    write,
)

PAPER = REPO / "configs" / "paper.toml"
QUICKSTART = REPO / "configs" / "quickstart.toml"


def warnings_of(result) -> list[str]:
    return [line for line in text_lines(result) if line.startswith("fibernet: warning: ")]


# --------------------------------------------------------------------------
# refusals: exit 2, one line naming the key, no traceback, no file, before the build
# --------------------------------------------------------------------------

REFUSED = [
    # id, --set overrides on configs/paper.toml, key named, parts of the message
    ("box-too-big", ["box.L=1000"], "box.L", ["TiB of memory", "available"]),
    (
        "density-too-big",
        ["network.strand_density=1e12"],
        "network.strand_density",
        ["EiB of memory", "available"],
    ),
    ("box-overflows", ["box.L=1e200"], "box.L", ["beyond any machine's memory"]),
    ("edge-under-2-r0", ["box.L=1", "network.n_t=20"], "box.L", ["shorter than 2 r0"]),
    (
        "under-10-fibers",
        ["box.L=2.5", "network.n_t=20"],
        "network.n_t",
        ["only 8 fibers", "at least 10"],
    ),
    # issue 11 item 4's endless build: fibers of 10^6 n0 each; the 16^3 box holds
    # 4096 x 10 / 10^6 = 0.041 of one (the build would make its floor of 2), and 10
    # fibers need L = (10 x 10^6 / 10)^(1/3) = 100
    (
        "fibers-longer-than-everything",
        ["network.n_t=1e6"],
        "network.n_t",
        ["only 0.041 fibers", "box.L >= 100 "],
    ),
    (
        "dt-over-compression-spacing",
        ["numerics.dt=1"],
        "numerics.dt",
        ["compress.sample_dlnd / (2 compress.rate) = 0.5"],
    ),
    (
        "dt-over-relax-spacing",
        ["numerics.dt=0.3", "relax.sample_dt=0.2"],
        "numerics.dt",
        ["relax.sample_dt = 0.2"],
    ),
    (
        "dt-over-hold-spacing",
        ["hold.t=5", "hold.sample_dt=0.05", "numerics.dt=0.1"],
        "numerics.dt",
        ["hold.sample_dt = 0.05"],
    ),
    (
        "strain-per-step",
        ["compress.rate=0.1", "numerics.dt=0.1", "compress.sample_dlnd=0.05"],
        "numerics.dt",
        ["strain per step", "0.01", "numerics.dt <= 0.001"],
    ),
]


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("sets,key,parts", [r[1:] for r in REFUSED], ids=[r[0] for r in REFUSED])
def test_refused_in_one_line_before_anything_is_written(command, sets, key, parts, tmp_path):
    out = tmp_path / "out.h5"
    args = [command, PAPER] + [x for s in sets for x in ("--set", s)]
    if command == "run":
        args += ["-o", out]
    msg = assert_user_error(invoke(*args), str(PAPER), key, *parts)
    assert msg.startswith(f"fibernet: error: {PAPER}: "), msg
    assert os.listdir(tmp_path) == []  # no output, no checkpoint, no lock


def test_the_issue_command_is_one_line_exit_2(tmp_path):
    # the real entry point, as the issue ran it (a 42-line traceback, exit 1, before)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "fibernet",
            "run",
            str(QUICKSTART),
            "--set",
            "box.L=1000",
            "-o",
            str(tmp_path / "big.h5"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fibernet: error: "), proc.stderr
    assert "box.L" in lines[0] and "available" in lines[0]
    assert os.listdir(tmp_path) == []


def test_resume_checks_the_stored_config(tmp_path, monkeypatch):
    """`fibernet resume` refuses from the config stored in the file, before it builds."""
    cfg = write(tmp_path / "tiny.toml", TINY)
    out = tmp_path / "r.h5"
    assert invoke("run", cfg, "-o", out, "-q").exit_code == 0
    with h5py.File(out, "a") as f:  # an unfinished file without a checkpoint: a restart
        f["fibernet"].attrs["complete"] = False
    assert not is_complete(out)
    before = out.read_bytes()
    monkeypatch.setattr(limits, "available_memory", lambda: 2**20)
    assert_user_error(invoke("resume", out, "-q"), "box.L", "of memory", "1 MiB is available")
    assert out.read_bytes() == before
    monkeypatch.undo()
    assert invoke("resume", out, "-q").exit_code == 0
    assert is_complete(out)


def test_sweep_checks_every_point_before_writing(tmp_path):
    base = write(tmp_path / "base.toml", TINY)
    out = tmp_path / "sw"
    for extra in ([], ["--count"], ["--list"]):
        msg = assert_user_error(
            invoke("sweep", "length", base, "--values", "5,1e6", "--out", out, *extra),
            "point 1 (n_t = 1000000)",
            "network.n_t",
            "only 0.0022 fibers",
        )
        assert "Traceback" not in msg
        assert not out.exists()


def test_library_check_raises_a_config_error():
    cfg = load_config(PAPER, ["box.L=1000"])
    with pytest.raises(limits.LimitError) as e:
        limits.check(cfg)
    assert isinstance(e.value, ConfigError)
    assert e.value.key == "box.L, network.strand_density"
    assert str(e.value) == f"{PAPER}: {e.value.key}: {e.value.message}"


def test_memory_test_against_the_given_memory():
    cfg = load_config(QUICKSTART)
    need = limits.estimate(cfg).peak_bytes
    with pytest.raises(limits.LimitError, match="of memory"):
        limits.check(cfg, available=need * 0.99)
    near = limits.check(cfg, available=need * 1.05)
    assert any("may not fit" in w for w in near), near
    assert not any("may not fit" in w for w in limits.check(cfg, available=need * 2))
    room = machine.available_memory()
    assert room is not None and room > 0


@pytest.mark.parametrize(
    "sets,keys",
    [
        ([], "box.L, network.strand_density"),
        (["hold.t=1e7"], "hold.t, hold.sample_dt"),
        (["compress.mode=force", "compress.t_max=1e7"], "compress.t_max, compress.sample_dt"),
    ],
)
def test_a_memory_refusal_names_what_takes_the_memory(sets, keys):
    """A long hold or force press keeps millions of samples: the refusal named the box
    and density and said to shrink a small box."""
    cfg = load_config(QUICKSTART, sets)
    est = limits.estimate(cfg)
    with pytest.raises(limits.LimitError) as e:
        limits.check(cfg, available=est.peak_bytes * 0.99)
    assert e.value.key == keys
    if sets:
        spacing = keys.split(", ")[1]
        assert f"a longer {spacing} makes fewer" in e.value.message
        # the samples are the larger part: a network of this box takes far less
        assert est.samples * limits.BYTES_PER_SAMPLE > est.strands * limits.BYTES_PER_STRAND


# --------------------------------------------------------------------------
# the thresholds of dt
# --------------------------------------------------------------------------


def dt_notes(path, *sets):
    return [
        w
        for w in limits.check(load_config(path, list(sets)), available=math.inf)
        if w.startswith("numerics.dt")
    ]


def test_dt_thresholds_literal_reading():
    # the paper's own step (rate x dt = 1e-4 up to round-off) is the accurate bound
    assert dt_notes(PAPER) == []
    assert dt_notes(PAPER, "numerics.dt=0.005") == []
    (w,) = dt_notes(PAPER, "numerics.dt=0.03")
    assert "= 0.0003 strain per step" in w and "about 2.4 % high at d/d0 = 0.5" in w
    assert "numerics.dt = 0.01 is accurate" in w
    # a step as long as the sample spacing is allowed, with its warning
    (w,) = dt_notes(PAPER, "numerics.dt=0.5")
    assert "about 20 % high at d/d0 = 0.5 and about 41 % at 0.3" in w
    with pytest.raises(limits.LimitError, match="sample spacing"):
        dt_notes(PAPER, "numerics.dt=0.5000001")
    with pytest.raises(limits.LimitError, match="strain per step"):
        dt_notes(PAPER, "compress.rate=1", "numerics.dt=0.01", "compress.sample_dlnd=0.05")
    (w,) = dt_notes(PAPER, "compress.rate=1", "numerics.dt=0.0099", "compress.sample_dlnd=0.05")
    assert "about 29 % high at d/d0 = 0.5" in w


def test_dt_thresholds_soft_sliding():
    # the soft-slide reading is not converged at dt = 0.01, even at the paper's rate
    soft = REPO / "configs" / "paper-soft-slide.toml"
    (w,) = dt_notes(soft)
    assert "model.F_y_slide = 0.001 below model.F_y = 0.1" in w
    assert "up to about 45 % high" in w and "numerics.dt = 0.0005 is accurate" in w
    assert dt_notes(soft, "numerics.dt=0.0005") == []
    with pytest.raises(limits.LimitError, match="soft sliding"):
        dt_notes(soft, "numerics.dt=0.03")
    # at a fast press the strain per step still counts
    (w,) = dt_notes(soft, "numerics.dt=0.0005", "compress.rate=1")
    assert "strain per step" in w and "more with soft sliding" in w


# --------------------------------------------------------------------------
# warnings: one line each, exit 0; shown by validate and where a run starts
# --------------------------------------------------------------------------


def test_validate_warns_and_ends_with_the_estimate_as_comments():
    result = invoke("validate")  # the embedded quickstart: rate x dt = 5e-4
    assert result.exit_code == 0, all_text(result)
    if stderr_of(result):
        (w,) = stderr_of(result).splitlines()
        assert w.startswith("fibernet: warning: numerics.dt: ") and "about 3.7 % high" in w
    cfg = load_config(QUICKSTART)
    assert config_from_dict(tomllib.loads(result.stdout)) == cfg
    text = cfg.to_toml(template=True)
    assert result.stdout.startswith(text)
    tail = result.stdout[len(text) :].splitlines()
    assert tail and all(line.startswith("# estimate: ") for line in tail), tail
    assert "1000 fibers, 4500 slip-links, 10000 strands" in tail[0]
    assert "peak memory" in tail[1] and "available" in tail[1]


def test_fibers_longer_than_the_box_warn(tmp_path):
    def contour_notes(*sets):
        return [
            w
            for w in limits.check(load_config(PAPER, list(sets)), available=math.inf)
            if w.startswith("network.n_t")
        ]

    assert contour_notes() == []  # 10 r0 fibers in the paper's 16 r0 box
    assert contour_notes("box.L=10") == []  # the quickstart's box: as long as the fibers
    (w,) = contour_notes("network.n_t=20")  # Fig. 2's longest fibers
    assert "20 r0 long" in w and "box.L = 16" in w and "own periodic images" in w
    cfg = write(tmp_path / "c.toml", "[box]\nL = 8.0\n")
    result = invoke("validate", cfg)
    assert result.exit_code == 0
    assert any(w.startswith("fibernet: warning: network.n_t: ") for w in warnings_of(result))


def test_run_warns_after_the_build_and_quiet_hides_it(tmp_path):
    cfg = write(tmp_path / "tiny.toml", TINY)  # rate x dt = 4e-3
    result = invoke("run", cfg, "-o", tmp_path / "a.h5")
    assert result.exit_code == 0, all_text(result)
    lines = text_lines(result)
    assert lines[0].startswith("built "), lines
    (w,) = warnings_of(result)
    assert w.startswith("fibernet: warning: numerics.dt: ") and lines[1] == w
    quiet = invoke("run", cfg, "-o", tmp_path / "b.h5", "-q")
    assert quiet.exit_code == 0 and all_text(quiet).strip() == ""


def test_sweep_warns_once_per_warning():
    paper = load_config(PAPER)
    assert sw.check_plan(sw.make_plan(paper, "network.n_t", [3, 5, 10, 20], "x")) == [
        (
            "n_t = 20: network.n_t: the fibers (20 r0 long) are longer than the box edge "
            "(box.L = 16): a fiber meets its own periodic images, and no slip-link forms there "
            "(a fiber never links to itself)"
        )
    ]
    coarse = paper.replace(**{"numerics.dt": 0.05})
    (note,) = sw.check_plan(sw.make_plan(coarse, "network.n_t", [5, 10], "x", replicas=3))
    assert note.startswith("every point: numerics.dt: compress.rate x numerics.dt = 0.0005"), note
    fig3 = load_config(REPO / "configs" / "paper-fig3.toml")
    (note,) = sw.check_plan(
        sw.make_plan(fig3, "compress.rate", [1e-3, 3e-3, 1e-2, 3e-2, 1e-1], "x")
    )
    assert note.startswith("every point: numerics.dt: a step of 0.01 with model.F_y_slide"), note
    literal = load_config(REPO / "configs" / "paper-fig3-literal.toml")
    notes = sw.check_plan(sw.make_plan(literal, "compress.rate", [1e-3, 1e-2, 3e-2, 1e-1], "x"))
    assert [n.split(":")[0] for n in notes] == ["rate = 3e-02", "rate = 1e-01"], notes


def test_sweep_prints_its_warnings(tmp_path):
    base = write(tmp_path / "base.toml", TINY + "threads = 1\n")
    result = invoke("sweep", "length", base, "--values", "4", "--out", tmp_path / "sw")
    assert result.exit_code == 0, all_text(result)
    (w,) = warnings_of(result)
    assert w.startswith("fibernet: warning: n_t = 4: numerics.dt: "), w


# --------------------------------------------------------------------------
# snapshots: never skipped without a line saying why
# --------------------------------------------------------------------------


def test_skipped_snapshots_are_reported_and_really_skipped(tmp_path):
    # TINY: rate 0.2, d_final 0.5, dt' = 0.01992. 0.999 is a tenth of a step from the
    # start; 0.9 and 0.901 share step 13; 0.6 is given twice; 0.3 is never reached;
    # 0.5 = d_final is the final snapshot itself, so it is not a loss
    cfg = write(
        tmp_path / "s.toml",
        TINY + "\n[output]\nsnapshots = [0.999, 0.9, 0.901, 0.6, 0.6, 0.5, 0.3]\n",
    )
    out = tmp_path / "s.h5"
    result = invoke("run", cfg, "-o", out)
    assert result.exit_code == 0, all_text(result)
    notes = [w for w in warnings_of(result) if "output.snapshots" in w]
    assert len(notes) == 4, notes
    assert "d/d0 = 0.999 is less than half a compression step" in notes[0]
    assert "d/d0 = 0.9 and 0.901 fall on the same compression step" in notes[1]
    assert "only d/d0 = 0.901 is written" in notes[1]
    assert "d/d0 = 0.6 is given twice" in notes[2]
    assert "d/d0 = 0.3 is below compress.d_final = 0.5" in notes[3]
    labels = [s["label"] for s in read(out)["snapshots"]]
    assert labels == ["relaxed", "d=0.901", "d=0.6", "final"], labels


@pytest.mark.parametrize(
    "sets",
    [
        [],
        ["numerics.dt=0.3"],
        ["numerics.dt=0.5", "output.snapshots=[0.995, 0.99, 0.9899, 0.95]"],
        [
            "compress.rate=0.2",
            "numerics.dt=0.02",
            "compress.sample_dlnd=0.02",
            "output.snapshots=[0.999, 0.998, 0.9, 0.8999, 0.2, 1.0, 0.3]",
        ],
    ],
)
def test_plan_and_warnings_account_for_every_snapshot(sets):
    """Each requested value is in the compression plan, or covered by the relaxed or
    final snapshot, or named in a warning."""
    cfg = load_config(PAPER, sets)
    snaps = compress_plan(cfg)[5]
    notes = [w for w in limits.check(cfg, available=math.inf) if w.startswith("output.snapshots")]
    for d in cfg.output.snapshots:
        written = d in snaps.values() or d in (1.0, cfg.compress.d_final)
        named = any(w.startswith(f"output.snapshots: d/d0 = {d:g} ") for w in notes)
        assert written != named or cfg.output.snapshots.count(d) > 1, (d, snaps, notes)
    dt, _ = compress_steps(cfg)
    assert len(snapshot_plan(cfg, dt)[1]) >= len(notes)


# --------------------------------------------------------------------------
# the estimate against real builds and runs
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path,sets",
    [
        (QUICKSTART, []),
        (PAPER, ["box.L=8"]),
        (PAPER, ["box.L=6", "network.n_t=5"]),
        (PAPER, ["box.L=7", "network.n_t=3.5", "seed=5"]),
    ],
)
def test_estimated_counts_are_the_built_ones(path, sets):
    cfg = load_config(path, sets)
    est = limits.estimate(cfg)
    net, info = build_network(cfg)
    assert (
        (est.fibers, est.slip_links)
        == (info.n_fibers, info.n_contacts)
        == (net.n_fibers, net.n_nodes)
    )
    assert est.strands == int((net.Z + 1).sum())


@pytest.mark.slow  # a 328k-strand run in a subprocess, to measure its peak memory
def test_memory_estimate_within_a_factor_2_of_the_measured_peak(tmp_path):
    """Peak RSS of a real ``fibernet run`` (L = 32: 328k strands, two snapshots kept)."""
    sets = [
        "box.L=32",
        "relax.t_max=0.2",
        "relax.t_min=0.1",
        "relax.sample_dt=0.1",
        "compress.d_final=0.98",
        "output.checkpoint_every=0",
    ]
    argv = [sys.executable, "-m", "fibernet", "run", str(PAPER), "-o", str(tmp_path / "m.h5"), "-q"]
    proc = subprocess.Popen(
        argv + [x for s in sets for x in ("--set", s)], cwd=tmp_path, stderr=subprocess.PIPE
    )
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert os.waitstatus_to_exitcode(status) == 0, err
    measured = usage.ru_maxrss * 1024
    est = limits.estimate(load_config(PAPER, sets)).peak_bytes
    assert 0.5 < est / measured < 2.0, (est / 2**20, measured / 2**20)


# --------------------------------------------------------------------------
# the shipped configs run as they are
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    sorted((REPO / "configs").glob("*.toml")) + [REPO / "fibernet" / "quickstart.toml"],
    ids=lambda p: p.name,
)
def test_shipped_configs_are_not_refused(path):
    cfg = load_config(path)
    notes = limits.check(cfg)
    kinds = sorted(w.split(":", 1)[0] for w in notes)
    if path.name == "quickstart.toml" or cfg.model.F_y_slide < cfg.model.F_y:
        # a faster press; the soft-slide reading, not converged at dt = 0.01
        assert kinds == ["numerics.dt"], notes
    else:
        assert kinds == [], notes
    result = invoke("validate", path)
    assert result.exit_code == 0, all_text(result)


# --------------------------------------------------------------------------
# any valid config: a list of one-line warnings or one LimitError, nothing else
# --------------------------------------------------------------------------

_positive = st.floats(min_value=5e-324, max_value=1e300, allow_nan=False, allow_infinity=False)
_config = st.fixed_dictionaries(
    {
        "box": st.fixed_dictionaries({"L": _positive}),
        "network": st.fixed_dictionaries(
            {"n_t": st.floats(1.0000001, 1e300), "strand_density": _positive}
        ),
        "numerics": st.fixed_dictionaries({"dt": _positive}),
        "compress": st.fixed_dictionaries(
            {"rate": _positive, "sample_dlnd": _positive, "d_final": st.floats(1e-300, 0.999999)}
        ),
        "relax": st.fixed_dictionaries(
            {"t_max": st.floats(0, 1e300), "t_min": st.just(0.0), "sample_dt": _positive}
        ),
        "hold": st.fixed_dictionaries({"t": st.floats(0, 1e300), "sample_dt": _positive}),
        "output": st.fixed_dictionaries(
            {"snapshots": st.lists(st.floats(1e-300, 1.0), max_size=6)}
        ),
    }
)


@settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(doc=_config)
def test_any_valid_config_gives_warnings_or_one_refusal(doc):
    from fibernet.config import config_from_dict

    cfg = config_from_dict(doc, "<fuzz>")
    try:
        notes = limits.check(cfg)
    except limits.LimitError as e:
        assert "\n" not in str(e) and str(e).startswith("<fuzz>: ") and e.key
        return
    assert all("\n" not in w for w in notes)
    assert all("\n" not in line for line in limits.report(cfg))


# --------------------------------------------------------------------------
# the allocator policy of fibernet's own processes
# --------------------------------------------------------------------------

FREED = """
import sys
import numpy as np
from fibernet.machine import return_freed_memory

def resident():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * 4096

if sys.argv[1] == "on" and not return_freed_memory():
    print("unsupported")
    sys.exit()
big = np.ones(20 * 2**20 // 8)  # mapped; freeing it raises glibc's threshold to 20 MiB
del big
a = np.ones(10 * 2**20 // 8)
before = resident()
del a
print(before - resident())
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="Linux only")
def test_freed_temporaries_go_back_to_the_system():
    """After a large block is freed, a 10 MiB temporary comes from glibc's heap by
    default and stays resident when freed (the first topology passes' temporaries at
    64^3 held ~40 B per strand so); with machine.return_freed_memory it is mapped and
    given back. In a fresh process each: the setting is process-wide."""

    def freed(setting):
        out = subprocess.run(
            [sys.executable, "-c", FREED, setting], capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 0, out.stderr
        return out.stdout.strip()

    on = freed("on")
    if on == "unsupported":
        pytest.skip("not glibc: return_freed_memory changes nothing")
    assert int(on) >= 9 * 2**20
    # the default it changes: the same block stays in the process (glibc)
    assert int(freed("off")) < 2**20


def test_the_command_line_sets_the_policy_before_anything_runs(monkeypatch):
    import signal

    from fibernet import cli
    from fibernet.guard import STOP_SIGNALS

    calls = []
    monkeypatch.setattr(machine, "return_freed_memory", lambda: calls.append("policy"))
    monkeypatch.setattr(cli, "main", lambda: calls.append("main"))
    monkeypatch.setattr(cli, "HARD_STOP", False)
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    try:
        cli.entry()  # the console script's process: it ignores signals once done
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    assert calls == ["policy", "main"]


def test_too_few_fibers_are_counted_from_the_lengths_the_build_uses(tmp_path):
    """The quickstart's box (L = 10) holds 1000 fibers of n_t = 10; with one length of
    1e9 in a length file it holds 1e-5 of one, and 10 fibers need L = (10 1e9 / 10)^(1/3)
    = 1000: the count, the keys and the advice follow the file, not n_t (which it
    replaces), and not the build's floor of 2 fibers."""
    f = tmp_path / "long.txt"
    f.write_text("1e9\n")
    msg = assert_user_error(
        invoke("validate", "--set", f"network.n_t_file={f}"),
        "network.n_t_file",
        "holds only 1e-05 fibers",
        "the file's mean length",
        "box.L >= 1000 ",
    )
    assert "network.n_t," not in msg
    # 1e-9 of the density: 1e-7 fibers, and L >= (10 10 / 1e-9)^(1/3) = 4642 -> 4700
    msg = assert_user_error(
        invoke("validate", "--set", "network.strand_density=1e-9"),
        "holds only 1e-07 fibers",
        "box.L >= 4700 ",
    )
    # the embedded quickstart named as the user knows it, in validate and in run
    assert msg.startswith("fibernet: error: the built-in quickstart config: ")
    msg = assert_user_error(invoke("run", "-o", tmp_path / "x.h5", "--set", "box.L=2"))
    assert msg.startswith("fibernet: error: the built-in quickstart config: ") and "8 fibers" in msg
    assert not (tmp_path / "x.h5").exists()
