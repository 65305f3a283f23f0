"""FrameSeries: per-frame statistics, worst frames and per-point worst values, checked
against the same figures computed from the stacked frames directly."""

import csv
import io

import numpy as np
import pytest

import closest_surface as core


def frames_of(rng, signed, count=7, n=50):
    stacked = rng.normal(size=(count, n)) * np.arange(1, count + 1)[:, None] * 0.1
    if not signed:
        stacked = np.abs(stacked)
    stacked[2, 3] = np.inf  # nothing within reach at one frame
    return np.arange(10, 10 + 2 * count, 2), stacked


@pytest.mark.parametrize("signed", [False, True])
def test_worst_values_frames_and_table_follow_the_stacked_frames(signed):
    rng = np.random.default_rng(4)
    frames, stacked = frames_of(rng, signed)
    series = core.FrameSeries(signed=signed, keep=True)
    worse_masks = []
    for frame, distances in zip(frames, stacked):
        summary = core.distance_statistics(distances, max_distance=10.0)
        summary["largest"] = {"source": 'Cloth "A"', "index": int(np.argmax(np.where(np.isfinite(distances), abs(distances), -1))),
                              "position": [1.0, 2.0, 3.0], "distance": 0.5}
        worse_masks.append(series.add(frame, distances, dict(summary, update="refitted")))
    np.testing.assert_array_equal(series.distances, stacked)
    expected = stacked.min(axis=0) if signed else stacked.max(axis=0)
    np.testing.assert_array_equal(series.worst, expected)
    # argmin / argmax take the first of equal values, as the series does.
    first = stacked.argmin(axis=0) if signed else stacked.argmax(axis=0)
    np.testing.assert_array_equal(series.worst_frames, frames[first])
    # The last frame each point was reported worse at is its worst frame.
    last_worse = np.array(worse_masks)[::-1].argmax(axis=0)
    np.testing.assert_array_equal(frames[len(frames) - 1 - last_worse], frames[first])
    assert worse_masks[0].all() and all(mask.dtype == bool for mask in worse_masks)

    finite = np.where(np.isfinite(stacked), stacked, np.nan)
    magnitude = np.nanmax(np.abs(finite), axis=1)
    overview = series.overview(tolerance=0.2)
    assert overview["frame_count"] == len(frames) and (overview["first"], overview["last"]) == (frames[0], frames[-1])
    worst = int(np.argmax(magnitude))
    assert overview["worst_frame"] == frames[worst]
    row = finite[worst]
    assert overview["worst_distance"] == row[np.nanargmax(np.abs(row))]  # with its sign
    if signed:
        lowest = np.nanmin(finite, axis=1)
        assert overview["deepest_frame"] == frames[int(np.argmin(lowest))]
        assert overview["deepest_distance"] == lowest.min()
        assert overview["frames_inside"] == [int(f) for f, low in zip(frames, lowest) if low < -0.2]
    else:
        assert "frames_inside" not in overview and "deepest_frame" not in overview

    text = series.table(extra=("update",))
    header = text.splitlines()[0].split(",")
    places = ["largest", "smallest"] if signed else ["largest"]
    assert header == ["frame", "count", "beyond", "min", "max", "mean", "median", "rms", "std", "p95", "update"] + [
        f"{place}_{part}" for place in places for part in ("source", "index", "x", "y", "z", "distance")]
    assert all(len(next(csv.reader([line]))) == len(header) for line in text.splitlines()[1:])
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [int(r["frame"]) for r in rows] == list(frames)
    for row, distances in zip(rows, stacked):
        kept = distances[np.isfinite(distances)]
        assert float(row["max"]) == kept.max() and float(row["min"]) == kept.min()
        assert int(row["count"]) == len(kept) and int(row["beyond"]) == len(distances) - len(kept)
        assert row["update"] == "refitted" and row["largest_source"] == 'Cloth "A"'
        assert float(row["largest_y"]) == 2.0 and float(row["largest_distance"]) == 0.5
        assert int(row["largest_index"]) == int(np.argmax(np.where(np.isfinite(distances), abs(distances), -1)))
        if signed:
            assert row["smallest_source"] == ""  # no place given for it


def test_a_signed_series_that_never_goes_inside_has_no_deepest_frame():
    series = core.FrameSeries(signed=True)
    for frame in range(3):
        distances = np.full(4, 0.5 + frame)
        distances[0] = 0.0  # on the surface is not inside
        series.add(frame, distances, core.distance_statistics(distances))
    overview = series.overview(tolerance=0.0)
    assert overview["deepest_frame"] is None and overview["deepest_distance"] is None
    assert overview["frames_inside"] == []
    assert overview["worst_frame"] == 2 and overview["worst_distance"] == 2.5


def test_frames_inside_are_those_beyond_the_tolerance_strictly():
    series = core.FrameSeries(signed=True)
    for frame, low in enumerate([-0.3, -0.2, -0.1, 0.1, -0.25]):
        distances = np.array([low, 0.4])
        series.add(frame, distances, core.distance_statistics(distances))
    nothing = np.full(2, np.inf)
    series.add(5, nothing, core.distance_statistics(nothing))  # a frame with nothing within reach
    overview = series.overview(tolerance=0.2)
    assert overview["frames_inside"] == [0, 4]
    assert overview["deepest_frame"] == 0 and overview["deepest_distance"] == -0.3
    assert overview["worst_frame"] == 0 and overview["worst_distance"] == 0.4  # |0.4| beats |-0.3|, the first of equals


def test_ties_keep_the_earlier_frame_and_the_positive_extreme():
    for signed in (False, True):
        series = core.FrameSeries(signed=signed)
        for frame in (3, 4):
            distances = np.array([-0.5, 0.5]) if signed else np.array([0.5, 0.5])
            series.add(frame, distances, core.distance_statistics(distances))
        np.testing.assert_array_equal(series.worst_frames, [3, 3])
        assert series.overview()["worst_frame"] == 3 and series.overview()["worst_distance"] == 0.5
    deeper = core.FrameSeries(signed=True)
    deeper.add(1, [-0.9, 0.1], core.distance_statistics([-0.9, 0.1]))
    assert deeper.overview()["worst_distance"] == -0.9  # the larger magnitude, with its sign


def test_zero_distances_have_a_worst_frame_and_integer_input_stays_exact():
    series = core.FrameSeries()
    assert not series.signed and not series.keep  # the defaults
    series.add(1, [0, 0], core.distance_statistics([0.0, 0.0]))
    assert series.overview()["worst_frame"] == 1 and series.overview()["worst_distance"] == 0.0
    series.add(2, [1.5, 0.25], core.distance_statistics([1.5, 0.25]))
    np.testing.assert_array_equal(series.worst, [1.5, 0.25])
    np.testing.assert_array_equal(series.worst_frames, [2, 2])


def test_frames_with_nothing_found_have_no_worst_distance():
    series = core.FrameSeries()
    nothing = np.full(3, np.inf)
    series.add(1, nothing, core.distance_statistics(nothing))
    overview = series.overview()
    assert overview["worst_frame"] is None and overview["worst_distance"] is None
    assert np.isinf(series.worst).all()


def test_bad_input_is_refused():
    series = core.FrameSeries()
    with pytest.raises(ValueError, match="^no frame added yet$"):
        series.overview()
    with pytest.raises(ValueError, match="no frame"):
        series.worst
    with pytest.raises(ValueError, match="no frame"):
        series.worst_frames
    with pytest.raises(ValueError, match="keep=True"):
        series.distances
    with pytest.raises(ValueError, match="^distances contain NaN: pass inf for points with no result$"):
        series.add(0, [np.nan], {})
    with pytest.raises(ValueError, match="shape"):
        series.add(0, [[1.0]], {})
    with pytest.raises(ValueError, match="distance_statistics"):
        series.add(0, [1.0], {"count": 1})
    series.add(0, [1.0, 2.0], core.distance_statistics([1.0, 2.0]))
    with pytest.raises(ValueError, match="^frame 1 measured 1 points, the frames before 2: the same points must be "
                       "measured at every frame$"):
        series.add(1, [1.0], core.distance_statistics([1.0]))
    signed = core.FrameSeries(signed=True)
    signed.add(0, [1.0], core.distance_statistics([1.0]))
    for bad in (-1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="tolerance"):
            signed.overview(tolerance=bad)
