"""obsjax: reinforcement learning in which the agent chooses, and pays for, how accurately it observes.

``obsjax.make(env_id)`` gives a pure-JAX gymnax-API environment; ``obsjax.make(env_id, scenario)``
wraps it in the paper's costly-observation setting with the paper's Q and kappa.
"""

from __future__ import annotations

from typing import Any

from obsjax import envs, observation
from obsjax.envs import ENV_IDS
from obsjax.observation import SCENARIOS, CostlyObservation, ObsParams, PRESETS
from obsjax.observation.scenarios import Scenario, get_scenario

__version__ = "0.1.0"


def make(env_id: str, scenario: str | Scenario | None = None, **overrides: Any):
    """Return ``(env, params)``.

    With ``scenario=None`` this is the plain environment and its default params. With a scenario
    (a name in ``SCENARIOS`` or a ``Scenario`` object) the environment is wrapped in
    ``CostlyObservation`` with the paper's preset for ``env_id`` (``observation.PRESETS``); any
    of ``Q``, ``kappa``, ``lambda_``, ``sensors``, ``env_params`` in ``overrides`` replaces the
    preset's value.
    """
    env, env_params = envs.make_env(env_id)
    if scenario is None:
        if overrides:
            raise ValueError(f"overrides {sorted(overrides)} need a scenario; valid scenarios: {', '.join(SCENARIOS)}")
        return env, env_params
    scenario = get_scenario(scenario)
    preset = PRESETS[env_id]
    settings = {
        "Q": preset.Q,
        "kappa": preset.kappa(scenario.name),
        "sensors": preset.sensors() if preset.sensors else None,
        "env_params": env_params,
    }
    unknown = set(overrides) - {"Q", "kappa", "lambda_", "sensors", "env_params"}
    if unknown:
        raise ValueError(f"unknown overrides {sorted(unknown)}; valid: ['Q', 'env_params', 'kappa', 'lambda_', 'sensors']")
    settings.update(overrides)
    wrapped = CostlyObservation(env, scenario, **settings)
    return wrapped, wrapped.default_params


__all__ = ["ENV_IDS", "PRESETS", "SCENARIOS", "CostlyObservation", "ObsParams", "envs", "make", "observation"]
