"""The CSV tables and histograms of measured distances, read back with Python's csv module
and checked against values written out by hand."""

import csv
import io

import numpy as np
import pytest

from closest_surface.measures.tables import csv_table, histogram, statistics_table


def read(text):
    return list(csv.reader(io.StringIO(text)))


def test_histogram_counts_finite_values_with_those_outside_clamped_into_the_end_bins():
    values = [-5.0, 0.0, 0.24, 0.25, 0.5, 0.99, 1.0, 7.0, np.nan, np.inf, -np.inf]
    counts, edges = histogram(values, 0.0, 1.0, bins=4)
    # Bins [0, .25) [.25, .5) [.5, .75) [.75, 1]: -5 clamps to 0 and 7 to 1; nan and inf are left out.
    assert counts.tolist() == [3, 1, 1, 3]
    assert edges.tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]
    counts, edges = histogram(np.array([0.33]), 0.0, 1.0)
    assert len(counts) == 20 and len(edges) == 21 and counts.sum() == 1 and counts[6] == 1


def test_csv_table_rows_read_back_exactly():
    rng = np.random.default_rng(4)
    positions, closest = rng.normal(size=(2, 5, 3)) * 1e3
    distances = rng.random(5) / 3
    indices, items = np.array([0, 3, 4, 9, 12]), np.array([7, 0, 7, 2, 1])
    rows = read(csv_table(indices, positions, closest, distances, items))
    assert rows[0] == ["index", "x", "y", "z", "closest_x", "closest_y", "closest_z", "distance", "triangle"]
    assert len(rows) == 6
    for row, i, p, c, d, t in zip(rows[1:], indices, positions, closest, distances, items):
        assert row[0] == str(i) and row[8] == str(t)
        # 17 significant digits: every float reads back to the same double.
        assert [float(v) for v in row[1:8]] == [*p, *c, d]


def test_csv_table_extra_columns_offsets_and_quoted_target_names():
    positions = np.array([[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]])
    closest = np.array([[1.0, 2.0, 2.5], [0.1, 0.2, 0.7]])
    offsets = closest - positions
    names = ['Plain', 'With "quotes", and a comma']
    text = csv_table([5, 6], positions, closest, [0.5, 0.4], [10, 11], item_name="vertex",
                     columns=[("part", np.array([2, 3])), ("group", np.array([-1, 0]))], offsets=offsets, targets=names)
    rows = read(text)
    assert rows[0] == ["index", "x", "y", "z", "closest_x", "closest_y", "closest_z", "distance", "vertex",
                       "part", "group", "dx", "dy", "dz", "target"]
    assert rows[1][:2] == ["5", "1"] and rows[1][8:11] == ["10", "2", "-1"] and rows[2][8:11] == ["11", "3", "0"]
    assert [float(v) for v in rows[2][11:14]] == offsets[1].tolist()
    assert [row[14] for row in rows[1:]] == names and [row[0] for row in rows] == ["index", "5", "6"]
    assert '"With ""quotes"", and a comma"' in text


def test_csv_table_writes_floats_as_c_printf_g_with_17_digits():
    # The text itself, as spreadsheets and scripts see it: lower-case exponents, no padding.
    text = csv_table([0], [[0.1, 1e-20, -2.5]], [[1e300, 0.0, 3.0]], [0.1], [4], offsets=[[1e-20, -0.5, 2.0]])
    assert text.splitlines()[1] == ("0,0.10000000000000001,9.9999999999999995e-21,-2.5,1.0000000000000001e+300,"
                                    "0,3,0.10000000000000001,4,9.9999999999999995e-21,-0.5,2")


def test_csv_table_without_rows_is_the_header():
    empty = np.zeros((0, 3))
    assert read(csv_table(np.zeros(0, int), empty, empty, np.zeros(0), np.zeros(0, int))) == [
        ["index", "x", "y", "z", "closest_x", "closest_y", "closest_z", "distance", "triangle"]]


def test_statistics_table_one_row_per_source_with_empty_cells_for_none():
    first = {"count": 3, "beyond": 0, "min": 0.1, "max": 1 / 3, "mean": 0.2, "median": 0.2, "rms": 0.25,
             "std": 0.05, "p95": 0.3, "bands": [{"tolerance": 0.001, "fraction": 0.5},
                                                 {"tolerance": 0.1, "fraction": 2 / 3}]}
    second = {"count": 0, "beyond": 4, "min": None, "max": None, "mean": None, "median": None, "rms": None,
              "std": None, "p95": None, "bands": [{"tolerance": 0.001, "fraction": None},
                                                   {"tolerance": 0.1, "fraction": None}]}
    rows = read(statistics_table(["Cube", 'A "quoted", name'], [first, second]))
    assert rows[0] == ["source", "count", "beyond", "min", "max", "mean", "median", "rms", "std", "p95",
                       "within_0.001", "within_0.10000000000000001"]
    assert rows[1][:4] == ["Cube", "3", "0", "0.10000000000000001"]
    assert [float(v) for v in rows[1][3:]] == [0.1, 1 / 3, 0.2, 0.2, 0.25, 0.05, 0.3, 0.5, 2 / 3]
    assert rows[2] == ['A "quoted", name', "0", "4"] + [""] * 9
    # One source; and summaries without bands (no tolerances asked for) have no band columns.
    assert read(statistics_table(["Cube"], [first]))[1] == rows[1]
    plain = {key: value for key, value in first.items() if key != "bands"}
    assert read(statistics_table(["Cube", "Cube"], [plain, plain])) == [rows[0][:10], rows[1][:10], rows[1][:10]]
    assert statistics_table(["Big"], [dict(plain, count=10 ** 16 + 1)]).splitlines()[1].startswith(
        '"Big",10000000000000001,0,')
    assert read(statistics_table([], [])) == [["source", "count", "beyond", "min", "max", "mean", "median",
                                                "rms", "std", "p95"]]


@pytest.mark.parametrize("bins", [1, 3, 50])
def test_histogram_edges_span_the_range_evenly(bins):
    counts, edges = histogram(np.linspace(-1, 3, 101), -1.0, 3.0, bins=bins)
    assert counts.sum() == 101
    assert np.allclose(np.diff(edges), 4 / bins, rtol=0, atol=1e-15) and edges[0] == -1 and edges[-1] == 3
