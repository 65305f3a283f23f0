"""The covariance tree's oriented boxes, fitted at the build and at every refit.

Each node's box is in the node's own frame (its axes fixed at the build). Leaves, and
inner nodes of at most ``exact_box_items`` items, bound their triangles' corners
exactly; every other inner node bounds the leaf boxes beneath it, or takes its box
from its two children where their frames are its own turned a quarter. A refit keeps
the frames and fits the boxes again, from a plan (index arrays) made once per tree:
on large trees from the boxes ``REFIT_LEVELS`` levels down rather than every leaf,
and with no inner node fitted exactly (still enclosing, cheaper). ``docs/architecture.md``
describes the refits of every structure.
"""

from dataclasses import dataclass, field

import numpy as np

from ..kernels.boxes import outward_float32
from ..kernels.vectors import gather
from ..parallel import thread_map
from ..tree.build import BUILD_CHUNK
from ..tree.flat_tree import padded_positions, run_starts, segment_chunks, segment_positions

# A refit takes each inner node's box around the boxes this many levels down rather
# than around every leaf box beneath it; below this many leaves the levels' call
# overhead costs more than the pairs it saves, and a refit fits like a build (at 2.7k
# leaves 11% faster than by levels; at 5.5k and 11k leaves 5% slower).
REFIT_LEVELS = 4
_REFIT_MIN_LEAVES = 1 << 12
# Nodes at depths divisible by this take a frame from their own covariance; the others
# take their parent's frame turned a quarter about z, so they split along its y axis.
# Every second level: builds 8-13% faster than every level, queries within noise (3 and
# 4 made queries far from the surface 11-18% slower).
FRAME_EVERY = 2


@dataclass
class NodeFrames:
    """What a covariance tree fixes at its build, kept through refits.

    Attributes
    ----------
    axes : ndarray, shape (9, k), float64
        Row ``3 i + j``: component j of every node's axis i (contiguous for the fits
        and bounds).
    split : ndarray, shape (4, k), float32
        Each inner node's split plane: its x axis and the centroid's offset along it.
    refit_plan : FitPlan or None
        The refits' plan, made at the first refit (about 20 bytes a triangle): later
        refits were 14-22% faster with it kept (1k-248k triangles).
    """

    axes: np.ndarray
    split: np.ndarray
    refit_plan: object = None


@dataclass
class OrientedBoxes:
    """A covariance tree's bounds: per node ``low``, ``high`` (k, 3) in the node's
    frame, and ``table`` (15, k) float32, the frame's 9 entries then low x, y, z and
    high x, y, z rounded outwards, which the lower bound reads."""

    frames: NodeFrames
    low: np.ndarray
    high: np.ndarray
    table: np.ndarray = field(repr=False)


@dataclass
class FitPlan:
    """What :func:`fit_boxes` does, as index arrays that depend on the tree alone:
    ``count`` box vectors and the ``steps``, in order."""

    count: int
    steps: list


def fit_boxes(plan, items, frames, node_count, workers=1):
    """The :class:`OrientedBoxes` of every node, by ``plan`` (from :func:`fit_plan`),
    each step's independent parts on ``workers`` threads."""
    # Zeros, not garbage, in the inner nodes until their boxes are set (a refit
    # stores every node's vectors first).
    low = np.zeros((node_count, 3))
    high = np.zeros((node_count, 3))
    fit = _Fit(items, frames.axes, low, high, _BoxVectors(frames.axes, low, high, plan.count), workers)
    for step in plan.steps:
        step.apply(fit)
    # float32 rows, the query's slack covering the rotation's rounding.
    low32, high32 = outward_float32(low, high)
    rows = list(frames.axes) + list(low32.T) + list(high32.T)
    table = np.empty((len(rows), node_count), dtype=np.float32)
    for row, values in zip(table, rows):
        row[:] = values
    return OrientedBoxes(frames, low, high, table)


@dataclass
class _Fit:
    """The boxes being fitted: what the steps read and write."""

    items: object
    axes: np.ndarray
    low: np.ndarray
    high: np.ndarray
    vectors: object
    workers: int = 1


@dataclass
class CornerExtents:
    """Set the boxes of small nodes to the extremes of their triangles' corners in their
    own frames (exact); ``tables`` from :func:`_extent_tables`."""

    tables: list

    def apply(self, fit):
        vertices = fit.items.vertex_columns

        # The axes broadcast over each table and the extremes reduce over its rows,
        # several times faster than repeats and reduceat.
        def extremes(table):
            part, rows = table
            own = gather(vertices, rows, axis=1)  # (3, width, nodes)
            for i in range(3):
                axis = gather(fit.axes[3 * i:3 * i + 3], part, axis=1)
                values = own[0] * axis[0] + own[1] * axis[1] + own[2] * axis[2]
                fit.low[part, i] = values.min(axis=0)
                fit.high[part, i] = values.max(axis=0)

        thread_map(extremes, self.tables, fit.workers)


@dataclass
class StoreVectors:
    """Take the current boxes of ``nodes`` as vectors into ``rows``."""

    rows: object
    nodes: object

    def apply(self, fit):
        fit.vectors.store(self.rows, self.nodes)


@dataclass
class UnionOfBoxes:
    """Set the boxes of nodes (in their own frames) around the boxes of the members
    beneath them; ``chunks`` from :func:`_union_chunks`."""

    chunks: list

    def apply(self, fit):
        def union(chunk):
            part, fan, below, seg = chunk
            lc = gather(fit.vectors.centre, below, axis=1)
            la = gather(fit.vectors.half_axes, below, axis=2)
            for i in range(3):
                n = np.repeat(gather(fit.axes[3 * i:3 * i + 3], part, axis=1), fan, axis=1)
                c = n[0] * lc[0] + n[1] * lc[1] + n[2] * lc[2]
                h = sum(np.abs(n[0] * a[0] + n[1] * a[1] + n[2] * a[2]) for a in la)
                fit.low[part, i] = np.minimum.reduceat(c - h, seg)
                fit.high[part, i] = np.maximum.reduceat(c + h, seg)

        thread_map(union, self.chunks, fit.workers)


@dataclass
class MergeTurned:
    """Set the boxes of nodes from their two children's, where the children's frames
    are the node's turned a quarter about z (``batches`` from :func:`_merge_batches`).

    The children's axes are the node's y, -x and z, so the node's extremes are their
    extremes, without projecting anything: as tight as the children's boxes (tighter
    than the leaf boxes' union where they fit their corners)."""

    batches: list

    def apply(self, fit):
        low, high = fit.low, fit.high
        for part, left in self.batches:
            lo = np.minimum(low[left], low[left + 1])
            hi = np.maximum(high[left], high[left + 1])
            low[part] = np.stack([-hi[:, 1], lo[:, 0], lo[:, 2]], axis=1)
            high[part] = np.stack([-lo[:, 1], hi[:, 0], hi[:, 2]], axis=1)


def fit_plan(tree, items, exact_box_items, refit):
    """What :func:`fit_boxes` does for ``tree``, as index arrays that depend on the tree
    alone: a :class:`FitPlan`. A refit's plan, kept, made later refits 14-22% faster (1k-248k
    triangles) and holds about 20 bytes per triangle."""
    k = tree.node_count
    # Leaves in item order: their items are then 0..m-1, in the corners' own order.
    leaves = tree.leaves_in_item_order
    steps = [CornerExtents(_extent_tables(tree, items, leaves, refit))]
    inner = np.flatnonzero(tree.child_count > 0)
    # Nodes whose children both divide, in frames that are the node's turned, take
    # their box from the children's (see _merge_turned); the others are fitted.
    first = tree.first_child[inner]
    depth_of = np.repeat(np.arange(tree.depth + 1), np.diff(tree.level_start))
    turned = ((depth_of[inner] + 1) % FRAME_EVERY != 0) & (tree.child_count[first] > 0) & (tree.child_count[first + 1] > 0)
    merged, fitted = inner[turned], inner[~turned]
    exact_items = 0 if refit else exact_box_items
    if exact_items:  # small inner nodes from their corners too
        steps.append(CornerExtents(_extent_tables(tree, items, fitted[tree.item_count[fitted] <= exact_items], False)))
    unioned = fitted[tree.item_count[fitted] > exact_items]
    # Every other inner node: the union of the leaf boxes beneath it, each projected
    # into the node's frame (no box of boxes compounding up the levels).
    # Small trees: the levels' call overhead would cost more than the pairs saved.
    levels = REFIT_LEVELS if refit and len(leaves) >= _REFIT_MIN_LEAVES else tree.depth + 1
    # Nodes less than ``levels`` above the deepest level take the leaves beneath them.
    top = max(tree.depth + 1 - levels, 0)
    if not top:  # every inner node from the leaves: their vectors in leaf order
        steps += [StoreVectors(slice(None), leaves),
                  UnionOfBoxes(_union_chunks(tree, [(np.arange(len(leaves)), leaves, unioned)])),
                  MergeTurned(_merge_batches(tree, merged))]
        return FitPlan(len(leaves), steps)
    # Vectors by node id, stored as each level's boxes are set.
    bottom = slice(tree.level_start[top], None)
    steps += [StoreVectors(slice(None), slice(None)),
              UnionOfBoxes(_union_chunks(tree, [(leaves, leaves, fitted[fitted >= bottom.start])])),
              MergeTurned(_merge_batches(tree, merged[merged >= bottom.start])),
              StoreVectors(bottom, bottom)]
    # Above, bottom-up, nodes of depth d take the boxes of the cut at depth
    # d + levels: its nodes and the leaves above it, in item order. Those are
    # all deeper than d + 1 - levels, so ``levels`` depths go at once.
    parent = np.empty(k, dtype=np.int64)
    parent[segment_positions(tree.first_child[inner], tree.child_count[inner])] = np.repeat(inner, tree.child_count[inner])
    cut, cut_depth = leaves, tree.depth + 1
    for deepest in range(top - 1, -1, -levels):
        batch = []
        for depth in range(deepest, max(deepest - levels, -1), -1):
            while cut_depth > depth + levels:
                cut_depth -= 1
                cut = np.where(depth_of[cut] > cut_depth, parent[cut], cut)
                cut = cut[run_starts(cut)]
            at_depth = (fitted >= tree.level_start[depth]) & (fitted < tree.level_start[depth + 1])
            batch.append((cut, cut, fitted[at_depth]))
        done = slice(tree.level_start[depth], tree.level_start[deepest + 1])
        steps += [UnionOfBoxes(_union_chunks(tree, batch)),
                  MergeTurned(_merge_batches(tree, merged[(merged >= done.start) & (merged < done.stop)])),
                  StoreVectors(done, done)]
    return FitPlan(k, steps)


class _BoxVectors:
    """Oriented boxes as world centres and half-axis vectors (each node's axes times
    its half sizes), one row per component: along a unit vector n a box spans
    n . centre -+ sum_k |n . half_axis_k|."""

    def __init__(self, axes, low, high, count):
        self._axes, self._low, self._high = axes, low, high
        self.centre = np.empty((3, count))
        self.half_axes = np.empty((3, 3, count))

    def store(self, rows, nodes):
        """Take the current boxes of ``nodes`` into ``rows`` (a slice: the products are
        written in place)."""
        low, high = self._low[nodes], self._high[nodes]
        for i in range(3):
            mid, half = (high[:, i] + low[:, i]) / 2, (high[:, i] - low[:, i]) / 2
            for j in range(3):
                axis = self._axes[3 * i + j, nodes]
                np.multiply(axis, half, out=self.half_axes[i, j, rows])
                if i == 0:
                    np.multiply(axis, mid, out=self.centre[j, rows])
                else:
                    self.centre[j, rows] += axis * mid


def _merge_batches(tree, nodes):
    """For :class:`MergeTurned`: ``(nodes, left children)`` batches, each node after
    any of its children that is among ``nodes``."""
    pending = np.zeros(tree.node_count, dtype=bool)
    pending[nodes] = True
    batches = []
    while nodes.size:  # once when FRAME_EVERY is 2: no such child is among them
        left = tree.first_child[nodes]
        ready = ~(pending[left] | pending[left + 1])
        part, nodes = nodes[ready], nodes[~ready]
        pending[part] = False
        batches.append((part, left[ready]))
    return batches


def _extent_tables(tree, items, nodes, distinct):
    """For :class:`CornerExtents`: ``(nodes, vertices)`` tables of small nodes,
    (width, nodes) vertex indices of their items' corners, each node padded with its
    last item. Nodes go in classes of similar size (see _table_widths): half the
    time of padding every leaf to the largest. With ``distinct`` each vertex comes
    once per node, padded with its last one, in classes by those counts: triangles
    share corners (a leaf of 6 has about 9 distinct of 18), which halves the fits
    but costs a sort, so refits, which keep the tables, take those."""
    corner_vertices = items.corner_vertices
    classes = []  # (nodes, (width, nodes) item positions)
    for width, members in _table_classes(tree.item_count[nodes]):
        part = nodes[members]
        classes.append((part, padded_positions(tree.item_start[part], tree.item_count[part], width)))
    if not distinct:  # (corner, slot, node) tables at once: no transposed copy
        by_corner = np.ascontiguousarray(corner_vertices.T)
        return [(part, gather(by_corner, items, axis=1).reshape(-1, len(part))) for part, items in classes]
    tables = [(part, gather(corner_vertices, items.T, axis=0).reshape(len(part), -1)) for part, items in classes]  # (node, corner)
    rows, found = [], []
    for _, own in tables:
        # Sorted rows: a vertex's repeats follow it.
        own.sort(axis=1)
        repeat = np.zeros(own.shape, dtype=bool)
        np.equal(own[:, 1:], own[:, :-1], out=repeat[:, 1:])
        # Distinct vertices first (stable: ascending), then each row's last distinct
        # one in the places of its repeats, out to the widest row of all.
        rows.append(np.take_along_axis(own, np.argsort(repeat, axis=1, kind="stable"), axis=1))
        found.append(own.shape[1] - repeat.sum(axis=1))
    widest = max(int(f.max()) for f in found)
    own = np.concatenate([np.take_along_axis(r, np.minimum(np.arange(widest), f[:, None] - 1), axis=1)
                          for r, f in zip(rows, found)])
    nodes = np.concatenate([part for part, _ in tables])
    # Tables again, by the distinct counts: half the padding of the items' classes.
    # int32 halves what a refit keeps; the gathers take it as fast as intp.
    return [(nodes[members], np.ascontiguousarray(own[members, :width].T, dtype=np.int32))
            for width, members in _table_classes(np.concatenate(found))]


def _union_chunks(tree, problems):
    """For :class:`UnionOfBoxes`: ``(nodes, members per node, member rows, segment
    starts)`` chunks for ``(rows, members, nodes)`` triples: ``members`` (their
    vectors at ``rows``) in item order, covering the items of each of the ``nodes``."""
    firsts, counts, offset = [], [], 0
    for _, members, nodes in problems:
        starts = tree.item_start[members]
        first_member = np.searchsorted(starts, tree.item_start[nodes])
        counts.append(np.searchsorted(starts, tree.item_start[nodes] + tree.item_count[nodes]) - first_member)
        firsts.append(first_member + offset)
        offset += len(members)
    members = np.concatenate([rows for rows, _, _ in problems])
    nodes = np.concatenate([nodes for _, _, nodes in problems])
    first_member, member_count = np.concatenate(firsts), np.concatenate(counts)
    chunks = []
    for first, last in segment_chunks(member_count, BUILD_CHUNK):
        fan = member_count[first:last]
        below = gather(members, segment_positions(first_member[first:last], fan))
        chunks.append((nodes[first:last], fan, below, np.cumsum(fan) - fan))
    return chunks


def _table_classes(counts):
    """``(width, members)`` per padded table of nodes with ``counts`` entries:
    ``members`` index ``counts``, in classes of :func:`_table_widths`, each table of at
    most ``BUILD_CHUNK`` entries where its width allows."""
    widths = _table_widths(counts, BUILD_CHUNK)
    for width in np.unique(widths).tolist():
        of_width = np.flatnonzero(widths == width)
        step = max(BUILD_CHUNK // width, 1)
        for first in range(0, len(of_width), step):
            yield width, of_width[first:first + step]


def _table_widths(counts, chunk):
    """Padded table width for nodes of ``counts`` items: the smallest of 4, 6, 8, 12,
    16, 24, ... that holds them (above 4 items padding wastes under a third), but a
    class whose table would have fewer than ``chunk / 4`` entries joins the next wider
    one, and nodes that fit one ``chunk`` at the widest share one table: there the
    calls would cost more than the padding saved."""
    widest = int(counts.max(initial=1))
    if len(counts) * widest <= chunk:
        return np.full(len(counts), widest)
    # Class 2 p - 1 is 3 2**(p - 2) wide, class 2 p is 2**p: counted by bincount, not
    # sorted by np.unique (0.32 against 0.54 ms for 10k nodes).
    counts = np.maximum(counts, 4)
    power = np.ceil(np.log2(counts)).astype(np.int64)
    label = 2 * power - (counts <= 3 << (power - 2))
    sizes = np.bincount(label)
    classes = np.flatnonzero(sizes)
    width = np.where(classes % 2, 3 << (classes // 2 - 1), 1 << (classes // 2))
    # Small classes join the next wider one (by label: a width for every class).
    merged = classes.copy()
    total = sizes[classes]
    for i in range(len(classes) - 1):
        if total[i] * width[i] < chunk // 4:
            merged[merged == merged[i]] = merged[i + 1]
            total[i + 1] += total[i]
    target = np.zeros(len(sizes), dtype=np.int64)
    target[classes] = width[np.searchsorted(classes, merged)]
    return target[label]
