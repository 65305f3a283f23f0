"""Axis-aligned boxes in float32, rounded outwards, and the squared distance to them."""

import numpy as np

from .vectors import gather


def outward_float32(low, high):
    """float32 copies of bounds rounded outwards, so the boxes only grow."""
    low32, high32 = low.astype(np.float32), high.astype(np.float32)
    # Every value moves out by at least one float32 step, more than the conversion's
    # half step: |x| 2**-23 is one to two steps, the smallest subnormal covers zero.
    # About ten times faster than nextafter where the conversion rounded inwards.
    step, tiny = np.float32(2.0 ** -23), np.float32(np.finfo(np.float32).smallest_subnormal)
    return low32 - (np.abs(low32) * step + tiny), high32 + (np.abs(high32) * step + tiny)


def box_table(low, high):
    """(6, k) float32 table of box bounds (rows low x, y, z, high x, y, z), rounded outwards."""
    low32, high32 = outward_float32(low, high)
    return np.ascontiguousarray(np.concatenate([low32.T, high32.T]))


def squared_box_distance(px, py, pz, table, nodes, slack):
    """Squared distance from float32 points to the boxes ``table[:, nodes]``, less ``slack``."""
    g = gather(table, nodes, axis=1)
    total = None
    slack = np.float32(slack)
    # Against an array of zeros: against the scalar 0, np.maximum takes 3 times as long
    # (numpy 1.26 and 2.x).
    zero = np.zeros(len(nodes), dtype=np.float32)
    for k, p in enumerate((px, py, pz)):
        gap = np.maximum(np.maximum(g[k] - p, p - g[k + 3]) - slack, zero)
        total = gap * gap if total is None else total + gap * gap
    return total
