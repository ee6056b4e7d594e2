"""Nadaraya-Watson regression of return on context: CURROT's performance model (ALGORITHM.md 1.6)."""
from __future__ import annotations

import numpy as np
_NEAREST_FALLBACK = 10
_CHUNK = 4096


class NadarayaWatson:
    """Gaussian-kernel mean of training returns over the neighbours of each query.

    Neighbours are the training points within 3h, at most int(0.5 * n_train) of them (a random subset
    when more fall inside), or the 10 nearest when none does; so far from the data the model
    extrapolates from the nearest points instead of returning nothing.
    """

    def __init__(
        self, contexts: np.ndarray, returns: np.ndarray, lengthscale: float, rng: np.random.Generator
    ) -> None:
        self.contexts = np.asarray(contexts, dtype=np.float64)
        self.returns = np.asarray(returns, dtype=np.float64)
        self.lengthscale = lengthscale
        self.radius = 3.0 * lengthscale
        self.max_neighbours = max(1, int(0.5 * self.contexts.shape[0]))
        self.rng = rng

    def predict(self, queries: np.ndarray) -> np.ndarray:
        """Predicted return for each query; any leading shape, last axis = context dim."""
        queries = np.asarray(queries, dtype=np.float64)
        flat = queries.reshape(-1, queries.shape[-1])
        out = np.concatenate([self._predict_rows(flat[i : i + _CHUNK]) for i in range(0, len(flat), _CHUNK)])
        return out.reshape(queries.shape[:-1])

    def _predict_rows(self, queries: np.ndarray) -> np.ndarray:
        sq_dists = (
            np.sum(queries**2, axis=1)[:, None]
            + np.sum(self.contexts**2, axis=1)[None, :]
            - 2.0 * queries @ self.contexts.T
        )
        np.maximum(sq_dists, 0.0, out=sq_dists)
        inside = sq_dists <= self.radius**2
        n_train = self.contexts.shape[0]
        too_many = np.flatnonzero(inside.sum(axis=1) > self.max_neighbours)
        if too_many.size:
            # A uniform random subset of the in-radius points: keep those with the smallest random keys.
            keys = np.where(inside[too_many], self.rng.random((too_many.size, n_train)), np.inf)
            keep = np.argpartition(keys, self.max_neighbours - 1, axis=1)[:, : self.max_neighbours]
            inside[too_many] = False
            inside[too_many[:, None], keep] = True
        empty = np.flatnonzero(~inside.any(axis=1))
        if empty.size:
            k = min(_NEAREST_FALLBACK, n_train)
            nearest = np.argpartition(sq_dists[empty], k - 1, axis=1)[:, :k]
            inside[empty[:, None], nearest] = True
        # Normalised kernel weights, shifted by each row's nearest neighbour (log-sum-exp stable).
        masked = np.where(inside, sq_dists, np.inf)
        shift = masked.min(axis=1, keepdims=True)
        weights = np.exp((shift - masked) / (2.0 * self.lengthscale**2))
        return (weights @ self.returns) / weights.sum(axis=1)
