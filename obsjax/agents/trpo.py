"""TRPO with hill-a stable-baselines semantics (the paper's Table 3 settings).

One update, on a batch whose advantages A are standardised:

    L(theta)  = mean_t[ exp(log pi_theta(a_t|o_t) - log pi_old(a_t|o_t)) A_t ] + entcoeff * mean_t H[pi_theta(.|o_t)]
    g         = grad L(theta_old)
    F v       = grad^2 mean_{t in every 5th sample} KL(pi_old || pi_theta) . v  +  cg_damping * v
    s         = CG(F, g), 10 iterations from x0 = 0 (stopping once r.r < 1e-10)
    full step = s / sqrt(0.5 s'Fs / max_kl)
    line search: theta_old + 0.5^i full step, i = 0..9; the first try that is finite, has
                 mean KL <= 1.5 max_kl over the whole batch and does not decrease L is taken;
                 if none is, theta stays theta_old.

With a recurrent policy (``policy.recurrent``) every distribution above, the Fisher's subsample
included, comes from a replay of each env's whole sequence from the carry stored at the batch
start (``agents.algorithm.batch_dist_params``); the value fit reads the stored states.

The line search stops at the first acceptable try (a ``while_loop``; vmapped over seeds it runs
until every seed has accepted), or with ``linesearch_early_exit=False`` evaluates all tries and
chooses the first acceptable one afterwards: the same choice. ``fisher="gauss-newton"`` takes
each F v as J' H J v through one linearisation of the distribution (``gauss_newton_fvp``): the
same products at the old policy, to rounding, and twice as fast for a GRU; the default is the
Hessian form above. ``decision_kl_weight`` w (beyond the paper; 1, stable-baselines' single KL,
by default) puts KL_control + w KL_decision in the trust region, its products and its line search
in place of the action's KL: below 1 the decision may move further per update than the control.
The value function is then fitted by Adam over shuffled minibatches of
``vf_minibatch`` (partial minibatch dropped) for ``vf_iters`` epochs, to targets computed from
the values before the update.

``Config`` holds the hyperparameters (defaults: the paper's Table 3 and stable-baselines' fixed
choices); ``ALGORITHM`` is what ``agents/registry.py`` lists.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jax.flatten_util import ravel_pytree

from obsjax.agents.algorithm import Algorithm, Split, UpdateStats, batch_dist_params, setting, shuffled_minibatches


@struct.dataclass
class Config:
    """TRPO's settings; traced ones can be vmapped over (see ``agents.algorithm``)."""

    max_kl: float = setting(0.000193, "TRPO: KL threshold (Table 3: 0.000193)", traced=True, low=0, low_open=True)
    cg_damping: float = setting(2.35e-5, "TRPO: Fisher damping (Table 3: 2.35e-5)", traced=True, low=0)
    cg_iters: int = setting(10, "TRPO: conjugate-gradient iterations", low=1)
    entcoeff: float = setting(0.01118, "TRPO: entropy weight (Table 3: 0.01118)", traced=True, low=0)
    vf_iters: int = setting(10, "TRPO: value-function epochs per update (Table 3: 10)", low=1)
    vf_stepsize: float = setting(
        0.00428, "TRPO: value-function Adam step size (Table 3: 0.00428)", traced=True, low=0, low_open=True
    )
    vf_minibatch: int = setting(128, "TRPO: value-function minibatch size (stable-baselines: 128)", low=1)
    fvp_subsample: int = setting(5, "TRPO: Fisher-vector products use every k-th sample (stable-baselines: 5)", low=1)
    linesearch_tries: int = setting(10, "TRPO: backtracking line-search tries (stable-baselines: 10)", low=1)
    linesearch_early_exit: bool = setting(
        True, "TRPO: stop the line search at the first acceptable try (false: evaluate all; the same choice)"
    )
    fisher: str = setting(
        "hessian",
        "TRPO: how Fisher-vector products are taken: hessian (stable-baselines': the KL's Hessian by "
        "differentiating its gradient) or gauss-newton (J' H J v, the policy's distribution linearised "
        "once per update; the same products at the old policy, to rounding; beyond the paper)",
    )
    decision_kl_weight: float = setting(
        1.0,
        "TRPO: weight of the decision's KL in the trust region (1: stable-baselines', one KL over the "
        "whole action; below 1 the decision may move up to max_kl / weight while the control keeps "
        "max_kl; beyond the paper)",
        low=0,
        low_open=True,
    )


def conjugate_gradient(f_Ax, b: jax.Array, iters: int = 10, residual_tol: float = 1e-10) -> jax.Array:
    """Solve F x = b by ``iters`` conjugate-gradient iterations from x0 = 0 (stable-baselines' ``cg``).

    Iterations after r.r falls below ``residual_tol`` leave x unchanged, as the reference breaks.
    """

    def body(carry, _):
        x, r, p, rdotr, done = carry
        z = f_Ax(p)
        v = rdotr / jnp.dot(p, z)
        x_new, r_new = x + v * p, r - v * z
        new_rdotr = jnp.dot(r_new, r_new)
        p_new = r_new + (new_rdotr / rdotr) * p
        keep = lambda old, new: jnp.where(done, old, new)  # noqa: E731
        x, r, p, rdotr_next = keep(x, x_new), keep(r, r_new), keep(p, p_new), keep(rdotr, new_rdotr)
        return (x, r, p, rdotr_next, done | (new_rdotr < residual_tol)), None

    init = (jnp.zeros_like(b), b, b, jnp.dot(b, b), jnp.asarray(False))
    (x, *_), _ = jax.lax.scan(body, init, None, length=iters)
    return x


def fisher_vector_product(mean_kl, theta: jax.Array, v: jax.Array, damping) -> jax.Array:
    """F v + damping v, with F the Hessian at ``theta`` of ``mean_kl(theta) = mean KL(pi_old || pi_theta)``."""
    return jax.jvp(jax.grad(mean_kl), (theta,), (v,))[1] + damping * v


def hessian_fvp(mean_kl, theta: jax.Array, damping, linearize_once: bool = False):
    """``v -> fisher_vector_product(mean_kl, theta, v, damping)``. With ``linearize_once`` the
    gradient is linearised once (``jax.linearize``) and each product evaluates only its tangent
    part: for a GRU, whose replay dominates, the forward pass and its gradient then run once per
    update, not once per product (TRPO, CartPole B, the paper's batch: 6.5k -> 8.1k env-steps/s
    for 1 seed, 5.5k -> 6.9k for 16; benchmarks/gru_derivative.py). For the MLP it was slower with
    16 seeds vmapped (96k against 76k env-steps/s: the stored residuals outweigh a forward pass on
    205 samples), so TRPO takes it for recurrent policies only. The two agree to rounding (tested)."""
    if not linearize_once:
        return lambda v: fisher_vector_product(mean_kl, theta, v, damping)
    _, hvp = jax.linearize(jax.grad(mean_kl), theta)
    return lambda v: hvp(v) + damping * v


FISHER = ("hessian", "gauss-newton")


def gauss_newton_fvp(dist_fn, kl_of_dist, theta: jax.Array, damping):
    """``v -> F v + damping v`` with F = J' H J: J the Jacobian at ``theta`` of the distribution
    parameters ``dist_fn(theta)``, H the Hessian of ``kl_of_dist`` (the mean KL from the old policy)
    with respect to them. At the old policy the KL's gradient in the distribution is zero, so this
    is the Hessian of ``mean_kl(theta) = kl_of_dist(dist_fn(theta))`` there, to rounding. The
    distribution is linearised once (``jax.linearize``: its forward pass, a GRU's replay included,
    runs once per update); each product is then one forward-mode pass of J and one transposed
    pass of J', where the Hessian form differentiates a gradient (forward and backward passes
    again, each with tangents)."""
    p0, jvp = jax.linearize(dist_fn, theta)
    vjp = jax.linear_transpose(jvp, theta)

    def hvp_dist(u):
        return jax.jvp(jax.grad(kl_of_dist), (p0,), (u,))[1]

    def fvp(v):
        (jtu,) = vjp(hvp_dist(jvp(v)))
        return jtu + damping * v

    return fvp


class LineSearchResult(NamedTuple):
    theta: jax.Array
    accepted: jax.Array  # a try was taken
    tries: jax.Array  # index of the try taken (tries when none was)
    kl: jax.Array  # mean KL of the step taken (0 when reverted)
    improvement: jax.Array  # L(new) - L(old) (0 when reverted)


def line_search(
    objective_and_kl,
    theta: jax.Array,
    fullstep: jax.Array,
    f0,
    max_kl,
    tries: int = 10,
    kl_tolerance: float = 1.5,
    early_exit: bool = True,
) -> LineSearchResult:
    """Backtracking line search over the steps 0.5^i * fullstep, i = 0..tries-1, taking the first acceptable.

    ``early_exit`` (the default) evaluates the tries one at a time in a ``while_loop`` that stops at
    the first acceptable one; vmapped over seeds, the loop runs until every seed has accepted (or
    run out of tries), each seed keeping its own first acceptable try. Without it every try is
    evaluated and the first acceptable chosen afterwards (stable-baselines' loop also stops early;
    the choice is the same either way)."""
    if early_exit:
        return _line_search_early_exit(objective_and_kl, theta, fullstep, f0, max_kl, tries, kl_tolerance)
    fracs = 0.5 ** jnp.arange(tries, dtype=theta.dtype)
    candidates = theta[None, :] + fracs[:, None] * fullstep[None, :]
    f, kl = jax.lax.map(objective_and_kl, candidates)
    improvement = f - f0
    ok = jnp.isfinite(f) & jnp.isfinite(kl) & (kl <= kl_tolerance * max_kl) & (improvement >= 0)
    first = jnp.argmax(ok)
    accepted = jnp.any(ok)
    return LineSearchResult(
        theta=jnp.where(accepted, candidates[first], theta),
        accepted=accepted,
        tries=jnp.where(accepted, first, tries),
        kl=jnp.where(accepted, kl[first], 0.0),
        improvement=jnp.where(accepted, improvement[first], 0.0),
    )


def _line_search_early_exit(objective_and_kl, theta, fullstep, f0, max_kl, tries, kl_tolerance) -> LineSearchResult:
    def acceptable(i):
        candidate = theta + (0.5 ** i.astype(theta.dtype)) * fullstep
        f, kl = objective_and_kl(candidate)
        improvement = f - f0
        ok = jnp.isfinite(f) & jnp.isfinite(kl) & (kl <= kl_tolerance * max_kl) & (improvement >= 0)
        return ok, candidate, kl, improvement

    def cond(carry):
        i, accepted = carry[0], carry[1]
        return (i < tries) & ~accepted

    def body(carry):
        i, _, best, best_kl, best_improvement = carry
        ok, candidate, kl, improvement = acceptable(i)
        keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        return (
            jnp.where(ok, i, i + 1),
            ok,
            keep(candidate, best),
            keep(kl, best_kl),
            keep(improvement, best_improvement),
        )

    zero = jnp.zeros((), theta.dtype)
    init = (jnp.zeros((), jnp.int32), jnp.asarray(False), theta, zero, zero)
    i, accepted, new_theta, kl, improvement = jax.lax.while_loop(cond, body, init)
    return LineSearchResult(theta=new_theta, accepted=accepted, tries=i, kl=kl, improvement=improvement)


class TRPOStats(NamedTuple):
    kl: jax.Array
    entropy: jax.Array
    value_loss: jax.Array
    accepted: jax.Array
    improvement: jax.Array


def standardize(x: jax.Array) -> jax.Array:
    """(x - mean) / std, as stable-baselines does (with 1e-8 added to std, so a constant batch gives 0, not NaN)."""
    return (x - x.mean()) / (x.std() + 1e-8)


def _scaled_kl(part, weight: float):
    """``part`` (a distribution part) with its KL scaled by ``weight``: what the trust region reads
    (the line search's KL, the Fisher-vector products, and the step's reported KL)."""
    return part._replace(kl=lambda p, q: weight * part.kl(p, q))


def policy_step(
    policy,
    actor_params,
    batch,
    hp: Config,
    *,
    cg_iters: int,
    fvp_subsample: int,
    tries: int,
    early_exit: bool = True,
    fisher: str = "hessian",
    decision_kl_weight: float = 1.0,
):
    """The TRPO policy update (``hp``: the traced ``Config``). Returns ``(new actor params, LineSearchResult, "
    "entropy)``."""
    dist = policy.dist
    if decision_kl_weight != 1.0:  # a static choice: at 1 the program is stable-baselines' own
        dist = dist._replace(decision=_scaled_kl(dist.decision, decision_kl_weight))
    theta0, unravel = ravel_pytree(actor_params)
    adv = standardize(batch.advantages)

    if policy.recurrent:  # every sample's distribution through a replay of each env's whole sequence

        def dist_all(theta):
            return batch_dist_params(policy, unravel(theta), batch)

        def dist_sub(theta):
            return jax.tree.map(lambda x: x[::fvp_subsample], dist_all(theta))

    else:

        def dist_all(theta):
            return policy.actor(unravel(theta), (), batch.obs)[1]

        def dist_sub(theta):
            return policy.actor(unravel(theta), (), batch.obs[::fvp_subsample])[1]

    old = jax.lax.stop_gradient(dist_all(theta0))
    read = batch.decision_read  # None: every decision was read
    sub_read = None if read is None else read[::fvp_subsample]

    def objective(theta):
        p = dist_all(theta)
        ratio = jnp.exp(dist.log_prob(p, batch.actions, read) - batch.log_prob)
        return jnp.mean(ratio * adv) + hp.entcoeff * jnp.mean(dist.entropy(p, read)), p

    def objective_and_kl(theta):
        f, p = objective(theta)
        return f, jnp.mean(dist.kl(old, p, read))

    sub_old = jax.tree.map(lambda x: x[::fvp_subsample], old)

    def kl_of_sub(p):  # the mean KL from the old policy over the subsample, in its distribution
        return jnp.mean(dist.kl(sub_old, p, sub_read))

    def mean_kl_sub(theta):
        return kl_of_sub(dist_sub(theta))

    (f0, p0), g = jax.value_and_grad(objective, has_aux=True)(theta0)

    if fisher == "gauss-newton":
        fvp = gauss_newton_fvp(dist_sub, kl_of_sub, theta0, hp.cg_damping)
    else:
        fvp = hessian_fvp(mean_kl_sub, theta0, hp.cg_damping, linearize_once=policy.recurrent)

    stepdir = conjugate_gradient(fvp, g, cg_iters)
    shs = 0.5 * jnp.dot(stepdir, fvp(stepdir))
    fullstep = stepdir / jnp.sqrt(shs / hp.max_kl)
    # stable-baselines skips the update on an all-zero gradient; a non-finite step is rejected too
    usable = jnp.any(g != 0) & jnp.all(jnp.isfinite(fullstep))
    fullstep = jnp.where(usable, fullstep, 0.0)
    result = line_search(objective_and_kl, theta0, fullstep, f0, hp.max_kl, tries, early_exit=early_exit)
    result = result._replace(accepted=result.accepted & usable, theta=jnp.where(usable, result.theta, theta0))
    return unravel(result.theta), result, jnp.mean(dist.entropy(p0, read))


def value_step(policy, critic_params, opt_state, batch, key, lr, *, epochs: int, minibatch: int):
    """Fit V to ``batch.targets``: Adam (stable-baselines' MpiAdam settings) over shuffled minibatches."""
    tx = optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-8)
    size = batch.targets.shape[0]

    def loss_fn(params, obs, target, memory):
        return jnp.mean((policy.critic(params, obs, memory) - target) ** 2)

    def epoch(carry, key):
        params, opt_state = carry
        idx = shuffled_minibatches(key, size, minibatch)
        # the epoch's minibatches gathered at once, (num_mb, minibatch, ...), and scanned over: the
        # same rows in the same order as gathering each minibatch inside the loop, without a gather
        # in each of the loop's sequential steps
        shuffled = (batch.obs[idx], batch.targets[idx], None if batch.memory is None else batch.memory[idx])

        def mb(carry, xs):
            params, opt_state = carry
            obs, targets, memory = xs  # memory: a recurrent policy's state, or None
            loss, grads = jax.value_and_grad(loss_fn)(params, obs, targets, memory)
            updates, opt_state = tx.update(grads, opt_state)
            params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
            return (params, opt_state), loss

        (params, opt_state), losses = jax.lax.scan(mb, (params, opt_state), shuffled)
        return (params, opt_state), losses.mean()

    (critic_params, opt_state), losses = jax.lax.scan(epoch, (critic_params, opt_state), jax.random.split(key, epochs))
    return critic_params, opt_state, losses[-1]


def init_value_optimizer(critic_params):
    return optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-8).init(critic_params)


def init(params, config: Config):
    """TRPO's optimiser state: the value function's Adam (the policy step needs none)."""
    return init_value_optimizer(params["critic"])


def actor_update(policy, actor_params, batch, config: Config):
    """TRPO's policy step alone: ``(actor_params, LineSearchResult, entropy)``. It draws no random
    numbers, and the next rollout needs nothing else of the update."""
    return policy_step(
        policy,
        actor_params,
        batch,
        config,
        cg_iters=config.cg_iters,
        fvp_subsample=config.fvp_subsample,
        tries=config.linesearch_tries,
        early_exit=config.linesearch_early_exit,
        fisher=config.fisher,
        decision_kl_weight=config.decision_kl_weight,
    )


def critic_update(policy, critic_params, opt_state, batch, key, config: Config):
    """TRPO's value fit alone: ``(critic_params, opt_state, value_loss)``; independent of the policy
    step, so it can run beside the next rollout (``Algorithm.split``)."""
    return value_step(
        policy,
        critic_params,
        opt_state,
        batch,
        key,
        config.vf_stepsize,
        epochs=config.vf_iters,
        minibatch=config.vf_minibatch,
    )


def _split_stats(actor_out, v_loss) -> UpdateStats:
    _, ls, entropy = actor_out
    return UpdateStats(ls.kl, entropy, v_loss, ls.accepted)


def update(policy, params, opt_state, batch, key, config: Config):
    """One TRPO update: the policy step, then the value fit. Returns ``(params, opt_state, UpdateStats)``."""
    out = actor_update(policy, params["actor"], batch, config)
    critic, opt_state, v_loss = critic_update(policy, params["critic"], opt_state, batch, key, config)
    return {"actor": out[0], "critic": critic}, opt_state, _split_stats(out, v_loss)


def check(config: Config, batch_size: int) -> None:
    if config.fisher not in FISHER:
        raise ValueError(f"unknown fisher {config.fisher!r}; valid: {', '.join(FISHER)}")
    if config.vf_minibatch > batch_size:
        raise ValueError(
            f"the value-function minibatch vf_minibatch ({config.vf_minibatch}) is larger than the batch ({batch_size})"
        )


ALGORITHM = Algorithm(
    "trpo", Config, init, update, check, split=Split(lambda out: out[0], actor_update, critic_update, _split_stats)
)
