"""Benchmarks: speed and learning measured side by side, never asserted in timed tests."""

from obsjax.envs.random_bits import unroll_jax_threefry_on_cpu

# obsjax's commands lower jax.random's hash unrolled on the CPU; the benchmarks measure what they run
unroll_jax_threefry_on_cpu()
