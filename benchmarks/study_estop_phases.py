"""Does an e-stop topple the robot, by where in the gait cycle it lands? (docs/decisions/0025)

Lockstep, so each row repeats exactly: stand 2 s, walk at `--speed`, e-stop at tick k after `walking`
begins (k from `--ticks A:B[:STEP]`), hold `--hold-s`, and read the simulator's truth (a lab study:
the runtime never reads it). Per e-stop it prints the gait, the phase, how far the last target led the
joints, whether the robot fell and its lowest chassis height. `--can` runs the same walk over a virtual
CAN bus with the firmware emulator instead of the loopback bus.

    python benchmarks/study_estop_phases.py --ticks 0:100            # one cycle, about 2 min on one core
    python benchmarks/study_estop_phases.py --ticks 68:80 --can

Run it on the commit before decision 0025 to get the old hold's falls (phases 0.71-0.78 of p0057).
"""

from __future__ import annotations

import argparse
import json
import uuid

import numpy as np

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.lab.bench import _library
from dyretkit.robot.fall import fallen
from dyretkit.runtime import Runtime, RuntimeConfig, State


def one(lib, k: int, speed: float, hold_s: float, over_can: bool) -> dict:
    """E-stop at tick `k` of the walk; what followed."""
    cfg = RuntimeConfig(rate_hz=100.0, command_timeout_s=0.5)
    if over_can:
        from dyretkit.bus.registry import can_bus

        bus = can_bus(emulate=True, channel="estop" + uuid.uuid4().hex[:8])
        robot = lambda: bus.peer.robot  # noqa: E731
    else:
        bus = LoopbackBus(control_period_s=cfg.period_s)
        robot = lambda: bus.robot  # noqa: E731
    rt = Runtime(lib, bus, cfg)
    try:
        rt.open()
        rt.arm()
        rt.spin(2.0)
        for _ in range(1000):
            rt.command(speed, 0.0)
            rt.step()
            if rt.state == State.WALKING:
                break
        for _ in range(k):
            rt.command(speed, 0.0)
            rt.step()
        js = bus.receive()
        lead = float(np.max(np.abs(rt.last_setpoint - js.position))) if js is not None else float("nan")
        row = {"k": k, "gait": rt.current_primitive, "phase": round(float(rt.gen.phase), 3) if rt.gen else None,
               "lead_rad": round(lead, 3)}
        rt.estop()
        fell, low = False, 9.0
        for _ in range(int(hold_s * 100)):
            rt.command(speed, 0.0)
            rt.step()
            b = robot().body_state()
            fell = fell or bool(fallen(b.quaternion, float(b.position[2]), b.knee_heights))
            low = min(low, float(b.position[2]))
        row.update(fell=fell, counted=rt.falls, chassis_min_m=round(low, 3), state=rt.state.value)
        return row
    finally:
        rt.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", default=None, help="library folder (default: the shipped default)")
    ap.add_argument("--ticks", default="0:100", help="A:B[:STEP], the ticks after `walking` to e-stop at")
    ap.add_argument("--speed", type=float, default=0.15, help="walking command, m/s (the hostile benchmark's)")
    ap.add_argument("--hold-s", type=float, default=3.0, help="how long to watch the latched robot")
    ap.add_argument("--can", action="store_true", help="over virtual CAN with the firmware emulator")
    args = ap.parse_args(argv)
    a, b, *step = (int(x) for x in args.ticks.split(":"))
    lib = _library(args.library)
    rows = [one(lib, k, args.speed, args.hold_s, args.can) for k in range(a, b, step[0] if step else 1)]
    for r in rows:
        print(json.dumps(r))
    print(f"{lib.name} {lib.version}, {'CAN + emulator' if args.can else 'loopback'}: "
          f"fell after {sum(r['fell'] for r in rows)} of {len(rows)} e-stops")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
