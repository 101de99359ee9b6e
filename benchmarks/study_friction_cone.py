"""Does a gait walk the same from every heading? The measurements of decision 0026.

docs/decisions/0026-the-payload-fall-is-the-friction-pyramid.md rests on these numbers. p0066 (3.0.0) walks
the payload robot stably for ~30 s from rest, open loop, and then topples. Nothing runs but the physics and
the gait's setpoints, so whatever accumulates is in the mechanical state. It is the heading: the model's
pyramidal friction cone grips less along the world's diagonals than along its axes, and a turning gait
sweeps them. Three measurements, on the evaluator's model and controls (`mujoco.rollout`, whole gait
cycles), each on the model's cone or `--cone elliptic` (the exact, round one):

- `cycles`: the per-cycle means (height, roll, pitch) over the walk: a drift shows as a trend;
- `divergence`: two walks whose starts differ by `--eps` rad of heading (physically nothing): the
  distance between their per-cycle states (the Poincaré section at the cycle's start, heading and
  position factored out), and each walk's return distance from one cycle to the next;
- `survival`: `--runs` walks from start headings `--eps` apart (or spread evenly over `--spread` rad),
  each up to `--seconds`: when each falls, and at what heading modulo a quarter turn (the pyramid's
  period);
- `labels`: every gait of `--library` walked as its labels were (the library's evaluation, nominal robot,
  10 s) on the model's cone and then on the elliptic one: how far the switch moves the labels.

    python benchmarks/study_friction_cone.py survival --gait p0066 --scenario payload [--cone elliptic]

and `cone CONE dyret-command...` runs a `dyret` command in this process with the model's friction cone
replaced (the experiment of the decision: what the remedy would do to a runtime benchmark), e.g.:

    python benchmarks/study_friction_cone.py cone elliptic bench adaptation --scenarios payload --modes closed --timelines 7,8,9 --seed 22 --state estimate

or a study script the same way (`cone elliptic benchmarks/study_long_walks.py --scenarios payload`).

About 70 s walked per second of CPU (`survival` with 24 runs of 60 s: ~20 s on one core).
"""

from __future__ import annotations

import argparse
import copy
import math
from collections.abc import Sequence

import numpy as np

SPEC_NAME = "mjSTATE_FULLPHYSICS"


def _setup(gait: str, scenario: str, cone: str | None, library: str):
    import mujoco

    from dyretkit.lab.scenario import load_scenario
    from dyretkit.library.loader import load_library
    from dyretkit.robot.build import build_model, rest_data
    from dyretkit.robot.variation import vary_model

    lib = load_library(library)
    params = next(p for p in lib.primitives if p.id == gait).params
    model = build_model()
    sc = load_scenario(scenario) if scenario != "nominal" else None
    if sc is not None and not sc.is_nominal:
        model = vary_model(model, sc.variation)
    model = copy.deepcopy(model)
    if cone is not None:
        model.opt.cone = getattr(mujoco.mjtCone, f"mjCONE_{cone.upper()}")
    rest = rest_data(model)
    spec = getattr(mujoco.mjtState, SPEC_NAME)
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, rest, state0, spec)
    return model, np.asarray(params, dtype=np.float64), state0


def turned(state0: np.ndarray, yaw: float) -> np.ndarray:
    """The rest state with the chassis turned `yaw` about the vertical (the same robot, another heading)."""
    s = state0.copy()
    s[4:8] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]  # FULLPHYSICS: time, then qpos (pos, quat, ...)
    return s


def section(states: np.ndarray) -> np.ndarray:
    """(..., nstate) -> (..., 33): the state with position and heading factored out (a free body on a flat
    floor walks the same from any of them): height, roll, pitch, the joints, the body-frame velocities."""
    from dyretkit.robot.urdf import quat_to_rpy

    flat = states.reshape(-1, states.shape[-1])
    out = np.empty((len(flat), 1 + 2 + 12 + 6 + 12))
    for i, s in enumerate(flat):
        q = s[4:8]
        roll, pitch, yaw = quat_to_rpy(q)
        c, si = math.cos(yaw), math.sin(yaw)
        vxy = s[20:22]
        out[i, 0] = s[3]
        out[i, 1:3] = roll, pitch
        out[i, 3:15] = s[8:20]
        out[i, 15:17] = c * vxy[0] + si * vxy[1], -si * vxy[0] + c * vxy[1]
        out[i, 17] = s[22]
        out[i, 18:21] = s[23:26]  # the free joint's angular velocity is in the body frame already
        out[i, 21:33] = s[26:38]
    return out.reshape(*states.shape[:-1], out.shape[-1])


def walk(model, params: np.ndarray, starts: np.ndarray, seconds: float):
    """Roll every start out under the gait's setpoints, a cycle at a time. Returns (per-cycle states at
    each cycle's end, (runs, cycles, nstate), NaN after a fall; per-cycle means of height, roll, pitch;
    the fall time of each run, inf if none; the heading at the fall, NaN if none)."""
    import mujoco
    from mujoco import rollout

    from dyretkit.gait.spline import setpoints
    from dyretkit.robot.fall import fallen, yaw_of
    from dyretkit.robot.urdf import quat_to_rpy

    period = float(params[4, 0])
    dt = float(model.opt.timestep)
    per = int(round(period / dt))
    ncycles = int(round(seconds / period))
    n = len(starts)
    data = mujoco.MjData(model)
    state = starts.copy()
    ends = np.full((n, ncycles, starts.shape[1]), np.nan)
    means = np.full((n, ncycles, 3), np.nan)
    fall = np.full(n, np.inf)
    heading = np.full(n, np.nan)
    active = np.arange(n)
    for k in range(ncycles):
        if not active.size:
            break
        t = (k * per + np.arange(per)) * dt
        ctrl = np.clip(setpoints(params, t), model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
        st, _ = rollout.rollout(model, data, state[active], ctrl[None], nstep=per)
        quat, z = st[:, :, 4:8], st[:, :, 3]
        down = fallen(quat, z)
        for j, row in enumerate(active):
            rpy = np.array([quat_to_rpy(q)[:2] for q in quat[j, ::10]])
            means[row, k] = [z[j].mean(), *rpy.mean(axis=0)]
        ends[active, k] = st[:, -1]
        state[active] = st[:, -1]
        fell = down.any(axis=1)
        at = down[fell].argmax(axis=1)
        fall[active[fell]] = (k * per + at + 1) * dt
        heading[active[fell]] = yaw_of(quat[fell, at])
        active = active[~fell]
    return ends, means, fall, heading


def with_cone(cone: str) -> None:
    """Every model this process builds has `cone` as its friction cone from here on, whatever its leg
    lengths: each built model (cached by build_model) is changed as it is handed out, and the varied ones
    copy it. A study's switch, not the model."""
    import mujoco

    from dyretkit.robot import build

    value = getattr(mujoco.mjtCone, f"mjCONE_{cone.upper()}")
    built = build._build_cached

    def switched(*args, **kwargs):
        model = built(*args, **kwargs)
        model.opt.cone = value
        return model

    build._build_cached = switched  # type: ignore[assignment]


def _labels(library: str) -> int:
    """The library's gaits walked 10 s on the nominal robot on each cone, against their labels. The second
    walk switches this process's models to the elliptic cone (`with_cone`), so it comes last."""
    import dataclasses

    from dyretkit.evaluate.evaluator import evaluate_params
    from dyretkit.library.loader import load_library

    lib = load_library(library)
    cfg = dataclasses.replace(lib.evaluation_config(), duration_s=10.0)
    params = np.stack([p.params for p in lib.primitives])
    label = {"speed": np.array([p.speed for p in lib.primitives]),
             "turn_rate": np.array([p.turn_rate for p in lib.primitives])}
    pyramid = evaluate_params(params, cfg)
    with_cone("elliptic")
    round_ = evaluate_params(params, cfg)
    for k, unit in (("speed", "m/s"), ("turn_rate", "rad/s")):
        a, b = getattr(pyramid, k), getattr(round_, k)
        print(f"{k} ({unit}): model's cone - label: mean |.| {np.abs(a - label[k]).mean():.4f}, max"
              f" {np.abs(a - label[k]).max():.4f}; elliptic - model's: mean {np.abs(b - a).mean():.4f}, max"
              f" {np.abs(b - a).max():.4f}; the labels' spread over gaits {label[k].std():.4f}")
    print(f"fell in 10 s: {int(pyramid.fallen.sum())} on the model's cone, {int(round_.fallen.sum())} elliptic,"
          f" of {len(params)}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["cone"]:
        from dyretkit.cli import main as dyret

        if len(args) < 3 or args[1] not in ("pyramidal", "elliptic"):
            print("error: cone: expected pyramidal|elliptic and a dyret command", file=sys.stderr)
            return 2
        with_cone(args[1])
        if args[2].endswith(".py"):  # a study script, run as its own main in this process
            import runpy

            sys.argv = args[2:]
            try:
                runpy.run_path(args[2], run_name="__main__")
            except SystemExit as done:
                return int(done.code or 0)
            return 0
        return dyret(args[2:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["cycles", "divergence", "survival", "labels"])
    ap.add_argument("--gait", default="p0066")
    ap.add_argument("--scenario", default="payload")
    ap.add_argument("--library", default="primitives/dyret-default/3.0.0")
    ap.add_argument("--cone", choices=["pyramidal", "elliptic"], default=None, help="default: the model's")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--eps", type=float, default=1e-6, help="heading difference between starts (rad)")
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--spread", type=float, default=0.0,
                    help="survival: start headings spread evenly over this many rad instead of --eps apart")
    a = ap.parse_args(args)
    if a.what == "labels":
        return _labels(a.library)
    model, params, state0 = _setup(a.gait, a.scenario, a.cone, a.library)
    if a.what == "cycles":
        _, means, fall, _ = walk(model, params, state0[None], a.seconds)
        print("cycle  height_m  roll_rad  pitch_rad")
        for k, (z, r, p) in enumerate(means[0]):
            if np.isfinite(z):
                print(f"{k + 1:5d}  {z:.4f}  {r:+.4f}  {p:+.4f}")
        print(f"fall at {fall[0]:.3f} s")
    elif a.what == "divergence":
        starts = np.stack([turned(state0, 0.0), turned(state0, a.eps)])
        ends, _, fall, _ = walk(model, params, starts, a.seconds)
        sec = section(ends)
        ret = np.linalg.norm(sec[0, 1:] - sec[0, :-1], axis=-1)
        print(f"falls at {fall[0]:.3f} s and {fall[1]:.3f} s (heading {a.eps:g} rad apart)")
        print("cycle  |x_k - x'_k| (two walks)  |x_k - x_k-1| (return)  roll,pitch apart")
        for k in range(sec.shape[1]):
            d = np.linalg.norm(sec[0, k] - sec[1, k])
            if not np.isfinite(d):
                break
            rp = np.abs(sec[0, k, 1:3] - sec[1, k, 1:3]).max()
            print(f"{k + 1:5d}  {d:.3e}  {ret[k - 1] if k else float('nan'):.3e}  {rp:.3e}")
    else:
        step = a.spread / a.runs if a.spread else a.eps
        starts = np.stack([turned(state0, i * step) for i in range(a.runs)])
        _, _, fall, heading = walk(model, params, starts, a.seconds)
        order = np.argsort(fall)
        fell = [i for i in order if np.isfinite(fall[i])]
        print(f"{a.gait} on {a.scenario} (cone {a.cone or 'model'}): {len(fell)} of {a.runs} fell in {a.seconds:g} s;"
              f" fall times {', '.join(f'{fall[i]:.1f}' for i in fell) or 'none'}")
        if fell:  # the square pyramid repeats every quarter turn: where in it each fall came
            quarter = np.sort(np.mod(heading[fell], math.pi / 2))
            print(f"heading at the fall, modulo a quarter turn (rad): {', '.join(f'{h:.2f}' for h in quarter)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
