"""Sensor noise models: how an accuracy level beta turns into a perturbation.

A noise model is a small pure object made by a factory (optax style). Its ``sample`` maps
``(key, beta, Q) -> delta``, a perturbation with one entry per sensor, which the sensor model then
adds to the true observation. All take ``beta``, ``Q`` of shape (n,). With beta = 0 every model
returns exactly 0, so a perfectly accurate observation is the true one, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp


class NoiseModel(NamedTuple):
    name: str
    sample: Callable[[jax.Array, jax.Array, jax.Array], jax.Array]
    # (beta, Q) -> the variance of each sensor's delta (what the Kalman fill weighs a reading by)
    variance: Callable[[jax.Array, jax.Array], jax.Array] | None = None


def uniform() -> NoiseModel:
    """The paper's model (eqs. 9, 14, 16): delta_i = Q_i * D_i with D_i ~ U(-beta_i, beta_i)."""

    def sample(key, beta, Q):
        return Q * beta * jax.random.uniform(key, jnp.shape(beta), minval=-1.0, maxval=1.0)

    return NoiseModel("uniform", sample, lambda beta, Q: (Q * beta) ** 2 / 3.0)


GAUSSIAN_PARAMETRIZATIONS = ("std", "variance")


def gaussian(parametrization: str = "std") -> NoiseModel:
    """Additive Gaussian noise, eq. 4.

    ``"std"`` (default): o~_i ~ N(o_i, (Q_i beta_i)^2), beta the noise's standard deviation in units
    of Q. ``"variance"``: o~_i ~ N(o_i, Q_i^2 beta_i), beta the variance in units of Q^2 (the
    paper's "reasonable choice" beta = sigma^2, and the reading that the AWGN cost of Appendix A.1,
    beta = P_v / P_x, assumes).
    """
    if parametrization not in GAUSSIAN_PARAMETRIZATIONS:
        raise ValueError(
            f"unknown Gaussian parametrization {parametrization!r}; valid: {', '.join(GAUSSIAN_PARAMETRIZATIONS)}"
        )
    scale: Callable[[jax.Array], jax.Array] = (lambda b: b) if parametrization == "std" else jnp.sqrt

    def sample(key, beta, Q):
        return Q * scale(beta) * jax.random.normal(key, jnp.shape(beta))

    return NoiseModel(f"gaussian-{parametrization}", sample, lambda beta, Q: (Q * scale(beta)) ** 2)


NOISE_MODELS: dict[str, Callable[[], NoiseModel]] = {
    "uniform": uniform,
    "gaussian": gaussian,
    "gaussian-variance": lambda: gaussian("variance"),
}


def get_noise_model(noise: str | NoiseModel) -> NoiseModel:
    """A noise model by name (``uniform``, ``gaussian``, ``gaussian-variance``), or the model itself."""
    if isinstance(noise, NoiseModel):
        return noise
    if noise not in NOISE_MODELS:
        raise ValueError(f"unknown noise model {noise!r}; valid: {', '.join(NOISE_MODELS)}")
    return NOISE_MODELS[noise]()
