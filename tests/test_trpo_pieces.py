"""Layer 3: TRPO and GAE pieces against independent references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from obsjax.agents import algorithm
from obsjax.agents import distributions as D
from obsjax.agents.gae import gae
from obsjax.agents.trpo import conjugate_gradient, fisher_vector_product, line_search
from tests import exact

jax.config.update("jax_enable_x64", False)


def test_conjugate_gradient_solves_spd_system():
    """10 CG iterations solve a 10x10 SPD system with condition number 100 (steepest descent would not)."""
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(10, 10)))
    A = Q @ np.diag(np.logspace(0, 2, 10)) @ Q.T
    b = rng.normal(size=10)
    x = conjugate_gradient(lambda v: jnp.asarray(A, jnp.float32) @ v, jnp.asarray(b, jnp.float32), iters=10)
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(A, b), rtol=1e-3, atol=1e-3)


def test_conjugate_gradient_stops_at_residual_tolerance():
    """Like the reference, it stops updating once r.r < tol: with A = I, one step solves it exactly."""
    b = jnp.array([1.0, 2.0, 3.0])
    x = conjugate_gradient(lambda v: v, b, iters=10)
    np.testing.assert_array_equal(np.asarray(x), np.asarray(b))
    assert np.all(np.isfinite(np.asarray(x)))


def _tiny_policy():
    """A tiny Gaussian-times-categorical policy: linear layers, 2-d obs."""
    dist = D.ActionDist(D.diag_gaussian(1), D.categorical(3))
    key = jax.random.PRNGKey(0)
    params = {"w": jax.random.normal(key, (2, 4)) * 0.5, "b": jnp.zeros(4), "logstd": (jnp.array([0.1]), jnp.zeros(0))}

    def dist_params(params, obs):
        return dist.from_outputs(obs @ params["w"] + params["b"], params["logstd"])

    return dist, params, dist_params


@pytest.mark.slow
def test_fisher_vector_product_equals_explicit_fisher():
    dist, params, dist_params = _tiny_policy()
    obs = jax.random.normal(jax.random.PRNGKey(1), (4, 2))
    theta, unravel = ravel_pytree(params)
    old = jax.lax.stop_gradient(dist_params(params, obs))

    def mean_kl(th):
        return jnp.mean(dist.kl(old, dist_params(unravel(th), obs)))

    # the explicit Fisher of these exponential families: E_obs[J^T F_dist J], with F_dist the
    # Fisher information of each part's natural outputs. Build it from the log-likelihood instead:
    # F = E_{a ~ pi}[grad log pi grad log pi^T], estimated exactly by enumerating the categorical
    # part and integrating the Gaussian by quadrature.
    nodes, weights = np.polynomial.hermite_e.hermegauss(24)
    F = np.zeros((theta.size, theta.size))

    @jax.jit  # one compiled gradient for all 4 x 24 x 3 points
    def grad_logp(th, o, a_c, k):
        return jax.grad(lambda th: dist.log_prob(dist_params(unravel(th), o), (a_c, k)))(th)

    for i in range(obs.shape[0]):
        p = jax.tree.map(lambda x, i=i: x[i], old)
        mean, logstd = p[0]
        probs = np.asarray(jax.nn.softmax(p[1]))
        for node, w in zip(nodes, weights / weights.sum()):
            a_c = mean + jnp.exp(logstd) * node
            for k in range(3):
                g = np.asarray(grad_logp(theta, obs[i], a_c, jnp.int32(k)), np.float64)
                F += w * probs[k] * np.outer(g, g)
    F /= obs.shape[0]
    v = np.asarray(jax.random.normal(jax.random.PRNGKey(2), theta.shape), np.float64)
    fvp = fisher_vector_product(mean_kl, theta, jnp.asarray(v, jnp.float32), 0.01)
    np.testing.assert_allclose(np.asarray(fvp), F @ v + 0.01 * v, rtol=2e-3, atol=2e-4)


@pytest.mark.parametrize("early_exit", [True, False])
def test_line_search_takes_first_acceptable_try(early_exit):
    theta = jnp.zeros(2)
    fullstep = jnp.array([4.0, 0.0])

    def f_and_kl(th):  # improves only for small steps; KL grows with the step
        x = th[0]
        return x * (2.0 - x), x**2 / 100

    max_kl = 0.01
    res = line_search(f_and_kl, theta, fullstep, 0.0, max_kl, tries=10, early_exit=early_exit)
    # tries: x = 4 (kl .16, no), 2 (kl .04 > .015), 1 (kl .01 ok, improvement 1 >= 0) -> take x = 1
    assert bool(res.accepted) and int(res.tries) == 2
    np.testing.assert_allclose(np.asarray(res.theta), [1.0, 0.0])
    assert float(res.kl) <= 1.5 * max_kl


@pytest.mark.parametrize("early_exit", [True, False])
def test_line_search_reverts_when_nothing_is_acceptable(early_exit):
    theta = jnp.array([0.5, -1.0])
    res = line_search(
        lambda th: (-jnp.sum(th**2) - 10.0, 0.0 * th[0]),
        theta,
        jnp.array([1.0, 1.0]),
        -1.25,
        0.01,
        early_exit=early_exit,
    )
    assert not bool(res.accepted) and int(res.tries) == 10
    np.testing.assert_array_equal(np.asarray(res.theta), np.asarray(theta))


@pytest.mark.parametrize("early_exit", [True, False])
def test_line_search_rejects_non_finite_tries(early_exit):
    theta = jnp.zeros(1)
    # the full step's objective is +inf (an "improvement" that must not be taken), the half step is fine
    res = line_search(
        lambda th: (jnp.where(th[0] > 0.75, jnp.inf, th[0]), 0.0 * th[0]),
        theta,
        jnp.ones(1),
        0.0,
        1.0,
        early_exit=early_exit,
    )
    assert bool(res.accepted) and int(res.tries) == 1
    # and a NaN KL is rejected too
    res = line_search(
        lambda th: (th[0], jnp.where(th[0] > 0.75, jnp.nan, 0.0)), theta, jnp.ones(1), 0.0, 1.0, early_exit=early_exit
    )
    assert bool(res.accepted) and int(res.tries) == 1


def test_the_early_exit_line_search_vmaps_and_chooses_what_evaluating_every_try_does():
    # per seed a different number of halvings is needed, and one seed accepts nothing
    scales = jnp.array([1.0, 4.0, 16.0, 1e9])

    def search(scale, early_exit):
        def f_and_kl(th):
            x = th[0]
            return x * (2.0 - x), scale * x**2 / 100

        return line_search(f_and_kl, jnp.zeros(1), jnp.array([4.0]), 0.0, 0.01, tries=10, early_exit=early_exit)

    early = jax.jit(jax.vmap(lambda s: search(s, True)))(scales)
    every = jax.jit(jax.vmap(lambda s: search(s, False)))(scales)
    for a, b in zip(early, every):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6)
    assert early.tries.tolist() == [2, 3, 4, 10] and early.accepted.tolist() == [True, True, True, False]


def _gae_loop(r, v, nv, term, done, gamma, lam):
    T = len(r)
    adv = np.zeros(T)
    last = 0.0
    for t in reversed(range(T)):
        delta = r[t] + gamma * (0.0 if term[t] else nv[t]) - v[t]
        last = delta + gamma * lam * (0.0 if done[t] else last)
        adv[t] = last
    return adv, adv + v


def test_gae_scan_equals_python_loop_with_truncation_and_termination():
    rng = np.random.default_rng(0)
    T = 50
    r, v, nv = rng.normal(size=T), rng.normal(size=T), rng.normal(size=T)
    term = np.zeros(T, bool)
    trunc = np.zeros(T, bool)
    term[[7, 30]] = True
    trunc[[15, 44]] = True
    done = term | trunc
    adv, tgt = gae(*(jnp.asarray(x, jnp.float32) for x in (r, v, nv)), jnp.asarray(term), jnp.asarray(done), 0.98, 0.9)
    ref_adv, ref_tgt = _gae_loop(r, v, nv, term, done, 0.98, 0.9)
    np.testing.assert_allclose(np.asarray(adv), ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(tgt), ref_tgt, rtol=1e-5, atol=1e-5)
    # a truncated step bootstraps from the final observation's value; a terminated one does not
    assert adv[15] == pytest.approx(r[15] + 0.98 * nv[15] - v[15], abs=1e-5)
    assert adv[7] == pytest.approx(r[7] - v[7], abs=1e-5)


@pytest.mark.parametrize(
    "part, params, other",
    [
        (D.categorical(3), jnp.array([0.1, -0.5, 1.0]), jnp.array([0.3, 0.2, -1.0])),
        (
            D.diag_gaussian(2),
            (jnp.array([0.1, -0.5]), jnp.array([0.2, -0.3])),
            (jnp.array([0.4, 0.1]), jnp.array([-0.1, 0.2])),
        ),
        (D.bernoulli((3,)), jnp.array([0.1, -2.0, 1.5]), jnp.array([0.5, 0.0, -1.0])),
        (D.bernoulli(()), jnp.array(0.7), jnp.array(-0.4)),
    ],
)
def test_distribution_parts_against_monte_carlo(part, params, other):
    """Entropy and KL of each part match Monte Carlo estimates from its own sample and log_prob."""
    keys = jax.random.split(jax.random.PRNGKey(0), 200_000)
    xs = jax.vmap(lambda k: part.sample(k, params))(keys)
    lp = jax.vmap(lambda x: part.log_prob(params, x))(xs)
    lq = jax.vmap(lambda x: part.log_prob(other, x))(xs)
    assert float(part.entropy(params)) == pytest.approx(float(-lp.mean()), abs=0.02)
    assert float(part.kl(params, other)) == pytest.approx(float((lp - lq).mean()), abs=0.02)


@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id, scenario, network, mask",
    [("Pendulum-v0", "B", "mlp", False), ("CartPole-v1", "B", "gru", False), ("CartPole-v1", "timer", "mlp", True)],
    ids=["pendulum-mlp", "cartpole-gru", "timer-masked"],
)
def test_gauss_newton_fisher_products_equal_the_hessian_ones_and_so_does_the_update(env_id, scenario, network, mask):
    """At the old policy J' H J v is the KL's Hessian times v (its gradient in the distribution is
    zero there): the products agree to rounding (and with them those of the gradient linearised
    once, the GRU's form), through a GRU's replay and with unread decisions
    masked, and (for the MLPs) one policy step with either takes the same try to the same parameters."""
    from obsjax.agents import TrainConfig
    from obsjax.agents.acting import collect
    from obsjax.agents.algorithm import batch_dist_params
    from obsjax.agents.trpo import gauss_newton_fvp, hessian_fvp, policy_step
    from obsjax.experiment import build_trainer

    config = TrainConfig.create(env=env_id, scenario=scenario, policy=network, gru_size=8, hidden=(16,),
                                timesteps_per_batch=200, mask_unread=mask, total_timesteps=200)  # fmt: skip
    trainer = build_trainer(config)
    state = trainer.init(jax.random.PRNGKey(0))
    policy, actor = trainer.policy, state.params["actor"]
    actor = jax.tree.map(lambda x: x + 0.05 * jax.random.normal(jax.random.PRNGKey(4), x.shape), actor)
    params = {**state.params, "actor": actor}
    _, traj = collect(policy, trainer.env, actor, state.runner, jax.random.PRNGKey(1), trainer.hyper.env_params, 200)
    batch = trainer.make_batch(params, traj, trainer.hyper)
    theta, unravel = ravel_pytree(actor)
    read = None if batch.decision_read is None else batch.decision_read[::5]
    dist = policy.dist

    def dist_sub(th):
        return jax.tree.map(lambda x: x[::5], batch_dist_params(policy, unravel(th), batch))

    old = jax.lax.stop_gradient(dist_sub(theta))

    def kl_of_dist(p):
        return jnp.mean(dist.kl(old, p, read))

    v = jax.random.normal(jax.random.PRNGKey(2), theta.shape)
    hessian = jax.jit(lambda v: fisher_vector_product(lambda th: kl_of_dist(dist_sub(th)), theta, v, 0.0))(v)
    gn = jax.jit(lambda v: gauss_newton_fvp(dist_sub, kl_of_dist, theta, 0.0)(v))(v)
    scale = float(jnp.max(jnp.abs(hessian)))
    assert scale > 0
    np.testing.assert_allclose(np.asarray(gn), np.asarray(hessian), rtol=1e-3, atol=1e-4 * scale)
    once = jax.jit(lambda v: hessian_fvp(lambda th: kl_of_dist(dist_sub(th)), theta, 0.0, linearize_once=True)(v))(v)
    np.testing.assert_allclose(np.asarray(once), np.asarray(hessian), rtol=1e-4, atol=1e-5 * scale)
    if network == "gru":  # the step is CG on these products, checked for the MLPs below (and a GRU
        return  # policy step's two compiles took half of this case's time)
    hp = trainer.hyper.algo
    steps = {
        f: exact.jit(  # CG amplifies rounding: the two steps' programs round as users' do
            lambda a, f=f: policy_step(policy, a, batch, hp, cg_iters=10, fvp_subsample=5, tries=10, fisher=f)
        )(actor)
        for f in ("hessian", "gauss-newton")
    }
    (new_h, ls_h, _), (new_g, ls_g, _) = steps["hessian"], steps["gauss-newton"]
    assert int(ls_h.tries) == int(ls_g.tries) and bool(ls_h.accepted)
    step_h, step_g = ravel_pytree(new_h)[0] - theta, ravel_pytree(new_g)[0] - theta
    np.testing.assert_allclose(
        np.asarray(step_g), np.asarray(step_h), rtol=1e-2, atol=1e-3 * float(jnp.max(jnp.abs(step_h)))
    )


@pytest.mark.parametrize("fisher, calls", [("hessian", 0), ("gauss-newton", 1)])
def test_the_fisher_setting_reaches_the_update(fisher, calls, monkeypatch):
    from obsjax.agents import TrainConfig, trpo
    from obsjax.experiment import build_trainer

    seen = []
    real = trpo.gauss_newton_fvp
    monkeypatch.setattr(trpo, "gauss_newton_fvp", lambda *a: seen.append(1) or real(*a))
    config = TrainConfig.create(hidden=(8,), timesteps_per_batch=64, vf_minibatch=64, total_timesteps=64, fisher=fisher)
    trainer = build_trainer(config.validate())
    state = trainer.init(jax.random.PRNGKey(0))
    jax.eval_shape(lambda s: trainer.run(s, None, 1), state)  # traces one update
    assert len(seen) == calls
    with pytest.raises(ValueError, match="unknown fisher 'exact'; valid: hessian, gauss-newton"):
        TrainConfig.create(fisher="exact").validate()


@pytest.mark.parametrize("n", [1, 7, 2048, 3000, algorithm.PACKED_PERMUTATION_MAX + 1])
def test_the_minibatch_permutation_is_a_permutation_and_repeats_for_its_key(n):
    key = jax.random.PRNGKey(n)
    perm = algorithm.permutation(key, n)
    assert perm.dtype == jnp.int32 and perm.shape == (n,)
    assert (np.sort(np.asarray(perm)) == np.arange(n)).all()
    assert (np.asarray(algorithm.permutation(key, n)) == np.asarray(perm)).all()
    if n >= 128:
        assert not (np.asarray(perm) == np.arange(n)).all()
        assert not (np.asarray(algorithm.permutation(jax.random.PRNGKey(n + 1), n)) == np.asarray(perm)).all()


def test_the_minibatch_permutation_is_uniform():
    """All 24 orders of 4 items equally often (chi-square over 48,000 vmapped draws), and at 2048 items
    (two rounds, 1000 draws) each item lands anywhere on average and as often before its neighbour as after it."""
    # one program a size (eager, each op would compile on its own)
    draws = jax.jit(
        lambda key, n, d: jax.vmap(lambda k: algorithm.permutation(k, n))(jax.random.split(key, d)),
        static_argnums=(1, 2),
    )
    perms = np.asarray(draws(jax.random.PRNGKey(0), 4, 48000))
    _, counts = np.unique(perms @ np.array([64, 16, 4, 1]), return_counts=True)
    assert len(counts) == 24
    chi2 = ((counts - 2000.0) ** 2 / 2000.0).sum()
    assert chi2 < 49.7  # the 0.999 quantile of chi-square with 23 degrees of freedom
    big = np.asarray(draws(jax.random.PRNGKey(1), 2048, 1000))
    position = np.argsort(big, axis=1)  # where each item went
    assert abs((position[:, :-1] < position[:, 1:]).mean() - 0.5) < 0.003  # 2M pairs, standard error 0.00035
    assert np.abs(position.mean(axis=0) - 1023.5).max() < 6 * 591.2 / np.sqrt(1000)  # 6 standard errors
    assert algorithm.permutation_rounds(2048) == 2 and algorithm.permutation_rounds(4) == 1


@pytest.mark.slow
def test_the_decision_kl_weight_scales_the_decisions_share_of_the_trust_region():
    """With ``decision_kl_weight`` w the trust region reads KL_control + w KL_decision: the step it
    takes has that weighted KL (within the line search's 1.5 max_kl), and at w = 0.1 the decision's
    own KL is larger than at 1 (it may move up to max_kl / w); at 1 the step is the default's to
    the bit (a static choice: the program is stable-baselines' own)."""
    from obsjax.agents import TrainConfig
    from obsjax.agents.acting import collect
    from obsjax.agents.trpo import policy_step
    from obsjax.experiment import build_trainer

    config = TrainConfig.create(env="CartPole-v1", scenario="B", hidden=(16,), timesteps_per_batch=200,
                                total_timesteps=200)  # fmt: skip
    trainer = build_trainer(config)
    state = trainer.init(jax.random.PRNGKey(0))
    policy, actor = trainer.policy, state.params["actor"]
    _, traj = collect(policy, trainer.env, actor, state.runner, jax.random.PRNGKey(1), trainer.hyper.env_params, 200)
    batch = trainer.make_batch(state.params, traj, trainer.hyper)
    hp, dist = trainer.hyper.algo, policy.dist
    old = policy.actor(actor, (), batch.obs)[1]

    def step(weight):  # None: the setting left at its default
        kw = {} if weight is None else {"decision_kl_weight": weight}
        new, ls, _ = policy_step(policy, actor, batch, hp, cg_iters=10, fvp_subsample=5, tries=10, **kw)
        p = policy.actor(new, (), batch.obs)[1]
        return new, ls, (jnp.mean(dist.control.kl(old[0], p[0])), jnp.mean(dist.decision.kl(old[1], p[1])))

    default = jax.jit(lambda: step(None))()
    kls = {}
    for w in (1.0, 0.1):
        new, ls, (kl_c, kl_d) = jax.jit(lambda w=w: step(w))()
        if w == 1.0:  # the same program as the default's, so the same step to the bit
            for a, b in zip(jax.tree.leaves(default[0]), jax.tree.leaves(new), strict=True):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert bool(ls.accepted)
        np.testing.assert_allclose(float(ls.kl), float(kl_c + w * kl_d), rtol=1e-4)
        assert float(ls.kl) <= 1.5 * float(hp.max_kl)
        kls[w] = float(kl_d)
    assert kls[0.1] > 2 * kls[1.0]


@pytest.mark.parametrize("weight, calls", [(1.0, []), (0.5, [0.5])])
def test_the_decision_kl_weight_reaches_the_update_and_is_refused_at_zero(weight, calls, monkeypatch):
    from obsjax.agents import TrainConfig, trpo
    from obsjax.experiment import build_trainer

    seen = []
    real = trpo._scaled_kl
    monkeypatch.setattr(trpo, "_scaled_kl", lambda part, w: seen.append(w) or real(part, w))
    config = TrainConfig.create(scenario="B", hidden=(8,), timesteps_per_batch=64, vf_minibatch=64,
                                total_timesteps=64, decision_kl_weight=weight)  # fmt: skip
    trainer = build_trainer(config.validate())
    state = trainer.init(jax.random.PRNGKey(0))
    jax.eval_shape(lambda s: trainer.run(s, None, 1), state)  # traces one update
    assert seen == calls
    with pytest.raises(ValueError, match="decision_kl_weight must be > 0, got 0"):
        TrainConfig.create(decision_kl_weight=0.0).validate()
