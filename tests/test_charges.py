"""Rod directions and lengths of the initial charge (fibernet.charges).

Statistical checks use one fixed seed and a band of 4 standard errors computed from
the distribution itself (not tuned to the draw): a wrong distribution misses it by
far more, a right one lies inside with probability 0.99994 per component.
"""

import math

import numpy as np
import pytest

from fibernet import charges as C

N_RODS = 20000
N_LENGTHS = 40000


def _a2(dirs):
    return C.rod_orientation(dirs, np.ones(len(dirs)))


def _offdiag_se(lam, n):
    """Standard error of a2_ij, i != j (mean 0): sqrt(E[u_i^2 u_j^2]/n)."""
    return np.sqrt(C.acg_fourth_moments(lam) / n)


# --------------------------------------------------------------------------------
# ACG moments and fit


@pytest.mark.parametrize("scale", [1.0, 7.5, 1e-3])
def test_equal_lam_gives_one_third(scale):
    assert np.abs(C.acg_moments(np.full(3, scale)) - 1 / 3).max() < 1e-12


@pytest.mark.parametrize("eps", [1e-6, 1e-2, 0.3])
def test_moments_match_the_2d_closed_form(eps):
    # 2-D ACG: E[u_y^2] = sqrt(l_y)/(sqrt(l_x) + sqrt(l_y)) (integral done by hand in
    # acg_moments' substitution), an independent check of the quadrature
    m = C.acg_moments([1.0, eps, 0.0])
    assert m[1] == pytest.approx(math.sqrt(eps) / (1 + math.sqrt(eps)), abs=1e-14)
    assert m[2] == 0.0


@pytest.mark.parametrize("lam", [(1, 0.3, 0.01), (1, 1e-12, 1e-20), (1, 1, 0), (1, 0, 0)])
def test_quadrature_converged(lam):
    fine = C._panel_rule(order=32, levels=90)
    assert np.abs(C.acg_moments(lam) - C.acg_moments(lam, fine)).max() < 1e-13
    assert np.abs(C.acg_fourth_moments(lam) - C.acg_fourth_moments(lam, fine)).max() < 1e-13


def test_fourth_moments_exact_cases():
    M = C.acg_fourth_moments([1.0, 1.0, 1.0])
    assert np.abs(np.diag(M) - 1 / 5).max() < 1e-13
    assert np.abs(M[~np.eye(3, dtype=bool)] - 1 / 15).max() < 1e-13
    planar = C.acg_fourth_moments([1.0, 1.0, 0.0])
    # uniform angle in the plane: E[cos^4] = 3/8, E[cos^2 sin^2] = 1/8
    assert planar[0, 0] == pytest.approx(3 / 8, abs=1e-13)
    assert planar[0, 1] == pytest.approx(1 / 8, abs=1e-13)
    assert np.all(planar[2] == 0.0)
    # |u| = 1: sum_j E[u_i^2 u_j^2] = E[u_i^2], whatever lam
    lam = [1.0, 0.27, 0.05]
    assert np.abs(C.acg_fourth_moments(lam).sum(axis=1) - C.acg_moments(lam)).max() < 1e-13


FIT_CASES = [
    (0.45, 0.45, 0.10),
    (0.6, 0.3, 0.1),
    (0.7, 0.2, 0.1),
    (0.2, 0.3, 0.5),
    (0.98, 0.01, 0.01),
    (0.5, 0.5, 0.0),
    (0.8, 0.0, 0.2),
    (0.999, 0.001, 0.0),
    (1.0, 0.0, 0.0),
]


@pytest.mark.parametrize("a", FIT_CASES)
def test_fit_acg_reproduces_the_tensor(a):
    lam = C.fit_acg(a)
    assert lam.max() == 1.0
    assert np.abs(C.acg_moments(lam) - np.array(a)).max() < 1e-10
    assert np.all((lam == 0.0) == (np.array(a) == 0.0))


def test_fit_acg_isotropic_is_exactly_equal():
    lam = C.fit_acg((1 / 3, 1 / 3, 1 / 3))
    assert lam[0] == lam[1] == lam[2] == 1.0


def test_fit_acg_refuses_an_invalid_tensor():
    with pytest.raises(ValueError, match="trace 1"):
        C.fit_acg([0.3, 0.3, 0.3])


# --------------------------------------------------------------------------------
# directions


def test_isotropic_is_bitwise_the_legacy_draw():
    dirs = C.sample_directions(np.random.default_rng(7), 1000, "isotropic")
    rng = np.random.default_rng(7)
    legacy = rng.normal(size=(1000, 3))
    legacy /= np.linalg.norm(legacy, axis=1)[:, None]
    assert np.array_equal(dirs, legacy)


def test_every_kind_consumes_the_same_draw():
    after = []
    for orientation in ("isotropic", "planar", [0.6, 0.3, 0.1], [1.0, 0.0, 0.0]):
        rng = np.random.default_rng(3)
        C.sample_directions(rng, 50, orientation)
        after.append(rng.random())
    assert len(set(after)) == 1


def test_isotropic_second_moment():
    dirs = C.sample_directions(np.random.default_rng(11), N_RODS, "isotropic")
    assert np.abs(np.linalg.norm(dirs, axis=1) - 1).max() < 1e-15
    a2 = _a2(dirs)
    se = C.sampling_error("isotropic", N_RODS)
    assert se == pytest.approx(np.full(3, math.sqrt((1 / 5 - 1 / 9) / N_RODS)), rel=1e-12)
    assert np.all(np.abs(np.diag(a2) - 1 / 3) < 4 * se)
    # off-diagonal: mean 0, variance E[u_x^2 u_y^2] = 1/15
    off = a2[~np.eye(3, dtype=bool)]
    assert np.all(np.abs(off) < 4 * math.sqrt(1 / 15 / N_RODS))


def test_planar_second_moment():
    dirs = C.sample_directions(np.random.default_rng(12), N_RODS, "planar")
    assert np.all(dirs[:, 2] == 0.0)
    assert np.abs(np.linalg.norm(dirs, axis=1) - 1).max() < 1e-15
    a2 = _a2(dirs)
    assert a2[2, 2] == 0.0
    se = C.sampling_error("planar", N_RODS)
    assert se[0] == pytest.approx(math.sqrt((3 / 8 - 1 / 4) / N_RODS), rel=1e-12)
    assert np.all(np.abs(np.diag(a2)[:2] - 0.5) < 4 * se[:2])
    assert abs(a2[0, 1]) < 4 * math.sqrt(1 / 8 / N_RODS)


@pytest.mark.parametrize("a", [(0.45, 0.45, 0.10), (0.6, 0.3, 0.1), (0.7, 0.2, 0.1)])
def test_tensor_is_reproduced(a):
    dirs = C.sample_directions(np.random.default_rng(13), N_RODS, list(a))
    assert np.abs(np.linalg.norm(dirs, axis=1) - 1).max() < 1e-15
    a2 = _a2(dirs)
    se = C.sampling_error(list(a), N_RODS)
    assert np.all(np.abs(np.diag(a2) - np.array(a)) < 4 * se)
    off = ~np.eye(3, dtype=bool)
    assert np.all(np.abs(a2[off]) < 4 * _offdiag_se(C.fit_acg(a), N_RODS)[off])


def test_single_axis_tensor_keeps_the_sign_of_the_draw():
    dirs = C.sample_directions(np.random.default_rng(5), 200, [1.0, 0.0, 0.0])
    x = np.random.default_rng(5).normal(size=(200, 3))[:, 0]
    assert np.array_equal(dirs[:, 0], np.sign(x))
    assert np.all(dirs[:, 1:] == 0.0)


class _FixedNormal:
    """A stand-in generator whose normal draw is given (to reach a zero row)."""

    def __init__(self, x):
        self.x = np.array(x, dtype=float)

    def normal(self, size):
        assert size == self.x.shape
        return self.x.copy()


def test_zero_row_becomes_plus_x():
    rng = _FixedNormal([[0.0, 0.5, -1.0], [-2.0, 1.0, 1.0]])
    dirs = C.sample_directions(rng, 2, [1.0, 0.0, 0.0])
    assert np.array_equal(dirs, [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])


def test_rod_orientation_small_cases():
    dirs = np.eye(3)
    assert np.array_equal(C.rod_orientation(dirs, [1.0, 2.0, 3.0]), np.diag([1, 2, 3]) / 6)
    s = math.sqrt(0.5)
    a2 = C.rod_orientation([[1.0, 0.0, 0.0], [s, s, 0.0]], [2.0, 2.0])
    expect = np.array([[0.75, 0.25, 0.0], [0.25, 0.25, 0.0], [0.0, 0.0, 0.0]])
    assert np.abs(a2 - expect).max() < 1e-15


# --------------------------------------------------------------------------------
# orientation values


@pytest.mark.parametrize(
    "value",
    ["isotropic", "planar", [1 / 3, 1 / 3, 1 / 3], (0.6, 0.3, 0.1), [1, 0, 0], [0.5, 0.5, 1e-10]],
)
def test_check_orientation_accepts(value):
    assert C.check_orientation(value) is None


@pytest.mark.parametrize(
    "value",
    [
        [0.7, 0.4, -0.1],
        [0.3, 0.3, 0.3],
        [0.5, 0.5],
        [0.25, 0.25, 0.25, 0.25],
        "Isotropic",
        "uniform",
        ["a", 0.5, 0.5],
        [True, False, False],
        [float("nan"), 0.5, 0.5],
        None,
        0.5,
        np.eye(3),
    ],
)
def test_check_orientation_refuses(value):
    message = C.check_orientation(value)
    assert message is not None and message.startswith('expected "isotropic", "planar"')
    assert "\n" not in message
    with pytest.raises(ValueError, match="network.orientation"):
        C.sample_directions(np.random.default_rng(0), 3, value)


def test_a_rounded_tensor_is_used_divided_by_its_trace():
    """A measured tensor rounded to a few decimals ([0.333, 0.333, 0.333], trace 0.999;
    here [0.52, 0.33, 0.13], trace 0.98) was refused as not of trace 1 (new-user trial);
    it is fitted as a/tr(a), said in a warning. A trace of 0.97 is still refused."""
    a = np.array([0.52, 0.33, 0.13])  # trace 0.98
    assert C.check_orientation(a) is None
    assert np.array_equal(C.fit_acg(a), C.fit_acg(a / a.sum()))
    note = C.trace_note(a.tolist())
    assert note.startswith("network.orientation: [0.52, 0.33, 0.13] has trace 0.98, not 1")
    used = [float(x) for x in note.split("[")[-1].rstrip("]").split(", ")]
    assert np.allclose(used, a / 0.98, rtol=1e-6) and abs(sum(used) - 1) < 1e-5
    assert C.trace_note([1 / 3, 1 / 3, 1 / 3]) is None
    assert C.trace_note("planar") is None and C.trace_note([0.9, 0.1, 0.1]) is None
    assert C.check_orientation([0.5, 0.3, 0.17]) is not None
    # at the bound itself: 0.34 x 3 is 1.0200000000000002 in floating point
    assert C.check_orientation([0.34, 0.34, 0.34]) is None
    assert C.check_orientation([0.49, 0.49, 0.0]) is None


# --------------------------------------------------------------------------------
# lengths


def test_fixed_lengths_draw_nothing():
    for dist, cv in (("fixed", 0.0), ("fixed", 0.4), ("weibull", 0.0), ("lognormal", 0.0)):
        rng = np.random.default_rng(9)
        before = rng.bit_generator.state
        lengths = C.sample_lengths(rng, 5, 12.5, dist, cv, minimum=2.0)
        assert rng.bit_generator.state == before
        assert np.array_equal(lengths, np.full(5, 12.5))


def test_weibull_shape_solve():
    # k = 1 is the exponential: cv = 1 exactly
    assert abs(C.weibull_shape(1.0) - 1.0) < 1e-9
    # k = 2: cv^2 = Gamma(2)/Gamma(3/2)^2 - 1 = 4/pi - 1
    assert C.weibull_cv(2.0) == pytest.approx(math.sqrt(4 / math.pi - 1), rel=1e-14)
    assert C.weibull_shape(math.sqrt(4 / math.pi - 1)) == pytest.approx(2.0, rel=1e-12)
    # large k: cv -> pi/(sqrt(6) k), where a plain difference of lgammas loses digits
    assert C.weibull_cv(1e8) * 1e8 == pytest.approx(math.pi / math.sqrt(6), rel=1e-7)
    for cv in (1e-6, 0.05, 0.5, 3.0):
        assert C.weibull_cv(C.weibull_shape(cv)) == pytest.approx(cv, rel=1e-12)


def _mean_and_cv_errors(moments, n):
    """Standard errors of the sample mean and cv from the raw moments E[l^r], r = 1..4
    (delta method on cv = sqrt(m2/m1^2 - 1))."""
    m1, m2, m3, m4 = moments
    cv = math.sqrt(m2 / m1**2 - 1)
    grad = np.array([-m2 / m1**3, 0.5 / m1**2]) / cv
    cov = np.array([[m2 - m1**2, m3 - m1 * m2], [m3 - m1 * m2, m4 - m2**2]]) / n
    return math.sqrt(cov[0, 0]), math.sqrt(grad @ cov @ grad)


@pytest.mark.parametrize("dist", ["weibull", "lognormal"])
@pytest.mark.parametrize("cv", [0.3, 1.0])
def test_mean_and_cv_of_the_draw(dist, cv):
    mean = 10.0
    lengths = C.sample_lengths(np.random.default_rng(21), N_LENGTHS, mean, dist, cv, minimum=1e-9)
    if dist == "weibull":
        k = C.weibull_shape(cv)
        scale = mean / math.gamma(1 + 1 / k)
        moments = [scale**r * math.gamma(1 + r / k) for r in (1, 2, 3, 4)]
    else:
        s2 = math.log1p(cv * cv)
        mu = math.log(mean) - s2 / 2
        moments = [math.exp(r * mu + r * r * s2 / 2) for r in (1, 2, 3, 4)]
        # the log of the draw is normal with sigma^2 = ln(1 + cv^2)
        logs = np.log(lengths)
        assert abs(logs.mean() - mu) < 4 * math.sqrt(s2 / N_LENGTHS)
        assert abs(logs.var() - s2) < 4 * s2 * math.sqrt(2 / N_LENGTHS)
    assert moments[0] == pytest.approx(mean, rel=1e-12)
    assert math.sqrt(moments[1] / moments[0] ** 2 - 1) == pytest.approx(cv, rel=1e-10)
    se_mean, se_cv = _mean_and_cv_errors(moments, N_LENGTHS)
    stats = C.length_stats(lengths)
    assert abs(stats["number_average"] - mean) < 4 * se_mean
    assert abs(stats["cv"] - cv) < 4 * se_cv


@pytest.mark.parametrize("dist", ["weibull", "lognormal"])
def test_short_lengths_are_drawn_again(dist):
    mean, cv, minimum = 10.0, 0.5, 6.0
    lengths = C.sample_lengths(np.random.default_rng(4), N_LENGTHS, mean, dist, cv, minimum=minimum)
    assert lengths.min() >= minimum
    # redrawing keeps the parameters of the untruncated distribution, so the draw is
    # that distribution conditioned on l >= minimum: it loses its short tail and its
    # mean rises above the requested one ...
    se = cv * mean / math.sqrt(N_LENGTHS)
    assert lengths.mean() > mean + 10 * se
    # ... to the conditional mean, estimated here from an untruncated draw
    free = C.sample_lengths(np.random.default_rng(5), 4 * N_LENGTHS, mean, dist, cv)
    kept = free[free >= minimum]
    se_both = math.sqrt(lengths.var() / lengths.size + kept.var() / kept.size)
    assert abs(lengths.mean() - kept.mean()) < 4 * se_both


def test_hopeless_minimum_is_refused():
    with pytest.raises(ValueError, match=r"^network.n_t_cv: more than 99.9% of the lengths"):
        C.sample_lengths(np.random.default_rng(0), 100, 10.0, "weibull", 0.1, minimum=20.0)
    with pytest.raises(ValueError, match=r"^network.n_t_file: more than 99.9%"):
        C.sample_lengths(np.random.default_rng(0), 10, 1.0, "file", file_lengths=[1, 2], minimum=5)


def test_length_stats_small_case():
    s = C.length_stats([1.0, 2.0, 3.0, 6.0])
    assert s["number_average"] == 3.0
    assert s["weight_average"] == 50.0 / 12.0
    # population variance ((-2)^2 + (-1)^2 + 0 + 3^2)/4 = 3.5
    assert s["cv"] == pytest.approx(math.sqrt(3.5) / 3.0, rel=1e-15)
    assert (s["min"], s["max"], s["count"]) == (1.0, 6.0, 4)


# --------------------------------------------------------------------------------
# the length file


def _within_binomial(sample, values, p):
    n = sample.size
    for v, pv in zip(values, p):
        freq = np.count_nonzero(sample == v) / n
        assert abs(freq - pv) <= 4 * math.sqrt(pv * (1 - pv) / n)


def test_one_length_per_line(tmp_path):
    path = tmp_path / "lengths.txt"
    path.write_text("# measured\n\n12.5\n8\n20.25\n8\n")
    values, counts = C.read_length_file(path)
    assert np.array_equal(values, [12.5, 8.0, 20.25, 8.0])
    assert np.array_equal(counts, [1.0, 1.0, 1.0, 1.0])
    rng = np.random.default_rng(6)
    sample = C.sample_lengths(rng, N_LENGTHS, 0.0, "file", file_lengths=values, minimum=1.0)
    assert set(np.unique(sample)) == {8.0, 12.5, 20.25}
    _within_binomial(sample, [8.0, 12.5, 20.25], [0.5, 0.25, 0.25])


def test_histogram_file(tmp_path):
    path = tmp_path / "hist.csv"
    path.write_text("length,count\n# bins\n5, 1\n10,3\n\n15,6\n40,0\n")
    values, counts = C.read_length_file(path)
    assert np.array_equal(values, [5.0, 10.0, 15.0, 40.0])
    assert np.array_equal(counts, [1.0, 3.0, 6.0, 0.0])
    rng = np.random.default_rng(8)
    sample = C.sample_lengths(rng, N_LENGTHS, 0.0, "file", file_lengths=(values, counts))
    assert not np.any(sample == 40.0)
    _within_binomial(sample, values[:3], counts[:3] / counts.sum())
    # a minimum above the shortest bin: it is drawn again, the others keep their ratios
    sample = C.sample_lengths(rng, N_LENGTHS, 0.0, "file", file_lengths=(values, counts), minimum=6)
    assert sample.min() == 10.0
    _within_binomial(sample, [10.0, 15.0], [1 / 3, 2 / 3])


@pytest.mark.parametrize(
    "text, line",
    [
        ("10\n12\nabc\n", 3),
        ("10\n-4\n", 2),
        ("# c\n0\n", 2),
        ("10,2\n12,-1\n", 2),
        ("10,0\n12,0\n", None),
        ("10\n12,3\n", 2),
        ("10,3\n\n12\n", 3),
        ("10,3,4\n", 1),
        ("10\nlength\n", 2),
        ("10,x\n", 1),
        ("10\nnan\n", 2),
        ("", None),
        ("# only comments\n\n", None),
        ("length,count\n", None),
    ],
)
def test_malformed_file(tmp_path, text, line):
    path = tmp_path / "lengths.csv"
    path.write_text(text)
    with pytest.raises(ValueError) as err:
        C.read_length_file(path)
    message = str(err.value)
    assert "lengths.csv" in message and "\n" not in message
    if line is not None:
        assert f"lengths.csv: line {line}:" in message
    else:
        assert "line" not in message


def test_missing_and_unreadable_file(tmp_path):
    with pytest.raises(ValueError, match=r"nowhere\.csv: cannot read"):
        C.read_length_file(tmp_path / "nowhere.csv")
    path = tmp_path / "binary.csv"
    path.write_bytes(b"10\n\xff\xfe\x00\x81\n")
    with pytest.raises(ValueError, match=r"binary\.csv: cannot read"):
        C.read_length_file(path)
