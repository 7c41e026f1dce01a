"""Quadratic forms of a map's covariance over many rows, by BLAS products.

``np.einsum`` with three operands and no ``optimize`` loops over every index in C without
BLAS: diag(M C Mᵀ) as ``einsum("ij,jk,ik->i", M, C, M)`` does m·P² products in that loop.
The same sums as (M C) row by row with M (one BLAS product, then m·P products) are equal to
rounding and 6–9 times faster at a map's sizes (3 × 1331 and 3 × 4368 rows, 51 parameters:
bench/einsum_products.py; docs/testing.md, "Suite time", session 10).
"""

from __future__ import annotations

import numpy as np


def row_variances(M: np.ndarray, C: np.ndarray) -> np.ndarray:
    """diag(M C Mᵀ) for rows M (m, P) and a covariance C (P, P): each row's variance, (m,)."""
    return np.einsum("ij,ij->i", M @ C, M)


def point_variances(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The variance of each coordinate, (n, 3), of A θ for design matrices A (n, 3, P) and a
    covariance C (P, P) of θ: the diagonals of A_n C A_nᵀ."""
    return np.einsum("nij,nij->ni", A @ C, A)


def point_covariances(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """A_n C A_nᵀ, (n, 3, 3): the covariance of A θ at each position, for design matrices A
    (n, 3, P) and a covariance C (P, P) of θ."""
    return (A @ C) @ A.transpose(0, 2, 1)


__all__ = ["point_covariances", "point_variances", "row_variances"]
