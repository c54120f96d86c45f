"""Observation costs for continuous accuracy (Scenario A): how beta is paid for.

A cost model maps ``(beta, params) -> cost`` for the beta actually applied (shape (n,)); the
shaped reward is ``r - cost``. Weights are read from the traced params (``params.kappa``,
``params.lambda_``), so a grid of them can be vmapped. Made by factories, so new costs are a few
lines.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from obsjax.observation.sensors import mean_over_sensors, sum_over_sensors


class CostModel(NamedTuple):
    name: str
    cost: Callable[[jax.Array, Any], jax.Array]  # (beta, params) -> cost


def inaccuracy_bonus() -> CostModel:
    """The paper's shaping, eqs. 10 and 15: r~ = r + kappa_A * mean_i(beta_i).

    As a cost this is ``-kappa * mean(beta)``: never positive, a bonus for observing less
    accurately. Reads ``params.kappa``.
    """
    return CostModel("inaccuracy-bonus", lambda beta, params: -params.kappa * mean_over_sensors(beta))


def additive(c: Callable[[jax.Array], jax.Array], name: str = "additive") -> CostModel:
    """The general additive form, eq. 8: r~ = r - lambda * sum_i c_i(beta_i).

    ``c`` maps the beta vector (n,) to the per-sensor costs c_i(beta_i) (n,); it should be
    non-increasing in each beta_i. Reads ``params.lambda_``.
    """

    def cost(beta, params):
        return params.lambda_ * sum_over_sensors(c(beta))

    return CostModel(name, cost)


def awgn_power(noise_power: float = 1.0, beta_min: float = 1e-3) -> CostModel:
    """Transmit-power cost of the AWGN channel, Appendix A.1.

    With beta = P_v / P_x (the normalised noise variance) the transmitter spends P_x = P_v / beta,
    so c_i(beta_i) = P_v / max(beta_i, beta_min). ``beta_min`` caps the cost of a noiseless
    reading, which would need infinite power. Pair it with ``gaussian("variance")``, under which
    beta is that variance. Reads ``params.lambda_``.
    """
    if noise_power <= 0:
        raise ValueError(f"noise_power must be > 0, got {noise_power}")
    if not 0 < beta_min <= 1:
        raise ValueError(f"beta_min must be in (0, 1], got {beta_min}")
    return additive(lambda beta: noise_power / jnp.maximum(beta, beta_min), name="awgn-power")


COST_MODELS: dict[str, Callable[[], CostModel]] = {
    "inaccuracy-bonus": inaccuracy_bonus,
    "awgn-power": awgn_power,
}


def get_cost_model(cost: str | CostModel) -> CostModel:
    """A cost model by name (``inaccuracy-bonus``, ``awgn-power``), or the model itself."""
    if isinstance(cost, CostModel):
        return cost
    if cost not in COST_MODELS:
        raise ValueError(f"unknown cost model {cost!r}; valid: {', '.join(COST_MODELS)}")
    return COST_MODELS[cost]()
