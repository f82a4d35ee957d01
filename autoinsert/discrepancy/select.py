"""Model selection on the whitened, linearized problem: greedy forward selection, bootstrap, aliasing.

All quantities are whitened (each row's residual and columns multiplied by its
noise whitening matrix), so under the noise model the residual equations are
independent N(0, 1) and chi-square statistics apply directly.

Forward selection adds, at each step, the candidate that lowers the fit-split
chi-square most, and accepts it only when

- the F-test of that drop has p < ``alpha`` (Bonferroni over the candidates);
- the effect, fitted on the fit split, lowers the held-out chi-square by more
  than held-out noise explains: for the change d in held-out predictions the
  improvement 2 d.r - d.d has standard deviation 2|d| under the null, and its
  z-score must exceed ``z_holdout``.

Candidates whose columns cannot be told apart on this log (cosine above
``alias_cos``) are grouped before selection; a candidate that the already
selected ones explain (its Schur complement below ``1 - alias_cos**2``) is not
tried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["SelectionConfig", "Step", "greedy", "bootstrap_inclusion", "alias_groups"]


@dataclass(frozen=True)
class SelectionConfig:
    alpha_family: float = 0.01  # F-test level per step, shared over the candidates
    z_holdout: float = 1.0  # held-out improvement, in null standard deviations
    alias_cos: float = 0.995  # columns closer than this cannot be told apart
    max_effects: int = 16
    alpha_lack_of_fit: float = 1e-3  # structured residual left (F-test against smooth patterns)
    bootstrap: int = 100
    min_inclusion: float = 0.8


@dataclass(frozen=True)
class Step:
    index: int  # candidate column
    delta_chi2_fit: float
    p_value: float
    z_holdout: float
    delta_chi2_holdout: float


def _solve(G: np.ndarray, g: np.ndarray, S: list[int]) -> np.ndarray:
    if not S:
        return np.zeros(0)
    return np.linalg.solve(G[np.ix_(S, S)], g[S])


def greedy(G: np.ndarray, g: np.ndarray, bb: float, n_eq: float, Ah: np.ndarray, bh: np.ndarray,
           allowed: list[int], cfg: SelectionConfig) -> list[Step]:
    """Forward selection from the fit Gram matrix ``G = A^T A``, ``g = A^T b``, ``bb = b.b`` over ``n_eq``
    equations; ``Ah``, ``bh`` are the held-out equations. Columns are assumed normalized on the fit split."""
    K = len(allowed)
    if K == 0:
        return []
    alpha = cfg.alpha_family / K
    S: list[int] = []
    steps: list[Step] = []
    theta = np.zeros(0)
    chi2 = bb
    rh = bh.copy()
    diagG = np.diag(G)
    tried = 0
    while len(S) < cfg.max_effects and tried < 4 * cfg.max_effects:
        tried += 1
        best, best_drop, best_theta = -1, 0.0, None
        for c in allowed:
            if c in S:
                continue
            if diagG[c] <= 0:
                continue
            if S:
                GS = G[np.ix_(S, S)]
                v = G[S, c]
                try:
                    schur = diagG[c] - v @ np.linalg.solve(GS, v)
                except np.linalg.LinAlgError:
                    continue
                if schur < (1.0 - cfg.alias_cos**2) * diagG[c]:
                    continue  # explained by what is already selected
            T = S + [c]
            try:
                th = np.linalg.solve(G[np.ix_(T, T)], g[T])
            except np.linalg.LinAlgError:
                continue
            new = bb - g[T] @ th
            drop = chi2 - new
            if drop > best_drop:
                best, best_drop, best_theta = c, drop, th
        if best < 0 or best_theta is None:
            break
        new_chi2 = chi2 - best_drop
        dof = max(n_eq - len(S) - 1, 1.0)
        F = best_drop / max(new_chi2 / dof, 1e-300)
        p = float(stats.f.sf(F, 1, dof))
        T = S + [best]
        d = Ah[:, T] @ best_theta - (Ah[:, S] @ theta if S else 0.0)
        dn = float(np.linalg.norm(d))
        dh = float(2.0 * d @ rh - d @ d)
        z = dh / (2.0 * dn) if dn > 0 else 0.0
        if p > alpha or z < cfg.z_holdout:
            break
        steps.append(Step(best, float(best_drop), p, z, dh))
        S, theta, chi2 = T, best_theta, new_chi2
        # backward step: drop an earlier effect that the later ones have made redundant
        while len(S) > 1:
            worst, worst_rise, worst_theta = -1, np.inf, None
            for c in S[:-1]:
                R = [x for x in S if x != c]
                th = np.linalg.solve(G[np.ix_(R, R)], g[R])
                rise = (bb - g[R] @ th) - chi2
                if rise < worst_rise:
                    worst, worst_rise, worst_theta = c, rise, th
            dof = max(n_eq - len(S), 1.0)
            p_drop = float(stats.f.sf(worst_rise / max(chi2 / dof, 1e-300), 1, dof))
            if worst < 0 or p_drop <= alpha:
                break
            S = [x for x in S if x != worst]
            theta = worst_theta
            chi2 = chi2 + worst_rise
            steps = [st for st in steps if st.index != worst]
        rh = bh - Ah[:, S] @ theta
    return steps


def bootstrap_inclusion(A: np.ndarray, b: np.ndarray, eq_row: np.ndarray, fit_rows: np.ndarray, hold_rows: np.ndarray,
                        allowed: list[int], cfg: SelectionConfig, rng: np.random.Generator) -> np.ndarray:
    """Share of bootstrap resamples of the fit rows in which each column is selected.

    Each resample refits on rows drawn with replacement and judges the held-out
    criterion on the rows it left out plus the held-out split.
    """
    counts = np.zeros(A.shape[1])
    B = cfg.bootstrap
    if B <= 0:
        return np.ones(A.shape[1])
    n_rows = int(eq_row.max()) + 1 if eq_row.size else 0
    fit_rows = np.asarray(fit_rows, dtype=int)
    hold_mask_rows = np.zeros(n_rows, bool)
    hold_mask_rows[np.asarray(hold_rows, dtype=int)] = True
    for _ in range(B):
        draw = rng.integers(0, len(fit_rows), len(fit_rows))
        w_rows = np.zeros(n_rows)
        w_rows[fit_rows] = np.bincount(draw, minlength=len(fit_rows))
        w = w_rows[eq_row]
        h_rows = hold_mask_rows.copy()
        h_rows[fit_rows[w_rows[fit_rows] == 0]] = True
        h_eq = h_rows[eq_row]
        Aw = A * w[:, None]
        G = A.T @ Aw
        g = Aw.T @ b
        bb = float(b @ (w * b))
        scale = np.sqrt(np.maximum(np.diag(G), 1e-300))
        Gn = G / np.outer(scale, scale)
        gn = g / scale
        steps = greedy(Gn, gn, bb, float(w.sum()), A[h_eq] / scale, b[h_eq], allowed, cfg)
        for st in steps:
            counts[st.index] += 1
    return counts / B


def alias_groups(A: np.ndarray, idx: list[int], cos_limit: float) -> list[list[int]]:
    """Groups of columns (among ``idx``) whose pairwise |cosine| exceeds ``cos_limit`` (transitively)."""
    if not idx:
        return []
    X = A[:, idx]
    nrm = np.linalg.norm(X, axis=0)
    Xn = X / np.where(nrm > 0, nrm, 1.0)
    C = np.abs(Xn.T @ Xn)
    parent = list(range(len(idx)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(idx)):
        for j in range(i + 1, len(idx)):
            if C[i, j] > cos_limit:
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(len(idx)):
        groups.setdefault(find(i), []).append(idx[i])
    return [g for g in groups.values()]


def cosine_matrix(A: np.ndarray) -> np.ndarray:
    nrm = np.linalg.norm(A, axis=0)
    An = A / np.where(nrm > 0, nrm, 1.0)
    return An.T @ An
