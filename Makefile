# Every target sets up what it needs: a pinned virtual environment in .venv (bpy 5.0.1
# is Blender 5.0 as a Python module, CPython 3.11) and, for drawing, Mesa's software
# OpenGL from Debian. A second run reuses both.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cksum < requirements.txt | cut -d' ' -f1)
# The core must also run on numpy 2.x (outside Blender) as the library users install: a
# second, small environment gets the wheel (pip install of this folder as the package
# closest_surface) and runs every test under tests/core against it.
VENV2 := .venv-numpy2
STAMP2 := $(VENV2)/.installed-$(shell cksum < requirements-numpy2.txt | cut -d' ' -f1)
WHEEL_BUILD := build/wheel
# Mutation testing: mutmut, pinned, beside the core's numpy-2 set (make mutate) or beside
# bpy (make mutate-addon).
VENV3 := .venv-mutate
STAMP3 := $(VENV3)/.installed-$(shell cat requirements-numpy2.txt requirements-mutate.txt | cksum | cut -d' ' -f1)
# The benchmarks' peers (Open3D, libigl, fcpw) and matplotlib, beside the numpy-2 set.
VENV5 := .venv-bench
STAMP5 := $(VENV5)/.installed-$(shell cat requirements-numpy2.txt requirements-bench.txt | cksum | cut -d' ' -f1)
VENV4 := .venv-mutate-addon
STAMP4 := $(VENV4)/.installed-$(shell cat requirements.txt requirements-mutate.txt | cksum | cut -d' ' -f1)

# A test still running after 10 minutes (each takes seconds) prints every thread's stack,
# so that a hang shows where it is.
HANG_REPORT := -o faulthandler_timeout=600

.PHONY: test test-blender test-numpy2 install-wheel docs demo dist bench bench-scale bench-frames bench-live bench-winding bench-dask mutate mutate-addon system-packages clean

$(STAMP): requirements.txt
	@command -v $(PYTHON) >/dev/null || { echo "Python 3.11 is required (the bpy 5.0.1 wheel is built for it); set PYTHON=/path/to/python3.11" >&2; exit 1; }
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

$(STAMP2): requirements-numpy2.txt
	rm -rf $(VENV2)
	$(PYTHON) -m venv $(VENV2)
	$(VENV2)/bin/pip install --quiet --disable-pip-version-check -r requirements-numpy2.txt
	touch $@

$(STAMP3): requirements-numpy2.txt requirements-mutate.txt
	rm -rf $(VENV3)
	$(PYTHON) -m venv $(VENV3)
	$(VENV3)/bin/pip install --quiet --disable-pip-version-check -r requirements-numpy2.txt -r requirements-mutate.txt
	touch $@

$(STAMP4): requirements.txt requirements-mutate.txt
	rm -rf $(VENV4)
	$(PYTHON) -m venv $(VENV4)
	$(VENV4)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt -r requirements-mutate.txt
	touch $@

$(STAMP5): requirements-numpy2.txt requirements-bench.txt
	rm -rf $(VENV5)
	$(PYTHON) -m venv $(VENV5)
	$(VENV5)/bin/pip install --quiet --disable-pip-version-check -r requirements-numpy2.txt -r requirements-bench.txt
	touch $@

system-packages:
	@sh tools/system_packages.sh

# The two runs go side by side (two cores): the whole suite in Blender, the core on numpy 2
# (as the installed wheel); and the API reference is built, without a warning.
test: $(STAMP) $(STAMP2) system-packages
	$(MAKE) --no-print-directory -j2 test-blender test-numpy2 docs

test-blender: $(STAMP) system-packages
	$(PY) -m pytest tests $(HANG_REPORT) $(PYTEST_ARGS)

# The wheel of this folder, installed into the numpy-2 environment as users install it.
install-wheel: $(STAMP2)
	rm -rf $(WHEEL_BUILD)
	$(VENV2)/bin/pip wheel --quiet --disable-pip-version-check --no-deps --wheel-dir $(WHEEL_BUILD) .
	$(VENV2)/bin/pip install --quiet --disable-pip-version-check --no-deps --force-reinstall $(WHEEL_BUILD)/closest_surface-*.whl

test-numpy2: install-wheel
	CLOSEST_SURFACE_INSTALLED=1 $(VENV2)/bin/python -m pytest tests/core $(HANG_REPORT) $(PYTEST_ARGS)

# The API reference (numpydoc docstrings) rendered by pdoc into docs/api/ from the
# installed package; any warning fails the build.
docs: install-wheel
	rm -rf docs/api
	$(VENV2)/bin/python -W error -m pdoc --docformat numpy --output-directory docs/api closest_surface

demo: $(STAMP) system-packages
	$(PY) tools/demo.py --output demo_output

# The Blender extension (zip) and the Python library (wheel).
dist: $(STAMP)
	$(PY) tools/build_dist.py --output dist
	$(PY) -m pip wheel --quiet --disable-pip-version-check --no-deps --wheel-dir dist .

# PEERS=1: also Open3D, libigl and fcpw (benchmarks/peers.py) in the numpy-2 environment
# their wheels need, on the meshes and queries run.py made in Blender (PEER_ARGS its flags).
BENCH_MESHES := build/bench-meshes
bench: $(STAMP) system-packages $(if $(PEERS),$(STAMP5))
	$(if $(PEERS),@sh tools/system_packages.sh libusb-1.0-0)
	$(PY) benchmarks/run.py $(BENCH_ARGS) $(if $(PEERS),--export $(BENCH_MESHES))
	$(if $(PEERS),$(VENV5)/bin/python benchmarks/peers.py --meshes $(BENCH_MESHES) $(PEER_ARGS))

# Time per query and memory from 1k to 10M queries at 1M triangles (benchmarks/scale.py).
bench-scale: $(STAMP) $(STAMP5)
	$(PY) benchmarks/run.py --levels 5 --export $(BENCH_MESHES) --export-only
	$(VENV5)/bin/python benchmarks/scale.py --mesh $(BENCH_MESHES)/suzanne5.npz $(BENCH_ARGS)

# Frame ranges (refit against rebuild per frame, the demo plot) and live updates, in Blender.
bench-frames: $(STAMP) system-packages
	$(PY) benchmarks/frames.py $(BENCH_ARGS)

bench-live: $(STAMP) system-packages
	$(PY) benchmarks/live.py $(BENCH_ARGS)

# Winding numbers within a tolerance against the exact sum and libigl (benchmarks/winding.py).
bench-winding: $(STAMP5)
	$(VENV5)/bin/python benchmarks/winding.py $(BENCH_ARGS)

# 10M points against 1.1M triangles, one process against a dask LocalCluster (benchmarks/dask_cluster.py).
bench-dask: $(STAMP2)
	$(VENV2)/bin/python benchmarks/dask_cluster.py $(BENCH_ARGS)

mutate: $(STAMP3)
	$(VENV3)/bin/python tools/mutate.py $(MUTATE_ARGS)

mutate-addon: $(STAMP4) system-packages
	$(VENV4)/bin/python tools/mutate.py --addon $(MUTATE_ARGS)

clean:
	rm -rf dist demo_output build
