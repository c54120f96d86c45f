"""MLPs as in stable-baselines' ``MlpPolicy``: tanh hidden layers, orthogonal init.

Hidden layers use orthogonal weights (``orthogonal`` below) with scale sqrt(2) and zero biases; the
policy's output layer uses scale 0.01 and the value's scale 1, as stable-baselines' ``linear(..., init_scale)`` does.
"""

from __future__ import annotations

import contextvars
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, TypeVar

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from obsjax.envs import random_bits

T = TypeVar("T")


def orthogonal(scale: float = 1.0):
    """Orthogonal initialisation (Haar-distributed, like ``flax.linen.initializers.orthogonal``).

    Built by Gram-Schmidt (twice, for stability) from plain matrix products rather than a LAPACK
    QR: under ``jax.vmap`` over seeds a batched QR runs through jaxlib's CPU ``ParallelBatchMap``,
    which was seen to deadlock on this 2-core machine (both pool threads waiting on each other).
    Gram-Schmidt's R has a positive diagonal, so Q has the same distribution as a sign-corrected QR.
    Inside ``init_drawing_once`` the kernel's normal numbers are drawn with every other kernel's.
    """

    def init(key, shape, dtype=jnp.float32):
        pending = _DEFERRED.get()
        if pending is not None:  # filled in by init_drawing_once, from numbers drawn with the others'
            placeholder = jnp.zeros(shape, dtype)
            pending.append(_Pending(placeholder, key, scale, tuple(shape), dtype))
            return placeholder
        return _orthogonal_from(jax.random.normal(key, _draw_shape(shape), jnp.float32), tuple(shape), scale, dtype)

    return init


def _draw_shape(shape) -> tuple[int, int]:
    """The (m, n), m >= n, standard normal numbers ``orthogonal`` makes a kernel of ``shape`` from."""
    rows, cols = int(np.prod(shape[:-1])), shape[-1]
    return max(rows, cols), min(rows, cols)


def _orthogonal_from(a: jax.Array, shape: tuple[int, ...], scale: float, dtype) -> jax.Array:
    """``orthogonal``'s kernel of ``shape`` from its standard normal numbers ``a`` (m, n), m >= n."""
    m, n = a.shape

    def column(j, q):
        v = a[:, j]
        for _ in range(2):  # unfilled columns of q are zero, so q q^T v projects on the filled ones
            v = v - q @ (q.T @ v)
        return q.at[:, j].set(v / jnp.linalg.norm(v))

    q = jax.lax.fori_loop(0, n, column, jnp.zeros((m, n), jnp.float32))
    if int(np.prod(shape[:-1])) < shape[-1]:
        q = q.T
    return (scale * q).reshape(shape).astype(dtype)


class _Pending(NamedTuple):
    placeholder: jax.Array
    key: jax.Array
    scale: float
    shape: tuple[int, ...]
    dtype: Any


_DEFERRED: contextvars.ContextVar[list[_Pending] | None] = contextvars.ContextVar("obsjax_deferred", default=None)


def init_drawing_once(init: Callable[[], T]) -> T:
    """``init()`` (flax ``Module.init`` calls, returning their parameters), with the normal numbers of
    every ``orthogonal`` kernel it makes drawn in one call (``random_bits.normals``), each from the
    key flax gave it: the same parameters, bit for bit, as ``init()`` alone (under XLA's default
    emitters; tested). XLA compiles each ``jax.random`` draw of another shape as a program part of
    its own: a ``TrainState``'s init, with the commands' threefry lowering, took 2.6-2.8 s of XLA's
    compile for CartPole B and 4.3-4.6 s for Pendulum A drawn kernel by kernel, 1.8-1.9 s and 1.6-1.8 s
    so (``benchmarks/init_compile.py``, three runs, 2026-12-25, AMD EPYC, 2 cores)."""
    token = _DEFERRED.set([])
    try:
        params = init()
        pending = _DEFERRED.get() or []
    finally:
        _DEFERRED.reset(token)
    if not pending:
        return params
    draws = random_bits.normals([p.key for p in pending], [_draw_shape(p.shape) for p in pending])
    kernels = {id(p.placeholder): _orthogonal_from(a, p.shape, p.scale, p.dtype) for p, a in zip(pending, draws)}
    filled: set[int] = set()

    def fill(leaf):
        if id(leaf) in kernels:
            filled.add(id(leaf))
            return kernels[id(leaf)]
        return leaf

    params = jax.tree.map(fill, params)
    if len(filled) != len(kernels):
        raise RuntimeError(
            f"init_drawing_once: {len(kernels) - len(filled)} of {len(kernels)} kernels not found in the parameters"
        )
    return params


@jax.custom_vjp
def _matmul(x: jax.Array, w: jax.Array) -> jax.Array:
    return jax.lax.dot_general(x, w, (((x.ndim - 1,), (0,)), ((), ())))


def _matmul_fwd(x, w):
    return _matmul(x, w), (x, w)


def _weight_gradient_product(x: jax.Array, g: jax.Array) -> jax.Array:
    """``x.T @ g`` for activations ``x`` (rows, k) and output gradients ``g`` (rows, n), with ``x``
    transposed first, behind a barrier: left to itself XLA folds the transpose into the product, a
    contraction over both operands' row axis, which its CPU backend does not hand to YNNPACK
    (measured: 51-58 against 88-90 GFLOP/s)."""
    return jax.lax.optimization_barrier(x.T) @ g


# The widest layer output whose weight gradient, vmapped over seeds, is a sum over the rows of
# products rather than a batched matrix product. XLA's CPU backend runs a batched product with a
# narrow output, [seeds, k, rows] @ [seeds, rows, n], slowly: 16 seeds x 256 rows x 64 inputs, one
# call in a scan, took 263 / 350 / 330 / 440 / 359 / 317 us for n = 1 / 2 / 3 / 4 / 6 / 8 as a
# product and 106 / 95 / 130 / 200 / 246 / 354 us as the sum (2026-12-24, AMD EPYC, 2 cores;
# benchmarks/narrow_gradient.py measures it, and the PPO epochs both ways). The networks' output
# layers are that narrow (a value, a few logits or Gaussian means).
NARROW_OUTPUT = 4


@jax.custom_batching.custom_vmap
def _weight_gradient(x: jax.Array, g: jax.Array) -> jax.Array:
    return _weight_gradient_product(x, g)


@_weight_gradient.def_vmap
def _weight_gradient_vmapped(axis_size, in_batched, x, g):
    """Under vmap (seeds, kappas: each with its own weights): a narrow output's weight gradient as a
    sum over the rows, the same values to float rounding; a single seed (a batch of 1) and wider
    outputs keep the product, so their numbers are the product's to the bit."""
    x, g = (a if batched else jnp.broadcast_to(a, (axis_size, *a.shape)) for a, batched in zip((x, g), in_batched))
    if axis_size < 2 or g.shape[-1] > NARROW_OUTPUT:
        return jax.vmap(_weight_gradient_product)(x, g), True
    return _weight_gradient_sum(x, g), True


def _weight_gradient_sum(x: jax.Array, g: jax.Array) -> jax.Array:
    """``x.T @ g`` as a sum over the rows (the second-last axis, after any leading ones) of
    elementwise products, one output column at a time: for a narrow ``g``."""
    return jnp.stack([jnp.sum(x * g[..., i : i + 1], axis=-2) for i in range(g.shape[-1])], axis=-1)


def _matmul_bwd(residuals, g):
    x, w = residuals
    k, n = w.shape
    dw = _weight_gradient(x.reshape(-1, k), g.reshape(-1, n))
    dx = jax.lax.dot_general(g, w, (((g.ndim - 1,), (1,)), ((), ())))
    return dx, dw


_matmul.defvjp(_matmul_fwd, _matmul_bwd)


def reverse_mode_dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    """``lax.dot_general`` for ``nn.Dense`` (``lhs @ kernel``) with its own backward pass, whose weight
    gradient runs as a plain matrix product on XLA's CPU backend (``_matmul_bwd``). The same values
    as autodiff's to float rounding; reverse mode only: forward-mode autodiff (``jax.jvp``) of it
    is an error. Any other contraction is ``lax.dot_general``'s."""
    plain = dimension_numbers == (((lhs.ndim - 1,), (0,)), ((), ())) and rhs.ndim == 2
    if plain and precision is None and preferred_element_type is None:
        return _matmul(lhs, rhs)
    return jax.lax.dot_general(lhs, rhs, dimension_numbers, precision, preferred_element_type)


# how the networks' kernels start: "orthogonal" (stable-baselines', the paper's: hidden layers at
# sqrt(2), the policy's output at 0.01, the value's at 1) or "lecun" (flax's default, lecun_normal
# for every kernel, as rejax's and other flax code's networks; beyond the paper). Biases start at 0.
WEIGHT_INITS = ("orthogonal", "lecun")


def check_weight_init(weight_init: str) -> str:
    if weight_init not in WEIGHT_INITS:
        raise ValueError(f"unknown weight_init {weight_init!r}; valid: {', '.join(WEIGHT_INITS)}")
    return weight_init


def kernel_init(weight_init: str, scale: float):
    """A kernel initialiser: ``orthogonal(scale)``, or flax's ``lecun_normal`` (``scale`` unused)."""
    return orthogonal(scale) if check_weight_init(weight_init) == "orthogonal" else nn.initializers.lecun_normal()


class MLP(nn.Module):
    """tanh hidden layers and a linear output; with ``features`` the output and the last hidden
    layer's activations (gSDE's latent features), from the same parameters. ``reverse_mode_only``
    gives its layers ``reverse_mode_dot_general``'s backward pass, for an algorithm that never
    takes forward-mode derivatives (PPO: 1.1-1.3x updates on this CPU; TRPO's Fisher products use
    ``jax.jvp``); the parameters are the same either way."""

    hidden: Sequence[int]
    out_dim: int
    out_scale: float
    features: bool = False
    reverse_mode_only: bool = False
    weight_init: str = "orthogonal"

    @nn.compact
    def __call__(self, x: jax.Array):
        dot = reverse_mode_dot_general if self.reverse_mode_only else None
        hidden_init, out_init = (
            kernel_init(self.weight_init, np.sqrt(2.0)),
            kernel_init(self.weight_init, self.out_scale),
        )
        for h in self.hidden:
            x = nn.Dense(h, kernel_init=hidden_init, bias_init=nn.initializers.zeros, dot_general=dot)(x)
            x = jnp.tanh(x)
        out = nn.Dense(self.out_dim, kernel_init=out_init, bias_init=nn.initializers.zeros, dot_general=dot)(x)
        return (out, x) if self.features else out


class RecurrentMLP(nn.Module):
    """A tanh embedding of ``hidden[0]`` units, a GRU cell of ``gru`` units, then tanh layers of
    ``hidden[1:]`` and a linear output; ``(h, x) -> (h', y)``, over any leading batch dims.

    Every kernel is orthogonal (``orthogonal``, no LAPACK QR): the embedding and hidden layers at
    sqrt(2), the GRU's input and recurrent kernels at 1, the output at ``out_scale``. With
    ``weight_init="lecun"`` the dense kernels are ``lecun_normal`` and the GRU cell takes flax's
    defaults (lecun_normal input, orthogonal recurrent kernels)."""

    hidden: Sequence[int]
    gru: int
    out_dim: int
    out_scale: float
    weight_init: str = "orthogonal"

    @nn.compact
    def __call__(self, h: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        dense = kernel_init(self.weight_init, np.sqrt(2.0))
        x = jnp.tanh(nn.Dense(self.hidden[0], kernel_init=dense, bias_init=nn.initializers.zeros)(x))
        if self.weight_init == "orthogonal":
            cell = nn.GRUCell(self.gru, kernel_init=orthogonal(1.0), recurrent_kernel_init=orthogonal(1.0))
        else:
            cell = nn.GRUCell(self.gru)
        h, y = cell(h, x)
        for size in self.hidden[1:]:
            y = jnp.tanh(nn.Dense(size, kernel_init=dense, bias_init=nn.initializers.zeros)(y))
        out_init = kernel_init(self.weight_init, self.out_scale)
        out = nn.Dense(self.out_dim, kernel_init=out_init, bias_init=nn.initializers.zeros)(y)
        return h, out


def recurrent_mlp_sequence(net: RecurrentMLP, variables, h0: jax.Array, xs: jax.Array, starts: jax.Array):
    """``net`` over a whole time-major sequence ``xs`` (T, ...) from ``h0``, its state zeroed before
    each step where ``starts``: the outputs (T, ..., out_dim) a ``lax.scan`` of ``net.apply`` gives,
    computed otherwise. Only the recurrence runs step by step, as one matmul of the state with the
    three recurrent kernels side by side; every layer that does not read the state (the embedding,
    the GRU's input projections, the layers after it) is applied to all T steps at once. Under
    ``vmap`` over seeds, the scan of ``net.apply`` spent its time in one tiny matmul per seed, per
    layer, per step (docs/training.md). The parameters are ``net``'s own: flax's ``GRUCell``
    (r, z from sigmoids, n from tanh with the reset gate applied to ``hn``'s output, its bias included)."""
    p = variables["params"]
    gru = p["GRUCell_0"]

    def dense(layer, x):
        return x @ layer["kernel"] + layer["bias"]

    e = jnp.tanh(dense(p["Dense_0"], xs))
    w_h = jnp.concatenate([gru["hr"]["kernel"], gru["hz"]["kernel"], gru["hn"]["kernel"]], axis=-1)
    i_r, i_z, i_n = dense(gru["ir"], e), dense(gru["iz"], e), dense(gru["in"], e)
    y = gru_states(w_h, gru["hn"]["bias"], h0, i_r, i_z, i_n, jnp.asarray(starts, bool))
    for i in range(1, len(net.hidden)):
        y = jnp.tanh(dense(p[f"Dense_{i}"], y))
    return dense(p[f"Dense_{len(net.hidden)}"], y)


def _gru_scan(w_h, b_n, h0, i_r, i_z, i_n, starts):
    """The GRU recurrence, step by step: the states after each step, (T, ..., size)."""
    size = h0.shape[-1]

    def step(h, x):
        ir, iz, in_, start = x
        h = jnp.where(start[..., None], 0.0, h)
        g = h @ w_h
        r = jax.nn.sigmoid(ir + g[..., :size])
        z = jax.nn.sigmoid(iz + g[..., size : 2 * size])
        n = jnp.tanh(in_ + r * (g[..., 2 * size :] + b_n))
        h = (1.0 - z) * n + z * h
        return h, h

    return jax.lax.scan(step, h0, (i_r, i_z, i_n, starts))[1]


@jax.custom_jvp
def gru_states(w_h, b_n, h0, i_r, i_z, i_n, starts):
    """The states a GRU takes over a time-major sequence: ``h0`` zeroed where ``starts``, then
    ``h = (1 - z) n + z h`` with ``r, z = sigmoid(i + h W)``, ``n = tanh(i_n + r (h W_n + b_n))``
    (flax's ``GRUCell``; ``w_h`` holds the three recurrent kernels side by side).

    Its derivative is written out (``_gru_states_jvp``) so that only the state's tangent runs step
    by step. Differentiating the scan above as it stands, JAX's reverse mode added a (size,
    3 size) weight cotangent on every step and split the tangent step into two loops besides the
    forward one, each step a handful of tiny kernels: on the CPU a gradient cost 5.5x a forward
    pass (docs/training.md)."""
    return _gru_scan(w_h, b_n, h0, i_r, i_z, i_n, starts)


@gru_states.defjvp
def _gru_states_jvp(primals, tangents):
    """The tangent of the states, dh_t = A_t dh_{t-1} + (the inputs' and weights' part), with every
    coefficient of A_t and the whole second part computed for all steps at once from the states
    (the weights' part h_{t-1} dW as one matmul): the loop carries dh alone and reads one packed
    row a step, so reverse mode (its transpose) and forward over reverse (TRPO's Fisher-vector
    products) stay one small loop each."""
    w_h, b_n, h0, i_r, i_z, i_n, starts = primals
    dw, db, dh0, di_r, di_z, di_n, _ = tangents
    size = h0.shape[-1]
    hs = _gru_scan(w_h, b_n, h0, i_r, i_z, i_n, starts)
    keep = ~starts[..., None]
    h_prev = jnp.where(keep, jnp.concatenate([h0[None], hs[:-1]]), 0.0)  # the state each step starts from
    g = h_prev @ w_h
    r = jax.nn.sigmoid(i_r + g[..., :size])
    z = jax.nn.sigmoid(i_z + g[..., size : 2 * size])
    a = g[..., 2 * size :] + b_n
    n = jnp.tanh(i_n + r * a)
    c = h_prev @ dw
    # per step: the linear inputs (u_r, u_z, u_n, di_n) packed side by side, and the coefficients
    u = jnp.concatenate([c[..., :size] + di_r, c[..., size : 2 * size] + di_z, c[..., 2 * size :] + db, di_n], -1)
    kept = jnp.broadcast_to(keep, z.shape).astype(z.dtype)
    k = (r * (1.0 - r), z * (1.0 - z), 1.0 - n * n, a, r, h_prev - n, 1.0 - z, z, kept)

    def step(dh, x):  # every op reads dh or u: none on the coefficients alone, which JAX would loop over apart
        u, (sr, sz, sn, a, r, hn, omz, z, keep) = x
        ur, uz, un, din = (u[..., i * size : (i + 1) * size] for i in range(4))
        dh = keep * dh
        q = dh @ w_h
        dr = sr * (ur + q[..., :size])
        dz = sz * (uz + q[..., size : 2 * size])
        dn = sn * (din + dr * a + r * (un + q[..., 2 * size :]))
        dh = dz * hn + omz * dn + z * dh
        return dh, dh

    _, dhs = jax.lax.scan(step, dh0, (u, k))
    return hs, dhs
