"""Every method on small fixed-seed sets, calibration outputs, and bad input."""

import json
import math

import numpy as np
import pytest

from irmap.classify import METHODS, Classifier
from irmap.classify.paper_b import RuleThresholds
from irmap.cli import main
from irmap.dataset import DatasetError, ScanSet, save
from irmap.evaluate import score
from irmap.references import ReferenceLibrary

# floors on 24 scans per protocol (seed 11); the floors are for 120/160 scans
FLOORS = {("paper-a", "ls-maxdip"): 0.93, ("paper-a", "ls-cog"): 0.89, ("paper-a", "matched"): 0.97,
          ("paper-a", "best"): 1.0, ("paper-b", "rules"): 0.913, ("paper-b", "best"): 1.0}


@pytest.mark.parametrize("protocol,method", list(FLOORS))
def test_accuracy_above_the_floor(protocol_sets, protocol, method):
    refs = protocol_sets["refs-single" if protocol == "paper-a" else "refs-dual"]
    tests = protocol_sets[protocol]
    report = score(Classifier(refs, method).classify(tests), tests)
    assert report["accuracy"] >= FLOORS[(protocol, method)]
    if method == "best":
        assert report["range_mae_cm"] <= 0.3 and report["azimuth_mae_deg"] <= 0.5


def test_detections_carry_a_posterior_and_a_covariance(protocol_sets):
    tests = protocol_sets["paper-b"]
    for method in METHODS:
        for d in Classifier(protocol_sets["refs-dual"], method).classify(tests.select(slice(0, 24, 5))):
            assert d.posterior.shape == (4,) and d.posterior.sum() == pytest.approx(1.0)
            assert 0.0 <= d.confidence <= 1.0
            assert np.all(np.linalg.eigvalsh(d.covariance) > 0)


def test_learned_thresholds_split_the_references(protocol_sets):
    lib = ReferenceLibrary(protocol_sets["refs-dual"])
    t = RuleThresholds.learned(lib)
    assert 1.0 < math.degrees(t.plane_max_separation_rad) < 8.5     # between planes and edges
    assert 0.1 < t.edge_min_ratio < 0.54                           # between cylinders and edges


def test_sorted_search_brackets_the_central_intensity(protocol_sets):
    lib = ReferenceLibrary(protocol_sets["refs-single"])
    r = lib["plane"]
    live = np.nonzero(~r.saturated)[0]
    j = live[3]
    mid = 0.5 * (r.central_v[j] + r.central_v[j + 1])
    lo, hi, t = lib.bracket("plane", mid)
    assert {lo, hi} == {j, j + 1} and t == pytest.approx(0.5)
    assert lib.range_from_central("plane", r.central_v[j]) == pytest.approx(r.range_m[j])
    # past the farthest reference the curve is extrapolated by one step at most
    assert r.range_m[-1] < lib.range_from_central("plane", 0.5 * r.central_v[-1]) <= r.range_m[-1] + 0.025 + 1e-9


def _set(angles, intensity, kinds):
    n = intensity.shape[0]
    return ScanSet(angles, intensity, np.array(kinds), np.full(n, 0.3), np.zeros(n),
                   sensor_names=("left", "right")[: intensity.shape[1]] if intensity.shape[1] == 2 else ("centre",),
                   separation_m=0.11 if intensity.shape[1] == 2 else 0.0)


def test_bad_input_is_refused_with_the_reason(protocol_sets):
    refs = protocol_sets["refs-dual"]
    lacking = refs.select(refs.truth_type != "edge")
    with pytest.raises(DatasetError, match="lacks type 'edge'"):
        Classifier(lacking, "best")
    clf = Classifier(refs, "rules", calibrated=False)
    single = protocol_sets["paper-a"]
    with pytest.raises(DatasetError, match="1-sensor scans, but the references have 2"):
        clf.classify(single)
    short = _set(np.radians(np.linspace(-5, 5, 8)), np.ones((1, 2, 8)), ["plane"])
    with pytest.raises(DatasetError, match="too short"):
        clf.classify(short)
    away = _set(np.radians(np.linspace(100, 170, 200)), np.ones((1, 2, 200)), ["plane"])
    with pytest.raises(DatasetError, match="does not match the references"):
        clf.classify(away)
    with pytest.raises(DatasetError, match="rules method needs two-sensor"):
        Classifier(protocol_sets["refs-single"], "rules")


def test_a_scan_that_does_not_cross_is_undecided(protocol_sets):
    lib = ReferenceLibrary(protocol_sets["refs-dual"])
    a = lib.angles_rad
    left = 4.0 * np.exp(-0.5 * ((a + 0.15) / 0.30) ** 2)       # broad and tall, peaks at -8.6 deg
    right = 1.0 * np.exp(-0.5 * ((a - 0.15) / 0.05) ** 2)      # narrow and low, peaks at +8.6 deg
    assert np.all(left > right)                                # so the two never cross
    clf = Classifier(lib, "rules", calibrated=False, thresholds=RuleThresholds(math.radians(1.0), 0.5))
    d = clf.classify_scan(a, np.stack([left, right]))
    assert d.type == "undecided" and d.confidence == 0.0 and math.isnan(d.range_m)


@pytest.mark.parametrize("method", METHODS)
def test_a_blank_scan_is_undecided(protocol_sets, method):
    lib = ReferenceLibrary(protocol_sets["refs-dual"])
    rng = np.random.default_rng(0)
    blank = np.clip(rng.normal(0.0, 0.01, (2, lib.angles_rad.size)), 0, None)
    d = Classifier(lib, method, calibrated=False).classify_scan(lib.angles_rad, blank)
    assert d.type == "undecided" and d.confidence == 0.0


def test_classify_cli_json_has_exactly_the_keys(tmp_path, protocol_sets, capsys):
    save(protocol_sets["refs-dual"], tmp_path / "refs.npz")
    save(protocol_sets["paper-b"].select(slice(0, 24, 6)), tmp_path / "tests.npz")
    assert main(["classify", str(tmp_path / "tests.npz"), "--refs", str(tmp_path / "refs.npz"),
                 "--method", "rules", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 4 and all(set(o) == {"type", "range_cm", "azimuth_deg", "confidence"} for o in out)
    assert main(["evaluate", "--protocol", "paper-b", "--method", "best", "--refs", str(tmp_path / "refs.npz"),
                 "--tests", str(tmp_path / "tests.npz"), "--json", "-q"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert {"accuracy", "confusion", "range_mae_cm", "azimuth_mae_deg", "n", "per_type"} <= set(rep)
    assert rep["n"] == 4 and set(rep["confusion"]) >= {"labels", "matrix"}
    code = main(["classify", str(tmp_path / "missing.npz"), "--refs", str(tmp_path / "refs.npz"), "--method", "best"])
    assert code == 2 and "missing" in capsys.readouterr().err


def test_the_template_fit_equals_the_squared_error_summed_directly():
    """best's fit expands sum w (o - a - t d)^2 into matrix products over sliding windows of
    the padded scan; summed directly, shift by shift and pair by pair, it is the same cost,
    blend and argmin, with masks that cut the window and a blend past the last reference."""
    from irmap.classify.best import _Shifts, _fit, _products

    rng = np.random.default_rng(5)
    s, p, k, g = 2, 61, 7, 9
    refs = rng.uniform(0.0, 3.0, (k, s, p))
    scan = rng.uniform(0.0, 3.0, (s, p))
    scattered = rng.uniform(size=(s, p)) > 0.3
    runs = np.zeros((s, p), dtype=bool)                 # a return: a run of each sensor's positions
    runs[0, 10:30], runs[1, 25:52] = True, True
    one_sensor = runs.copy()
    one_sensor[1] = False
    cases = [(mask, first_shift, pairs) for mask in (scattered, runs, one_sensor)
             for first_shift, pairs in ((-4, np.arange(0, 4)), (3, np.arange(2, 6)), (-20, np.arange(3, 6)))]
    for mask, first_shift, pairs in cases:
        shifts = _Shifts(scan, mask, reach=40)
        cost, j, t, gi = _fit(*shifts.window(first_shift, g), refs, pairs, _products(refs))
        want = np.empty((g, len(pairs)))
        blends = np.empty_like(want)
        for a in range(g):
            u = first_shift + a                                   # the scan read at index i + u
            src = np.arange(p) + u
            inside = (src >= 0) & (src < p)
            obs = np.zeros((s, p))
            wt = np.zeros((s, p))
            obs[:, inside] = scan[:, src[inside]]
            wt[:, inside] = mask[:, src[inside]]
            for b, jj in enumerate(pairs):
                d = refs[jj + 1] - refs[jj]
                e = obs - refs[jj]
                den = float(np.sum(wt * d * d))
                top = 2.0 if jj == k - 2 else 1.0
                tt = float(np.clip(np.sum(wt * e * d) / den, 0.0, top)) if den > 0 else 0.0
                want[a, b] = np.sum(wt * (e - tt * d) ** 2) * (s * p) / max(wt.sum(), 1.0)
                blends[a, b] = tt
        np.testing.assert_allclose(cost, want, rtol=1e-9, atol=1e-9)
        ga, jb = np.unravel_index(int(np.argmin(want)), want.shape)
        assert (gi, j) == (ga, jb) and t == pytest.approx(blends[ga, jb], abs=1e-9)
    # a shift that keeps less than half the mask in the window is not tried: an empty
    # overlap would otherwise cost nothing and win
    cost, *_ = _fit(*_Shifts(scan, scattered, reach=40).window(-45, g), refs, np.arange(0, 3), _products(refs))
    assert np.all(np.isinf(cost))
    cost, *_ = _fit(*_Shifts(scan, np.zeros_like(mask), reach=5).window(0, g), refs, np.arange(0, 3))
    assert np.all(np.isinf(cost))


def test_the_fit_covariance_predicts_the_spread_of_fits_to_noisy_scans(protocol_sets):
    """Scans made of a known blend of two plane references plus white noise: the spread of
    best's range over 300 noise draws is the fit's own covariance, sigma^2 (J^T J)^-1 (the
    least-squares estimate's, for a model that is exact), within 30 %; its azimuth's is
    conservative (measured: 2.7 times the spread's variance, which the whole-step shifts and
    their parabola explain), and at most 4 times."""
    from irmap.classify.best import TemplateFit
    from irmap.references import ReferenceLibrary

    lib = ReferenceLibrary(protocol_sets["refs-dual"])
    method = TemplateFit()
    r = lib["plane"]
    j = r.range_m.size // 2
    truth = 0.5 * (r.scans[j] + r.scans[j + 1])
    rng = np.random.default_rng(3)
    est, covs = [], []
    for _ in range(300):
        scan = truth + rng.normal(0.0, 0.01, truth.shape)
        prepared = method.prepare(lib.angles_rad, scan, lib.noise_v)
        details = {}
        _, ranges, azimuths, _ = method.fit(lib, lib.angles_rad, scan, types=("plane",), prepared=prepared,
                                            details=details)
        est.append((ranges[0], azimuths[0]))
        covs.append(method.covariance(lib, "plane", details[0], prepared))
    spread, predicted = np.cov(np.array(est).T), np.mean(covs, axis=0)
    assert np.mean(est, axis=0)[0] == pytest.approx(0.5 * (r.range_m[j] + r.range_m[j + 1]), abs=2e-4)
    assert 0.7 < predicted[0, 0] / spread[0, 0] < 1.3
    assert 1.0 < predicted[1, 1] / spread[1, 1] < 4.0


def test_the_shift_between_grid_points_is_the_parabolas_vertex_or_the_grid_point():
    """A parabola through three costs puts the shift at its vertex; beside a shift that was
    not tried (cost inf, too little overlap) it stays on the grid point instead of NaN."""
    from irmap.classify.best import _refine

    thetas = np.array([0.0, 0.1, 0.2, 0.3])
    assert _refine(thetas, (thetas - 0.13) ** 2, 1) == pytest.approx(0.13)
    assert _refine(thetas, np.array([np.inf, 1.0, 2.0, 3.0]), 1) == 0.1
    assert _refine(thetas, np.array([5.0, 1.0, np.inf, 3.0]), 1) == 0.1


def test_a_mask_too_small_to_tell_range_from_azimuth_has_no_fit_covariance(protocol_sets):
    """One position of one sensor gives the model's derivatives in range and azimuth one
    direction, and one a sensor no residual beyond the two parameters: either way the fit's
    covariance is None (the detector then uses the references')."""
    from irmap.classify.best import TemplateFit
    from irmap.references import ReferenceLibrary

    lib = ReferenceLibrary(protocol_sets["refs-dual"])
    method = TemplateFit()
    r = lib["plane"]
    scan = r.scans[r.range_m.size // 2]
    for sensors in (slice(0, 1), slice(None)):
        mask = np.zeros(scan.shape, dtype=bool)
        mask[sensors, scan.shape[1] // 2] = True
        prepared = method.prepare(lib.angles_rad, scan, lib.noise_v, mask=mask)
        details = {}
        method.fit(lib, lib.angles_rad, scan, mask=mask, types=("plane",), prepared=prepared, details=details)
        assert method.covariance(lib, "plane", details[0], prepared) is None


# -- best, batched and with a gain ---------------------------------------------------------
def test_the_gain_solvers_are_the_least_squares_optimum_summed_directly():
    """The closed forms of the batched fit against the squared error summed directly: one
    gain (with and without its prior, and fixed at 1), and a gain per side of the vertex."""
    from irmap.classify.batched import _solve, _solve_sides

    rng = np.random.default_rng(8)
    p, mid = 60, 25
    a, b = rng.uniform(1, 3, p), rng.uniform(1, 3, p)
    side = np.arange(p) < mid
    obs = np.where(side, 0.8, 1.15) * (a + 0.35 * (b - a)) + rng.normal(0, 0.02, p)

    def sums(w):
        return [np.array(v)[None, None, None] for v in (obs @ (w * a), obs @ (w * b), a @ (w * a), a @ (w * b),
                                                         b @ (w * b))]

    x0, x1, yaa, yab, ybb = sums(np.ones(p))
    oo = np.array(obs @ obs)[None, None, None]
    for lam in (0.0, 3.0, np.inf):
        sse, t, g = _solve(x0, x1, yaa, yab, ybb, oo, np.array(lam), False)
        m = a + t.item() * (b - a)
        assert sse.item() == pytest.approx(np.sum((obs - g.item() * m) ** 2) + (0 if np.isinf(lam) else lam)
                                           * (g.item() - 1) ** 2, rel=1e-9)
        # nothing nearby does better: the blend and the gain are the optimum
        grid = [(tt, gg) for tt in np.linspace(0, 1, 101) for gg in ([1.0] if np.isinf(lam) else np.linspace(0.8, 1.3, 101))]
        direct = min(np.sum((obs - gg * (a + tt * (b - a))) ** 2) + (0 if np.isinf(lam) else lam) * (gg - 1) ** 2
                     for tt, gg in grid)
        assert sse.item() <= direct + 1e-9
    left, right = sums(side.astype(float)), sums((~side).astype(float))
    yl, yr = np.stack(left[2:], axis=-1), np.stack(right[2:], axis=-1)
    _, t0, _ = _solve(x0, x1, yaa, yab, ybb, oo, np.array(1e-9), False)
    sse, t = _solve_sides(left[0], left[1], yl, right[0], right[1], yr, oo, np.array(1e-9), t0, False, rounds=6)
    m = a + t.item() * (b - a)
    gl = (obs[side] @ m[side]) / (m[side] @ m[side])
    gr = (obs[~side] @ m[~side]) / (m[~side] @ m[~side])
    assert sse.item() == pytest.approx(np.sum((obs - np.where(side, gl, gr) * m) ** 2), rel=1e-6)
    assert t.item() == pytest.approx(0.35, abs=0.02) and gl == pytest.approx(0.8, abs=0.01)


def test_best_finds_a_brighter_target_at_its_range_and_azimuth(protocol_sets):
    """A scan that is a blend of two edge references, 6 % brighter, turned by 13 grid steps:
    best reads its range from the shape (to a millimetre) and its azimuth to a hundredth of
    a degree; with the gain fixed at the references' the range is off by centimetres."""
    from irmap.classify.batched import BatchSettings, fit_many
    from irmap.references import ReferenceLibrary

    lib = ReferenceLibrary(protocol_sets["refs-dual"])
    r = lib["edge"]
    j = r.range_m.size // 2
    blend = 0.6 * r.scans[j] + 0.4 * r.scans[j + 1]
    scan = np.zeros_like(blend)
    scan[:, 13:] = 1.06 * blend[:, :-13]
    step = float(np.median(np.diff(lib.angles_rad)))
    cost, ranges, azimuths, saturated = fit_many(lib, lib.angles_rad, scan[None], BatchSettings())
    assert int(np.argmin(cost[0])) == 2 and not saturated[0]
    assert ranges[0, 2] == pytest.approx(r.range_m[j] + 0.4 * (r.range_m[j + 1] - r.range_m[j]), abs=1e-3)
    assert math.degrees(azimuths[0, 2]) == pytest.approx(math.degrees(13 * step), abs=0.01)
    _, fixed, _, _ = fit_many(lib, lib.angles_rad, scan[None], BatchSettings(gain_sigma=None))
    assert abs(fixed[0, 2] - ranges[0, 2]) > 0.005


def test_best_one_scan_at_a_time_is_best_batched(protocol_sets):
    clf = Classifier(protocol_sets["refs-dual"], "best", calibrated=False)
    tests = protocol_sets["paper-b"].select(slice(0, 24, 3))
    lib = clf.library.on_grid(tests.scan_angle_rad)
    many = clf.method.estimate_many(lib, tests.scan_angle_rad, tests.intensity_v)
    for scan, e in zip(tests.intensity_v, many):
        one = clf.method.estimate(lib, tests.scan_angle_rad, scan)
        assert one.type == e.type and one.range_m == pytest.approx(e.range_m) and one.azimuth_rad == pytest.approx(e.azimuth_rad)


@pytest.mark.parametrize("protocol", ["paper-a-hard", "paper-b-hard"])
def test_best_on_a_hard_protocol_is_right_and_never_below_the_matched_filter(protocol_sets, small_lab, protocol):
    import dataclasses

    from irmap.protocol import Lab

    lab = Lab(small_lab.sensor, small_lab.targets, dataclasses.replace(small_lab.protocol, a_per_type=5, b_per_type=5))
    tests = lab.test_set(protocol, seed=11)
    refs = protocol_sets["refs-single" if protocol == "paper-a-hard" else "refs-dual"]
    best = score(Classifier(refs, "best").classify(tests), tests)
    matched = score(Classifier(refs, "matched").classify(tests), tests)
    assert best["accuracy"] == 1.0 and matched["accuracy"] <= best["accuracy"]
    assert best["range_mae_cm"] < matched["range_mae_cm"] and best["range_mae_cm"] < 2.0
    assert best["azimuth_mae_deg"] < 1.5


def test_two_humps_are_told_from_one_with_noise_and_a_plateau():
    from irmap.classify.batched import double_humped

    x = np.linspace(-60, 60, 200)
    rng = np.random.default_rng(2)
    two = 5 * np.exp(-0.5 * ((x + 40) / 4) ** 2) + 3 * np.exp(-0.5 * ((x - 42) / 4) ** 2) + 0.5
    one = 6 * np.exp(-0.5 * (x / 5) ** 2)
    plateau = np.minimum(12 * np.exp(-0.5 * (x / 8) ** 2), 10.7)
    shallow = 5 * np.exp(-0.5 * ((x + 4.5) / 4) ** 2) + 5 * np.exp(-0.5 * ((x - 4.5) / 4) ** 2)   # a 4 % dip
    rows = np.stack([two, one, plateau, shallow]) + rng.normal(0, 0.01, (4, x.size))
    assert double_humped(rows, 0.01).tolist() == [True, False, False, False]
    deeper = 5 * np.exp(-0.5 * ((x + 5) / 4) ** 2) + 5 * np.exp(-0.5 * ((x - 5) / 4) ** 2)    # a 13 % dip
    assert double_humped(deeper[None], 0.01).tolist() == [True]
    # a second hump of 1 V: a hump beside a noise of 0.01 V, not beside one of 0.5 V (8 sigmas)
    small = 5 * np.exp(-0.5 * ((x + 40) / 4) ** 2) + 1 * np.exp(-0.5 * ((x - 42) / 4) ** 2)
    assert double_humped(small[None], 0.01).tolist() == [True]
    assert double_humped(small[None], 0.5).tolist() == [False]
