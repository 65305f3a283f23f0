"""The seed's covariance tree: a binary tree of oriented boxes."""

import numpy as np

from ..kernels.boxes import outward_float32
from ..kernels.frames import moment_sums, principal_frames
from ..kernels.vectors import gather
from ..tree.build import BUILD_CHUNK, build_tree
from ..tree.flat_tree import padded_positions, run_starts, segment_chunks, segment_positions
from ..validation import check_count, check_length
from .search_structure import SearchStructure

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


class CovarianceTree(SearchStructure):
    """Binary tree whose nodes are boxes aligned with their contents' principal axes.

    A node's frame comes from the eigenvectors of the covariance of its items' sort
    points (triangle centroids, or the cloud points); items go left or right by the
    sign of their sort point's local x coordinate (x is the axis of largest variance,
    origin at the centroid). Every second level saves the covariance: a node takes its
    parent's frame turned a quarter turn about z (x becomes the parent's y), and so
    splits across its parent's split (the halves of a patch are cut into quarters).
    Each node bounds all corners of its triangles in its own frame, so the lower bound
    is the exact distance to an oriented box.

    Parameters
    ----------
    leaf_size : int, default 8
        Nodes with at most this many items are leaves (the seed's ``minCount``).
    min_diagonal : float, default 0.0
        Nodes whose axis-aligned box of corners has at most this diagonal are leaves
        (the seed's ``minDiag``).
    exact_box_items : int, default 32
        Inner nodes with at most this many items also bound their corners exactly, as
        leaves do; larger ones bound the leaf boxes beneath them, which overshoot. With
        32 (against 0) queries on 1k-248k triangles ran 5-12% faster and builds took
        at most 5% longer; for building once and querying many times, 512 made queries
        on 4k-1M triangles 6-13% faster than 0 and builds 10-30% longer (measured before
        nodes took their children's boxes where they share axes; now 512 against 32
        costs about 3% more build time at 62k triangles for 8% fewer box tests).
    """

    defaults = {"leaf_size": 8, "min_diagonal": 0.0, "exact_box_items": 32}

    def _check_options(self):
        check_count("leaf_size", self.options["leaf_size"])
        check_length("min_diagonal", self.options["min_diagonal"])
        check_count("exact_box_items", self.options["exact_box_items"], minimum=0)

    def _build(self, items):
        # Structure-of-arrays: long 1D arrays are several times faster than (m, 3) rows.
        corners = items.corner_columns
        # The levels split float32 sort points: half the bytes to move and compute (builds
        # 5-11% faster at 248k-1M triangles, the same work for queries after them); a
        # power of two scales them to about unit size, so that the moments' squares
        # neither overflow nor underflow (its exponent clipped for subnormal extents).
        scale = np.ldexp(1.0, -max(int(np.frexp(self._extent)[1]), -1000))
        sort = [(c * scale).astype(np.float32) for c in sum(corners) / len(corners)]
        leaf_size = self.options["leaf_size"]
        min_diagonal = self.options["min_diagonal"]
        frames, split_offsets = [], []
        # Per depth: the frames of the dividing nodes in node order, and how many nodes
        # the calls so far have handled.
        dividing, handled = {}, {}

        def split(values, seg, counts, depth):
            ids, coords = values[0], values[1:]
            splits = counts > leaf_size
            if min_diagonal > 0:
                own = [c[:, ids] for c in corners]
                low = np.minimum.reduceat(np.minimum.reduce(own), seg, axis=1)
                high = np.maximum.reduceat(np.maximum.reduce(own), seg, axis=1)
                splits &= np.linalg.norm(high - low, axis=0) > min_diagonal
            first = handled.get(depth, 0)
            handled[depth] = first + len(counts)
            if not first:  # a new level: the one above is complete, older ones are done
                dividing.pop(depth - 2, None)
            own_frames = depth % FRAME_EVERY == 0
            # Only dividing nodes need a frame here (a leaf's comes from its corners);
            # small trees pay per call, so the common case, where all divide, masks nothing.
            every = bool(splits.all())
            divide = slice(None) if every else np.flatnonzero(splits)
            owned = counts[divide]
            kept = coords if every else [c[np.repeat(splits, counts)] for c in coords]
            starts = np.cumsum(owned) - owned
            if own_frames:  # leaves keep the identity until their corners' frames replace it
                mean, dividing_frames = principal_frames(moment_sums([kept], starts, owned), owned)
                if every:
                    rotation = dividing_frames
                else:
                    rotation = np.broadcast_to(np.eye(3), (len(counts), 3, 3)).copy()
                    rotation[divide] = dividing_frames
            else:
                # A dividing node always has two children: node i of this level is a
                # child of the (i // 2)-th dividing node of the level above.
                if not first:
                    dividing[depth - 1] = np.concatenate(dividing[depth - 1])
                parent = dividing[depth - 1][(first + np.arange(len(counts))) // 2]
                rotation = np.stack([parent[:, 1], -parent[:, 0], parent[:, 2]], axis=1)
                dividing_frames = rotation if every else rotation[divide]
            if (depth + 1) % FRAME_EVERY:  # the next level turns these frames
                dividing.setdefault(depth, []).append(dividing_frames)
            frames.append(rotation)
            # Which side of the plane through the centroid, normal to the x axis.
            axis = dividing_frames[:, 0]
            axis32 = axis.astype(np.float32)
            x = kept[0] * np.repeat(axis32[:, 0], owned)
            x += kept[1] * np.repeat(axis32[:, 1], owned)
            x += kept[2] * np.repeat(axis32[:, 2], owned)
            if own_frames:
                plane = mean[0] * axis[:, 0] + mean[1] * axis[:, 1] + mean[2] * axis[:, 2]
            else:
                plane = np.add.reduceat(x, starts) / owned if owned.size else np.zeros(0)
            if every:
                split_offsets.append(plane)
            else:
                split_offsets.append(np.zeros(len(counts)))  # leaves have no split plane
                split_offsets[-1][divide] = plane
            return x >= np.repeat(plane.astype(np.float32), owned), 2, splits

        expected_depth = int(np.ceil(np.log2(max(items.count / leaf_size, 1))))
        tree, order = yield from build_tree(sort, split, expected_depth=expected_depth)
        rotation = np.concatenate(frames)
        self._set_split_planes(tree, rotation, np.concatenate(split_offsets) / scale)
        self._rotation = rotation  # until _finish_build gives the leaves theirs
        self._refit_plan = None
        return tree, order

    def _finish_build(self):
        # Leaves bound only a few triangles, whose centroids alone leave the frame
        # arbitrary (two coplanar triangles give a line): use all their corners, each
        # leaf's as one point set, in cache-sized chunks of leaves. In leaf order the
        # items' corner columns hold every leaf's corners as one slice.
        tree, rotation = self.tree, self._rotation
        del self._rotation
        leaves = tree.leaves_in_item_order
        counts = tree.item_count[leaves]
        corners = self._items.corner_columns
        ends = np.cumsum(counts)
        for first, last in segment_chunks(counts, BUILD_CHUNK):
            lo, hi = ends[first - 1] if first else 0, ends[last - 1]
            own = [list(corner[:, lo:hi]) for corner in corners]
            fan = counts[first:last]
            rotation[leaves[first:last]] = principal_frames(moment_sums(own, np.cumsum(fan) - fan, fan), len(corners) * fan)[1]
        # Row 3 i + j: component j of every node's axis i, contiguous for the fits and
        # bounds (the frames stay fixed through refits).
        self._axes = np.ascontiguousarray(rotation.reshape(len(rotation), 9).T)

    def _set_split_planes(self, tree, rotation, offsets):
        """Each inner node's split plane: x axis and centroid offset along it.

        The seeding descent goes to the query's own side of each split (child boxes
        overlap, and near the surface a query is often inside both).
        """
        self._split = np.ascontiguousarray(np.concatenate([rotation[:, 0].T, offsets[None]]), dtype=np.float32)

    def _seed_side(self, px, py, pz, nodes):
        g = gather(self._split, nodes, axis=1)
        return px * g[0] + py * g[1] + pz * g[2] >= g[3]

    def _fit_bounds(self, refit=False):
        """Exact boxes for the leaves (and inner nodes up to ``exact_box_items``) from
        their triangles' corners, then each other inner node's box around the leaf boxes
        beneath it, or from its children's where they share its axes; a refit of a large
        tree takes the boxes ``REFIT_LEVELS`` levels down instead, and a refit fits no
        inner node exactly (still enclosing; 24-41% more bound tests after it at 62k-1M
        triangles)."""
        if not refit:
            plan = self._fit_plan(False)
        else:  # the tree never changes: the first refit's plan serves every later one
            plan = self._refit_plan = self._refit_plan or self._fit_plan(True)
        count, steps = plan
        k = self.tree.node_count
        # Zeros, not garbage, in the inner nodes until their boxes are set (a refit
        # stores every node's vectors first).
        low = np.zeros((k, 3))
        high = np.zeros((k, 3))
        vectors = _BoxVectors(self._axes, low, high, count)
        for step, arguments in steps:
            if step == "extents":
                self._corner_extents(arguments, low, high)
            elif step == "store":
                vectors.store(*arguments)
            elif step == "union":
                self._union_of_boxes(arguments, vectors, low, high)
            else:
                self._merge_turned(arguments, low, high)
        # float32 rows: the frame's 9 entries (x, y, z axes), then low x, y, z, high x, y, z
        # rounded outwards; the query's slack covers the rotation's rounding.
        self._low, self._high = low, high
        low32, high32 = outward_float32(low, high)
        rows = list(self._axes) + list(low32.T) + list(high32.T)
        self._boxes = np.empty((len(rows), k), dtype=np.float32)
        for row, values in zip(self._boxes, rows):
            row[:] = values

    def _fit_plan(self, refit):
        """What :meth:`_fit_bounds` does, as index arrays that depend on the tree alone:
        ``(vector count, steps)``, each step ``(kind, arguments)`` for the method of
        that kind. A refit's plan, kept, made later refits 14-22% faster (1k-248k
        triangles) and holds about 20 bytes per triangle."""
        tree = self.tree
        k = tree.node_count
        # Leaves in item order: their items are then 0..m-1, in the corners' own order.
        leaves = tree.leaves_in_item_order
        steps = [("extents", self._extent_tables(leaves, refit))]
        inner = np.flatnonzero(tree.child_count > 0)
        # Nodes whose children both divide, in frames that are the node's turned, take
        # their box from the children's (see _merge_turned); the others are fitted.
        first = tree.first_child[inner]
        depth_of = np.repeat(np.arange(tree.depth + 1), np.diff(tree.level_start))
        turned = ((depth_of[inner] + 1) % FRAME_EVERY != 0) & (tree.child_count[first] > 0) & (tree.child_count[first + 1] > 0)
        merged, fitted = inner[turned], inner[~turned]
        exact_items = 0 if refit else self.options["exact_box_items"]
        if exact_items:  # small inner nodes from their corners too
            steps.append(("extents", self._extent_tables(fitted[tree.item_count[fitted] <= exact_items], False)))
        unioned = fitted[tree.item_count[fitted] > exact_items]
        # Every other inner node: the union of the leaf boxes beneath it, each projected
        # into the node's frame (no box of boxes compounding up the levels).
        # Small trees: the levels' call overhead would cost more than the pairs saved.
        levels = REFIT_LEVELS if refit and len(leaves) >= _REFIT_MIN_LEAVES else tree.depth + 1
        # Nodes less than ``levels`` above the deepest level take the leaves beneath them.
        top = max(tree.depth + 1 - levels, 0)
        if not top:  # every inner node from the leaves: their vectors in leaf order
            steps += [("store", (slice(None), leaves)),
                      ("union", self._union_chunks([(np.arange(len(leaves)), leaves, unioned)])),
                      ("merge", self._merge_batches(merged))]
            return len(leaves), steps
        # Vectors by node id, stored as each level's boxes are set.
        bottom = slice(tree.level_start[top], None)
        steps += [("store", (slice(None), slice(None))),
                  ("union", self._union_chunks([(leaves, leaves, fitted[fitted >= bottom.start])])),
                  ("merge", self._merge_batches(merged[merged >= bottom.start])),
                  ("store", (bottom, bottom))]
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
            steps += [("union", self._union_chunks(batch)),
                      ("merge", self._merge_batches(merged[(merged >= done.start) & (merged < done.stop)])),
                      ("store", (done, done))]
        return k, steps

    def _merge_batches(self, nodes):
        """For :meth:`_merge_turned`: ``(nodes, left children)`` batches, each node after
        any of its children that is among ``nodes``."""
        tree = self.tree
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

    def _merge_turned(self, batches, low, high):
        """Set the boxes of nodes from their two children's, where the children's frames
        are the node's turned a quarter about z (``batches`` from :meth:`_merge_batches`).

        The children's axes are the node's y, -x and z, so the node's extremes are
        their extremes, without projecting anything: as tight as the children's boxes
        (tighter than the leaf boxes' union where they fit their corners)."""
        for part, left in batches:
            lo = np.minimum(low[left], low[left + 1])
            hi = np.maximum(high[left], high[left + 1])
            low[part] = np.stack([-hi[:, 1], lo[:, 0], lo[:, 2]], axis=1)
            high[part] = np.stack([-lo[:, 1], hi[:, 0], hi[:, 2]], axis=1)

    def _extent_tables(self, nodes, distinct):
        """For :meth:`_corner_extents`: ``(nodes, vertices)`` tables of small nodes,
        (width, nodes) vertex indices of their items' corners, each node padded with its
        last item. Nodes go in classes of similar size (see _table_widths): half the
        time of padding every leaf to the largest. With ``distinct`` each vertex comes
        once per node, padded with its last one, in classes by those counts: triangles
        share corners (a leaf of 6 has about 9 distinct of 18), which halves the fits
        but costs a sort, so refits, which keep the tables, take those."""
        tree = self.tree
        corner_vertices = self._items.corner_vertices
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

    def _corner_extents(self, tables, low, high):
        """Set ``low``, ``high`` of the nodes of ``tables`` (from :meth:`_extent_tables`)
        to the extremes of their triangles' corners in their own frames (exact)."""
        vertices = self._items.vertex_columns
        # The axes broadcast over each table and the extremes reduce over its rows,
        # several times faster than repeats and reduceat.
        for part, rows in tables:
            own = gather(vertices, rows, axis=1)  # (3, width, nodes)
            for i in range(3):
                axis = gather(self._axes[3 * i:3 * i + 3], part, axis=1)
                values = own[0] * axis[0] + own[1] * axis[1] + own[2] * axis[2]
                low[part, i] = values.min(axis=0)
                high[part, i] = values.max(axis=0)

    def _union_chunks(self, problems):
        """For :meth:`_union_of_boxes`: ``(nodes, members per node, member rows, segment
        starts)`` chunks for ``(rows, members, nodes)`` triples: ``members`` (their
        vectors at ``rows``) in item order, covering the items of each of the ``nodes``."""
        tree = self.tree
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

    def _union_of_boxes(self, chunks, vectors, low, high):
        """Set the boxes of nodes (in their own frames) around the boxes of the members
        beneath them (``chunks`` from :meth:`_union_chunks`)."""
        axes = self._axes
        for part, fan, below, seg in chunks:
            lc = gather(vectors.centre, below, axis=1)
            la = gather(vectors.half_axes, below, axis=2)
            for i in range(3):
                n = np.repeat(gather(axes[3 * i:3 * i + 3], part, axis=1), fan, axis=1)
                c = n[0] * lc[0] + n[1] * lc[1] + n[2] * lc[2]
                h = sum(np.abs(n[0] * a[0] + n[1] * a[1] + n[2] * a[2]) for a in la)
                low[part, i] = np.minimum.reduceat(c - h, seg)
                high[part, i] = np.maximum.reduceat(c + h, seg)

    def _lower_bound(self, px, py, pz, nodes, slack):
        g = gather(self._boxes, nodes, axis=1)
        total = None
        slack = np.float32(slack)
        # Against an array of zeros: against the scalar 0, np.maximum takes 3 times as long
        # (numpy 1.26 and 2.x): this bound 6% faster on the pairs of 100k queries at 4k triangles.
        zero = np.zeros(len(nodes), dtype=np.float32)
        for k in range(3):
            local = px * g[3 * k] + py * g[3 * k + 1] + pz * g[3 * k + 2]
            gap = np.maximum(np.maximum(g[9 + k] - local, local - g[12 + k]) - slack, zero)
            total = gap * gap if total is None else total + gap * gap
        return total

    def _node_box_frames(self, depth):
        nodes = self.tree.level(depth)
        return self._axes[:, nodes].T.reshape(-1, 3, 3), self._low[nodes], self._high[nodes]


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
