"""Real charges in the network (issue 13): oriented and polydisperse rods built into the
network, the ``orientation`` observable, and the config's one-line errors.

The sampling itself (directions, lengths, files) is tested in tests/test_charges.py;
here: what the build and the run make of it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fibernet import api, charges, runner
from fibernet.build import build_network, draw_lengths, fiber_count, min_length
from fibernet.config import config_from_dict
from fibernet.observables import orientation
from helpers import assert_one_line_error, invoke, small_config, stderr_of, tomllib, write


def strand_a2_against_rods(net):
    """(strands' a2, the rods' a2 weighted by each fiber's strand content): a fiber's
    strands lie along its rod, up to the contact offsets (each slip-link sits midway
    between two rods, D_c apart)."""
    rods = []
    w = []
    for f in range(net.n_fibers):
        z = net.Z[f]
        if z < 2:
            continue
        a, b = net.fib_nodes[f, 0], net.fib_nodes[f, z - 1]
        d = net.R[b] - net.R[a] + net.fimg[f, 1:z].sum(axis=0) * net.edges
        rods.append(d / np.linalg.norm(d))
        w.append(net.fn[f, 1:z].sum())
    return orientation(net), charges.rod_orientation(np.array(rods), np.array(w))


@pytest.mark.parametrize("orient", ["isotropic", "planar", [0.45, 0.45, 0.10]])
def test_the_built_strands_have_the_rods_orientation(orient):
    cfg = small_config(box__L=8.0, network__orientation=orient, network__n_t=10.0)
    net, info = build_network(cfg)
    strands, rods = strand_a2_against_rods(net)
    assert np.trace(strands) == pytest.approx(1.0, abs=1e-12)
    # the contact offsets tilt a strand of length ~1 by about D_c/2 against its rod:
    # a2 moves by at most about that angle
    np.testing.assert_allclose(strands, rods, atol=info.D_c)
    # and the rods' own a2 (length-weighted, from the build) is the requested one
    # within the sampling error of this many rods
    target = {"isotropic": [1 / 3] * 3, "planar": [0.5, 0.5, 0.0]}.get(
        orient if isinstance(orient, str) else "", orient
    )
    se = charges.sampling_error(target, info.n_fibers)
    np.testing.assert_array_less(np.abs(np.diag(info.rod_a2) - target), 4 * se + 1e-15)
    if orient == "planar":
        assert np.diag(info.rod_a2)[2] == 0.0


def test_each_fiber_keeps_its_own_length_at_all_times(tmp_path):
    cfg = small_config(
        network={"n_t": 6.0, "n_t_dist": "weibull", "n_t_cv": 0.5},
        output={"snapshots": [0.8, 0.6]},
    )
    lengths = draw_lengths(cfg, np.random.default_rng(1))
    assert lengths.min() >= min_length(cfg)
    # the count follows the realised mean: the charge keeps its strand density
    want = cfg.network.strand_density * cfg.box.L**3 * cfg.model.n0
    assert abs(lengths.size * lengths.mean() - want) <= lengths.mean()
    net, info = build_network(cfg)
    assert info.lengths["cv"] > 0.3 and info.lengths["min"] >= min_length(cfg)
    runner.run(cfg, tmp_path / "w.h5")
    res = api.load(tmp_path / "w.h5")
    for snap in res.snapshots:
        per_fiber = np.bincount(snap.fiber, weights=snap.n, minlength=net.n_fibers)
        per_fiber += np.asarray(snap.end_n).sum(axis=1)
        np.testing.assert_allclose(per_fiber, net.n_t, rtol=0, atol=1e-9)
    # the realised statistics are stored with the run
    assert res.attrs["lengths"]["number_average"] == pytest.approx(info.lengths["number_average"])
    np.testing.assert_allclose(res.attrs["rod_a2"], info.rod_a2)


def test_the_affine_limit_maps_every_strand_vector(tmp_path):
    """Motion and sliding pinned (yield forces far above any force) and no topology
    pass: every strand vector d follows the box, d -> F d with F = diag(edges/edges0),
    and ``orientation`` is a2 of the mapped initial vectors at every sample."""
    cfg = small_config(
        network={"n_t": 6.0, "orientation": [0.5, 0.3, 0.2]},
        model={"F_y": 1e9, "F_y_slide": 1e9, "F_y_end": 1e9},
        numerics={"dt": 0.02, "topology_every": 10**9},
        output={"snapshots": []},
    )
    runner.run(cfg, tmp_path / "a.h5")
    res = api.load(tmp_path / "a.h5")
    obs = res.observables
    # the pass at step 0 removes the slip-links of ends born too short; from the
    # relaxed snapshot on nothing changes the topology
    first = res.snapshots[0]
    after = np.nonzero(res.step >= first.step)[0]
    assert len(after) > 5
    assert not np.any(obs["removals"][after[1:]]) and not np.any(obs["creations"][after[1:]])
    d0 = first.strand_vectors()
    e0 = first.edges
    for k in after:
        F = np.asarray(obs["edges"][k]) / e0
        d = d0 * F
        r = np.linalg.norm(d, axis=1)
        expect = (d.T / r) @ d / r.sum()
        np.testing.assert_allclose(obs["orientation"][k], expect, rtol=0, atol=1e-12)
    # the press did turn the strands towards the plane
    assert obs["orientation"][-1][2, 2] < 0.5 * obs["orientation"][0][2, 2]


def test_a_length_histogram_is_reproduced():
    lengths = np.array([3.0, 6.0, 12.0])
    counts = np.array([1, 2, 1])
    cfg = small_config()
    table = charges.sample_lengths(
        np.random.default_rng(5),
        20000,
        0.0,
        "file",
        0.0,
        file_lengths=(lengths, counts),
        minimum=min_length(cfg),
    )
    assert set(np.unique(table)) <= set(lengths)
    freq = np.array([(table == v).mean() for v in lengths])
    p = counts / counts.sum()
    np.testing.assert_array_less(np.abs(freq - p), 4 * np.sqrt(p * (1 - p) / table.size))


def test_the_fiber_count_follows_the_file_mean(tmp_path):
    path = write(tmp_path / "lengths.csv", "length,count\n4,1\n8,1\n")
    toml = write(
        tmp_path / "c.toml",
        small_config().to_toml().replace('n_t_file = ""', 'n_t_file = "lengths.csv"'),
    )
    from fibernet.config import load_config

    cfg = load_config(toml)
    assert cfg.network.n_t_file == str(path)  # relative to the config file, made absolute
    assert fiber_count(cfg) == fiber_count(small_config(network__n_t=6.0))
    # relative to the working directory when given with --set
    from fibernet.config import ConfigError

    with pytest.raises(ConfigError, match="--set network.n_t_file"):
        load_config(toml, ["network.n_t_file=lengths.csv"])  # cwd is not tmp_path


def test_defaults_draw_the_paper_charge():
    """The new keys at their defaults leave the charge as it was: the same draws."""
    cfg = small_config()
    assert (
        cfg.network.orientation,
        cfg.network.n_t_dist,
        cfg.network.n_t_cv,
        cfg.network.n_t_file,
    ) == ("isotropic", "fixed", 0.0, "")
    net, info = build_network(cfg)
    rng = np.random.default_rng(cfg.seed)
    n = info.n_fibers
    rng.random((n, 3))
    legacy = rng.normal(size=(n, 3))
    legacy /= np.linalg.norm(legacy, axis=1)[:, None]
    again = np.random.default_rng(cfg.seed)
    again.random((n, 3))
    np.testing.assert_array_equal(charges.sample_directions(again, n, "isotropic"), legacy)
    assert np.all(net.n_t == 5.0)


@pytest.mark.parametrize(
    "override, key",
    [
        ("network.orientation=[-0.1,0.6,0.5]", "network.orientation[0]"),
        ("network.orientation=[0.5,0.4,0.2]", "network.orientation"),
        ("network.orientation=sideways", "network.orientation"),
        ("network.n_t_cv=-0.2", "network.n_t_cv"),
        ("network.n_t_cv=0.3", "network.n_t_cv"),
        ("network.n_t_file=missing.csv", "network.n_t_file"),
        ("network.n_t_dist=gamma", "network.n_t_dist"),
    ],
)
def test_bad_charge_values_are_one_line_errors_naming_the_key(tmp_path, override, key):
    toml = write(tmp_path / "c.toml", small_config().to_toml())
    res = invoke("validate", toml, "--set", override)
    assert_one_line_error(res, 2, key)


def test_a_malformed_length_file_names_the_key_and_the_line(tmp_path):
    write(tmp_path / "bad.csv", "4\n5\nfive\n")
    toml = write(
        tmp_path / "c.toml",
        small_config().to_toml().replace('n_t_file = ""', 'n_t_file = "bad.csv"'),
    )
    res = invoke("run", toml, "-o", tmp_path / "x.h5")
    assert_one_line_error(res, 2, "network.n_t_file", "line 3")
    assert not (tmp_path / "x.h5").exists()


def test_a_planar_config_from_a_dict_round_trips():
    cfg = config_from_dict({"network": {"orientation": [0.45, 0.45, 0.1]}})
    assert config_from_dict(__import__("tomllib").loads(cfg.to_toml())) == cfg


def test_a_sweep_point_of_an_edited_length_file_is_not_passed_off_as_done(tmp_path):
    """The file name stays, its lengths change: the finished point is a conflict, not
    a result to skip."""
    from fibernet.config import load_config
    from fibernet.sweep.plans import point_status

    write(tmp_path / "lengths.csv", "4\n6\n8\n")
    toml = write(
        tmp_path / "c.toml",
        small_config().to_toml().replace('n_t_file = ""', 'n_t_file = "lengths.csv"'),
    )
    cfg = load_config(toml)
    out = tmp_path / "p.h5"
    runner.run(cfg, out)
    assert point_status(cfg, str(out))[0] == "complete"
    write(tmp_path / "lengths.csv", "3\n3\n3\n")
    state, why = point_status(cfg, str(out))
    assert state == "conflict" and "n_t_file" in why


def _length_file_run(tmp_path):
    write(tmp_path / "lengths.csv", "4\n6\n8\n")
    return write(
        tmp_path / "c.toml",
        small_config().to_toml().replace('n_t_file = ""', 'n_t_file = "lengths.csv"'),
    )


def test_run_resume_of_an_edited_length_file_is_refused(tmp_path):
    """`run --resume` of a finished output whose length file now holds other lengths
    said "already complete" (exit 0): a requeued job kept the old material's result."""
    toml = _length_file_run(tmp_path)
    out = tmp_path / "r.h5"
    assert invoke("run", toml, "-o", out, "-q").exit_code == 0
    assert invoke("run", toml, "-o", out, "--resume", "-q").exit_code == 0  # same file
    write(tmp_path / "lengths.csv", "3\n3\n3\n")
    res = invoke("run", toml, "-o", out, "--resume")
    assert_one_line_error(res, 2, "cannot resume", "the content of network.n_t_file")


def test_resume_from_a_checkpoint_needs_no_length_file(tmp_path):
    """The checkpoint holds the network built from the lengths: a project moved without
    its length file resumes (it was a traceback, exit 1), to the same bits, and says so."""
    import signal

    from helpers import assert_same_run, lines_of, paused_process

    toml = _length_file_run(tmp_path)
    ref = tmp_path / "ref.h5"
    assert invoke("run", toml, "-o", ref, "-q").exit_code == 0
    out = tmp_path / "k.h5"
    proc, _ = paused_process(["run", toml, "-o", out, "-q"], tmp_path, "compress@3")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    (tmp_path / "lengths.csv").rename(tmp_path / "moved.csv")
    res = invoke("resume", out)
    assert res.exit_code == 0, res.output
    warned = [ln for ln in lines_of(res.output) if "cannot be read" in ln]
    assert len(warned) == 1 and "goes on from its checkpoint" in warned[0]
    assert_same_run(ref, out)
    # run --resume of a checkpoint whose length file now holds other lengths: refused
    # (the output's attributes get the digest only when it is finished: the checkpoint's
    # build record has it)
    out2 = tmp_path / "k2.h5"
    (tmp_path / "moved.csv").rename(tmp_path / "lengths.csv")
    proc, _ = paused_process(["run", toml, "-o", out2, "-q"], tmp_path, "compress@3")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 143
    write(tmp_path / "lengths.csv", "3\n3\n3\n")
    res = invoke("run", toml, "-o", out2, "--resume")
    assert_one_line_error(res, 2, "cannot resume", "the content of network.n_t_file")
    (tmp_path / "lengths.csv").unlink()
    # with no checkpoint the network has to be built again: a one-line error then
    res = invoke("run", toml, "-o", tmp_path / "new.h5")
    assert_one_line_error(res, 2, "network.n_t_file", "cannot read the length file")


def test_a_missing_length_file_is_a_config_error_from_python(tmp_path):
    """fibernet.run() of a dict or a Config whose length file cannot be read raises
    ConfigError, as api.md says of a bad config (it was BuildError)."""
    from fibernet.config import ConfigError

    with pytest.raises(ConfigError, match="network.n_t_file.*cannot read the length file"):
        runner.run({"network": {"n_t_file": str(tmp_path / "none.csv")}}, None)


def test_a_relative_length_file_of_a_dict_config_is_stored_absolute(tmp_path, monkeypatch):
    """Resolved once against the working directory, as --set resolves it: the stored
    config names the file wherever the run is read or resumed from."""
    write(tmp_path / "l.csv", "4\n6\n8\n")
    monkeypatch.chdir(tmp_path)
    d = tomllib.loads(small_config().to_toml())
    d["network"]["n_t_file"] = "l.csv"
    runner.run(d, tmp_path / "r.h5")
    stored = tomllib.loads(api.load(tmp_path / "r.h5").config_toml)
    assert stored["network"]["n_t_file"] == str(tmp_path / "l.csv")


def test_validate_refuses_the_lengths_a_build_cannot_draw(tmp_path):
    """A length file (or distribution) almost all below the minimum passed validate and
    failed in the run; both refuse it now, with the config's name and the key."""
    write(tmp_path / "short.csv", "0.5\n0.8\n")
    toml = write(
        tmp_path / "c.toml",
        small_config().to_toml().replace('n_t_file = ""', 'n_t_file = "short.csv"'),
    )
    for cmd in ("validate", "run"):
        args = [cmd, toml] + (["-o", tmp_path / "x.h5"] if cmd == "run" else [])
        assert_one_line_error(invoke(*args), 2, "c.toml: network.n_t_file: more than 99.9%")
    narrow = ["--set", "network.n_t_dist=weibull", "--set", "network.n_t_cv=0.01"]
    narrow += ["--set", "network.n_t=1.2", "--set", "model.end_window=[0.9,1.5]"]
    res = invoke("validate", toml, "--set", "network.n_t_file=", *narrow)
    assert_one_line_error(res, 2, "network.n_t_cv: more than 99.9%", "minimum 1.8 n0")
    # the fixed length of the same mean: every fiber below the minimum (it ran to a
    # network of no slip-link, exit 0)
    res = invoke("validate", toml, "--set", "network.n_t_file=", *narrow[4:])
    assert_one_line_error(res, 2, "network.n_t, model.end_window", "shorter than 2 end_window[0]")


def test_a_wide_length_distribution_is_warned_of_fibers_longer_than_the_box():
    """The warning compared the box with the mean length only: a lognormal cv 1.5 of
    mean 5 in a 7 r0 box (a quarter of its fibers longer than the box) got none."""
    from fibernet import limits

    def longer(**over):
        notes = limits.check(small_config(**over), available=float("inf"))
        return [w for w in notes if "longer than the box edge" in w]

    assert longer(box={"L": 7.0}) == []  # n_t = 5 fixed
    (note,) = longer(box={"L": 7.0}, network={"n_t": 5.0, "n_t_dist": "lognormal", "n_t_cv": 1.5})
    # by hand: ln l ~ N(mu, s^2) of mean 5, cv 1.5; drawn again below 2 end_window[0] = 1
    s = math.sqrt(math.log(1 + 1.5**2))
    mu = math.log(5.0) - s * s / 2
    above = lambda x: 0.5 * math.erfc((math.log(x) - mu) / (s * math.sqrt(2)))  # noqa: E731
    expect = above(7.0) / above(1.0)
    assert note.startswith(f"network.n_t_cv: {expect:.0%} of the fibers")
    assert 0.15 < expect < 0.35
    assert longer(box={"L": 7.0}, network={"n_t": 5.0, "n_t_dist": "weibull", "n_t_cv": 0.1}) == []


def test_validate_of_a_length_file_says_n_t_is_not_used(tmp_path):
    toml = _length_file_run(tmp_path)
    res = invoke("validate", toml)
    assert res.exit_code == 0
    (line,) = [ln for ln in res.stdout.splitlines() if ln.startswith("n_t = ")]
    assert line.endswith("# not used: network.n_t_file gives the lengths")


def test_validate_warns_of_a_tensor_whose_trace_is_not_1(tmp_path):
    toml = write(tmp_path / "c.toml", small_config().to_toml())
    res = invoke("validate", toml, "--set", "network.orientation=[0.333,0.333,0.333]")
    assert res.exit_code == 0
    assert "warning: network.orientation: [0.333, 0.333, 0.333] has trace 0.999" in stderr_of(res)
    res = invoke("validate", toml, "--set", "network.orientation=[0.3,0.3,0.3]")
    assert_one_line_error(res, 2, "network.orientation", "trace 1 (to 0.02)", "(trace 0.9)")


def test_a_nearly_uniaxial_charge_that_cannot_be_built_names_the_orientation():
    """Rods nearly parallel cross seldom: the build's refusal blamed only the box and
    the density (new-user trial)."""
    from fibernet.build import BuildError

    cfg = small_config(network={"n_t": 5.0, "orientation": [0.999999, 5e-7, 5e-7]})
    with pytest.raises(BuildError, match=r"contacts could be placed .* too nearly parallel"):
        build_network(cfg)


@pytest.mark.parametrize("how", [["length"], ["param", "network.n_t"]])
def test_a_length_sweep_of_a_length_file_base_is_refused(how, tmp_path):
    """Every point would be the same charge: refused before anything is written."""
    toml = _length_file_run(tmp_path)
    res = invoke("sweep", *how, toml, "--values", "3,5", "--out", tmp_path / "s")
    assert_one_line_error(res, 2, "cannot sweep network.n_t", "network.n_t_file")
    assert not (tmp_path / "s").exists()
