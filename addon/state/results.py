"""The result of the last Closest Surface operator, for callers of ``bpy.ops``.

``bpy.ops`` returns only ``{'FINISHED'}`` or ``{'CANCELLED'}``, so each operator
returns its result here when it finishes (``operator``, ``message`` and its details:
what the command line writes with --json) or refuses (``operator``, ``error`` and
``bad_input``: whether the input was refused rather than the work failing).
"""

_last = {}


def record(**result):
    """Make ``result`` the last operator's result."""
    _last.clear()
    _last.update(result)


def last():
    """The last operator's result (a copy), ``{}`` before any."""
    return dict(_last)


def clear():
    _last.clear()
