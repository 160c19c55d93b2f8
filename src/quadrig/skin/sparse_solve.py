"""Sparse symmetric positive definite solves: SuperLU for small systems, CHOLMOD for large."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

__all__ = ["solve_spd", "CHOLMOD_MIN_SIZE"]

#: Systems at least this large are factorised by CHOLMOD (cholespy), smaller ones by SuperLU
#: (benchmarks/bench_skin.py times both on the same systems).
CHOLMOD_MIN_SIZE = 50_000


def solve_spd(A, rhs: np.ndarray, method: str | None = None) -> np.ndarray:
    """X with A X = rhs, one factorisation for all columns.

    Parameters
    ----------
    A : (n, n) scipy.sparse, symmetric positive definite.
    rhs : (n, k) float64.
    method : {"superlu", "cholmod"} or None (by size, see `CHOLMOD_MIN_SIZE`).

    Returns
    -------
    (n, k) float64.
    """
    if method is None:
        method = "cholmod" if A.shape[0] >= CHOLMOD_MIN_SIZE else "superlu"
    if method not in ("superlu", "cholmod"):
        raise ValueError(f"method: expected 'superlu', 'cholmod' or None, got {method!r}")
    A = sp.csc_matrix(A)
    rhs = np.ascontiguousarray(rhs, dtype=np.float64)
    if method == "cholmod":
        from cholespy import CholeskySolverD, MatrixType

        A.sort_indices()
        solver = CholeskySolverD(A.shape[0], A.indptr.astype(np.int32), A.indices.astype(np.int32),
                                 A.data.astype(np.float64), MatrixType.CSC)
        out = np.zeros_like(rhs)
        solver.solve(rhs, out)
        return out
    # A symmetric ordering and no pivoting (A is SPD); one-column panels suit these sparse factors.
    lu = spl.splu(A, permc_spec="MMD_AT_PLUS_A", panel_size=1, relax=1,
                  options=dict(SymmetricMode=True, DiagPivotThresh=0.0))
    return lu.solve(rhs)
