"""Segmentation of a wide scan on synthetic scans: Gaussian humps of known centres on a
circular 1200-position grid (0.3 deg steps), the right sensor lagging the left one."""

import math

import numpy as np
import pytest

from irmap.segmentation import humps, returns

P = 1200
STEP_RAD = math.radians(0.3)
FLOOR_V = 0.05
PROMINENCE_V = 0.1
MAX_PARALLAX_RAD = math.radians(5.1)          # 17 positions
SIGMA = 8.0                                   # positions


def gaussian(centre, height_v, sigma=SIGMA, p=P):
    """A hump on the circular grid: the distance to ``centre`` is taken round the circle."""
    i = np.arange(p)
    d = (i - centre + p / 2) % p - p / 2
    return height_v * np.exp(-0.5 * (d / sigma) ** 2)


def pair_scan(targets, lag=10):
    """(2, P): each target (centre, height) seen by the left sensor lag/2 positions early and
    by the right one lag/2 late."""
    left = sum((gaussian(c - lag / 2, h) for c, h in targets), np.zeros(P))
    right = sum((gaussian(c + lag / 2, h) for c, h in targets), np.zeros(P))
    return np.stack([left, right])


def circular_gap(a, b, p=P):
    return abs((a - b + p // 2) % p - p // 2)


def find(scan, circular=True):
    return returns(scan, STEP_RAD, FLOOR_V, PROMINENCE_V, MAX_PARALLAX_RAD, circular)


def test_a_flat_scan_has_no_returns():
    assert find(np.zeros((2, P))) == []
    assert find(np.full((2, P), 0.01)) == []               # below the floor
    assert humps(np.zeros(P), FLOOR_V, PROMINENCE_V, circular=False) == []


@pytest.mark.parametrize("lag", [0, 6, 10, 16])
def test_one_return_per_target_centred_on_it(lag):
    targets = [(150, 2.0), (420, 0.8), (700, 3.5), (1010, 1.2)]
    rets = find(pair_scan(targets, lag))
    assert [r.centre for r in rets] == pytest.approx([c for c, _ in targets], abs=1)
    for r, (c, h) in zip(rets, targets):
        left, right = r.humps
        assert left.peak == pytest.approx(c - lag / 2, abs=1)
        assert right.peak == pytest.approx(c + lag / 2, abs=1)
        assert left.height_v == pytest.approx(h, rel=0.01) and right.height_v == pytest.approx(h, rel=0.01)
        # each sensor's mask covers its own hump, and nothing of the other targets
        assert r.mask.shape == (2, P)
        assert r.mask[0, left.peak] and r.mask[1, right.peak]
        for other, _ in targets:
            if other != c:
                assert not r.mask[:, int(other)].any()


def test_left_and_right_humps_of_neighbouring_targets_pair_correctly():
    """Targets 40 positions apart with a lag of 12: the left sensor's second hump is nearer
    the right sensor's first than its own partner is, but lags the wrong way."""
    targets = [(300, 1.5), (340, 1.5)]
    rets = find(pair_scan(targets, lag=12))
    assert len(rets) == 2
    for r, (c, _) in zip(rets, targets):
        assert (r.humps[0].peak, r.humps[1].peak) == (c - 6, c + 6)
        assert r.centre == c


def paired(rets):
    return [r for r in rets if len(r.humps) == 2 and all(h is not None for h in r.humps)]


def test_humps_of_very_different_heights_are_not_paired():
    """Heights more than a factor of 3 apart are not one target: no pair forms."""
    scan = np.stack([gaussian(500, 3.0), gaussian(508, 0.5)])
    assert paired(find(scan)) == []
    assert paired(find(np.stack([gaussian(500, 2.9), gaussian(508, 1.0)])))       # within 3: paired


def test_a_right_hump_far_beyond_the_parallax_is_not_paired():
    scan = np.stack([gaussian(500, 1.0), gaussian(560, 1.0)])      # 60 positions: 18 deg
    assert paired(find(scan)) == []
    assert paired(find(np.stack([gaussian(500, 1.0), gaussian(517, 1.0)])))      # 17: the parallax


def test_a_right_hump_before_the_left_one_is_not_paired():
    """The right sensor sees a target after the left one (up to 3 deg of slack): a right hump
    12 deg early is another target."""
    assert paired(find(np.stack([gaussian(540, 1.0), gaussian(500, 1.0)]))) == []


def test_a_target_seen_by_one_sensor_of_a_pair_is_left_out():
    """Without the other sensor's hump there is no parallax to judge it by (Return's docstring)."""
    scan = np.stack([gaussian(500, 1.0), np.zeros(P)])
    assert find(scan) == []


def test_a_single_sensor_gives_one_return_per_hump():
    v = (gaussian(100, 1.0) + gaussian(600, 2.0))[None, :]
    rets = find(v)
    assert [r.centre for r in rets] == [100, 600]
    assert all(len(r.humps) == 1 and r.mask.shape == (1, P) for r in rets)


@pytest.mark.parametrize("centre", [0, 1199, 3, 1196])
def test_a_return_straddling_the_start_of_a_full_turn_is_one_return(centre):
    rets = find(pair_scan([(centre, 2.0), (600, 1.0)], lag=12))
    assert len(rets) == 2
    r = min(rets, key=lambda r: circular_gap(r.centre, centre))
    assert circular_gap(r.centre, centre) <= 1
    for row, h in enumerate(r.humps):
        # the hump owns positions on both sides of index 0, contiguous round the circle
        assert h.lo > h.hi                                  # lo..hi wraps
        assert r.mask[row, 0] and r.mask[row, P - 1]
        assert r.mask[row].sum() == (h.hi + P - h.lo) % P + 1
        assert not h.lo_valley and not h.hi_valley


def test_without_wrap_around_a_hump_cut_by_the_scan_end_stays_inside_it():
    scan = pair_scan([(4, 2.0)], lag=12)
    rets = find(scan, circular=False)
    assert len(rets) == 1
    for row, h in enumerate(rets[0].humps):
        assert 0 <= h.lo <= h.peak <= h.hi < P
        assert not rets[0].mask[row, P - 1]


def test_touching_humps_share_a_valley_above_the_floor():
    """Two humps 30 positions apart (sigma 8): the reading between them never falls to the
    floor, so the first hump's high end and the second's low end are the shared valley."""
    v = gaussian(400, 1.0) + gaussian(430, 1.0)
    assert v[400:431].min() > FLOOR_V
    a, b = humps(v, FLOOR_V, PROMINENCE_V, circular=True)
    assert (a.peak, b.peak) == (400, 430)
    assert a.hi_valley and b.lo_valley
    assert not a.lo_valley and not b.hi_valley
    assert a.hi == b.lo == pytest.approx(415, abs=1)       # the minimum between equal humps
    # and through returns(), both sensors of the pair agree
    r1, r2 = find(pair_scan([(400, 1.0), (430, 1.0)], lag=8))
    assert all(h.hi_valley for h in r1.humps) and all(h.lo_valley for h in r2.humps)


def test_humps_separated_by_the_floor_do_not_touch():
    v = gaussian(400, 1.0) + gaussian(480, 1.0)
    assert v[440] < FLOOR_V
    a, b = humps(v, FLOOR_V, PROMINENCE_V, circular=True)
    assert not (a.lo_valley or a.hi_valley or b.lo_valley or b.hi_valley)
    assert a.hi < 440 < b.lo
    # the ends are the last positions above the floor
    assert v[a.hi] >= FLOOR_V - 0.01 and v[a.hi + 1] < FLOOR_V + 0.01


def test_touching_humps_across_the_wrap():
    v = gaussian(1190, 1.0) + gaussian(20, 1.0)           # 30 positions apart round index 0
    a, b = sorted(humps(v, FLOOR_V, PROMINENCE_V, circular=True), key=lambda h: h.peak)
    # a is the hump at 20 (its low end is the valley near 1205 % 1200 = 5), b the one at 1190
    assert (a.peak, b.peak) == (20, 1190)
    assert a.lo_valley and b.hi_valley and not a.hi_valley and not b.lo_valley
    assert a.lo == b.hi == pytest.approx(5, abs=1)


def test_one_hump_above_the_floor_all_round_is_its_own_neighbour():
    """A full turn that never drops to the floor (a robot in a small painted ring) holds one
    hump; walked round the circle each way it meets its own peak: a valley on both sides at
    the turn's lowest reading."""
    v = 0.5 + gaussian(300, 1.0, sigma=40)
    v[999:1002] = 0.48, 0.40, 0.46                   # the lowest point, after smoothing too
    (h,) = humps(v, FLOOR_V, PROMINENCE_V, circular=True)
    assert h.peak == 300
    assert (h.lo, h.hi, h.lo_valley, h.hi_valley) == (1000, 1000, True, True)
