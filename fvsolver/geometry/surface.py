"""STL surfaces: export any geometry's fluid boundary, voxelize a user's closed STL lumen.

trimesh reads and writes the STL files; the zero level set of phi is extracted with VTK's
contour filter (through pyvista), and a user's surface is turned into a signed distance with
VTK's implicit poly-data distance.  Both libraries are imported here only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import GeometryError
from ..grid import VoxelGrid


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


@dataclass(frozen=True)
class MeshLumen:
    """Signed distance of a closed triangulated surface (< 0 inside), via VTK."""

    vertices: np.ndarray
    faces: np.ndarray

    def __call__(self, x, y, z):
        import pyvista as pv

        shape = np.broadcast(x, y, z).shape
        pts = np.column_stack([np.broadcast_to(v, shape).ravel() for v in (x, y, z)])
        surf = pv.PolyData(self.vertices, np.hstack([np.full((len(self.faces), 1), 3),
                                                     self.faces]).ravel())
        cloud = pv.PolyData(pts).compute_implicit_distance(surf)
        return np.asarray(cloud["implicit_distance"]).reshape(shape)


def stl_geometry(case):
    """Voxelize a user's closed STL lumen.  Its axis must be z: inlet at min z, outlet max z.

    The lumen is cut by the planes z_min and z_max of its bounding box shrunk by one voxel, so
    the open ends are flat grid planes.
    """
    import trimesh

    from .robots import Robot, check_robots
    from .vessels import Geometry

    path = Path(case.geometry.path)
    if not path.is_file():
        raise GeometryError("geometry.path", f"file not found: {path}")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as err:  # trimesh raises many types for unreadable files
        raise GeometryError("geometry.path", f"cannot read {path}: {err}") from None
    if not mesh.is_watertight:
        raise GeometryError("geometry.path", f"{path} is not a closed (watertight) surface")
    if mesh.volume < 0:
        mesh.invert()
    h = case.grid.spacing
    lo, hi = mesh.bounds
    lo = lo.copy()
    hi = hi.copy()
    lo[2] += h[2]
    hi[2] -= h[2]
    nz = int(math.floor((hi[2] - lo[2]) / h[2]))
    hi[2] = lo[2] + nz * h[2]
    grid = VoxelGrid.covering(lo, hi, h)
    grid = VoxelGrid((grid.shape[0], grid.shape[1], nz), grid.spacing,
                     (grid.origin[0], grid.origin[1], lo[2]))
    # pyvista's implicit distance is negative inside for outward normals
    lumen = MeshLumen(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    robots = tuple(Robot(i, tuple(c), case.robots.radius)
                   for i, c in enumerate(case.robots.centers))
    check_robots(robots, lumen, grid.origin, grid.upper, h)
    x, y = grid.points(2)[:2]
    area_in = float((lumen(x, y, np.float64(grid.origin[2])) < 0).sum() * h[0] * h[1])
    area_out = float((lumen(x, y, np.float64(grid.upper[2])) < 0).sum() * h[0] * h[1])
    return Geometry("stl", grid, lumen, robots, True, area_in, area_out, hi[2] - lo[2])
