"""Binned statistics over the observation space, accumulated step by step with bounded memory.

The paper's plots (Section 4.1, "Plots") average the chosen beta, or count skipped samples, over a
uniform grid of the observation space: "averages are taken with respect to the number of visits
to each given range". Here every sensor reading (``Sensors.read``: Pendulum's angle and angular
velocity, the raw components elsewhere) gets ``num_bins`` uniform bins on its range, and for each
single variable (1-D) and each pair of variables (2-D) we keep, per bin,

    visits,   sum of beta_j,   sum of skipped_j      (j over the sensors)

as segment sums (``.at[].add``) inside the evaluation scan, so memory is
O(pairs x bins^2 x sensors) whatever the number of episodes. Readings outside the range fall in
no bin. ``means`` turns sums into means and marks never-visited bins NaN (not 0).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class BinSpec(NamedTuple):
    low: tuple[float, ...]
    high: tuple[float, ...]
    num_bins: int = 20

    @property
    def n(self) -> int:
        return len(self.low)

    @property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        return tuple(itertools.combinations(range(self.n), 2))

    def edges(self, i: int) -> np.ndarray:
        return np.linspace(self.low[i], self.high[i], self.num_bins + 1)


def make_spec(ranges, num_bins: int = 20) -> BinSpec:
    ranges = [tuple(map(float, r)) for r in ranges]
    for lo, hi in ranges:
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"bin ranges must be finite with low < high, got {ranges}")
    if num_bins < 1:
        raise ValueError(f"num_bins must be >= 1, got {num_bins}")
    return BinSpec(tuple(r[0] for r in ranges), tuple(r[1] for r in ranges), int(num_bins))


class Bins(NamedTuple):
    """Sums for one binning basis (by observed or by true readings)."""

    visits1: jax.Array  # (n, B)
    beta1: jax.Array  # (n, B, n)
    skip1: jax.Array  # (n, B, n)
    visits2: jax.Array  # (P, B, B)
    beta2: jax.Array  # (P, B, B, n)
    skip2: jax.Array  # (P, B, B, n)


def zeros(spec: BinSpec, n_sensors: int) -> Bins:
    n, B, P = spec.n, spec.num_bins, len(spec.pairs)
    z = lambda *shape: jnp.zeros(shape, jnp.float32)  # noqa: E731
    return Bins(
        z(n, B), z(n, B, n_sensors), z(n, B, n_sensors), z(P, B, B), z(P, B, B, n_sensors), z(P, B, B, n_sensors)
    )


def bin_index(spec: BinSpec, x: jax.Array) -> jax.Array:
    """Bin of each reading (..., n), or ``num_bins`` (no bin) outside the range."""
    low, high = jnp.asarray(spec.low), jnp.asarray(spec.high)
    idx = jnp.floor((x - low) / (high - low) * spec.num_bins).astype(jnp.int32)
    inside = (x >= low) & (x <= high)
    idx = jnp.clip(idx, 0, spec.num_bins - 1)  # x == high belongs to the last bin
    return jnp.where(inside, idx, spec.num_bins)


def accumulate(bins: Bins, spec: BinSpec, x: jax.Array, beta: jax.Array, skipped: jax.Array, weight: jax.Array) -> Bins:
    """Add one step of E episodes: readings ``x`` (E, n), ``beta``/``skipped`` (E, m), ``weight`` (E,)."""
    B = spec.num_bins
    idx = bin_index(spec, x)  # (E, n)
    w = weight.astype(jnp.float32)
    # 1-D: flat index v * B + idx_v; out-of-range readings get an index past the end (dropped)
    v = jnp.arange(spec.n)
    flat1 = jnp.where(idx < B, v * B + idx, spec.n * B)  # (E, n)
    visits1 = bins.visits1.reshape(-1).at[flat1].add(jnp.broadcast_to(w[:, None], flat1.shape), mode="drop")
    beta1 = bins.beta1.reshape(spec.n * B, -1).at[flat1].add((w[:, None] * beta)[:, None, :], mode="drop")
    skip1 = bins.skip1.reshape(spec.n * B, -1).at[flat1].add((w[:, None] * skipped)[:, None, :], mode="drop")
    out = dict(
        visits1=visits1.reshape(bins.visits1.shape),
        beta1=beta1.reshape(bins.beta1.shape),
        skip1=skip1.reshape(bins.skip1.shape),
    )
    P = len(spec.pairs)
    if P:
        a = jnp.asarray([p[0] for p in spec.pairs])
        b = jnp.asarray([p[1] for p in spec.pairs])
        ia, ib = idx[:, a], idx[:, b]  # (E, P)
        flat2 = jnp.where((ia < B) & (ib < B), jnp.arange(P) * B * B + ia * B + ib, P * B * B)
        visits2 = bins.visits2.reshape(-1).at[flat2].add(jnp.broadcast_to(w[:, None], flat2.shape), mode="drop")
        beta2 = bins.beta2.reshape(P * B * B, -1).at[flat2].add((w[:, None] * beta)[:, None, :], mode="drop")
        skip2 = bins.skip2.reshape(P * B * B, -1).at[flat2].add((w[:, None] * skipped)[:, None, :], mode="drop")
        out.update(
            visits2=visits2.reshape(bins.visits2.shape),
            beta2=beta2.reshape(bins.beta2.shape),
            skip2=skip2.reshape(bins.skip2.shape),
        )
    else:
        out.update(visits2=bins.visits2, beta2=bins.beta2, skip2=bins.skip2)
    return Bins(**out)


def means(bins: Bins) -> dict[str, np.ndarray]:
    """Per-bin means of beta and skip frequency; NaN where a bin was never visited."""
    b = jax.tree.map(lambda x: np.asarray(x, np.float64), bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        v1 = np.where(b.visits1 > 0, b.visits1, np.nan)[..., None]
        v2 = np.where(b.visits2 > 0, b.visits2, np.nan)[..., None]
        return {
            "visits1": b.visits1,
            "beta1": b.beta1 / v1,
            "skip1": b.skip1 / v1,
            "visits2": b.visits2,
            "beta2": b.beta2 / v2,
            "skip2": b.skip2 / v2,
        }
