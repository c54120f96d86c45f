"""The explorations beyond white noise: gSDE (``--exploration gsde``) and AR(1) noise (``--exploration
ar1``). Their samples follow the distribution the algorithms are told of, their noise is held or
carried within an episode and drawn again where it should be, and bad input is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import obsjax
from obsjax.agents import TrainConfig
from obsjax.agents.acting import policy_actor
from obsjax.agents.policy import make_policy


def _policy(env_id="Pendulum-v0", scenario="A", **kw):
    env, params = obsjax.make(env_id, scenario)
    return env, params, make_policy(env, params, (8, 8), head="paper", exploration="gsde", **kw)


def _fresh(env, params, policy, n):
    """A fresh policy's parameters and ``n`` copies of the env's first observation, each from one
    jitted program (eager, each of their ops would compile on its own)."""
    p = jax.jit(policy.init)(jax.random.PRNGKey(0))
    first = jax.jit(env.reset)(jax.random.PRNGKey(1), params)[0]
    return p, jnp.broadcast_to(first, (n, env.observation_space(params).shape[0]))


def _actors_log_prob(policy, actor, obs, action):
    """The log-prob of ``action`` under the actor's own distribution at ``obs`` (the one the
    algorithms are told of), jitted."""
    return jax.jit(lambda o, a: policy.dist.log_prob(policy.actor(actor, (), o)[1], a))(obs, action)


def test_gsde_samples_have_the_marginal_its_distribution_states():
    env, params, policy = _policy(sde_log_std_init=-0.5)
    n = 20_000
    p, obs = _fresh(env, params, policy, n)
    explore, actor = jax.jit(policy.explore), jax.jit(policy.actor)
    carry, dist_params, sample = explore(p["actor"], policy.initial_carry(n), obs, jax.random.PRNGKey(2))
    carry, dist_params, sample = jax.tree.map(np.asarray, (carry, dist_params, sample))
    assert np.all(carry.age == 1)
    for part, (mean, logstd) in zip(sample, dist_params):  # control (1,), beta (2,): both Gaussian
        assert np.allclose(np.mean(part, 0), mean[0], atol=4 * float(np.exp(logstd).max()) / np.sqrt(n))
        assert np.allclose(np.var(part, 0), np.exp(2 * logstd[0]), rtol=0.05)
        assert np.all(logstd == logstd[:1])  # the same state: the same std
    # the std depends on the state (white noise's does not)
    other = jnp.full((1, obs.shape[1]), 0.7, obs.dtype)
    assert not np.allclose(actor(p["actor"], (), other)[1][0][1], dist_params[0][1][:1])
    # and the record is the log-prob of that distribution
    act = jax.jit(policy_actor(policy, p["actor"]))
    _, _, (action, log_prob) = act(policy.initial_carry(4), obs[:4], jax.random.PRNGKey(3))
    assert np.allclose(log_prob, _actors_log_prob(policy, p["actor"], obs[:4], action))


def test_gsde_holds_its_noise_in_an_episode_and_draws_it_again_at_a_start_and_every_k_steps():
    env, params, policy = _policy()
    p = policy.init(jax.random.PRNGKey(0))
    obs = jax.random.uniform(jax.random.PRNGKey(1), (3, env.observation_space(params).shape[0]))
    carry = policy.initial_carry(3)
    carry, _, first = policy.explore(p["actor"], carry, obs, jax.random.PRNGKey(10))
    # the same observation with another key: the same action, since the matrix is held (white
    # noise would draw anew)
    held, _, again = policy.explore(p["actor"], carry, obs, jax.random.PRNGKey(11))
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b), first, again)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b), carry.matrices, held.matrices)
    # an episode ends for env 0: its matrix is drawn again, the others' are kept
    reset = policy.reset_carry(held, jnp.array([True, False, False]))
    redrawn, _, _ = policy.explore(p["actor"], reset, obs, jax.random.PRNGKey(12))
    for before, after in zip(held.matrices, redrawn.matrices):
        assert not np.allclose(before[0], after[0])
        np.testing.assert_array_equal(before[1:], after[1:])
    # every k = 2 steps
    _, _, policy2 = _policy(sde_sample_freq=2)
    carry, changed = policy2.initial_carry(3), []
    for t in range(5):
        new, _, _ = policy2.explore(p["actor"], carry, obs, jax.random.PRNGKey(20 + t))
        changed.append(not np.allclose(new.matrices[0], carry.matrices[0]))
        carry = new
    assert changed == [True, False, True, False, True]


def test_gsde_refuses_what_it_cannot_do_and_names_the_choices():
    with pytest.raises(ValueError, match="valid: white, gsde, ar1"):
        TrainConfig(exploration="pink").validate()
    with pytest.raises(ValueError, match="mlp policy only"):
        TrainConfig(exploration="gsde", policy="gru").validate()
    with pytest.raises(ValueError, match="needs a Gaussian"):
        _policy("CartPole-v1", "B")  # stable-baselines' MultiDiscrete: nothing to explore with gSDE
    with pytest.raises(ValueError, match="sde_sample_freq"):
        TrainConfig(exploration="gsde", sde_sample_freq=-1).validate()


@pytest.mark.parametrize("exploration", ["gsde", "ar1"])
def test_an_exploration_trains_the_same_twice_and_finite(exploration):
    from obsjax.experiment import build_trainer

    config = TrainConfig.create(
        env="MountainCarContinuous-v0",
        scenario="B",
        exploration=exploration,
        hidden=(8, 8),
        timesteps_per_batch=256,
        total_timesteps=512,
        vf_iters=1,
    )
    train = jax.jit(build_trainer(config).train)
    (s1, m1), (s2, m2) = train(jax.random.PRNGKey(0)), train(jax.random.PRNGKey(0))
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b), (s1.params, m1), (s2.params, m2))
    assert bool(jnp.all(m1.params_finite)) and np.all(np.asarray(m1.kl) > 0)
    if exploration == "gsde":
        assert s1.runner.carry.matrices[0].shape == (1, 8, 1)  # the control's matrix, held between updates
    else:
        assert s1.runner.carry.eps[0].shape == (1, 1)  # the control's last noise, carried between updates


def test_train_and_sweep_refuse_gsde_without_a_gaussian_part_before_writing(tmp_path, capsys):
    from obsjax import sweep, train

    for main, args in ((train.main, []), (sweep.main, ["--kappas", "0"])):
        out = tmp_path / main.__module__
        with pytest.raises(SystemExit):
            flag = ["--exploration", "gsde"] if main is train.main else ["--set", "exploration=gsde"]
            main(["--env", "CartPole-v1", "--scenario", "B", *flag, *args, "--out", str(out)])
        assert "needs a Gaussian" in capsys.readouterr().err and not out.exists()


def _ar1(env_id="Pendulum-v0", scenario="A", head="paper", rho=0.9, parts="all"):
    env, params = obsjax.make(env_id, scenario)
    return env, params, make_policy(env, params, (8, 8), head=head, exploration="ar1", ar1_rho=rho, ar1_parts=parts)


def test_ar1_at_rho_0_samples_exactly_what_white_noise_samples():
    # Pendulum B with the factored head: a Gaussian torque and a Bernoulli skip bit (sampled as before)
    env, params, policy = _ar1("Pendulum-v0", "B", head="factored", rho=0.0)
    white = make_policy(env, params, (8, 8), head="factored")
    p = policy.init(jax.random.PRNGKey(0))
    obs = jax.random.uniform(jax.random.PRNGKey(1), (5, env.observation_space(params).shape[0]))
    carry = policy.initial_carry(5)
    for t in range(3):  # not only the first (fresh) draw
        key = jax.random.PRNGKey(10 + t)
        carry, _, record = policy_actor(policy, p["actor"])(carry, obs, key)
        _, _, expected = policy_actor(white, p["actor"])((), obs, key)
        jax.tree.map(np.testing.assert_array_equal, record, expected)


def test_ar1_noise_has_white_noise_marginal_and_the_asked_correlation_and_restarts_with_an_episode():
    rho, n = 0.9, 20_000
    env, params, policy = _ar1(rho=rho)
    p, obs = _fresh(env, params, policy, n)
    p["actor"]["logstd"] = (jnp.full((1,), -0.5), jnp.full((2,), 0.3))
    explore = jax.jit(policy.explore)
    carry, samples = policy.initial_carry(n), []
    for t in range(3):
        carry, dist_params, sample = explore(p["actor"], carry, obs, jax.random.PRNGKey(2 + t))
        samples.append(sample)
        for part, (mean, logstd) in zip(sample, dist_params):  # control (1,), beta (2,): both Gaussian
            part, mean, logstd = np.asarray(part), np.asarray(mean), np.asarray(logstd)
            assert np.allclose(np.mean(part, 0), mean[0], atol=4 * float(np.exp(logstd).max()) / np.sqrt(n))
            assert np.allclose(np.var(part, 0), np.exp(2 * logstd[0]), rtol=0.05)  # the same at every step
    for i in range(2):
        lag1 = np.corrcoef(np.asarray(samples[0][i][:, 0]), np.asarray(samples[1][i][:, 0]))[0, 1]
        lag2 = np.corrcoef(np.asarray(samples[0][i][:, 0]), np.asarray(samples[2][i][:, 0]))[0, 1]
        assert abs(lag1 - rho) < 0.02 and abs(lag2 - rho**2) < 0.02
    # the log-prob recorded is of white noise's distribution, the one the algorithms are told of
    head = jax.tree.map(lambda x: x[:4], carry)
    _, _, (action, log_prob) = jax.jit(policy_actor(policy, p["actor"]))(head, obs[:4], jax.random.PRNGKey(9))
    assert np.allclose(log_prob, _actors_log_prob(policy, p["actor"], obs[:4], action))
    # an episode ends for env 0: its noise is drawn anew (what a fresh policy draws with that key),
    # the others' carried on
    reset = jax.jit(policy.reset_carry)(carry, jnp.arange(n) == 0)
    new, _, _ = explore(p["actor"], reset, obs, jax.random.PRNGKey(7))
    fresh, _, _ = explore(p["actor"], policy.initial_carry(n), obs, jax.random.PRNGKey(7))
    for a, b, c in zip(*(jax.tree.map(np.asarray, x.eps) for x in (new, fresh, carry))):
        np.testing.assert_array_equal(a[0], b[0])
        assert not np.allclose(a[1:], b[1:]) and np.allclose(np.corrcoef(a[1:, 0], c[1:, 0])[0, 1], rho, atol=0.02)


def test_ar1_refuses_what_it_cannot_do_and_names_the_choices():
    with pytest.raises(ValueError, match="ar1_rho must be in"):
        _ar1(rho=1.0)
    with pytest.raises(ValueError, match="ar1_rho must be >= 0"):
        TrainConfig(exploration="ar1", ar1_rho=-0.1).validate()
    with pytest.raises(ValueError, match="mlp policy only"):
        TrainConfig(exploration="ar1", policy="gru").validate()
    with pytest.raises(ValueError, match="needs a Gaussian"):
        _ar1("CartPole-v1", "B")
    with pytest.raises(ValueError, match="valid: control, all"):
        TrainConfig(exploration="ar1", ar1_parts="decision").validate()


def test_ar1_on_the_control_only_leaves_the_decision_white():
    env, params, policy = _ar1(parts="control")  # Pendulum A, the paper's head: torque and betas Gaussian
    white = make_policy(env, params, (8, 8), head="paper")
    p = policy.init(jax.random.PRNGKey(0))
    obs = jax.random.uniform(jax.random.PRNGKey(1), (5, env.observation_space(params).shape[0]))
    carry = policy.initial_carry(5)
    for t in range(3):
        key = jax.random.PRNGKey(10 + t)
        carry, _, (action, _) = policy_actor(policy, p["actor"])(carry, obs, key)
        _, _, (expected, _) = policy_actor(white, p["actor"])((), obs, key)
        np.testing.assert_array_equal(action[1], expected[1])  # the betas: white noise's draws
        assert (t == 0) == np.array_equal(action[0], expected[0])  # the torque: white only when fresh
