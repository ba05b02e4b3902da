"""Linear algebra: multigrid V-cycles, Krylov solvers, the Stokes saddle-point solve.

    multigrid   geometric Galerkin multigrid on voxel grids, VCycle
    classical   the setup of classical (Ruge-Stueben) AMG levels from pyamg's kernels
    krylov      own right-preconditioned GMRES (true-residual stopping); scipy's GMRES / CG
    blocks      the block preconditioner and saddle-point product on both cores
    saddle      solve_saddle: GMRES + block-triangular multigrid preconditioner for Stokes
    direct      DirectSolver: sparse LU of the 2-D systems, its factors kept across steps
"""

from .krylov import KrylovResult, SolveInfo, gmres_p, krylov_solve
from .multigrid import VCycle, amg_hierarchy, geometric_hierarchy
from .saddle import solve_saddle

__all__ = ["KrylovResult", "SolveInfo", "VCycle", "amg_hierarchy", "geometric_hierarchy",
           "gmres_p", "krylov_solve", "solve_saddle"]
