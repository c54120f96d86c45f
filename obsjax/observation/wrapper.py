"""The costly-observation wrapper: any gymnax-API environment, with observations the agent pays for.

Each action is a pair ``(control, decision)``. The control goes to the wrapped environment; the
decision goes to the scenario (see ``scenarios``), which says what the agent observes and what
that costs. The reward is shaped, r~_t = r_t - c_t, and ``info`` carries what evaluation and
plotting need:

- ``task_reward``: r_t, the wrapped environment's own reward;
- ``obs_cost``: c_t (negative in Scenario A, where the paper's shaping is a bonus);
- ``true_obs``: the noise-free observation of this step's outcome;
- ``beta``: the accuracy applied per sensor, after clipping (1 for a skipped sensor);
- ``sampled``: per sensor, whether a fresh reading was taken;
- ``invalid_decision``: the decision was not one the scenario defines, and a full-accuracy sample
  at full cost was taken instead; ``nonfinite_action``: the control or decision held NaN or inf;
- ``decision_read``, only for a scenario that leaves some decisions unread (the timer, while its
  countdown runs; ``reads_every_decision`` is False): whether this step's decision was read.

Like gymnax's ``final_observation``, these describe the step's own outcome, before any
auto-reset.

Episode starts: the first observation of every episode is the exact one, given free (a reset
pays no reward, so there is nothing to charge it to). Hold-last memory restarts from it.

Skipped sensors show the last acquired observation (``fill="hold"``, the paper), or that
observation advanced by the env's own dynamics (``fill="predict"``), or the agent is shown an
extended Kalman filter's estimate from every reading so far (``fill="kalman"``): the shown
observation is then a belief, and ``info["true_obs"]`` stays the exact one.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces
from jax.experimental import checkify

from obsjax.envs.batched import Uniforms, pooled_resets_from, reset_draws, reset_pool_divisor, step_uses_key
from obsjax.observation.scenarios import Scenario, get_scenario
from obsjax.observation.sensors import Sensors, identity

FILLS = ("hold", "predict", "kalman")  # what the agent is shown (CostlyObservation's ``fill``)
KALMAN_PROCESS_VAR = 1e-6  # the Kalman fill's process noise per step: the dynamics are the env's own
KALMAN_EPS = 1e-8  # added to the reading covariance, which is singular where a sensor fixes a direction


@struct.dataclass
class ObsParams:
    """Params of the wrapped environment. Every leaf is traced, so grids of them can be vmapped.

    ``Q``: noise scale per sensor (n,). ``kappa``: the cost weight of Scenarios A (kappa_A), B
    (kappa_B), levels and component-skip. ``lambda_``: the weight of additive costs (eq. 8).
    ``level_beta``, ``level_weight``: the levels scenario's presets (empty otherwise).
    ``schedule``: a fixed schedule's p_skip, period, beta or delta (``scenarios.SCHEDULES``; empty otherwise).
    """

    env_params: Any
    Q: jax.Array
    kappa: jax.Array
    lambda_: jax.Array
    level_beta: jax.Array
    level_weight: jax.Array
    schedule: jax.Array


@struct.dataclass
class ObsState:
    env_state: Any
    held_obs: jax.Array  # the last acquired observation, shown on a skip


@struct.dataclass
class CarryObsState(ObsState):
    """The state of a wrapper that remembers more between steps: ``carry["scenario"]`` (the
    timer's countdown, ``Scenario.initial_carry``) and ``carry["filter"]`` (the Kalman fill's
    covariance). A subclass, so that other states (and checkpoints) are as before."""

    carry: Any = None


def _nonneg_scalar(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float32)
    if arr.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    if not np.isfinite(arr) or arr < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value}")
    return arr


def _check_inner(env: Any) -> None:
    """Refuse an inner environment whose work would be skipped.

    ``CostlyObservation`` steps the environment it wraps through ``step_env`` and ``reset_env``
    (gymnax's ``Environment.step`` then auto-resets the whole wrapped env once). An inner object that
    does its own work in ``step`` or ``reset`` (a gymnax wrapper such as ``LogWrapper`` or
    ``StickyActionWrapper``, or an env overriding ``step``) would silently be bypassed, so it is
    refused; such a wrapper belongs outside ``CostlyObservation``.
    """
    if not isinstance(env, environment.Environment):
        raise ValueError(
            f"CostlyObservation wraps a gymnax Environment, got {type(env).__name__}; a gymnax wrapper "
            "(LogWrapper, StickyActionWrapper, ...) does its work in step/reset, which CostlyObservation "
            "would bypass: put the wrapper outside, e.g. LogWrapper(CostlyObservation(env, ...))"
        )
    for method in ("step", "reset"):
        if getattr(type(env), method) is not getattr(environment.Environment, method):
            raise ValueError(
                f"{type(env).__name__} overrides {method}(), whose work CostlyObservation would bypass (it steps "
                "the inner env through step_env/reset_env); move that work into step_env/reset_env, or wrap "
                "CostlyObservation instead"
            )


class CostlyObservation(environment.Environment):
    """Wrap ``env`` so that every observation is chosen, and paid for, by the agent.

    Args:
        env: any gymnax-API environment (ours or gymnax's).
        scenario: a name in ``SCENARIOS`` or a ``Scenario`` from the factories in ``scenarios``.
        Q: noise scale per sensor, length ``sensors.n``. Defaults to ones.
        kappa: cost weight (kappa_A, kappa_B, ...), >= 0.
        lambda_: weight of an additive cost (eq. 8), >= 0.
        sensors: the sensor model; defaults to one sensor per observation component.
        env_params: the wrapped environment's params; defaults to its ``default_params``.
        fill: what a skipped sensor shows (``FILLS``): ``hold``, the last acquired observation (the
            paper), or ``predict``, the last one advanced by the environment's own dynamics with
            the controls taken since (what an agent with a known model would believe; the env
            must rebuild a state from an observation, ``state_from_obs``). With exact samples and
            deterministic dynamics, as here, ``predict`` shows the true observation: it then tells
            what observing is worth to an agent that knows its model perfectly. ``kalman``: an
            extended Kalman filter on the same dynamics weighs every reading by its noise (the
            scenario's noise model at the applied beta; exact readings are believed, held ones
            carry no information) and shows its estimate: for Scenario A, what an agent with a
            known model makes of noisy readings. ``info["true_obs"]`` stays exact.
        checked: raise, through ``jax.experimental.checkify``, on an invalid decision or a
            non-finite action, naming the env step (run the step under ``checkify.checkify``).
            Unchecked (the default), such an action is flagged in ``info`` (``invalid_decision``,
            ``nonfinite_action``) and an invalid decision is applied as a full-accuracy sample.

    Raises ``ValueError`` at construction on an unknown scenario, a negative or non-finite kappa,
    lambda or Q, a Q whose length is not the number of sensors, or an inner env whose ``step`` or
    ``reset`` does work that wrapping would bypass (a gymnax wrapper: put it outside instead).
    """

    def __init__(
        self,
        env: environment.Environment,
        scenario: str | Scenario = "A",
        *,
        Q: Any = None,
        kappa: float = 0.0,
        lambda_: float = 0.0,
        sensors: Sensors | None = None,
        env_params: Any = None,
        checked: bool = False,
        fill: str = "hold",
    ):
        super().__init__()
        _check_inner(env)
        if fill not in FILLS:
            raise ValueError(f"unknown fill {fill!r}; valid: {', '.join(FILLS)}")
        if fill != "hold" and getattr(env, "state_from_obs", None) is None:
            raise ValueError(
                f"fill {fill!r} needs an env that rebuilds its state from an observation (state_from_obs); "
                f"{getattr(env, 'name', type(env).__name__)} has none"
            )
        self.fill = fill
        self.checked = bool(checked)
        self._env = env
        self.scenario = get_scenario(scenario)
        self._env_params = env.default_params if env_params is None else env_params
        obs_shape = env.observation_space(self._env_params).shape
        if len(obs_shape) != 1:
            raise ValueError(f"CostlyObservation needs a flat observation vector, got shape {obs_shape}")
        self.obs_dim = int(obs_shape[0])
        if sensors is None:
            names = getattr(env, "obs_names", tuple(f"o{i}" for i in range(self.obs_dim)))
            sensors = identity(names)
        if len(sensors.obs_index) != self.obs_dim:
            raise ValueError(
                f"sensors map {len(sensors.obs_index)} observation components, the environment has {self.obs_dim}"
            )
        self.sensors = sensors
        if self.scenario.needs_step_count and not hasattr(
            env.reset_env(jax.random.PRNGKey(0), self._env_params)[1], "time"
        ):
            raise ValueError(
                f"scenario {self.scenario.name!r} needs an environment whose state counts steps (a `time` field)"
            )
        self._defaults = self._check_coefficients(Q=Q, kappa=kappa, lambda_=lambda_)

    # ------------------------------------------------------------------ params
    @property
    def n(self) -> int:
        """Number of sensors: the length of beta, Q and a per-sensor decision."""
        return self.sensors.n

    def _check_coefficients(self, *, Q: Any, kappa: Any, lambda_: Any) -> dict[str, np.ndarray]:
        Q = np.ones(self.n, np.float32) if Q is None else np.asarray(Q, dtype=np.float32)
        if Q.shape != (self.n,):
            raise ValueError(
                f"Q must have one entry per sensor {list(self.sensors.names)} (length {self.n}), got shape {Q.shape}"
            )
        if not np.all(np.isfinite(Q)) or np.any(Q < 0):
            raise ValueError(f"Q must be finite and >= 0, got {Q.tolist()}")
        return {"Q": Q, "kappa": _nonneg_scalar("kappa", kappa), "lambda_": _nonneg_scalar("lambda_", lambda_)}

    def make_params(self, env_params: Any = None, **coefficients: Any) -> ObsParams:
        """Params with some coefficients changed (``Q``, ``kappa``, ``lambda_``), checked as at construction."""
        unknown = set(coefficients) - {"Q", "kappa", "lambda_"}
        if unknown:
            raise ValueError(f"unknown coefficients {sorted(unknown)}; valid: ['Q', 'kappa', 'lambda_']")
        merged = {**self._defaults, **coefficients}
        checked = self._check_coefficients(**merged)
        extra = self.scenario.param_defaults
        return ObsParams(
            env_params=self._env_params if env_params is None else env_params,
            Q=jnp.asarray(checked["Q"]),
            kappa=jnp.asarray(checked["kappa"]),
            lambda_=jnp.asarray(checked["lambda_"]),
            level_beta=jnp.asarray(extra.get("level_beta", np.zeros(0, np.float32))),
            level_weight=jnp.asarray(extra.get("level_weight", np.zeros(0, np.float32))),
            schedule=jnp.asarray(extra.get("schedule", np.zeros(0, np.float32))),
        )

    @property
    def default_params(self) -> ObsParams:
        return self.make_params()

    # ------------------------------------------------------------------ dynamics
    def _decision(self, action: Any) -> tuple[Any, jax.Array]:
        try:
            control, decision = action
        except (TypeError, ValueError) as error:
            raise ValueError(
                "CostlyObservation expects an action pair (control, decision); "
                f"see action_space(). Got {type(action).__name__}"
            ) from error
        decision = jnp.asarray(decision)
        expected = self.scenario.decision_shape(self.n)
        if decision.shape != expected:
            raise ValueError(
                f"scenario {self.scenario.name!r} expects a decision of shape {expected} "
                f"for sensors {list(self.sensors.names)}, got shape {decision.shape}"
            )
        return control, decision

    def _checked_decision(self, control: Any, raw: jax.Array, params: ObsParams, t: Any):
        """The decision to apply, and ``info``'s flags: an invalid decision (one the scenario does not
        define: a level index out of range, a skip bit of 0.7, 2 or NaN, a NaN beta) becomes the
        scenario's ``fallback``, a full-accuracy sample at full cost, so a buggy policy pays rather
        than profits; a non-finite control or decision is flagged as well."""
        scenario = self.scenario
        valid = jnp.asarray(scenario.valid(raw, params))
        if scenario.fallback is not None:
            fallback = scenario.fallback(self.n, params)
        else:
            fallback = jnp.zeros(scenario.decision_shape(self.n), scenario.decision_dtype)
        decision = jnp.where(valid, raw.astype(scenario.decision_dtype), fallback)
        leaves = [jnp.asarray(x) for x in jax.tree.leaves(control)] + [raw]
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
        if self.checked:
            checkify.check(
                valid & finite,
                "invalid decision or non-finite action at env step {t}: decision {d}",
                t=jnp.asarray(t),
                d=jnp.asarray(raw, jnp.float32),
            )
        return decision, {"invalid_decision": ~valid, "nonfinite_action": ~finite}

    def step_env(self, key, state: ObsState, action, params: ObsParams):
        control, raw = self._decision(action)
        decision, flags = self._checked_decision(control, raw, params, getattr(state.env_state, "time", -1))
        key_obs: Any
        if isinstance(key, Uniforms):  # numbers drawn ahead, for the scenario alone (the inner env draws nothing)
            if self.draws_per_step is None:
                raise ValueError(f"scenario {self.scenario.name!r} takes a key, not numbers drawn ahead")
            key_env, key_obs = jax.random.PRNGKey(0), key
        else:
            key_env, key_obs = jax.random.split(key) if self.scenario.uses_key else (key, None)
        obs, env_state, reward, terminated, info = self._env.step_env(
            key_env, state.env_state, control, params.env_params
        )
        t = getattr(env_state, "time", 0)
        carry = dict(state.carry) if isinstance(state, CarryObsState) else {}
        if self.fill == "hold":
            held = state.held_obs
        elif self.fill == "predict":
            held = self._predict(state.held_obs, control, params)
        else:  # kalman: the prediction step; the held (and shown, for a skip) observation is the prior mean
            held, prior_cov = self._kalman_predict(state.held_obs, carry["filter"], control, params)
        if self.scenario.reads_decision is not None:  # from the countdown before this step
            flags = {**flags, "decision_read": jnp.asarray(self.scenario.reads_decision(carry["scenario"]))}
        if self.scenario.initial_carry is None:
            got = self.scenario.acquire(key_obs, decision, obs, held, params, self.sensors, t)
        else:
            acquire: Any = self.scenario.acquire  # (..., carry=) -> (Acquisition, carry)
            got, carry["scenario"] = acquire(
                key_obs, decision, obs, held, params, self.sensors, t, carry=carry["scenario"]
            )
        if self.fill == "kalman":  # the update step: the readings taken this step, weighed by their noise
            mean, carry["filter"] = self._kalman_update(held, prior_cov, got, params)
            got = got._replace(seen=mean)
        reward = jnp.asarray(reward, jnp.float32)
        info = {
            **info,
            "task_reward": reward,
            "obs_cost": got.cost.astype(jnp.float32),
            "true_obs": obs,
            "beta": got.beta.astype(jnp.float32),
            "sampled": got.sampled,
            **flags,
        }
        shaped = reward - got.cost.astype(jnp.float32)
        return got.seen, self._state(env_state, got.seen, carry), shaped, terminated, info

    def _predict(self, obs: jax.Array, control: Any, params: ObsParams) -> jax.Array:
        """``obs`` one step on by the wrapped env's dynamics under ``control`` (the predict fill)."""
        belief = self._env.state_from_obs(obs, params.env_params)
        predicted, *_ = self._env.step_env(jax.random.PRNGKey(0), belief, control, params.env_params)
        return jnp.asarray(predicted, obs.dtype)

    def _kalman_predict(self, mean: jax.Array, cov: jax.Array, control: Any, params: ObsParams):
        """The extended Kalman filter's prediction: the mean through the env's dynamics, the
        covariance through their Jacobian F, P- = F P F^T + ``KALMAN_PROCESS_VAR`` I."""

        def step(x):
            predicted = self._predict(x, control, params)
            return predicted, predicted  # (the Jacobian's function, and the value itself as aux)

        F, prior = jax.jacfwd(step, has_aux=True)(mean)
        return prior, F @ cov @ F.T + KALMAN_PROCESS_VAR * jnp.eye(mean.shape[0])

    def _kalman_update(self, prior: jax.Array, prior_cov: jax.Array, got, params: ObsParams):
        """The update with this step's observation z (``got.seen``: fresh readings, and the prior
        where a sensor was held): R = J diag(var) J^T + eps I, J = d perturb / d delta at 0, var the
        noise model's variance at each sensor's beta (held sensors: no information, var 1e8);
        K = P- (P- + R)^-1, mean = prior + K (z - prior), P = (I - K) P-."""
        n = self.sensors.n
        noise = self.scenario.noise
        if noise is None or noise.variance is None:
            var = jnp.zeros(n)
        else:
            var = noise.variance(jnp.where(got.sampled, got.beta, 0.0), params.Q)
        var = jnp.where(got.sampled, var, 1e8)
        J = jax.jacfwd(lambda d: self.sensors.perturb(prior, d))(jnp.zeros(n, prior.dtype))
        R = J @ jnp.diag(var) @ J.T + KALMAN_EPS * jnp.eye(prior.shape[0])
        S = prior_cov + R
        K = jnp.linalg.solve(S.T, prior_cov.T).T  # P- S^-1, S symmetric
        mean = prior + K @ (got.seen - prior)
        cov = (jnp.eye(prior.shape[0]) - K) @ prior_cov
        return mean.astype(prior.dtype), 0.5 * (cov + cov.T)

    def _state(self, env_state, held_obs, carry: dict) -> ObsState:
        if not carry:
            return ObsState(env_state=env_state, held_obs=held_obs)
        return CarryObsState(env_state=env_state, held_obs=held_obs, carry=carry)

    def reset_env(self, key, params: ObsParams):
        obs, env_state = self._env.reset_env(key, params.env_params)
        carry = {}
        if self.scenario.initial_carry is not None:
            carry["scenario"] = self.scenario.initial_carry()
        if self.fill == "kalman":  # the first observation is exact: the belief starts certain
            carry["filter"] = jnp.zeros((obs.shape[0], obs.shape[0]), jnp.float32)
        return obs, self._state(env_state, obs, carry)

    def is_truncated(self, state: ObsState, params: ObsParams) -> jax.Array:
        return self._env.is_truncated(state.env_state, params.env_params)

    def is_terminated(self, state: ObsState, params: ObsParams) -> jax.Array:
        return self._env.is_terminated(state.env_state, params.env_params)

    # ------------------------------------------------------------------ spaces
    @property
    def unwrapped(self) -> environment.Environment:
        return self._env

    @property
    def name(self) -> str:
        return f"{self._env.name}/{self.scenario.name}"

    @property
    def step_uses_key(self) -> bool:
        """Whether ``step_env`` draws from its key: a noisy reading, a random schedule, or an inner env that draws."""
        return self.scenario.uses_key or step_uses_key(self._env)

    @property
    def reset_draws(self) -> int | None:
        """How many U[-1, 1) numbers ``reset_env`` takes as ``Uniforms`` in place of its key: the inner
        env's (the wrapper's own reset draws nothing)."""
        return reset_draws(self._env)

    @property
    def reset_pool_divisor(self) -> int:
        """The batched stepping's reset pool, one state per this many envs: the inner env's (the
        wrapper's reset adds no draw of its own)."""
        return reset_pool_divisor(self._env)

    @property
    def pooled_resets_from(self) -> int | None:
        """From how many envs the batched stepping pools resets whatever the divisor: the scenario's
        (Scenario A's, ``batched.LARGE_BATCH``), else the inner env's."""
        own = self.scenario.pooled_resets_from
        return own if own is not None else pooled_resets_from(self._env)

    @property
    def draws_per_step(self) -> int | None:
        """How many U[-1, 1) numbers ``step_env`` takes as ``Uniforms`` in place of its key: the
        scenario's ``draws``, if it draws and the inner env does not (None otherwise: it takes a key)."""
        if not self.scenario.uses_key or self.scenario.draws is None or step_uses_key(self._env):
            return None
        return int(self.scenario.draws(self.n))

    @property
    def reads_every_decision(self) -> bool:
        """Whether every step's decision is read; if not, ``info["decision_read"]`` says which are."""
        return self.scenario.reads_decision is None

    @property
    def decision_family(self) -> str | None:
        """The distribution family a policy should use for the decision (the scenario declares it)."""
        return self.scenario.decision_family

    @property
    def num_actions(self) -> int:
        return self._env.num_actions

    def control_space(self, params: ObsParams | None = None) -> spaces.Space:
        env_params = self._env_params if params is None else params.env_params
        return self._env.action_space(env_params)

    def decision_space(self, params: ObsParams | None = None) -> spaces.Space:
        return self.scenario.decision_space(self.n)

    def action_space(self, params: ObsParams | None = None) -> spaces.Tuple:
        """``Tuple([control_space, decision_space])``: what a policy must output."""
        return spaces.Tuple([self.control_space(params), self.decision_space(params)])

    def observation_space(self, params: ObsParams | None = None) -> spaces.Space:
        env_params = self._env_params if params is None else params.env_params
        return self._env.observation_space(env_params)

    def state_space(self, params: ObsParams | None = None) -> spaces.Space:
        env_params = self._env_params if params is None else params.env_params
        return self._env.state_space(env_params)
