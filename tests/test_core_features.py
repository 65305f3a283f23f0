"""Which feature of a triangle a closest point lies on, and the signs that depend on it:
pseudo-normal signs at sharp, unevenly fanned vertices and edges of a closed mesh equal
the exact inside test (and the winding number's)."""

import numpy as np
import pytest

import core

STRUCTURES = list(core.STRUCTURES.values())


def split_tetrahedron(fan=12, height=10.0):
    """A tall thin tetrahedron (tip at (0, 0, height), base corners on the unit circle)
    whose side over the first base edge is split into ``fan`` thin triangles along that
    edge (and the base fanned to match), closed and outward: the tip's and the split
    edge's ends' fans are very uneven. Returns vertices, triangles and the four planes
    (unit outward normal, offset) of the solid."""
    base = np.array([[np.cos(a), np.sin(a), 0.0] for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)])
    tip = np.array([0.0, 0.0, height])
    along = [base[0] + (base[1] - base[0]) * k / fan for k in range(fan + 1)]  # along[0] is base[0], along[-1] base[1]
    vertices = np.vstack([along, base[2:], tip[None]])
    b2, top = fan + 1, fan + 2
    triangles = [(k, k + 1, top) for k in range(fan)]  # the split side
    triangles += [(fan, b2, top), (b2, 0, top)]  # the two whole sides
    triangles += [(k + 1, k, b2) for k in range(fan)]  # the base, fanned from its third corner
    triangles = np.array(triangles)
    centre = vertices.mean(axis=0)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - centre) > 0
    assert outward.all()  # every face turned out, as written
    solid = [base[0], base[1], base[2]]
    planes = []
    for p, q, r in ((solid[0], solid[1], tip), (solid[1], solid[2], tip), (solid[2], solid[0], tip),
                    (solid[1], solid[0], solid[2])):
        n = np.cross(q - p, r - p)
        n /= np.linalg.norm(n)
        planes.append((n, float(n @ p)))
    return vertices, triangles, planes


def _inside(points, planes):
    """The exact answer for a convex solid, and how far each point is from its nearest plane."""
    heights = np.stack([points @ n - d for n, d in planes], axis=1)
    return (heights < 0).all(axis=1), np.abs(heights).min(axis=1)


@pytest.mark.parametrize("structure_cls", STRUCTURES, ids=lambda cls: cls.__name__)
@pytest.mark.parametrize("around", ["tip", "split edge end", "split edge"])
def test_pseudonormal_signs_at_sharp_uneven_fans_equal_the_exact_inside(structure_cls, around):
    vertices, triangles, planes = split_tetrahedron()
    centre = {"tip": vertices[-1], "split edge end": vertices[0], "split edge": (vertices[0] + vertices[12]) / 2}[around]
    rng = np.random.default_rng(7)
    points = centre + rng.normal(scale=0.3, size=(20000, 3))
    inside, clearance = _inside(points, planes)
    clear = clearance > 1e-9  # off the surface: the sign is defined
    assert inside[clear].any() and not inside[clear].all()
    structure = structure_cls(vertices, triangles)
    signed = structure.signed_distances(points).distances
    np.testing.assert_array_equal((signed < 0)[clear], inside[clear])
    winding = structure.winding_numbers(points)
    np.testing.assert_array_equal((winding > 0.5)[clear], inside[clear])
