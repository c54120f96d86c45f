"""What machine a number came from (kept here for the benchmark scripts; lives in ``obsjax.machine``)."""

from obsjax.machine import describe, summary  # noqa: F401
