"""What every Closest Surface operator shares: reports, targets, the poll for modes."""

from .common import NothingToSearch, UserError, redraw_all
from .settings import scene_settings
from .surface import resolve_targets, target_surfaces

#: What the last operator found, for the command line's --json (message plus details).
last_result = {}


def poll_modes(cls, context, modes, message):
    if context.mode not in modes:
        cls.poll_message_set(message)
        return False
    return True


class ReportingOperator:
    """Runs ``self._run`` and turns a :class:`UserError` into a report and CANCELLED."""

    def execute(self, context):
        try:
            return self._run(context)
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}

    def _finish(self, context, message, **details):
        last_result.clear()
        last_result.update(operator=self.bl_idname, message=message, **details)
        scene_settings(context).last_report = message
        self.report({'INFO'}, message)
        redraw_all(context)
        return {'FINISHED'}

    def _surfaces(self, context, targets=None):
        """The target objects (resolved unless given) and their cached surfaces. Of several
        targets (a collection), those without the element searched are skipped and reported."""
        if targets is None:
            targets = resolve_targets(context, self.target, self.target_collection)
        structure, leaf_size = self.structure_choice()
        element = self.element(context)
        if len(targets) == 1:
            return targets, target_surfaces(context, targets, structure, leaf_size, element)
        kept, surfaces, skipped = [], [], []
        for obj in targets:
            try:
                surfaces += target_surfaces(context, [obj], structure, leaf_size, element)
            except NothingToSearch as error:
                skipped.append(obj.name)
                what = error.what
                continue
            kept.append(obj)
        if not kept:
            raise UserError(f"None of the {len(targets)} targets has {what}: pick others, or set Target Element")
        if skipped:
            self.report({'WARNING'}, f"Skipped {', '.join(repr(name) for name in skipped)}: no {what}")
        return kept, surfaces

    def _need_faces(self, context, what):
        """A :class:`UserError` unless the target element is faces; ``what`` needs them."""
        if self.element(context) != 'FACES':
            raise UserError(f"{what} needs the target's faces: set Target Element to Faces")
