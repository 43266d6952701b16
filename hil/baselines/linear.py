"""The linear-systems numerics the LQR baseline is designed with, in numpy alone (scipy is not
a dependency): the matrix exponential, the zero-order-hold discretisation, the discrete
algebraic Riccati equation, and the Popov-Belevitch-Hautus tests that say why a design has no
stabilising solution.

- :func:`expm`: scaling and squaring with the degree-13 Padé approximant (Higham, "The
  scaling and squaring method for the matrix exponential revisited", SIAM J. Matrix Anal.
  Appl. 26(4), 2005, Algorithm 2.3, with its lower degrees for small norms): backward error
  at most the unit roundoff.
- :func:`zoh`: ``Phi = e^{A Ts}``, ``Gamma = int_0^Ts e^{A s} ds B`` as the blocks of the
  exponential of ``[[A, B], [0, 0]] Ts`` (Van Loan 1978): exact for an input held over the
  tick.
- :func:`dare`: the structure-preserving doubling algorithm (Chu, Fan, Lin & Wang,
  "Structure-preserving algorithms for periodic discrete-time algebraic Riccati equations",
  Int. J. Control 77(8), 2004; Lin & Xu 2006 for the proof of quadratic convergence): each
  iteration doubles the horizon of the Riccati recursion, so a loop sampled 1000 times
  faster than its slowest closed-loop mode converges in some twenty iterations where the
  plain recursion would need tens of thousands.
- :func:`uncontrollable_modes`, :func:`undetectable_modes`: PBH rank tests of the modes in
  the closed right half-plane (continuous time) that an input cannot move or a cost does not
  see; either leaves the Riccati equation without a stabilising solution.

Pure: arrays in, arrays out.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["expm", "zoh", "dare", "dare_residual", "uncontrollable_modes",
           "undetectable_modes"]

# Higham 2005, Table 2.3: the largest 1-norm for which the degree-m Padé approximant is
# accurate to the unit roundoff in double precision.
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1,
          9: 2.097847961257068e0, 13: 5.371920351148152e0}
_PADE = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
        110880.0, 3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
         129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
         40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}


def expm(A: np.ndarray) -> np.ndarray:
    """``e^A`` of a square real matrix (scaling and squaring, Padé; module docstring).

    Parameters
    ----------
    A : ndarray, shape (n, n)

    Returns
    -------
    ndarray, shape (n, n)
    """
    A = np.asarray(A, dtype=np.float64)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"expm needs a square matrix, got shape {A.shape}")
    if not np.isfinite(A).all():
        raise ValueError("expm needs a finite matrix")
    eye = np.eye(n)
    norm = float(np.abs(A).sum(axis=0).max()) if n else 0.0
    A2 = A @ A
    for m in (3, 5, 7, 9):
        if norm <= _THETA[m]:
            b = _PADE[m]
            U = b[1] * eye
            V = b[0] * eye
            P = eye
            for k in range(1, (m + 1) // 2):
                P = P @ A2
                U = U + b[2 * k + 1] * P
                V = V + b[2 * k] * P
            U = A @ U
            return np.linalg.solve(V - U, V + U)
    s = max(0, int(math.ceil(math.log2(norm / _THETA[13]))))
    if s:
        A = A / 2.0 ** s
        A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    b = _PADE[13]
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
             + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 \
        + b[0] * eye
    R = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        R = R @ R
    return R


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma)`` of ``x' = A x + B u`` with ``u`` held over ``Ts`` seconds:
    ``x_{k+1} = Phi x_k + Gamma u_k``, exactly (the exponential of the augmented matrix)."""
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * Ts)
    return E[:n, :n].copy(), E[:n, n:].copy()


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-14,
         max_iter: int = 100) -> tuple[np.ndarray, int]:
    """The stabilising solution ``X`` of ``X = A^T X A - A^T X B (R + B^T X B)^-1 B^T X A + Q``
    by the structure-preserving doubling algorithm, and the iterations it took.

    ``A_0 = A``, ``G_0 = B R^-1 B^T``, ``H_0 = Q``; then, with ``W = I + G_k H_k``,
    ``A_{k+1} = A_k W^-1 A_k``, ``G_{k+1} = G_k + A_k W^-1 G_k A_k^T``,
    ``H_{k+1} = H_k + A_k^T H_k W^-1 A_k``; ``H_k`` converges to ``X`` (quadratically when
    ``(A, B)`` is stabilisable and ``(A, Q)`` detectable), ``A_k`` to 0.

    Raises
    ------
    ArithmeticError
        When ``H_k`` has not settled to ``tol`` (relative, 1-norm) in ``max_iter`` iterations
        or stops being finite.
    """
    A = np.asarray(A, dtype=np.float64)
    n = A.shape[0]
    eye = np.eye(n)
    G = B @ np.linalg.solve(R, B.T)
    G = 0.5 * (G + G.T)
    H = 0.5 * (Q + Q.T)
    Ak = A.copy()
    for k in range(1, max_iter + 1):
        W = eye + G @ H
        WA = np.linalg.solve(W, Ak)          # W^-1 A_k
        WG = np.linalg.solve(W, G)           # W^-1 G_k
        H_next = H + Ak.T @ H @ WA
        G = G + Ak @ WG @ Ak.T
        Ak = Ak @ WA
        H_next = 0.5 * (H_next + H_next.T)
        G = 0.5 * (G + G.T)
        if not np.isfinite(H_next).all():
            raise ArithmeticError(f"the doubling iteration diverged at iteration {k}")
        change = np.abs(H_next - H).sum(axis=0).max()
        size = np.abs(H_next).sum(axis=0).max()
        H = H_next
        if change <= tol * size:
            return H, k
    raise ArithmeticError(f"the doubling iteration did not settle in {max_iter} iterations")


def dare_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                  X: np.ndarray) -> np.ndarray:
    """``A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q``: zero at a solution."""
    BX = B.T @ X
    return A.T @ X @ A - X - (BX @ A).T @ np.linalg.solve(R + BX @ B, BX @ A) + Q


def uncontrollable_modes(A: np.ndarray, B: np.ndarray, rtol: float = 1e-7
                         ) -> list[tuple[complex, np.ndarray]]:
    """The modes of ``x' = A x + B u`` in the closed right half-plane no input moves (PBH:
    ``[A - lambda I, B]`` loses rank), each as ``(eigenvalue, left null vector)``.

    ``rtol`` scales the rank threshold with the norm of ``[A, B]``; it stays above the
    error of an eigenvalue of a Jordan block (the square root of the unit roundoff).
    """
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(np.hstack([A, B]), 2)))
    wl, vl = np.linalg.eig(A.T)
    out = []
    for i in range(n):
        lam = complex(wl[i])
        if lam.real <= -rtol * scale:
            continue
        M = np.hstack([A - lam * np.eye(n), B])
        u, s, _ = np.linalg.svd(M)
        if s[-1] <= rtol * scale:
            out.append((lam, u[:, -1]))
    return out


def undetectable_modes(A: np.ndarray, C: np.ndarray, rtol: float = 1e-7
                       ) -> list[tuple[complex, np.ndarray]]:
    """The modes of ``A`` in the closed right half-plane that ``C x`` does not see (PBH:
    ``[A - lambda I; C]`` loses rank), each as ``(eigenvalue, right null vector)``."""
    return [(lam, w.conj()) for lam, w in uncontrollable_modes(A.T, C.T, rtol)]
