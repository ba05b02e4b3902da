"""The PETSc backend: a case's Stokes flow and oxygen field solved on N MPI ranks.

    mpiexec -n N fvsolver run CASE.toml --set solver.backend='"petsc"'

    comm     the PETSc module, ranks, slabs, reductions, the global numbering by layers
    stokes   the MAC Stokes system by slabs, GMRES with a Schur field split
    coarse   the pressure block's axial coarse space by the pieces of each layer
    oxygen   the oxygen balance by slabs (the flux projection on the ranks), CG or GMRES
             with AMG; rank 0's serial field (where gathered) and the per-rank pieces of
             fields.pvti
    newton   the nonlinear iterations: the serial driver (fvsolver.oxygen.iteration) in a
             vector space of each rank's rows, with GMRES and the AMG
    reduced  summary.json's totals and profiles reduced over the ranks

Importing this package does not import petsc4py (the command line asks for :func:`rank`
before it knows the backend).
"""

from .comm import any_rank, barrier, rank
from .oxygen import oxygen_field, piece_arrays, piece_files, solve_oxygen_petsc, write_piece
from .reduced import gather_fits
from .stokes import solve_flow_petsc

__all__ = ["any_rank", "barrier", "gather_fits", "oxygen_field", "piece_arrays",
           "piece_files", "rank", "solve_flow_petsc", "solve_oxygen_petsc", "write_piece"]
