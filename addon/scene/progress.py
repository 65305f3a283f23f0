"""Progress for long work: in the UI the status bar's text (what is done, how far, that
Esc cancels) and the window manager's progress; a line on stderr in background mode
(the command line and scripts, where Blender shows nothing)."""

import sys
import time

import bpy


def progress_part(progress, number, count):
    """``progress(done, total)`` for part ``number`` of ``count`` equal parts of the work."""
    return lambda done, total: progress(number * total + done, count * total)


class Progress:
    """Context manager reporting ``update(done, total)`` calls.

    Reports start only after ``delay`` seconds so quick work stays silent; with
    ``announce`` the label is printed at the start in background mode all the same (one
    part of several, each of which the command line names).
    """

    def __init__(self, context, label, delay=0.5, announce=False, interactive=None):
        self.wm = context.window_manager
        self.workspace = getattr(context, "workspace", None)
        #: Shown in Blender's window (by default, unless in background mode).
        self.interactive = not bpy.app.background if interactive is None else interactive
        self.label = label
        self.announce = announce
        self.delay = delay
        self.start = time.perf_counter()
        self.began = False
        self.last_line = 0.0

    def __enter__(self):
        if self.announce and not self.interactive:
            print(f"{self.label}", file=sys.stderr, flush=True)
        return self

    def update(self, done, total):
        now = time.perf_counter()
        if now - self.start < self.delay:
            return
        if self.interactive and self.wm is not None:
            if not self.began:
                self.wm.progress_begin(0, 1000)
            self.wm.progress_update(int(1000 * done / max(total, 1)))
        if self.interactive and self.workspace is not None:
            self.workspace.status_text_set(f"{self.label}: {100 * done / max(total, 1):.0f}%    Esc to cancel")
        if not self.interactive and (now - self.last_line > 0.5 or done >= total):
            sys.stderr.write(f"\r{self.label}: {100 * done / max(total, 1):5.1f}% ({done}/{total})")
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()
            self.last_line = now
        self.began = True

    def __exit__(self, *exc):
        if self.began and self.interactive:
            if self.wm is not None:
                self.wm.progress_end()
            if self.workspace is not None:
                self.workspace.status_text_set(None)  # Blender's own status bar back
        return False
