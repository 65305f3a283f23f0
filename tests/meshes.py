"""Test meshes and helpers shared by the core tests (the oracles are in oracle.py)."""

import numpy as np

import closest_surface as core

#: Every search structure: the consistency suite runs over each.
STRUCTURES = list(core.STRUCTURES.values())


def small_leaves(structure_cls):
    """Options that make every structure split small meshes into several levels."""
    return {
        core.CovarianceTree: {"leaf_size": 2},
        core.SphereOctree: {"min_count": 2},
        core.BucketGrid: {"bucket_size": 1},
    }.get(structure_cls, {})


def run_steps(steps):
    """Everything a generator yields, and the value it returns."""
    yielded = []
    while True:
        try:
            yielded.append(next(steps))
        except StopIteration as stop:
            return yielded, stop.value


def random_mesh(rng, n_vertices=200, n_triangles=400):
    vertices = rng.normal(size=(n_vertices, 3))
    triangles = rng.integers(0, n_vertices, size=(n_triangles, 3))
    return vertices, triangles


def mesh_or_cloud(seed, cloud, n_vertices, n_triangles, n_points):
    """A random mesh (or its vertices as a cloud: triangles None) and query points."""
    rng = np.random.default_rng(seed)
    vertices, triangles = random_mesh(rng, n_vertices, n_triangles)
    return rng, vertices, None if cloud else triangles, rng.normal(size=(n_points, 3)) * 1.5


def sphere_mesh(n=24):
    """A UV sphere of unit radius (closed, with many queries' exact ties at poles)."""
    theta = np.linspace(0, np.pi, n)[1:-1]
    phi = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0, 0, 1], ring, [0, 0, -1]])
    rows, cols = len(theta), len(phi)
    idx = 1 + np.arange(rows * cols).reshape(rows, cols)
    tris = [[0, idx[0, j], idx[0, (j + 1) % cols]] for j in range(cols)]
    for i in range(rows - 1):
        for j in range(cols):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, (j + 1) % cols], idx[i, (j + 1) % cols]
            tris += [[a, b, c], [a, c, d]]
    last = len(vertices) - 1
    tris += [[last, idx[-1, (j + 1) % cols], idx[-1, j]] for j in range(cols)]
    return vertices, np.array(tris)
