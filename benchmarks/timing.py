"""Timing shared by the benchmarks, without Blender: the query sets, runs taking turns
and the plots' common finish.

The benchmarks in Blender's wheel (``run.py``) and in the numpy-2 environment
(``peers.py``, ``scale.py``) time alike and ask the same questions.
"""

import gc
import json
import time

import numpy as np


def query_sets(vertices, triangles, n, rng):
    v = vertices.astype(np.float64)
    low, high = v.min(axis=0), v.max(axis=0)
    size = float(np.linalg.norm(high - low))
    centre, extent = (low + high) / 2, (high - low) * 1.2
    spread = centre + (rng.random((n, 3)) - 0.5) * extent
    a, b, c = (v[triangles[:, k]] for k in range(3))
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    pick = rng.choice(len(triangles), n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    on_surface = (1 - r1)[:, None] * a[pick] + (r1 * (1 - r2))[:, None] * b[pick] + (r1 * r2)[:, None] * c[pick]
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    near = on_surface + direction * (rng.random(n) * 0.02 * size)[:, None]
    return {"near": near, "spread": spread}, size


# With repeat > 1, short calls run until this much time is spent (at most MAX_RUNS
# times), as timeit does: on this noisy machine one slow run of a few milliseconds
# would otherwise decide a ratio. repeat=1 means exactly once (first-frame costs).
MIN_SECONDS, MAX_RUNS = 0.5, 50


def best_of(repeat, function):
    """Fastest of the runs of ``function`` and its last result (see :func:`taking_turns`)."""
    return taking_turns(repeat, {None: function})[None]


def taking_turns(repeat, functions, prepare=None):
    """Fastest run of each of ``functions`` (name -> callable) and its last result, the
    functions taking turns (who goes first rotates), so that this machine's slow spells,
    which last tens of seconds and slow everything by up to half, fall on all of them
    alike and the ratios between them hold. ``prepare`` (name -> callable) sets up a
    function's run, untimed. Garbage is collected before each run but the collector
    stays on while it is timed, as in a script: building Python lists for BVHTree
    triggers collections, and that is part of its cost."""
    prepare = prepare or {}
    times = {name: [] for name in functions}
    results = {}

    def wants_more(name):
        done = times[name]
        return len(done) < repeat or (repeat > 1 and sum(done) < MIN_SECONDS and len(done) < MAX_RUNS)

    names = list(functions)
    while any(wants_more(name) for name in names):
        for name in names:
            if wants_more(name):
                if name in prepare:
                    prepare[name]()
                gc.collect()
                start = time.perf_counter()
                results[name] = functions[name]()
                times[name].append(time.perf_counter() - start)
        names = names[1:] + names[:1]
    return {name: (min(times[name]), results[name]) for name in functions}


def finish_plot(fig, axes, xlabel, path):
    """Label, grid and legend every axis of ``fig`` alike and save it to ``path``."""
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def write_results(folder, stem, results, plot, plotted):
    """``results`` as ``folder/stem.json`` and ``plot(plotted, folder/stem.png)``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{stem}.json").write_text(json.dumps(results, indent=2))
    plot(plotted, folder / f"{stem}.png")
    print(f"wrote {folder / (stem + '.json')} and {folder / (stem + '.png')}")
