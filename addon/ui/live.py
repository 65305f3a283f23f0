"""Live measurement: the last Measure Distances repeated whenever what it measured changes.

Blender's depsgraph tells of every change after it is evaluated (``depsgraph_update_post``:
edits, sculpt strokes, transforms, a deforming rig's target) and of every new frame
(``frame_change_post``, also while the timeline plays). Neither handler measures: each
notes what changed and asks a one-shot timer to, so that the work runs outside the
depsgraph's evaluation and at most so often that the viewport stays interactive (the
wait after an update is at least as long as the update took, and at least
``MIN_INTERVAL``). The timer repeats Measure Distances with its last options, without an
undo step of its own; its own write of the distances is an update too, which is let go
when the sources' points and the targets are as they were measured.
"""

import json
import time

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..common import UserError, add_handlers, remove_handlers
from ..scene.sources import resolve_sources
from ..scene.surface import known_targets, resolve_targets
from ..state.settings import subscribe

#: Seconds between the end of one live update and the start of the next, at least.
MIN_INTERVAL = 0.1
_state = {
    "pending": False,  # a timer is set (or, without an event loop, an update waits for run_pending)
    "targets_changed": True,  # since the last update: a target's geometry (or anything: a frame, Live switched on)
    "targets_moved": set(),  # since the last update: targets whose transform alone changed
    "measured": None,  # the sources' (indices, world positions) the last update measured
    "next": 0.0,  # perf_counter time before which no update starts
    "updates": 0,  # updates run (for tests and the benchmark)
    "seconds": 0.0,  # what the last one took
}


def _watched(settings):
    """The names of the sources and of the targets of the measurement Live repeats."""
    options = json.loads(settings.live_options)
    targets = set(json.loads(settings.last_measure or "{}").get("targets", []))
    return set(options["source"].split("\n")), targets


@persistent
def _on_depsgraph_update(scene, depsgraph):
    settings = scene.closest_surface
    if not settings.live_measure or not settings.live_options:
        return
    sources, targets = _watched(settings)
    for update in depsgraph.updates:
        if not isinstance(update.id, bpy.types.Object) or not (update.is_updated_geometry or
                                                               update.is_updated_transform):
            continue
        name = update.id.name
        if name in targets:
            if update.is_updated_geometry:
                _state["targets_changed"] = True
            else:
                _state["targets_moved"].add(name)
            _schedule()
        elif name in sources:
            _schedule()


@persistent
def _on_frame_change(scene, _depsgraph=None):
    if scene.closest_surface.live_measure:
        _state["targets_changed"] = True
        _schedule()


@persistent
def _on_load(*_args):
    """A file loaded: Live is off in every scene of it, and nothing waits."""
    stop()
    for scene in bpy.data.scenes:
        if scene.closest_surface.live_measure:
            scene.closest_surface.live_measure = False


def _schedule():
    if _state["pending"]:
        return
    _state["pending"] = True
    bpy.app.timers.register(_timer, first_interval=max(0.0, _state["next"] - time.perf_counter()))


def _timer():
    run_pending()
    return None  # one shot: the handlers set the next


def pending():
    """Whether a live update waits (for its timer)."""
    return _state["pending"]


def updates():
    """How many live updates have run, and the seconds the last one took."""
    return _state["updates"], _state["seconds"]


def run_pending(context=None):
    """Run the waiting live update now (what its timer does): repeat the last Measure
    Distances unless neither its targets nor its sources' points changed. Returns whether
    it measured. Errors (a source deleted, nothing selected) go to the Live status."""
    if not _state["pending"]:
        return False
    _state["pending"] = False
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)
    context = context or bpy.context
    settings = context.scene.closest_surface
    if not settings.live_measure:
        return False
    if not settings.live_options:
        settings.live_status = "Measure Distances once: Live repeats it"
        return False
    options = json.loads(settings.live_options)
    start = time.perf_counter()
    changed, moved = _state["targets_changed"], _state["targets_moved"]
    try:
        measured = _sources_now(context, options)
        if not changed and not moved and _same(measured, _state["measured"]):
            return False  # the update was this tool's own write, or left the points as they were
        _state.update(targets_changed=False, targets_moved=set())
        # What the depsgraph said of the targets spares reading unchanged ones again.
        _, targets = _watched(settings)
        known = {} if changed else {"unchanged": targets - moved, "moved": moved}
        with known_targets(**known):
            bpy.ops.closest_surface.measure('EXEC_DEFAULT', False, **options)
        _state["measured"] = measured
        status = f"Live: {settings.last_report}"
    except (UserError, RuntimeError) as error:
        _state["measured"] = None
        status = f"Live paused: {str(error).removeprefix('Error: ').strip()}"
    seconds = time.perf_counter() - start
    _state.update(updates=_state["updates"] + 1, seconds=seconds,
                  next=time.perf_counter() + max(MIN_INTERVAL, seconds))
    settings.live_status = status
    return True


def _sources_now(context, options):
    """Each source's chosen indices and world positions, read as the measurement reads them."""
    targets = resolve_targets(context, options["target"], options["target_collection"]) if (
        options["target"] or options["target_collection"]) else []
    read = "key" if options["use_base_mesh"] else "evaluated"
    return [(s.indices, s.world) for s in resolve_sources(context, targets, options["source"], read=read)]


def _same(now, before):
    return before is not None and len(now) == len(before) and all(
        np.array_equal(a, c) and np.array_equal(b, d) for (a, b), (c, d) in zip(now, before))


def _on_toggle(settings, _context):
    if settings.live_measure:
        _state.update(targets_changed=True, targets_moved=set(), measured=None)
        _schedule()
    else:
        stop()
        settings.live_status = ""


def stop():
    """No live update waits any more."""
    _state.update(pending=False, measured=None, targets_changed=True, targets_moved=set(), next=0.0)
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)


_HANDLERS = (("depsgraph_update_post", _on_depsgraph_update), ("frame_change_post", _on_frame_change),
             ("load_pre", _on_load), ("load_post", _on_load))


def register():
    subscribe("live_measure", _on_toggle)
    add_handlers(_HANDLERS)


def unregister():
    stop()
    remove_handlers(_HANDLERS)
    subscribe("live_measure", None)
