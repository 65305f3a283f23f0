"""distance_statistics against figures computed here, point by point, in plain Python."""

import math

import numpy as np
import pytest

import closest_surface as core


def by_hand(distances, max_distance=None, bands=()):
    """The summary, with the rules written out: points past max_distance (by magnitude)
    or not found (inf) are beyond; the rest are summarised; bands count every point."""
    values = [float(d) for d in distances]
    kept = [d for d in values if math.isfinite(d) and (max_distance is None or abs(d) <= max_distance)]
    summary = {"count": len(kept), "beyond": len(values) - len(kept)}
    if bands:
        summary["bands"] = [{"tolerance": b, "count": sum(abs(d) <= b for d in values),
                             "fraction": sum(abs(d) <= b for d in values) / max(len(values), 1)} for b in bands]
    if not kept:
        return {**summary, **dict.fromkeys(("min", "max", "mean", "median", "rms", "std", "p95"))}
    ordered, n = sorted(kept), len(kept)
    mean = sum(kept) / n
    median = ordered[n // 2] if n % 2 else (ordered[n // 2 - 1] + ordered[n // 2]) / 2
    rank = 0.95 * (n - 1)  # the 95th percentile, linear between the ranks around it
    low = int(math.floor(rank))
    p95 = ordered[low] + (ordered[min(low + 1, n - 1)] - ordered[low]) * (rank - low)
    return {**summary, "min": ordered[0], "max": ordered[-1], "mean": mean, "median": median,
            "rms": math.sqrt(sum(d * d for d in kept) / n),
            "std": math.sqrt(sum((d - mean) ** 2 for d in kept) / n), "p95": p95}


def assert_same(found, expected):
    assert set(found) == set(expected)
    for key, value in expected.items():
        if key == "bands":
            assert [b["tolerance"] for b in found[key]] == [b["tolerance"] for b in value]
            assert [b["count"] for b in found[key]] == [b["count"] for b in value]
            np.testing.assert_allclose([b["fraction"] for b in found[key]], [b["fraction"] for b in value], rtol=1e-15)
        elif value is None or isinstance(value, int):
            assert found[key] == value, key
        else:
            assert found[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key


CASES = {
    "unsigned": (np.random.default_rng(1).exponential(size=101), None, (0.5, 1.0)),
    "even count": (np.random.default_rng(2).exponential(size=40), None, ()),
    "signed, limited": (np.random.default_rng(3).normal(size=200), 1.5, (0.0, 0.25, 2.0)),
    "at the limit and tolerance": (np.array([0.0, 0.5, -0.5, 1.0, 1.0, 2.0]), 1.0, (0.5, 1.0)),
    "not found": (np.array([0.2, np.inf, 0.7, np.inf, 0.1]), None, (0.2,)),
    "nothing kept": (np.array([np.inf, np.inf]), None, (1.0,)),
    "all beyond": (np.array([3.0, -4.0]), 1.0, ()),
    "one point": (np.array([0.3]), None, ()),
    "none": (np.array([]), None, (1.0,)),
}


@pytest.mark.parametrize("case", CASES)
def test_statistics_are_the_rules_by_hand(case):
    distances, max_distance, bands = CASES[case]
    found = core.distance_statistics(distances, max_distance, bands)
    assert_same(found, by_hand(distances, max_distance, bands))
    assert all(type(found[k]) is float for k in ("min", "max", "mean") if found[k] is not None)
    assert type(found["count"]) is int and type(found["beyond"]) is int


def test_float32_and_nested_input_are_read_as_float64():
    distances = np.random.default_rng(4).exponential(size=(10, 3)).astype(np.float32)
    assert_same(core.distance_statistics(distances), by_hand(distances.astype(np.float64).ravel()))


@pytest.mark.parametrize("bands, message", [((-0.1,), "bands must be finite tolerances >= 0"),
                                            ((np.inf,), "bands must be finite tolerances >= 0"),
                                            ((np.nan,), "bands must be finite tolerances >= 0")])
def test_bad_bands_are_refused(bands, message):
    with pytest.raises(ValueError, match=message):
        core.distance_statistics([0.1, 0.2], bands=bands)


def test_nan_is_refused_with_the_fix():
    with pytest.raises(ValueError, match="^distances contain NaN: pass inf for points with no result$"):
        core.distance_statistics([0.1, np.nan])


def test_worst_spots_break_ties_by_lower_index_and_never_take_a_point_twice():
    # Four equal deviations far apart, then smaller ones: with radius 0 every point is a
    # place of its own; the equal ones come by index, a spot is never repeated.
    points = np.arange(30, dtype=np.float64).reshape(10, 3) * 10.0
    distances = np.array([0.1, 2.0, -2.0, 0.3, 2.0, np.inf, 2.0, -0.2, np.nan, 0.05])
    spots = core.worst_spots(points, distances, 10, 0.0)
    assert spots.tolist() == [1, 2, 4, 6, 3, 7, 0, 9]  # no inf, no NaN
    assert spots.dtype == np.int64


@pytest.mark.parametrize("count, radius, message", [
    (True, 1.0, "count must be a whole number"), (2.5, 1.0, "count must be a whole number"),
    (-1, 1.0, "count must be a whole number"), (2, np.inf, "radius must be a finite number"),
    (2, -0.1, "radius must be a finite number"), (2, np.nan, "radius must be a finite number")])
def test_worst_spots_refuse_bad_counts_and_radii(count, radius, message):
    with pytest.raises(ValueError, match=message):
        core.worst_spots(np.zeros((3, 3)), np.ones(3), count, radius)


@pytest.mark.parametrize("count, distances", [(0, [1.0, 2.0]), (3, [np.inf, np.inf])])
def test_no_worst_spot_is_an_empty_index_array(count, distances):
    spots = core.worst_spots(np.zeros((2, 3)), distances, count, 1.0)
    assert spots.shape == (0,) and spots.dtype == np.int64
