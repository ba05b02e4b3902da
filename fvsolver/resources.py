"""What a run will cost, estimated before anything is spent, and refused when it cannot fit.

The estimate is linear in the cells of the voxel grid's box (known from the case alone,
before any mask or matrix exists):

    peak ~ BASE + n_cells * per_cell,   per_cell = STOKES (Stokes flow) or OXYGEN (otherwise)

calibrated on the measured peaks of ``fvsolver bench`` (summed PSS of the process tree): C1
Stokes 0.39 GB at 1.4e5 cells and 2.17 GB at 1.1e6 (1840 B per cell between them; the GMRES
basis of 16 saddle-point vectors is 0.34 GB of it at 1.1e6), the C1
plasma oxygen stage 0.97 GB and C2 red cells 1.1 GB at 1.1-1.3e6 cells (860-870 B per cell);
the constants round these up by about 10 %.  Those boxes were ~78 % fluid.  A kind whose box
is mostly solid estimates its fluid share f by sampling its lumen
(:meth:`~fvsolver.geometry.vessel.Vessel.fluid_fraction`; the Y-vein's inclined branches
leave f = 0.18), and is charged BOX + f per_cell / 0.78 per box cell: on the half Y-vein at
50 um (2.0e6 box cells) 1.35 GB against 1.06 GB measured (maximum RSS of a whole run with
Stokes).  A run whose estimate exceeds the limit (default
80 % of this machine's memory) is refused as bad input, naming ``grid.spacing``.

On the PETSc backend each rank holds its slab: the estimate is per rank,

    rank peak ~ BASE + (f n_cells / ranks) * per_fluid_cell,

with per_fluid_cell PETSC_STOKES or PETSC_OXYGEN on one rank and the PARALLEL ones on more
(an MPIAIJ matrix's off-process part, ghosts, the parallel AMG), f the box's fluid share
(FITTED_FLUID where a kind does not estimate it), and the limit applies to the ranks this
machine runs (their count from the MPI launcher's environment, else all of them).
Calibrated on maximum RSS per rank (README, "PETSc backend"), summed over a machine's
ranks: with Stokes 3.5 kB per fluid cell on one rank (half Y-vein, 50 um) and 3.7-3.9 kB
(25 um), 4.9 kB per fluid cell of a rank on 2 and 4 ranks (50 um) and 5.9 kB on 2 (25 um:
8.1 + 9.7 GB for 3.0e6 fluid cells); still fluid 1.0 and 1.7 kB (sphere in a box, 2.1e6
cells, 1 and 2 ranks).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass

from .errors import CaseError

log = logging.getLogger(__name__)

BLOOD_DENSITY = 1.05e3  # [kg/m^3], for the Reynolds number only (the flow model has none)
#: Stokes flow neglects inertia: past this Reynolds number the velocities are said to be
#: approximate (the shipped veins, Re ~ 4, are within it) ...
RE_WARN = 10.0
#: ... and past this no steady laminar flow exists to approximate: refused
RE_MAX = 2000.0


def check_flow_regime(case, width: float) -> float:
    """The Reynolds number rho U D / mu of the case's flow, D = ``width``, the vessel's
    extent across its axis: a warning past RE_WARN, CaseError on flow.mean_speed past
    RE_MAX.  Returns Re (0 without flow)."""
    if case.flow.model == "none":
        return 0.0
    re_ = BLOOD_DENSITY * case.flow.mean_speed * width / case.flow.viscosity
    if re_ > RE_MAX:
        raise CaseError("flow.mean_speed", f"{case.flow.mean_speed:g} m/s in a {width:.3g} m "
                        f"vessel is Reynolds number {re_:.3g}: far past the Stokes regime "
                        f"(and past laminar flow, Re ~ {RE_MAX:g}); a speed in blood vessels "
                        "is mm/s to m/s")
    if re_ > RE_WARN:
        log.warning("flow.mean_speed: Reynolds number %.3g (%.3g m/s, %.3g m): Stokes flow "
                    "neglects the inertia that matters here; the velocities are approximate", re_,
                    case.flow.mean_speed, width)
    return re_

BASE = 0.2e9  # interpreter, numpy, scipy, VTK [bytes]
STOKES = 2000.0  # bytes per box cell with Stokes flow (matrices, multigrid, GMRES basis)
OXYGEN = 1000.0  # bytes per box cell otherwise (mesh, Jacobian, AMG levels, GMRES basis)
DEFAULT_FRACTION = 0.8
# kinds that estimate their box's fluid share (``Vessel.fluid_fraction``): BOX bytes per box
# cell (masks, apertures, signed distances) plus the per-cell costs above per fluid cell,
# scaled from the boxes they were measured on, which were FITTED_FLUID fluid
BOX = 100.0
FITTED_FLUID = 0.78
# the PETSc backend, bytes per fluid cell of a rank (module docstring): one rank, more ranks
PETSC_STOKES, PETSC_STOKES_PARALLEL = 4000.0, 6000.0
PETSC_OXYGEN, PETSC_OXYGEN_PARALLEL = 1100.0, 2000.0


def machine_memory() -> int:
    import psutil

    return int(psutil.virtual_memory().total)


def default_limit() -> int:
    return int(DEFAULT_FRACTION * machine_memory())


def parse_size(key: str, text: str) -> int:
    """'8G', '500M', '2.5GB', '1e9' -> bytes (binary units: K = 1024)."""
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*([kKmMgGtT]?)[iI]?[bB]?\s*", str(text))
    try:
        value = float(m.group(1)) * 1024 ** " KMGT".index(m.group(2).upper() or " ")
    except (AttributeError, ValueError):
        raise CaseError(key, f"must be a size such as 8G or 500M (got {text!r})") from None
    if not value > 0:
        raise CaseError(key, f"must be > 0 (got {text!r})")
    return int(value)


@dataclass(frozen=True)
class Launch:
    """The MPI launch this process belongs to: its ``rank``, the ranks in all (``size``)
    and on this machine (``local``); rank 0 of 1 outside one."""

    rank: int = 0
    size: int = 1
    local: int = 1


def mpi_launch(env=None) -> Launch:
    """:class:`Launch` from the launcher's own environment: Open MPI's OMPI_COMM_WORLD_*,
    MPICH / Hydra's PMI_RANK, PMI_SIZE and MPI_LOCALNRANKS.  The one rule of every part that
    asks (the command line before it knows the backend, the memory estimate, the PETSc
    backend before petsc4py is imported).  A batch allocation's task count (SLURM_NTASKS)
    is not a launch: a batch script runs fvsolver in one process until mpiexec or srun
    starts the ranks, which set these variables."""
    import os

    env = os.environ if env is None else env

    def first(*keys, default):
        return next((int(env[k]) for k in keys if str(env.get(k, "")).isdigit()), default)

    size = first("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", default=1)
    local = first("OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS", default=size)
    return Launch(first("OMPI_COMM_WORLD_RANK", "PMI_RANK", default=0), size,
                  min(local, size))


def mpi_ranks() -> tuple[int, int]:
    """(ranks in all, ranks on this machine) of this process's launch (:func:`mpi_launch`)."""
    launch = mpi_launch()
    return launch.size, launch.local


def estimate_rank_memory(case, grid, ranks: int) -> int:
    """Peak memory [bytes] of one of ``ranks`` PETSc ranks solving ``case`` on ``grid``
    (module docstring)."""
    stokes = case.flow.model == "stokes"
    if ranks > 1:
        per_cell = PETSC_STOKES_PARALLEL if stokes else PETSC_OXYGEN_PARALLEL
    else:
        per_cell = PETSC_STOKES if stokes else PETSC_OXYGEN
    fraction = case.geometry.fluid_fraction(case)
    fluid = grid.n_cells * (FITTED_FLUID if fraction is None else fraction)
    return int(BASE + fluid / ranks * per_cell)


def estimate_peak_memory(case, grid) -> int:
    """Peak memory [bytes] of solving ``case`` on ``grid`` (module docstring)."""
    per_cell = STOKES if case.flow.model == "stokes" else OXYGEN
    fraction = case.geometry.fluid_fraction(case)
    if fraction is None:
        return int(BASE + grid.n_cells * per_cell)
    return int(BASE + grid.n_cells * (BOX + fraction * per_cell / FITTED_FLUID))


def gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_resources(case, limit: int | None = None) -> tuple[int, int]:
    """Refuse (CaseError on grid.spacing) a case whose estimated peak memory exceeds
    ``limit`` (None: 80 % of this machine's); returns (estimate, limit) [bytes]."""
    limit = default_limit() if limit is None else limit
    if case.grid.mode == "axisymmetric":
        check_flow_regime(case, 2 * case.geometry.radius)
        grid = case.geometry.rz_grid(case)
        need = int(BASE + grid.n_cells * OXYGEN)
        if need > limit:
            raise CaseError("grid.wall_spacing", f"the r-z grid has {grid.n_cells:.3g} rings "
                            f"({grid.nr} x {grid.nz}), an estimated {gb(need)} of memory, more "
                            f"than the limit {gb(limit)} (--max-memory to change)")
        return need, limit
    grid = case.geometry.grid(case)
    check_flow_regime(case, min(grid.upper[a] - grid.origin[a] for a in (0, 1)))
    box = " x ".join(f"{n * h:.3g}" for n, h in zip(grid.shape, grid.spacing))
    if case.solver.backend == "petsc":
        ranks, here = mpi_ranks()
        rank_need = estimate_rank_memory(case, grid, ranks)
        need = rank_need * here
        if need > limit:
            raise CaseError("grid.spacing", f"{list(case.grid.spacing)} m makes "
                            f"{grid.n_cells:.3g} cells over the {box} m box, an estimated "
                            f"{gb(rank_need)} on each of {ranks} rank{'s' * (ranks > 1)}, "
                            f"{gb(need)} for the {here} on this machine, more than the limit "
                            f"{gb(limit)} (more machines, or --max-memory to change)")
        return need, limit
    need = estimate_peak_memory(case, grid)
    if need > limit:
        raise CaseError("grid.spacing", f"{list(case.grid.spacing)} m makes {grid.n_cells:.3g} "
                        f"cells over the {box} m box, an estimated {gb(need)} of memory, more "
                        f"than the limit {gb(limit)} (--max-memory to change)")
    return need, limit


#: rough solve times per box cell on this machine (two cores), for a study's time estimate
#: only: ``fvsolver bench`` (2026-12-21) C1 Stokes 16.5 s and plasma oxygen 9.1 s at 1.1e6
#: cells, the straight vein's red-cell Newton 26 s at 1.3e6 voxels; rounded
STOKES_SECONDS, OXYGEN_SECONDS, RED_CELL_SECONDS = 15e-6, 8e-6, 20e-6


def solve_seconds(case) -> tuple[float, float]:
    """(flow, oxygen) seconds one point of ``case`` should take here, from the box's cells
    (the r-z rings in the axisymmetric mode) and the rates above: a guess to within a
    factor of two, for saying how long a study will run before it starts."""
    if case.grid.mode == "axisymmetric":
        cells = case.geometry.rz_grid(case).n_cells
    else:
        cells = case.geometry.grid(case).n_cells
        fraction = case.geometry.fluid_fraction(case)
        if fraction is not None:
            cells *= fraction / FITTED_FLUID
    flow = cells * STOKES_SECONDS if case.flow.model == "stokes" else 0.0
    rate = RED_CELL_SECONDS if case.oxygen.red_cells else OXYGEN_SECONDS
    return flow, cells * rate if case.oxygen.enabled else 0.0


def duration(seconds: float) -> str:
    """'40 s', '12 min', '3.1 h', '2.5 days'."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


#: glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def reuse_freed_memory() -> bool:
    """Let this process's allocator reuse freed blocks instead of returning them to the
    kernel at once (glibc only; False where it cannot be set).

    Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also freezes
    glibc's mmap threshold at 128 KiB: every temporary array the solvers make (0.1-10 MB)
    is then a fresh mmap whose pages fault in on first touch.  Measured on C1 at
    dx = 0.25 um in one process: 1.1e6 minor page faults and 9.5 s of Stokes against 8e4
    and 6.2 s without it (oxygen 2.9 s against 1.4 s).  Here blocks up to 32 MiB (glibc's
    largest mmap threshold) come from the heap and up to 128 MiB of free heap is kept.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, 32 << 20)) and \
            bool(libc.mallopt(_M_TRIM_THRESHOLD, 128 << 20))
    except (OSError, AttributeError):
        return False
