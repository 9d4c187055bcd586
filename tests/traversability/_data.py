"""Small seeded strip sets shared by the model tests (cached: built once per session)."""

from __future__ import annotations

import functools

from traversability.data.synthetic import make_separable_strips, make_synthetic_strips


@functools.cache
def small_strips():
    """400 synthetic strips (seed 3), about 90 % traversable. Treat as read-only."""
    return make_synthetic_strips(400, seed=3)


@functools.cache
def separable():
    """8 clearly separable strips: even rows traversable, odd rows a 0.6 m wall."""
    return make_separable_strips(8, seed=0)
