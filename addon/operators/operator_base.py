"""What every Closest Surface operator shares: reports, targets, the poll for modes."""

from ..common import NothingToSearch, UserError, WorkFailed, redraw_all, run_through
from ..scene.progress import Progress, progress_part
from ..scene.surface import target_surface_steps
from ..state import results
from ..state.settings import scene_settings
from .properties import check_options

# Edit Modes of objects whose shape the tools cannot move or measure, as messages name them.
_OTHER_EDIT_MODES = {
    'EDIT_CURVE': "Bezier and NURBS curves", 'EDIT_SURFACE': "NURBS surfaces", 'EDIT_TEXT': "text objects",
    'EDIT_METABALL': "metaballs", 'EDIT_LATTICE': "lattices", 'EDIT_ARMATURE': "armatures",
    'EDIT_GREASE_PENCIL': "grease pencil objects",
}


def poll_modes(cls, context, modes, message):
    """Whether ``context.mode`` is one of ``modes``; else ``message`` as the poll message,
    after what the tools cannot do in an Edit Mode not among them."""
    if context.mode not in modes:
        other = _OTHER_EDIT_MODES.get(context.mode)
        if other:
            message = (f"Not in Edit Mode of {other} (their points are not the shape drawn): convert the object "
                       f"(Object > Convert) or leave Edit Mode. {message}")
        cls.poll_message_set(message)
        return False
    return True


class PointTool:
    """The poll of the tools that read or move points: Object Mode, or the Edit Modes
    whose points are the shape drawn."""

    @classmethod
    def poll(cls, context):
        return poll_modes(cls, context, {'OBJECT', 'EDIT_MESH', 'EDIT_POINTCLOUD', 'EDIT_CURVES'},
                          "Works in Object Mode, or Edit Mode of meshes, point clouds or Curves (hair) objects")


# Events a running modal tool lets through: looking around in the viewport. The rest
# (edits, deletions, mode changes) wait, so the scene stays as the tool found it.
_VIEW_EVENTS = {
    'MIDDLEMOUSE', 'WHEELUPMOUSE', 'WHEELDOWNMOUSE', 'MOUSEMOVE', 'INBETWEEN_MOUSEMOVE', 'TRACKPADPAN',
    'TRACKPADZOOM', 'MOUSEROTATE', 'MOUSESMARTZOOM', 'NDOF_MOTION',
}
# Points searched per timer event (and thread) when a tool runs from a click: 0.07-0.16 s
# at 1M triangles (100k took 0.45 s near the surface, 0.99 s spread), so Esc is answered soon.
STEP_POINTS = 16384


class ReportingOperator:
    """Runs ``self._run`` and turns a :class:`UserError` into a report and CANCELLED."""

    def execute(self, context):
        try:
            check_options(self)
            return self._run(context)
        except UserError as error:
            return self._refuse(error)

    def _refuse(self, error):
        """Report a :class:`UserError` and cancel (the result's ``bad_input`` tells bad
        input from a failure of the work)."""
        results.record(operator=self.bl_idname, error=str(error), bad_input=not isinstance(error, WorkFailed))
        self.report({'ERROR'}, str(error))
        return {'CANCELLED'}

    def _finish(self, context, message, **details):
        results.record(operator=self.bl_idname, message=message, **details)
        scene_settings(context).last_report = message
        self.report({'INFO'}, message)
        redraw_all(context)
        return {'FINISHED'}

    def _surfaces(self, context, targets=None):
        """The target objects (resolved unless given) and their cached surfaces. Of several
        targets (a collection), those without the element searched are skipped and reported."""
        return run_through(self._surface_steps(context, targets))

    def _surface_steps(self, context, targets=None, animated=False, signed=False):
        """:meth:`_surfaces` as a generator that yields after each stage of a build, with
        its progress shown (see :func:`target_surface_steps`, and for ``animated`` and
        ``signed`` there)."""
        if targets is None:
            targets = self.targets(context)
        structure, options = self.structure_choice(context)
        element = self.element(context)
        with Progress(context, "Building the search tree") as progress:
            if len(targets) == 1:
                return targets, (yield from target_surface_steps(
                    context, targets, structure, options, element, progress=progress.update, animated=animated,
                    signed=signed))
            kept, surfaces, skipped = [], [], []
            for number, obj in enumerate(targets):
                try:
                    surfaces += yield from target_surface_steps(
                        context, [obj], structure, options, element,
                        progress=progress_part(progress.update, number, len(targets)), animated=animated,
                        signed=signed)
                except NothingToSearch as error:
                    skipped.append(obj.name)
                    what = error.what
                    continue
                kept.append(obj)
            progress.update(1, 1)  # all parts done, skipped ones too: the line ends
        if not kept:
            raise UserError(f"None of the {len(targets)} targets has {what}: pick others, or set Target Element")
        if skipped:
            self.report({'WARNING'}, f"Skipped {', '.join(repr(name) for name in skipped)}: no {what}")
        return kept, surfaces

    def _need_faces(self, context, what):
        """A :class:`UserError` unless the target element is faces; ``what`` needs them."""
        if self.element(context) != 'FACES':
            raise UserError(f"{what} needs the target's faces: set Target Element to Faces")


class SteppedOperator(ReportingOperator):
    """An operator whose work is the generator ``self._steps(context, interactive)``: it
    yields between slices of work and returns the operator's result. A script's call
    (``execute``) runs it through; a click (``invoke``) runs a slice per timer event, so
    the viewport shows progress and Esc cancels. Slices change nothing in the scene (or
    undo what they showed when the generator is closed), so a cancel leaves it as it was.
    """

    #: What the Esc report says was stopped.
    cancel_label = "Cancelled"

    def _run(self, context):
        return run_through(self._steps(context, False))

    def invoke(self, context, event):
        try:
            check_options(self)
        except UserError as error:
            return self._refuse(error)
        self._stepping = self._steps(context, True)
        result = self._next_step(context, started=False)
        if result is None:
            self._start_modal(context)
            return {'RUNNING_MODAL'}
        return result

    def modal(self, context, event):
        if event.type == 'ESC':
            self.cancel(context)
            self.report({'INFO'}, f"{self.cancel_label}: nothing was changed")
            return {'CANCELLED'}
        if event.type == 'TIMER':
            result = self._next_step(context, started=True)
            return {'RUNNING_MODAL'} if result is None else result
        return {'PASS_THROUGH'} if event.type in _VIEW_EVENTS else {'RUNNING_MODAL'}

    def cancel(self, context):
        """Blender stopped the tool (a file loaded, the window closed): as Esc does."""
        self._stepping.close()
        self._stop_modal(context)

    def _next_step(self, context, started):
        """One slice: None while there is more, else the operator's result."""
        try:
            next(self._stepping)
            return None
        except StopIteration as stop:
            result = stop.value
        except UserError as error:
            result = self._refuse(error)
        except Exception:
            if started:  # a bug: no timer left behind, and Blender shows the traceback
                self._stop_modal(context)
            raise
        if started:
            self._stop_modal(context)
        return result

    def _start_modal(self, context):
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)

    def _stop_modal(self, context):
        context.window_manager.event_timer_remove(self._timer)
