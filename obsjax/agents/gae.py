"""Generalised advantage estimation over one trajectory, as a reverse ``lax.scan``.

For a time-major trajectory with auto-resets, step t has reward r_t, value v_t = V(o_t), and the
value of the observation its transition ended in, v'_t = V(final_observation_t) (this is o_{t+1}
unless the episode ended). Then

    delta_t = r_t + gamma (1 - terminated_t) v'_t - v_t
    A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},      A_T = 0
    R_t     = A_t + v_t                                           (the value targets)

with done_t = terminated_t or truncated_t. On a time-limit truncation the target bootstraps from
the value of the final observation. With ``truncation_as_termination`` (stable-baselines' view,
which saw a time limit as a terminal state) pass terminated_t | truncated_t as ``terminated``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(r_t, v_t, next_v_t, terminated_t, done_t, gamma, lambda_):
    """Advantages and value targets for arrays of shape (T,). Returns ``(advantages, targets)``."""
    not_term = 1.0 - terminated_t.astype(r_t.dtype)
    not_done = 1.0 - done_t.astype(r_t.dtype)
    delta = r_t + gamma * not_term * next_v_t - v_t

    def body(adv_next, xs):
        delta, not_done = xs
        adv = delta + gamma * lambda_ * not_done * adv_next
        return adv, adv

    _, adv = jax.lax.scan(body, jnp.zeros_like(r_t[0]), (delta, not_done), reverse=True)
    return adv, adv + v_t
