from dataclasses import dataclass

import numpy as np
import pytest

from treemocap.filter import FilterConfig, TreeFilter, log_normalize, occlusion_sigma, transition_logprior


@dataclass
class ToyTree:
    child_offsets: tuple
    features: tuple
    spread: tuple
    bias: tuple
    init_bias: tuple


def toy() -> ToyTree:
    # top: 2 nodes; middle: 4 (2 each); bottom: 6 (mid 0 -> 0,1; mid 1 -> 2; mid 2 -> 3,4; mid 3 -> 5)
    f_bot = np.zeros((6, 45), np.float32)
    f_bot[:, 0] = [0.0, 0.1, 0.2, 1.0, 1.1, 1.2]
    f_mid = f_bot[[0, 2, 3, 5]]
    f_top = f_bot[[0, 3]]
    return ToyTree((np.array([0, 2, 4]), np.array([0, 2, 3, 5, 6]), np.arange(7)),
                   (f_top, f_mid, f_bot), (0.0, 0.0, 0.0), (np.ones(2), np.ones(4), np.ones(6)), (np.ones(2), np.ones(4), np.ones(6)))


def test_first_update_is_prior_times_likelihood():
    tree = toy()
    lik_top = np.log([0.2, 0.8])
    f = TreeFilter(tree, FilterConfig(expand=(2, 4), keep=6, log_ratio=50))

    def lik(level, nodes):
        return lik_top[nodes] if level == 0 else np.zeros(nodes.size)

    diag = f.update(lik, np.full(15, 0.1))
    assert np.allclose(np.exp(diag.log_post[0]), [0.2, 0.8])
    # children split their parent's prior mass: bottom posterior with flat likelihood
    assert np.allclose(np.exp(diag.log_post[2]).sum(), 1.0)
    assert np.allclose(np.exp(diag.log_post[1]), [0.25, 0.25, 0.25, 0.25])
    assert set(f.nodes) == set(range(6))


def test_uniform_component_follows_node_weights():
    tree = toy()
    tree.init_bias = (np.array([1.0, 3.0]), np.ones(4), np.array([1.0, 3.0, 1.0, 1.0, 1.0, 1.0]))
    f = TreeFilter(tree, FilterConfig(expand=(2, 4), keep=6, log_ratio=50))
    diag = f.update(lambda level, nodes: np.zeros(nodes.size), np.full(15, 0.1))
    assert np.allclose(np.exp(diag.log_post[0]), [0.25, 0.75])
    post = dict(zip(diag.nodes[2], np.exp(diag.log_post[2])))
    # mid node 0 (prior 0.125) splits 1:3 between bottom nodes 0 and 1
    assert post[1] == pytest.approx(3 * post[0])
    assert sum(post.values()) == pytest.approx(1.0)


def test_pruning_skips_subtrees_of_unlikely_nodes():
    tree = toy()
    f = TreeFilter(tree, FilterConfig(expand=(1, 2), keep=6))
    seen = {}

    def lik(level, nodes):
        seen[level] = nodes
        return np.where(nodes == 1, 0.0, -30.0) if level == 0 else np.zeros(nodes.size)

    f.update(lik, np.full(15, 0.1))
    assert list(seen[1]) == [2, 3]  # only node 1's children
    assert set(seen[2]) <= {3, 4, 5}


def test_transition_prefers_nearby_nodes():
    tree = toy()
    f = TreeFilter(tree, FilterConfig(expand=(2, 4), keep=6, uniform=0.01, log_ratio=50))
    f.nodes, f.log_w = np.array([0]), np.array([0.0])
    diag = f.update(lambda level, nodes: np.zeros(nodes.size), np.full(15, 0.1))
    post_top = np.exp(diag.log_post[0])
    assert post_top[0] > 0.95  # feature distance 1.0 at sigma 0.1 is far
    assert f.best in (0, 1)


def test_transition_logprior_matches_brute_force():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 6)), rng.normal(size=(3, 6))
    w = log_normalize(rng.normal(size=3))
    s = rng.uniform(0.5, 2, size=6)
    brute = np.log([sum(np.exp(w[i] - 0.5 * (((a[j] - b[i]) / s) ** 2).sum()) for i in range(3)) for j in range(5)])
    assert np.allclose(transition_logprior(a, b, w, s), brute)


def test_occlusion_variance_switching():
    base = np.full(15, 0.02)
    occ = np.zeros(15, bool)
    occ[[4, 5]] = True
    s = occlusion_sigma(base, occ, 5.0)
    assert np.allclose(s[[4, 5]], 0.1) and np.allclose(np.delete(s, [4, 5]), 0.02)
    assert np.allclose(occlusion_sigma(base, occ, 1.0), base)


def test_widen_and_reset():
    f = TreeFilter(toy())
    f.nodes, f.log_w = np.array([0, 1]), np.log([0.9, 0.1])
    f.widen(2.0)
    w = np.exp(f.log_w)
    assert w.sum() == pytest.approx(1.0) and 0.5 < w[0] < 0.9
    f.reset()
    assert f.best == -1


def test_transition_logprior_of_selected_nodes_and_float32():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(9, 45)).astype(np.float32), rng.normal(size=(4, 45)).astype(np.float32)
    w = log_normalize(rng.normal(size=4))
    s = rng.uniform(0.5, 2, size=45)
    nodes = np.array([7, 2, 2, 0])
    full = transition_logprior(a.astype(np.float64), b.astype(np.float64), w, s)
    assert np.allclose(transition_logprior(a, b, w, s, nodes), full[nodes], rtol=1e-5)
