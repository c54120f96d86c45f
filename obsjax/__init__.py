"""obsjax: reinforcement learning in which the agent chooses, and pays for, how accurately it observes.

``obsjax.make(env_id)`` gives a pure-JAX gymnax-API environment; ``obsjax.make(env_id, scenario)``
wraps it in the paper's costly-observation setting with the paper's Q and kappa.
"""

from __future__ import annotations

from typing import Any

from obsjax import lazy_gymnax

lazy_gymnax.install()  # gymnax's Environment and spaces without its environment collection (1.3-1.6 s)

from obsjax import processes  # noqa: E402

processes.start_from_command_line()  # python -m obsjax.train/sweep --coordinator ...: before anything starts JAX

from obsjax import envs, observation  # noqa: E402
from obsjax.envs import ENV_IDS  # noqa: E402
from obsjax.observation import PRESETS, SCENARIOS, CostlyObservation, ObsParams  # noqa: E402
from obsjax.observation.presets import wrap  # noqa: E402
from obsjax.observation.scenarios import Scenario  # noqa: E402

__version__ = "0.1.0"


def make(env_id: str, scenario: str | Scenario | None = None, **overrides: Any):
    """Return ``(env, params)``: the one public way to get an obsjax environment.

    With ``scenario=None`` this is the plain environment and its default params. With a scenario
    (a name in ``SCENARIOS`` or a ``Scenario`` object) the environment is wrapped in
    ``CostlyObservation`` with the paper's preset for ``env_id`` (``observation.PRESETS``); any
    of ``Q``, ``kappa``, ``lambda_``, ``sensors``, ``env_params`` in ``overrides`` replaces the
    preset's value; ``features`` (``age``, ``flag``, ``last-action``, ``control-sum``) and ``age_max`` add memory
    features to the observation (``observation.memory``).
    """
    if scenario is None:
        if overrides:
            raise ValueError(f"overrides {sorted(overrides)} need a scenario; valid scenarios: {', '.join(SCENARIOS)}")
        return envs.create(env_id)
    return wrap(env_id, scenario, **overrides)


__all__ = ["ENV_IDS", "PRESETS", "SCENARIOS", "CostlyObservation", "ObsParams", "envs", "make", "observation"]
