"""Work spread over threads (:func:`thread_map`) or forked processes (:func:`forked_map`).

numpy releases the GIL only inside its array loops, so threads overlap only there: they
serve the builds' and searches' loops over long arrays. Processes do not share a GIL:
``closest_points(parallel="processes")`` forks its workers. A forked child sees the
structure and the query points as they are in the parent (the pages are shared until
written, nothing is pickled or copied), writes its answers into anonymous shared
memory made before the fork, counts its finished queries there for the parent's
progress, and exits with ``os._exit`` (no interpreter shutdown, no atexit handlers).
The parent searches its own share meanwhile. ``docs/benchmarks.md`` has the measured
speed-ups and the fork's cost.
"""

import mmap
import os
import signal
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor

import numpy as np

# Whether this platform can fork (Linux, macOS, the BSDs; not Windows).
CAN_FORK = hasattr(os, "fork")
# Bytes a child may use to say why it failed.
_MESSAGE_BYTES = 4096
# How long the parent sleeps between looks at its children once its own share is done.
_POLL_SECONDS = 0.001


def thread_map(function, items, workers):
    """``[function(item) for item in items]``, on ``workers`` threads when above 1 and
    there are several items (in the calling thread when it is one of the pool's
    itself: a task waiting for tasks of its own pool could wait for ever)."""
    items = list(items)
    if workers == 1 or len(items) < 2 or threading.current_thread().name.startswith(_THREAD_NAME):
        return [function(item) for item in items]
    return list(_pool(workers).map(function, items))


# One pool per number of workers, made at first use and kept: a build maps over every
# level's chunks, and starting threads each time cost more than small levels' work.
# Keyed by process too: a forked child has the parent's pools but none of their threads.
_POOLS = {}
_POOLS_LOCK = threading.Lock()
_THREAD_NAME = "closest_surface_worker"


def _pool(workers):
    key = (os.getpid(), workers)
    with _POOLS_LOCK:
        if key not in _POOLS:
            _POOLS[key] = ThreadPoolExecutor(workers, thread_name_prefix=_THREAD_NAME)
        return _POOLS[key]


class SharedArrays:
    """Arrays in one anonymous shared mapping, made before a fork: what a child writes
    into them the parent reads. ``shapes`` maps names to ``(shape, dtype)``. Every
    array holds the mapping: it is unmapped when the last of them goes (never closed
    under them)."""

    def __init__(self, shapes):
        layout, offset = {}, 0
        for name, (shape, dtype) in shapes.items():
            dtype = np.dtype(dtype)
            layout[name] = (offset, shape, dtype)
            offset += -(-int(np.prod(shape, dtype=np.int64)) * dtype.itemsize // 8) * 8  # 8-byte aligned
        mapping = mmap.mmap(-1, max(offset, 1))
        self.arrays = {name: np.ndarray(shape, dtype, buffer=mapping, offset=start)
                       for name, (start, shape, dtype) in layout.items()}


def forked_map(task, items, workers):
    """Run ``task(item)`` for every item, the parent and ``workers - 1`` forked children
    sharing them (item ``i`` goes to process ``i % workers``: neighbouring items, which
    cost alike, spread over all); a generator yielding the counts the tasks return as
    they finish. ``task`` must leave its results in memory the parent shares (see
    :class:`SharedArrays`) and return a count.

    A failing child makes the parent raise ``RuntimeError`` with the child's traceback;
    closing the generator (or an exception in the caller between counts) kills the
    children that are still running.
    """
    if not CAN_FORK:
        raise ValueError("parallel='processes' needs os.fork, which this platform lacks: use parallel='threads'")
    shared = SharedArrays({"done": ((workers,), np.int64), "message": ((workers, _MESSAGE_BYTES), np.uint8)})
    done, message = shared.arrays["done"], shared.arrays["message"]
    children = {}
    try:
        for k in range(1, workers):
            pid = os.fork()
            if pid == 0:  # the child: its share, then out without running anything of the parent's
                status = 0
                try:
                    for item in items[k::workers]:
                        done[k] += task(item)
                except BaseException:
                    text = traceback.format_exc().encode()[-_MESSAGE_BYTES:]
                    message[k, :len(text)] = np.frombuffer(text, dtype=np.uint8)
                    status = 1
                os._exit(status)
            children[pid] = k
        reported = 0
        for item in items[::workers]:
            done[0] += task(item)
            reported = yield from _report(done, reported, children, message)
        while children:
            time.sleep(_POLL_SECONDS)
            reported = yield from _report(done, reported, children, message)
    finally:
        for pid in children:
            os.kill(pid, signal.SIGKILL)
        for pid in children:
            os.waitpid(pid, 0)


def _report(done, reported, children, message):
    """Yield what was finished since ``reported``, and collect the children that have
    exited (raising where one failed); returns the new total."""
    for pid in list(children):
        finished, status = os.waitpid(pid, os.WNOHANG)
        if finished:
            k = children.pop(pid)
            if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0):
                text = bytes(message[k]).rstrip(b"\0").decode(errors="replace") or f"exit status {status}"
                raise RuntimeError(f"a worker process failed:\n{text}")
    total = int(done.sum())
    if total > reported:
        yield total - reported
    return total
