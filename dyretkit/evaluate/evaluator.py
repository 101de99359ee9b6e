"""Batched, chunked, parallel evaluation with `mujoco.rollout` (docs/evaluation.md).

The gait is open-loop, so a whole batch's controls are known before the rollout: one C call per chunk
of simulated time, no Python per physics step. Between chunks the fallen are dropped, so a fall costs
only what it ran. Across processes for all cores: each worker owns its model and evaluates a slice.
A genome's result depends only on its own parameters: not on batch size, chunking or worker count
(the model disables solver warm-start, so the physics state alone fixes the future).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import rollout

from dyretkit.errors import UserError
from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.evaluate.traces import NSENSOR, fallen_mask, score
from dyretkit.gait.spline import setpoints
from dyretkit.robot.build import build_model, rest_data
from dyretkit.robot.variation import Variation, delayed_times, vary_model

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class _Sim:
    """One process's model, data and rest state, built once."""

    def __init__(self, cfg: EvalConfig):
        self.model = build_model(cfg.femur_mm, cfg.tibia_mm)
        if self.model.nsensordata != NSENSOR:
            raise UserError(f"model has {self.model.nsensordata} sensor values, the evaluator reads {NSENSOR}")
        self.data = mujoco.MjData(self.model)
        rest = rest_data(self.model)
        self.state0 = np.empty(mujoco.mj_stateSize(self.model, _STATE_SPEC))
        mujoco.mj_getState(self.model, rest, self.state0, _STATE_SPEC)
        self.dt = float(self.model.opt.timestep)
        self.scratch = mujoco.MjData(self.model)  # for varying models and start states (not the rollout's)


_SIMS: dict[tuple, _Sim] = {}


def _sim_for(cfg: EvalConfig) -> _Sim:
    """The process's simulation for these legs on the model the robot metadata names now: keyed by the
    model file too, so `dyret evaluate --model` is never answered by a simulation built before it."""
    from dyretkit.robot import load_meta

    key = (str(load_meta().mjcf), cfg.femur_mm, cfg.tibia_mm)
    if key not in _SIMS:
        _SIMS[key] = _Sim(cfg)
    return _SIMS[key]


def _steps(cfg: EvalConfig, dt: float) -> tuple[int, int, int]:
    """(stride between samples, steps per chunk, total steps), all whole numbers of steps."""
    stride = max(1, int(round(1.0 / (cfg.sample_hz * dt))))
    nsamples = int(round(cfg.duration_s * cfg.sample_hz))
    chunk = max(1, int(round(cfg.chunk_s * cfg.sample_hz))) * stride
    return stride, chunk, nsamples * stride


def evaluate_params(params: np.ndarray, cfg: EvalConfig | dict | None = None,
                    variations: Sequence[Variation] | None = None) -> EvalResult:
    """Evaluate gait parameters (n, 5, 12) in this process, one row per genome, each on the nominal model or,
    with `variations`, on its own scenario (one `Variation` per row). The unit of work for local and Dask
    workers; robust labels over several scenarios are `dyretkit.evaluate.robust`'s, built on `simulate`."""
    if not isinstance(cfg, EvalConfig):
        cfg = EvalConfig.from_dict(cfg)
    samples, steps, _ = simulate(params, cfg, variations)
    return score(samples, cfg, steps)


def simulate(params: np.ndarray, cfg: EvalConfig, variations: Sequence[Variation] | None = None,
             group: np.ndarray | None = None, allowed_falls: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll out each row (its own scenario if `variations`) and return (samples, steps, first fallen sample).

    A row is dropped at the end of the chunk in which it fell; with `group` (rows of one genome share a
    label), every row of a group is dropped once more than `allowed_falls` of them fell: the group's verdict
    is then known, and its samples past the verdict are never read (so nothing depends on the chunking)."""
    params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
    n = len(params)
    sim = _sim_for(cfg)
    if variations is not None and len(variations) != n:
        raise ValueError(f"{len(variations)} variations for {n} rows")
    stride, chunk, total = _steps(cfg, sim.dt)
    nsamples = total // stride
    samples = np.zeros((n, nsamples, NSENSOR))
    models: list[mujoco.MjModel] | mujoco.MjModel = sim.model
    latency = np.zeros(n)
    if variations is None or all(v.is_nominal for v in variations):
        state = np.broadcast_to(sim.state0, (n, sim.state0.size)).copy()
    else:
        models = [vary_model(sim.model, v, data=sim.scratch) for v in variations]
        state = np.stack([v.start_state(sim.model, sim.state0, data=sim.scratch) for v in variations])
        latency = np.array([v.latency_s for v in variations], dtype=np.float64)
    steps = np.zeros(n, dtype=np.int64)
    fall_at = np.full(n, nsamples, dtype=np.int64)
    active = np.arange(n)
    s0 = 0
    while s0 < total and active.size:
        ns = min(chunk, total - s0)
        t = (s0 + np.arange(ns)) * sim.dt
        ctrl = _controls(params[active], t, latency[active])  # (na, ns, 12)
        model = models if not isinstance(models, list) else [models[i] for i in active]
        st, sens = rollout.rollout(model, sim.data, state[active], ctrl, nstep=ns)
        # sensordata row j holds the sensors of the state at step s0 + j (computed before that step)
        k0 = s0 // stride
        picked = sens[:, ::stride, :]
        samples[active, k0:k0 + picked.shape[1]] = picked
        state[active] = st[:, -1, :]
        steps[active] += ns
        s0 += ns
        # the still-active had no fall in earlier chunks: only this chunk's samples can hold one
        mask = fallen_mask(picked, cfg)
        fell = mask.any(axis=1)
        fall_at[active[fell]] = k0 + mask[fell].argmax(axis=1)
        drop = fell
        if group is not None:
            falls = np.bincount(group[fall_at < nsamples], minlength=int(group.max()) + 1)
            drop = fell | (falls[group[active]] > allowed_falls)
        active = active[~drop]
    return samples, steps, fall_at


def _controls(params: np.ndarray, t: np.ndarray, latency: np.ndarray) -> np.ndarray:
    """Setpoints the servos act on: each row's own control latency is a shift of its clock."""
    if not latency.any():
        return setpoints(params, t)
    out = np.empty((len(params), len(t), params.shape[-1]))
    for lat in np.unique(latency):
        rows = latency == lat
        out[rows] = setpoints(params[rows], delayed_times(t, float(lat)))
    return out
