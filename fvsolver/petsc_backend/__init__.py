"""The PETSc backend: a case's Stokes flow and oxygen field solved on N MPI ranks.

    mpiexec -n N fvsolver run CASE.toml --set solver.backend='"petsc"'

    comm     the PETSc module, ranks, slabs, reductions, the global numbering by layers
    stokes   the MAC Stokes system by slabs, GMRES with a Schur field split
    oxygen   the oxygen balance by slabs (the flux projection on the ranks), CG or GMRES
             with AMG; the reduced uptakes and balance; rank 0's serial field and the
             per-rank pieces of fields.pvti

Importing this package does not import petsc4py (the command line asks for :func:`rank`
before it knows the backend).
"""

from .comm import barrier, rank
from .oxygen import PIECE_ARRAYS, oxygen_field, piece_files, solve_oxygen_petsc, write_piece
from .stokes import solve_flow_petsc

__all__ = ["PIECE_ARRAYS", "barrier", "oxygen_field", "piece_files", "rank",
           "solve_flow_petsc", "solve_oxygen_petsc", "write_piece"]
