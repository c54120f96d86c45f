"""Sensor noise models: how an accuracy level beta turns into a perturbation.

A noise model is a small pure object made by a factory (optax style). Its ``sample`` maps
``(key, beta, Q) -> delta``, a perturbation with one entry per sensor, which the sensor model then
adds to the true observation. All take ``beta``, ``Q`` of shape (n,). With beta = 0 every model
returns exactly 0, so a perfectly accurate observation is the true one, bit for bit.

A model that declares ``takes_uniforms`` also accepts, in place of the key, n numbers uniform on
[-1, 1) drawn ahead (``obsjax.envs.batched.Uniforms``: the batched stepping draws a whole batch's
in one call) and maps them to the same distribution; given a key, it draws exactly as before.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from obsjax.envs.batched import Uniforms, drawn


class NoiseModel(NamedTuple):
    name: str
    sample: Callable[[jax.Array, jax.Array, jax.Array], jax.Array]
    # (beta, Q) -> the variance of each sensor's delta (what the Kalman fill weighs a reading by)
    variance: Callable[[jax.Array, jax.Array], jax.Array] | None = None
    # whether ``sample`` also takes ``Uniforms`` (numbers drawn ahead) in place of its key
    takes_uniforms: bool = False


def signed_uniform(source: jax.Array | Uniforms, shape: tuple[int, ...]) -> jax.Array:
    """U[-1, 1) numbers of ``shape``: drawn from ``source`` if a key (``jax.random.uniform``), else read from it."""
    if isinstance(source, Uniforms):
        return drawn(source, shape)
    return jax.random.uniform(source, shape, minval=-1.0, maxval=1.0)


def standard_normal(source: jax.Array | Uniforms, shape: tuple[int, ...]) -> jax.Array:
    """N(0, 1) numbers of ``shape``: ``jax.random.normal`` from a key, or, from numbers drawn ahead,
    the same inverse-CDF map that ``jax.random.normal`` applies to its own uniforms
    (sqrt(2) erfinv(u), u kept above -1)."""
    if isinstance(source, Uniforms):
        lowest = np.nextafter(np.float32(-1.0), np.float32(0.0))
        return np.float32(np.sqrt(2.0)) * jax.lax.erf_inv(jnp.maximum(drawn(source, shape), lowest))
    return jax.random.normal(source, shape)


def uniform() -> NoiseModel:
    """The paper's model (eqs. 9, 14, 16): delta_i = Q_i * D_i with D_i ~ U(-beta_i, beta_i)."""

    def sample(key, beta, Q):
        return Q * beta * signed_uniform(key, jnp.shape(beta))

    return NoiseModel("uniform", sample, lambda beta, Q: (Q * beta) ** 2 / 3.0, takes_uniforms=True)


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
        return Q * scale(beta) * standard_normal(key, jnp.shape(beta))

    return NoiseModel(
        f"gaussian-{parametrization}", sample, lambda beta, Q: (Q * scale(beta)) ** 2, takes_uniforms=True
    )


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
