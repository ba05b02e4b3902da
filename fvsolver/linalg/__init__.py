"""Linear algebra: multigrid V-cycles, Krylov solvers, the Stokes saddle-point solve.

    multigrid   geometric Galerkin multigrid on voxel grids, Ruge-Stueben levels, VCycle
    krylov      MINRES (own, true-residual stopping) and scipy's GMRES / CG wrapped alike
    blocks      the block preconditioner and saddle-point product on both cores
    saddle      solve_saddle: MINRES + block multigrid for Stokes
"""

from .krylov import KrylovResult, SolveInfo, krylov_solve, minres_p
from .multigrid import VCycle, amg_hierarchy, geometric_hierarchy
from .saddle import solve_saddle

__all__ = ["KrylovResult", "SolveInfo", "VCycle", "amg_hierarchy", "geometric_hierarchy",
           "krylov_solve", "minres_p", "solve_saddle"]
