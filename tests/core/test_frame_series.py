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
    assert worse_masks[0].all()

    finite = np.where(np.isfinite(stacked), stacked, np.nan)
    magnitude = np.nanmax(np.abs(finite), axis=1)
    overview = series.overview(tolerance=0.2)
    assert overview["frame_count"] == len(frames) and (overview["first"], overview["last"]) == (frames[0], frames[-1])
    worst = int(np.argmax(magnitude))
    assert overview["worst_frame"] == frames[worst]
    assert abs(overview["worst_distance"]) == magnitude[worst]
    if signed:
        lowest = np.nanmin(finite, axis=1)
        assert overview["deepest_frame"] == frames[int(np.argmin(lowest))]
        assert overview["deepest_distance"] == lowest.min()
        assert overview["frames_inside"] == [int(f) for f, low in zip(frames, lowest) if low < -0.2]
    else:
        assert "frames_inside" not in overview and "deepest_frame" not in overview

    rows = list(csv.DictReader(io.StringIO(series.table(extra=("update",)))))
    assert [int(r["frame"]) for r in rows] == list(frames)
    for row, distances in zip(rows, stacked):
        kept = distances[np.isfinite(distances)]
        assert float(row["max"]) == kept.max() and float(row["min"]) == kept.min()
        assert int(row["count"]) == len(kept) and int(row["beyond"]) == len(distances) - len(kept)
        assert row["update"] == "refitted" and row["largest_source"] == 'Cloth "A"'
        assert float(row["largest_y"]) == 2.0
        if signed:
            assert row["smallest_source"] == ""  # no place given for it


def test_a_signed_series_that_never_goes_inside_has_no_deepest_frame():
    series = core.FrameSeries(signed=True)
    for frame in range(3):
        distances = np.full(4, 0.5 + frame)
        series.add(frame, distances, core.distance_statistics(distances))
    overview = series.overview(tolerance=0.0)
    assert overview["deepest_frame"] is None and overview["frames_inside"] == []
    assert overview["worst_frame"] == 2 and overview["worst_distance"] == 2.5


def test_frames_with_nothing_found_have_no_worst_distance():
    series = core.FrameSeries()
    nothing = np.full(3, np.inf)
    series.add(1, nothing, core.distance_statistics(nothing))
    overview = series.overview()
    assert overview["worst_frame"] is None and overview["worst_distance"] is None
    assert np.isinf(series.worst).all()


def test_bad_input_is_refused():
    series = core.FrameSeries()
    with pytest.raises(ValueError, match="no frame"):
        series.overview()
    with pytest.raises(ValueError, match="no frame"):
        series.worst
    with pytest.raises(ValueError, match="no frame"):
        series.worst_frames
    with pytest.raises(ValueError, match="keep=True"):
        series.distances
    with pytest.raises(ValueError, match="NaN"):
        series.add(0, [np.nan], {})
    with pytest.raises(ValueError, match="shape"):
        series.add(0, [[1.0]], {})
    with pytest.raises(ValueError, match="distance_statistics"):
        series.add(0, [1.0], {"count": 1})
    series.add(0, [1.0, 2.0], core.distance_statistics([1.0, 2.0]))
    with pytest.raises(ValueError, match="same points"):
        series.add(1, [1.0], core.distance_statistics([1.0]))
    signed = core.FrameSeries(signed=True)
    signed.add(0, [1.0], core.distance_statistics([1.0]))
    for bad in (-1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="tolerance"):
            signed.overview(tolerance=bad)
