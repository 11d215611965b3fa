"""Tree-based Bayesian filter: a discrete posterior over bottom-level tree nodes, updated per frame.

Per frame (paper, eqs. 1-3, 8, 9):

* **prior** of a node ``j`` of level ``l``: ``(1 - eps) * T_j + eps * U_j`` with the
  transition term ``T_j ~ sum_i w_i N(f_j; f_i, Sigma_l)`` over the previous posterior
  ``{(i, w_i)}`` (first-order Gaussian in pose space: ``f`` are the 15 joint positions
  relative to the root's ground point, metres; ``Sigma_l`` diagonal, per joint, learned from
  mocap, times ``m`` for joints of occluded parts (eq. 9), plus the level's cluster spread),
  and ``U`` a uniform mixture (weighted per node, e.g. towards facing the camera) that
  lets the filter start without initialisation and recover after a loss;
* **likelihood** ``exp(-d^2 / (2 sigma^2))`` of the silhouette distance ``d`` (eq. 3), from
  the caller's callback (the tracker's sigma is relative to the frame's best distance);
* coarse to fine: the whole top level is evaluated; only the children of nodes whose
  posterior is within a factor of the best (and among the best ``expand``) are evaluated at
  the next level. The bottom level's best nodes form the new posterior.

The filter does not know images: the caller gives a likelihood callback per level.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numba
import numpy as np

#: Share of the previous posterior the transition prior sums over (the rest is negligible).
PRIOR_MASS = 0.999
#: log(0) stand-in that keeps arithmetic finite.
_LOG_ZERO = -1e30


@dataclass(frozen=True)
class FilterConfig:
    """Filter parameters.

    Attributes
    ----------
    uniform : float
        Weight ``eps`` of the uniform component of the prior.
    occlusion_factor : float
        ``m`` of eq. 9: standard-deviation factor of occluded parts (1 disables).
    expand : (int, int)
        Most nodes expanded at the top and middle level.
    keep : int
        Bottom-level nodes carried to the next frame.
    log_ratio : float
        A node is expanded only if its log-posterior is within this of the best.
    motion_scale : float
        Multiplies the learned per-joint motion standard deviation (the tracker also scales
        it by the time between frames).
    """

    uniform: float = 0.05
    occlusion_factor: float = 5.0
    expand: tuple[int, int] = (24, 48)
    keep: int = 48
    log_ratio: float = 12.0
    motion_scale: float = 1.0


class FilterTree(Protocol):
    """What the filter needs of a tree (``treemocap.tree.PoseTree`` adapted by the tracker)."""

    child_offsets: tuple[np.ndarray, np.ndarray, np.ndarray]  # per level, (n_l + 1,)
    features: tuple[np.ndarray, np.ndarray, np.ndarray]  # per level, (n_l, 45) float32 metres
    spread: tuple[float, float, float]  # per level, std of a cluster's poses about its node, m
    bias: tuple[np.ndarray, np.ndarray, np.ndarray]  # per level (n_l,): weights of the uniform component
    init_bias: tuple[np.ndarray, np.ndarray, np.ndarray]  # the same when the filter has no posterior yet


#: ``likelihood(level, nodes) -> log-likelihood (M,)`` of the nodes of a level; the nodes of
#: a lower level are always children of nodes evaluated at the level above.
Likelihood = Callable[[int, np.ndarray], np.ndarray]


def smallest(values: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` smallest of ``values`` (1-D), ascending, ties by index."""
    if k >= values.size:
        return np.argsort(values, kind="stable")
    part = np.argpartition(values, k - 1)[:k]
    return part[np.lexsort((part, values[part]))]


def log_normalize(logw: np.ndarray) -> np.ndarray:
    """Log-weights shifted so that ``exp`` sums to 1."""
    m = logw.max()
    return logw - (m + np.log(np.exp(logw - m).sum()))


@numba.njit(cache=True, fastmath=True)
def _transition_kernel(features, nodes, prev_scaled, prev_logw, inv_sigma, out):  # pragma: no cover - numba
    M, D = nodes.size, inv_sigma.size
    K = prev_scaled.shape[0]
    f = np.empty(D)
    x = np.empty(K)
    for a in range(M):
        row = features[nodes[a]]
        for d in range(D):
            f[d] = row[d] * inv_sigma[d]
        best = -np.inf
        for k in range(K):
            d2 = 0.0
            for d in range(D):
                e = f[d] - prev_scaled[k, d]
                d2 += e * e
            x[k] = prev_logw[k] - 0.5 * d2
            best = max(best, x[k])
        acc = 0.0
        for k in range(K):
            acc += np.exp(x[k] - best)
        out[a] = best + np.log(acc)


def transition_logprior(features: np.ndarray, prev_features: np.ndarray, prev_logw: np.ndarray,
                        sigma: np.ndarray, nodes: np.ndarray | None = None) -> np.ndarray:
    """Log of ``sum_i w_i N(f_j; f_i, diag(sigma^2))`` up to a constant.

    Parameters
    ----------
    features : (N, 3J) float ndarray
        Node features.
    prev_features : (K, 3J) float ndarray
        Nodes of the previous posterior.
    prev_logw : (K,) float ndarray
        Their normalized log-weights.
    sigma : (3J,) float ndarray
        Per-coordinate standard deviation, metres.
    nodes : (M,) int ndarray, optional
        Rows of ``features`` that are candidates (default: all).

    Returns
    -------
    (M,) float64 ndarray
    """
    idx = np.arange(len(features), dtype=np.int64) if nodes is None else np.asarray(nodes, np.int64)
    inv = 1.0 / np.asarray(sigma, np.float64)
    out = np.empty(idx.size)
    _transition_kernel(np.ascontiguousarray(features), idx, np.ascontiguousarray(prev_features * inv),
                       np.asarray(prev_logw, np.float64), inv, out)
    return out


@dataclass
class FilterStep:
    """Diagnostics of one update: the nodes evaluated and their posteriors per level."""

    nodes: list[np.ndarray]
    log_post: list[np.ndarray]
    log_lik: list[np.ndarray]


class TreeFilter:
    """Posterior over bottom-level nodes of a pose tree.

    Attributes
    ----------
    nodes : (K,) int64 ndarray
        Bottom-level nodes with posterior mass (empty before the first update).
    log_w : (K,) float64 ndarray
        Their normalized log-posteriors.
    """

    def __init__(self, tree: FilterTree, config: FilterConfig = FilterConfig()) -> None:
        self.tree = tree
        self.config = config
        self.nodes = np.zeros(0, np.int64)
        self.log_w = np.zeros(0)

    def reset(self) -> None:
        """Forget the posterior (next update starts from the uniform prior)."""
        self.nodes = np.zeros(0, np.int64)
        self.log_w = np.zeros(0)

    def _prior(self, level: int, nodes: np.ndarray, joint_sigma: np.ndarray,
               uniform_logw: np.ndarray) -> np.ndarray:
        cfg = self.config
        if self.nodes.size == 0:
            return uniform_logw
        sig = np.sqrt(joint_sigma ** 2 + self.tree.spread[level] ** 2)
        sig = np.repeat(sig, 3)
        # the nodes that hold all but a negligible share of the posterior
        order = np.argsort(-self.log_w, kind="stable")
        mass = np.cumsum(np.exp(self.log_w[order]))
        held = order[:int(np.searchsorted(mass, PRIOR_MASS)) + 1]
        trans = transition_logprior(self.tree.features[level], self.tree.features[2][self.nodes[held]],
                                    self.log_w[held], sig, nodes)
        trans = log_normalize(trans)
        return np.logaddexp(np.log1p(-cfg.uniform) + trans, np.log(cfg.uniform) + uniform_logw)

    def update(self, likelihood: Likelihood, joint_sigma: np.ndarray) -> FilterStep:
        """One predict-and-update step.

        Parameters
        ----------
        likelihood : callable
            See :data:`Likelihood`.
        joint_sigma : (J,) float ndarray
            Per-joint transition standard deviation for this frame, metres (occlusion
            inflation already applied by :func:`occlusion_sigma`).

        Returns
        -------
        FilterStep
        """
        cfg = self.config
        tree = self.tree
        n_top = tree.child_offsets[0].size - 1
        nodes = np.arange(n_top, dtype=np.int64)
        bias = tree.init_bias if self.nodes.size == 0 else tree.bias
        uni = log_normalize(np.log(np.maximum(bias[0], 1e-300)))
        diag = FilterStep([], [], [])
        for level in range(3):
            prior = self._prior(level, nodes, joint_sigma, uni)
            ll = likelihood(level, nodes)
            post = log_normalize(prior + ll)
            diag.nodes.append(nodes)
            diag.log_post.append(post)
            diag.log_lik.append(ll)
            if level == 2:
                break
            order = smallest(-post, cfg.expand[level])
            order = order[post[order] >= post[order[0]] - cfg.log_ratio]
            offs = tree.child_offsets[level]
            counts = offs[nodes[order] + 1] - offs[nodes[order]]
            children = np.concatenate([np.arange(offs[n], offs[n + 1]) for n in nodes[order]])
            # The uniform component of a child: its parent's share, split among the siblings
            # by their own weights (a cluster can hold front and back views alike).
            nodes = children.astype(np.int64)
            w = np.maximum(bias[level + 1][nodes], 1e-300)
            sums = np.add.reduceat(w, np.concatenate([[0], np.cumsum(counts)[:-1]]))
            uni = log_normalize(np.repeat(uni[order] - np.log(sums), counts) + np.log(w))
        keep = smallest(-post, cfg.keep)
        keep = keep[post[keep] >= post[keep[0]] - cfg.log_ratio]
        self.nodes = nodes[keep]
        self.log_w = log_normalize(post[keep])
        return diag

    def widen(self, factor: float) -> None:
        """Flatten the posterior (log-weights times ``1/factor``) when no observation came."""
        if self.log_w.size:
            self.log_w = log_normalize(self.log_w / factor)

    @property
    def best(self) -> int:
        """The MAP bottom node (-1 before the first update)."""
        return int(self.nodes[np.argmax(self.log_w)]) if self.nodes.size else -1


def occlusion_sigma(base_sigma: np.ndarray, occluded_joints: np.ndarray, factor: float) -> np.ndarray:
    """Eq. 9: per-joint standard deviation, times ``factor`` for occluded joints.

    Parameters
    ----------
    base_sigma : (J,) float ndarray
    occluded_joints : (J,) bool ndarray
    factor : float
        ``m`` (1 turns occlusion handling off).

    Returns
    -------
    (J,) float ndarray
    """
    return np.where(occluded_joints, base_sigma * factor, base_sigma)
