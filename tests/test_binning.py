"""Binned statistics of the evaluation equal a plain NumPy computation on the same recorded steps."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import obsjax
from obsjax import binning
from obsjax.agents.policy import make_policy
from obsjax.evaluation import make_evaluate


def _numpy_bins(spec, x, beta, skipped, alive):
    """Reference: loop over recorded steps, with np.histogram's own edges logic."""
    n, B = spec.n, spec.num_bins
    x, beta, skipped, w = (np.asarray(a, np.float64).reshape(-1, *np.shape(a)[2:]) for a in (x, beta, skipped, alive))
    w = w.reshape(-1)
    out = {
        "visits1": np.zeros((n, B)),
        "beta1": np.zeros((n, B, beta.shape[1])),
        "skip1": np.zeros((n, B, beta.shape[1])),
    }
    for v in range(n):
        edges = spec.edges(v)
        inside = (x[:, v] >= edges[0]) & (x[:, v] <= edges[-1])
        idx = np.clip(np.digitize(x[:, v], edges) - 1, 0, B - 1)
        for k in np.flatnonzero(inside & (w > 0)):
            out["visits1"][v, idx[k]] += w[k]
            out["beta1"][v, idx[k]] += w[k] * beta[k]
            out["skip1"][v, idx[k]] += w[k] * skipped[k]
    P = len(spec.pairs)
    out["visits2"] = np.zeros((P, B, B))
    out["skip2"] = np.zeros((P, B, B, beta.shape[1]))
    for p, (a, b) in enumerate(spec.pairs):
        H, _, _ = np.histogram2d(x[:, a], x[:, b], bins=[spec.edges(a), spec.edges(b)], weights=w)
        out["visits2"][p] = H
        for j in range(beta.shape[1]):
            out["skip2"][p, :, :, j] = np.histogram2d(
                x[:, a], x[:, b], bins=[spec.edges(a), spec.edges(b)], weights=w * skipped[:, j]
            )[0]
    return out


@pytest.mark.parametrize("env_id, scenario", [("CartPole-v1", "B"), ("Pendulum-v1", "A")])
def test_binned_statistics_equal_numpy_on_recorded_steps(env_id, scenario):
    env, params = obsjax.make(env_id, scenario)
    policy = make_policy(env, params)
    actor = policy.init(jax.random.PRNGKey(0))["actor"]
    ranges = obsjax.PRESETS[env_id].sensor_ranges
    spec = binning.make_spec([(lo * 0.5, hi * 0.5) for lo, hi in ranges], num_bins=6)  # some readings fall outside
    evaluate = make_evaluate(env, policy, 16, bins=spec, record=True, max_steps=60)
    out = evaluate(actor, jax.random.PRNGKey(1), params)
    rec = jax.tree.map(np.asarray, out.record)
    for basis, x in (("observed_bins", rec.observed), ("true_bins", rec.true)):
        ours = jax.tree.map(np.asarray, getattr(out, basis))
        ref = _numpy_bins(spec, x, rec.beta, rec.skipped, rec.alive)
        np.testing.assert_allclose(ours.visits1, ref["visits1"], atol=1e-4)
        np.testing.assert_allclose(ours.beta1, ref["beta1"], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(ours.skip1, ref["skip1"], atol=1e-4)
        np.testing.assert_allclose(ours.visits2, ref["visits2"], atol=1e-4)
        np.testing.assert_allclose(ours.skip2, ref["skip2"], atol=1e-4)
        assert ours.visits1.sum() > 0
    if scenario == "A":  # noisy readings spread further than true ones
        assert not np.allclose(out.observed_bins.visits1, out.true_bins.visits1)


def test_unvisited_bins_are_nan_not_zero():
    spec = binning.make_spec([(0.0, 1.0), (0.0, 1.0)], num_bins=4)
    bins = binning.zeros(spec, 2)
    x = np.array([[0.1, 0.1], [0.1, 0.9]], np.float32)
    beta = np.array([[0.0, 0.0], [1.0, 0.5]], np.float32)
    bins = binning.accumulate(bins, spec, x, beta, np.zeros((2, 2), np.float32), np.ones(2))
    m = binning.means(bins)
    assert m["beta1"][0, 0, 0] == pytest.approx(0.5)  # both readings of variable 0 fall in bin 0
    assert np.isnan(m["beta1"][0, 1:]).all()  # never visited: NaN
    assert m["visits1"][1].tolist() == [1, 0, 0, 1]
    assert np.isnan(m["beta2"][0, 1, 1]).all() and m["beta2"][0, 0, 3, 0] == pytest.approx(1.0)


def test_bad_bin_spec():
    with pytest.raises(ValueError, match="low < high"):
        binning.make_spec([(1.0, 0.0)])
    with pytest.raises(ValueError, match="num_bins"):
        binning.make_spec([(0.0, 1.0)], num_bins=0)


@pytest.mark.parametrize("env_id, scenario", [("CartPole-v1", "component-skip"), ("MountainCarContinuous-v0", "A")])
def test_eval_summary_is_consistent_with_the_recorded_steps(env_id, scenario):
    """observation_fraction = fresh readings / (steps x sensors), mean beta and lengths likewise."""
    from obsjax.evaluation import summarize

    env, params = obsjax.make(env_id, scenario)
    policy = make_policy(env, params)
    actor = policy.init(jax.random.PRNGKey(3))["actor"]
    out = make_evaluate(env, policy, 10, record=True, max_steps=80)(actor, jax.random.PRNGKey(4), params)
    rec = jax.tree.map(np.asarray, out.record)
    alive = rec.alive.astype(np.float64)  # (T, E)
    steps = alive.sum()
    summary = summarize(out.stats, env.sensors.names, "stochastic", seed=0)
    fresh = (alive[..., None] * (1 - rec.skipped)).sum()
    assert summary["observation_fraction"] == pytest.approx(fresh / (steps * env.n), rel=1e-5)
    for j, name in enumerate(env.sensors.names):
        assert summary["mean_beta"][name] == pytest.approx((alive * rec.beta[..., j]).sum() / steps, rel=1e-4, abs=1e-6)
    assert summary["episode_length_mean"] == pytest.approx(alive.sum(0).mean(), rel=1e-6)
    if scenario == "A":
        assert summary["observation_fraction"] == 1.0
