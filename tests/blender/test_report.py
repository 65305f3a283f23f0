"""The command line's --report: a self-contained HTML page, rendered by headless Chromium
(Debian's chromium package) to check that it shows its pictures."""

import html
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from scenes import add_source, add_target, addon, expected_snap, select_only, world_positions


@pytest.fixture
def report(bpy, scene, tmp_path):
    add_target(bpy)
    source = add_source(bpy)
    select_only(bpy, source)
    page, summary = tmp_path / "report.html", tmp_path / "report.json"
    status = addon().ui.command_line.run(["measure", "--source", "Source", "--target", "Target", "--worst", "3",
                                          "--bands", "0.5", "--fail-above", "1.0", "--report", str(page),
                                          "--json", str(summary)])
    return status, page.read_text(), json.loads(summary.read_text()), source


def test_the_page_holds_everything_and_needs_nothing_else(bpy, report):
    status, page, record, source = report
    assert status == 3  # the check failed, after every report was written
    assert "FAILED: check failed" in page
    assert len(re.findall(r'src="data:image/png;base64,', page)) == 4  # three views and the legend
    assert not re.search(r'(src|href)="(?!data:)', page)  # no file, no network
    statistics = record["statistics"]
    _, distances = expected_snap(bpy, world_positions(source), [bpy.data.objects["Target"]])
    assert statistics["count"] == len(distances) and statistics["max"] == pytest.approx(distances.max(), rel=1e-6)
    table = re.search(r'<table id="spots">(.*?)</table>', page, re.S).group(1)
    rows = re.findall(r"<tr><td>(\d+)</td><td>(.*?)</td><td>(\d+)</td>", table)
    assert [(int(n), html.unescape(name), int(index)) for n, name, index in rows] == [
        (n, s["source"], s["index"]) for n, s in enumerate(statistics["worst"], 1)]
    worst = np.argsort(-distances)[0]
    assert int(rows[0][2]) == worst  # the first spot is the largest deviation
    assert "within 0.5 m" in page


def test_chromium_renders_the_page_with_its_pictures(report, tmp_path):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (make test installs it as root)")
    _, page, _, _ = report
    path, shot = tmp_path / "page.html", tmp_path / "page.png"
    path.write_text(page)
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--screenshot={shot}", "--window-size=1400,1200", path.as_uri()],
                   check=True, capture_output=True, timeout=120, env={**os.environ, "HOME": str(tmp_path)})
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64) / 255.0
    # The pictures show the heatmap's ramp: many strongly coloured pixels, in several hues,
    # where the page itself is black text on white.
    saturation = pixels.max(axis=2) - pixels.min(axis=2)
    coloured = pixels[saturation > 0.3]
    assert len(coloured) > 20000
    hues = {tuple(c) for c in np.round(coloured / coloured.max(axis=1, keepdims=True) * 2)}
    assert len(hues) >= 4
