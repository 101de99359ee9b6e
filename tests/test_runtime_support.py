"""Shared by the runtime tests: an in-memory library (random genomes, evaluated once per session) and a
loopback bus that keeps every setpoint it was sent. No tests here."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from worker_cache import shared_evaluation

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.lab.sampled import sampled_library


@lru_cache(maxsize=2)
def library(seed: int = 0):
    """~110 upright gaits of ~130 random Simple/Medium/Complex genomes, 10 s each (~5 s on 2 cores), evaluated
    once per test run (worker_cache: the two xdist workers share the labels)."""
    return sampled_library(seed=seed, evaluate=shared_evaluation)


class SpyLoopback(LoopbackBus):
    """The real loopback bus; also keeps the setpoints it was handed (the bus side of the contract)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.sent: list[np.ndarray] = []

    def cycle(self, command):
        if command is not None:
            self.sent.append(np.array(command.position, copy=True))
        return super().cycle(command)
