"""STL export of any geometry's fluid boundary (a user's STL lumen is read in :mod:`.stl`).

The zero level set of phi is extracted with VTK's contour filter (through pyvista) and
written by trimesh; both are imported inside the functions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def surface_mesh(geometry, refine: int = 1):
    """The closed surface phi = 0 of the fluid domain (ends capped) as a ``trimesh.Trimesh``.

    phi is sampled at the nodes of the voxel grid refined ``refine`` times, padded by two
    nodes and closed at the open ends, then contoured (marching cubes / flying edges).
    """
    import pyvista as pv
    import trimesh

    g = geometry.grid
    h = np.asarray(g.spacing) / refine
    lo = np.asarray(g.origin) - 2 * h
    n = np.asarray(g.shape) * refine + 5
    axes = [lo[a] + h[a] * np.arange(n[a]) for a in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    phi = geometry.phi(x, y, z)
    zlo, zhi = g.origin[2], g.upper[2]
    phi = np.maximum(phi, np.maximum(zlo - z, z - zhi))  # cap the open ends
    img = pv.ImageData(dimensions=tuple(int(v) for v in n), spacing=tuple(h), origin=tuple(lo))
    img.point_data["phi"] = phi.ravel(order="F")
    surf = img.contour([0.0], scalars="phi").triangulate().clean()
    faces = surf.faces.reshape(-1, 4)[:, 1:]
    return trimesh.Trimesh(vertices=np.asarray(surf.points), faces=faces, process=True)


def export_stl(geometry, path: str | Path, refine: int = 1) -> Path:
    """Write the fluid-domain surface of ``geometry`` to an STL file."""
    path = Path(path)
    surface_mesh(geometry, refine).export(path)
    return path
