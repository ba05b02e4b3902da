"""A user's closed lumen surface, axis along z: inlet at its min z, outlet at its max z.

The lumen is cut by the planes z_min + dz and z_max - dz of its bounding box, so the open ends
are flat grid planes; that axial extent is divided into whole voxels
(:func:`~fvsolver.geometry.domain.fitted_grid`).  trimesh reads STL, OBJ, PLY, OFF and glTF
surfaces; every other surface format meshio reads (VTK .vtk / .vtu / .vtp, Gmsh .msh,
Medit .mesh, Abaqus .inp, Exodus, XDMF, ...: what VMTK, Gmsh, FEniCS and OpenFOAM users
have) is read by meshio, its triangles (quadrilaterals split in two) becoming the surface.
The signed distance comes from VTK's implicit poly-data distance (through pyvista).  All
three are imported here only.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from ..errors import CaseError, GeometryError
from ..params import param
from .domain import Geometry, fitted_grid
from .robots import check_robots, explicit_robots
from .vessel import Vessel, register

#: no blood vessel spans more than this [m]: a larger lumen is a file in other units
MAX_SPAN = 2.0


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


#: the surface formats trimesh reads itself; meshio reads the others
TRIMESH_FORMATS = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")


def _read_meshio(path: Path):
    """The triangles of a surface file meshio reads (quadrilaterals split along a
    diagonal), as a trimesh.Trimesh with duplicate vertices merged."""
    import meshio
    import trimesh

    m = meshio.read(path)
    tris = [c.data for c in m.cells if c.type == "triangle"]
    tris += [q[:, [0, 1, 2]] for c in m.cells if c.type == "quad" for q in (c.data,)]
    tris += [q[:, [0, 2, 3]] for c in m.cells if c.type == "quad" for q in (c.data,)]
    if not tris:
        kinds = sorted({c.type for c in m.cells}) or ["none"]
        raise GeometryError("geometry.path", f"{path} holds no surface triangles or "
                            f"quadrilaterals (cells: {', '.join(kinds)}); give the lumen's "
                            "closed boundary surface")
    return trimesh.Trimesh(np.asarray(m.points, float)[:, :3], np.concatenate(tris),
                           process=True)


def _load(path: Path):
    """The checked surface in ``path`` (read once per file version: the grid and the build
    both ask for it)."""
    if not path.is_file():
        raise GeometryError("geometry.path", f"file not found: {path}")
    st = path.stat()
    return _read(str(path.resolve()), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=4)
def _read(name: str, _mtime: int, _size: int):
    import trimesh

    path = Path(name)
    try:
        if path.suffix.lower() in TRIMESH_FORMATS:
            mesh = trimesh.load(path, force="mesh")
        else:
            mesh = _read_meshio(path)
    except GeometryError:
        raise
    except Exception as err:  # the readers raise many types for unreadable files
        raise GeometryError("geometry.path", f"cannot read {path}: {err}") from None
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise GeometryError("geometry.path", f"cannot read {path}: no triangles found")
    bodies = int(getattr(mesh, "body_count", 1))
    if bodies > 1:  # overlapping tubes in one file would be voxelized as more channels
        raise GeometryError("geometry.path", f"{path} holds {bodies} separate surfaces; give "
                            "the lumen as one closed surface (unite overlapping parts "
                            "first)")
    if not mesh.is_watertight:
        raise GeometryError("geometry.path", f"{path} is not a closed (watertight) surface")
    if mesh.volume < 0:
        mesh.invert()
    _check_simple(mesh, path)
    return mesh


#: points per axis of the lattice over the bounding box on which a surface's inside is
#: sampled, and the mismatch (in lattice spacings times the surface area) refused
INSIDE_LATTICE, INSIDE_TOLERANCE = 40, 0.2


def inside_volume(mesh) -> tuple[float, float]:
    """(volume, lattice spacing h): the volume of the lattice cells over the bounding box
    whose centres the signed distance (:class:`MeshLumen`, as the grid sees it) puts
    inside, with h the cube root of one cell's volume."""
    lo, hi = mesh.bounds
    n = INSIDE_LATTICE
    axes = [lo[k] + (hi[k] - lo[k]) * (np.arange(n) + 0.5) / n for k in range(3)]
    phi = MeshLumen(np.asarray(mesh.vertices), np.asarray(mesh.faces))(
        *np.meshgrid(*axes, indexing="ij"))
    cell = float(np.prod(hi - lo)) / n ** 3
    return float(np.count_nonzero(phi < 0)) * cell, cell ** (1 / 3)


def _check_simple(mesh, path) -> None:
    """Refuse a self-intersecting surface.  The enclosed volume of the divergence theorem,
    V = (1/3) sum over triangles of (x . n) dA, is the integral of the winding number: it
    counts a region where the surface overlaps itself twice (and one turned inside out
    negatively), while the signed distance the grid is built from sees a region once or
    not at all.  So the two differ by the overlap.  On a simple surface they differ only by
    the lattice's sampling, measured below 0.05 h A (a cylinder, a sphere, 256 to 16384
    faces; h the lattice spacing, A the area); past INSIDE_TOLERANCE h A the surface is
    refused (two tubes overlapping by a twentieth of their width in one body: 0.62 h A).
    An overlap smaller than that goes unseen."""
    seen, h = inside_volume(mesh)
    mismatch = abs(seen - mesh.volume)
    if mismatch > INSIDE_TOLERANCE * h * mesh.area:
        raise GeometryError("geometry.path", f"{path} is a self-intersecting surface: it "
                            f"encloses {mesh.volume:.3g} m^3 counting overlaps twice, "
                            f"{seen:.3g} m^3 as the grid sees it; unite the overlapping "
                            "parts into one lumen first")


@register
@dataclass(frozen=True)
class StlLumen(Vessel):
    kind = "stl"
    case_defaults = {"robots.count": 0}
    grid_aligned_flow: ClassVar[bool] = False
    path: str = param("", None, "closed surface of the lumen, inlet at min z: STL, OBJ, "
                      "PLY, or any surface format meshio reads (.vtk, .vtu, .msh, ...)")

    def check(self, case) -> None:
        if not self.path:
            raise CaseError("geometry.path", "is required for kind = 'stl'")

    def _grid(self, mesh, case):
        h = case.grid.spacing
        lo, hi = mesh.bounds[0].copy(), mesh.bounds[1].copy()
        span = float(np.max(hi - lo))
        if span > MAX_SPAN:
            raise GeometryError("geometry.path", f"the lumen in {self.path} spans {span:g} m; "
                                "STL coordinates are read in metres (is the file in "
                                "micrometres or millimetres?)")
        lo[2] += h[2]
        hi[2] -= h[2]
        if hi[2] <= lo[2]:
            raise GeometryError("grid.spacing", f"dz = {h[2]:g} m leaves nothing of the "
                                f"lumen's {span:g} m length between its end planes")
        return fitted_grid(lo, hi, h)

    def grid(self, case):
        return self._grid(_load(Path(self.path)), case)

    def build(self, case) -> Geometry:
        mesh = _load(Path(self.path))
        grid = self._grid(mesh, case)
        # pyvista's implicit distance is negative inside for outward normals
        lumen = MeshLumen(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        robots = explicit_robots(case.robots)
        check_robots(robots, lumen, grid.origin, grid.upper, grid.spacing)
        x, y = grid.points(2)[:2]
        cell = grid.spacing[0] * grid.spacing[1]
        area_in = float((lumen(x, y, np.float64(grid.origin[2])) < 0).sum() * cell)
        area_out = float((lumen(x, y, np.float64(grid.upper[2])) < 0).sum() * cell)
        # 4 A / P on the inlet plane: the exact perimeter of the surface's section there,
        # the area of the inlet plane's fluid faces
        section = mesh.section(plane_origin=(0.0, 0.0, grid.origin[2]),
                               plane_normal=(0.0, 0.0, 1.0))
        perimeter = float(section.length) if section is not None else 0.0
        d_h = 4.0 * area_in / perimeter if perimeter > 0 else 0.0
        return Geometry(self, grid, lumen, robots, open_ends=True, inlet_area=area_in,
                        outlet_area=area_out, length=grid.upper[2] - grid.origin[2],
                        hydraulic_diameter=d_h)
