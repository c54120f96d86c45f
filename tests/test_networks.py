"""The networks: orthogonal initialisation, free of LAPACK calls when vmapped over seeds, and input scaling."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import obsjax
from obsjax.agents import TrainConfig
from obsjax.agents.networks import orthogonal
from obsjax.agents.policy import make_policy
from obsjax.experiment import build_trainer
from tests import exact


@pytest.mark.parametrize("shape", [(4, 64), (64, 64), (64, 6), (64, 1)])
def test_orthogonal_init_is_orthogonal(shape):
    w = np.asarray(orthogonal(np.sqrt(2.0))(jax.random.PRNGKey(0), shape), np.float64)
    gram = w.T @ w if shape[0] >= shape[1] else w @ w.T
    np.testing.assert_allclose(gram, 2.0 * np.eye(gram.shape[0]), atol=1e-5)


def test_vmapped_policy_init_uses_no_lapack_qr():
    """A batched LAPACK QR (flax's orthogonal init under vmap) deadlocked jaxlib's 2-thread CPU pool."""
    env, params = obsjax.make("CartPole-v1", "A")
    policy = make_policy(env, params)
    hlo = jax.jit(jax.vmap(policy.init)).lower(jax.random.split(jax.random.PRNGKey(0), 4)).as_text()
    assert "geqrf" not in hlo and "lapack" not in hlo.lower()
    p = jax.vmap(policy.init)(jax.random.split(jax.random.PRNGKey(0), 2))
    k = p["actor"]["net"]["params"]["Dense_1"]["kernel"]
    assert float(abs(k[0] - k[1]).max()) > 0.1  # seeds differ


@pytest.mark.parametrize("network", ["mlp", "gru"])
def test_lecun_weight_init_is_flaxs_default_and_orthogonal_stays_the_default(network):
    env, params = obsjax.make("Pendulum-v1", "none")
    key = jax.random.PRNGKey(0)
    default = make_policy(env, params, (64, 64), network=network).init(key)
    orth = make_policy(env, params, (64, 64), network=network, weight_init="orthogonal").init(key)
    lecun = make_policy(env, params, (64, 64), network=network, weight_init="lecun").init(key)
    for a, b in zip(jax.tree.leaves(default), jax.tree.leaves(orth)):
        np.testing.assert_array_equal(a, b)  # the default is the orthogonal init, bit for bit
    assert jax.tree.structure(lecun) == jax.tree.structure(orth)  # the same parameters, started otherwise
    w_orth = np.asarray(orth["actor"]["net"]["params"]["Dense_2"]["kernel"])  # the actor's output layer
    w_lecun = np.asarray(lecun["actor"]["net"]["params"]["Dense_2"]["kernel"])
    assert np.linalg.norm(w_orth) == pytest.approx(0.01, rel=1e-3)  # orthogonal at 0.01: one column of norm 0.01
    assert np.std(w_lecun) == pytest.approx(1 / 8, rel=0.3)  # lecun_normal: std 1/sqrt(fan_in 64)
    config = TrainConfig.create(env="Pendulum-v1", scenario="none", policy=network, weight_init="lecun")
    trained = build_trainer(config.replace(num_envs=2, timesteps_per_batch=256, total_timesteps=256)).init(key)
    assert (
        np.std(np.asarray(trained.params["actor"]["net"]["params"]["Dense_2"]["kernel"])) > 0.05
    )  # it reaches the trainer
    with pytest.raises(ValueError, match="unknown weight_init 'xavier'; valid: orthogonal, lecun"):
        make_policy(env, params, weight_init="xavier")
    with pytest.raises(ValueError, match="valid: orthogonal, lecun"):
        TrainConfig.create(weight_init="xavier").validate()


def test_bounds_input_scaling_maps_finite_bounds_to_unit_range():
    """Mountain Car's bounds to [-1, 1] by hand; CartPole's unbounded velocities (gym's float max) untouched."""
    from obsjax.agents.policy import input_scaler

    env, params = obsjax.make("MountainCarContinuous-v0", "none")
    scale = input_scaler(env.observation_space(params), "bounds")
    obs = np.array([[-1.2, -0.07], [0.6, 0.07], [-0.3, 0.0], [-0.525, 0.035]], np.float32)
    np.testing.assert_allclose(scale(obs), [[-1, -1], [1, 1], [0, 0], [-0.25, 0.5]], atol=1e-6)
    env, params = obsjax.make("CartPole-v1", "B")
    scale = input_scaler(env.observation_space(params), "bounds")
    np.testing.assert_allclose(
        scale(np.array([2.4, 3.0, -0.2094395, -5.0], np.float32)), [0.5, 3.0, -0.5, -5.0], atol=1e-5
    )
    assert input_scaler(env.observation_space(params), "raw")(obs) is obs
    with pytest.raises(ValueError, match="valid: raw, bounds"):
        input_scaler(env.observation_space(params), "running")


def test_bounds_input_scaling_reaches_both_networks():
    """The scaled policy on obs equals the unscaled one's networks on the scaled obs (same parameters)."""
    env, params = obsjax.make("MountainCarContinuous-v0", "B")
    plain, scaled = make_policy(env, params, (8,)), make_policy(env, params, (8,), input_scaling="bounds")
    p = plain.init(jax.random.PRNGKey(0))
    obs = np.array([0.5, 0.07], np.float32)
    unit = np.array([(0.5 + 0.3) / 0.9, 1.0], np.float32)
    np.testing.assert_allclose(scaled.critic(p["critic"], obs), plain.critic(p["critic"], unit), rtol=1e-6)
    np.testing.assert_allclose(scaled.actor(p["actor"], (), obs)[1][0][0], plain.actor(p["actor"], (), unit)[1][0][0])
    assert not np.allclose(plain.critic(p["critic"], obs), plain.critic(p["critic"], unit))


def test_the_reverse_mode_layers_give_autodiffs_gradients_and_refuse_forward_mode():
    """``reverse_mode_dot_general``'s own backward pass (the weight gradient from the activations
    transposed first, so XLA's CPU backend runs it as a plain product): the same values as autodiff,
    on 1, 2 and 3 batch axes and vmapped over seeds; the same parameters and outputs; forward mode
    is refused. PPO asks for it; TRPO, whose Fisher products use jax.jvp, does not."""
    from obsjax.agents.networks import MLP
    from obsjax.agents.registry import ALGORITHMS

    plain, fast = MLP((16, 8), 3, 1.0), MLP((16, 8), 3, 1.0, reverse_mode_only=True)

    def loss(net, p, x):
        return (net.apply(p, x) ** 2 * np.arange(1, 4)).sum()

    grad = jax.jit(jax.grad(loss, (1, 2)), static_argnums=0)
    init, apply = jax.jit(plain.init), jax.jit(lambda net, p, x: net.apply(p, x), static_argnums=0)
    for shape in ((5,), (2, 7, 5)):
        x = jax.random.normal(jax.random.PRNGKey(len(shape)), shape)
        params = init(jax.random.PRNGKey(0), x)
        assert jax.tree.structure(jax.eval_shape(fast.init, jax.random.PRNGKey(0), x)) == jax.tree.structure(params)
        np.testing.assert_array_equal(np.asarray(apply(fast, params, x)), np.asarray(apply(plain, params, x)))
        for a, b in zip(jax.tree.leaves(grad(fast, params, x)), jax.tree.leaves(grad(plain, params, x))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    seeds = jax.jit(jax.vmap(plain.init, in_axes=(0, None)))(jax.random.split(jax.random.PRNGKey(1), 3), x)
    g_fast, g_plain = (jax.jit(jax.vmap(jax.grad(lambda p, n=n: loss(n, p, x))))(seeds) for n in (fast, plain))
    for a, b in zip(jax.tree.leaves(g_fast), jax.tree.leaves(g_plain)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    with pytest.raises(TypeError, match="forward-mode"):
        jax.jvp(lambda p: fast.apply(p, x), (params,), (params,))
    assert ALGORITHMS["ppo"].reverse_mode_only and not ALGORITHMS["trpo"].reverse_mode_only


def test_a_narrow_layers_weight_gradient_is_a_sum_over_rows_when_vmapped_over_seeds(monkeypatch):
    """Vmapped over 2 or more seeds, a layer with at most ``NARROW_OUTPUT`` outputs takes its weight
    gradient as a sum over the rows (XLA's CPU backend runs a batched product that narrow slowly),
    the same values as autodiff's, under one vmap and two nested (kappas x seeds); one seed, and the
    wider layers, keep the product."""
    from obsjax.agents import networks

    assert networks.NARROW_OUTPUT >= 3
    plain = networks.MLP((16, 8), 3, 1.0)  # kernels 5x16, 16x8, 8x3: the last narrow
    fast = networks.MLP((16, 8), 3, 1.0, reverse_mode_only=True)
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 7, 5))

    def grads(net, levels):
        g = jax.grad(lambda p: (net.apply(p, x) ** 2 * np.arange(1, 4)).sum())
        for _ in range(levels):
            g = jax.vmap(g)
        return g

    def products(levels: int, params, narrow: int) -> int:
        """How many dot_generals the gradient's program has with ``NARROW_OUTPUT`` at ``narrow``."""
        monkeypatch.setattr(networks, "NARROW_OUTPUT", narrow)
        jaxpr = jax.make_jaxpr(grads(fast, levels))(params).jaxpr
        monkeypatch.undo()

        def count(jaxpr) -> int:  # with the sub-programs' (jitted helpers, custom rules)
            subs = [getattr(v, "jaxpr", v) for e in jaxpr.eqns for v in e.params.values()]
            return sum(e.primitive.name == "dot_general" for e in jaxpr.eqns) + sum(
                count(j) for j in subs if isinstance(j, jax.extend.core.Jaxpr)
            )

        return count(jaxpr)

    for shape in ((1,), (3,), (2, 3)):  # 1 seed; 3 seeds; 2 kappas x 3 seeds
        keys = jax.random.split(jax.random.PRNGKey(1), int(np.prod(shape)))
        params = jax.jit(jax.vmap(plain.init, in_axes=(0, None)))(keys, x)
        params = jax.tree.map(lambda a, shape=shape: a.reshape(*shape, *a.shape[1:]), params)
        g_fast, g_plain = (jax.jit(grads(n, len(shape)))(params) for n in (fast, plain))
        for a, b in zip(jax.tree.leaves(g_fast), jax.tree.leaves(g_plain)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
        # one product fewer than with no layer counted narrow: the 8x3 layer's weight gradient
        # (the 16x8 and 5x16 layers' stay products); one seed keeps every product
        every = products(len(shape), params, 0)
        assert products(len(shape), params, 4) == every - (shape != (1,))
        assert products(len(shape), params, 8) == every - 2 * (shape != (1,))


@pytest.mark.parametrize("network", ["mlp", "gru"])
def test_a_policys_kernels_are_drawn_in_one_hash_and_are_the_kernels_drawn_one_by_one(network, monkeypatch):
    """``init_drawing_once``: the policy's orthogonal kernels come from one ``jax.random.normal``-like
    draw (one erf_inv in the program, where each kernel shape drawn apart has its own), and the parameters
    are those of the kernels drawn one by one, bit for bit (``tests/exact.py``), for one seed (and vmapped, the MLP)."""
    import obsjax.agents.policy as policy_module

    env, params = obsjax.make("CartPole-v1", "B")
    keys = jax.random.split(jax.random.PRNGKey(5), 3)

    def init_and_erf_invs():
        policy = make_policy(env, params, network=network)
        jaxpr = str(jax.make_jaxpr(policy.init)(keys[0]))
        many = exact.jit(jax.vmap(policy.init))(keys) if network == "mlp" else ()  # vmapped: normals' own test too
        return exact.jit(policy.init)(keys[0]), many, jaxpr.count("erf_inv")

    one, many, erf_invs = init_and_erf_invs()
    assert erf_invs == 1
    monkeypatch.setattr(policy_module, "init_drawing_once", lambda init: init())
    one_apart, many_apart, erf_invs_apart = init_and_erf_invs()
    assert erf_invs_apart > 1  # a draw of each kernel shape (jax.random.normal is one sub-program a shape)
    for a, b in zip(jax.tree.leaves((one, many)), jax.tree.leaves((one_apart, many_apart)), strict=True):
        np.testing.assert_array_equal(a, b)


def test_drawing_once_refuses_an_init_that_does_not_return_its_kernels():
    from obsjax.agents.networks import MLP, init_drawing_once

    net, x = MLP((8,), 2, 1.0), np.zeros((3,), np.float32)
    init_drawing_once(lambda: net.init(jax.random.PRNGKey(0), x))
    with pytest.raises(RuntimeError, match="kernels not found"):
        init_drawing_once(lambda: jax.tree.map(lambda p: p + 0.0, net.init(jax.random.PRNGKey(0), x)))
