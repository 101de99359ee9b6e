"""Evaluation settings. Every number the paper leaves open is here, recorded with each run
(docs/evaluation.md says why each value was chosen)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from dyretkit.robot.fall import KNEE_MIN_HEIGHT_M, MIN_HEIGHT_M, TILT_LIMIT_RAD
from dyretkit.schema import Choice, Number, Where, check_fields, load, place, setting

# Bounds of what a rollout can do (docs/evolve.md, "Input limits"): a duration of 1e300 s or 1e12 samples
# per second would allocate or loop beyond any machine, not fail. Evaluation is simulated time at 500 Hz
# physics: a 10-minute rollout is 300 000 steps per gait, the most any study here needs x60; samples above
# the physics rate add nothing.
_POSITIVE = Number(0.0, 1e6, open_lo=True)
_AT_LEAST_0 = Number(0.0, 1e6)
_ANY = Number(-1e6, 1e6)  # the pairs below are checked against the variation bounds in validate()


@dataclass(frozen=True)
class EvalConfig:
    """How a gait is judged: every number the paper leaves open, recorded with each run and each library so
    a result can be re-simulated exactly (docs/evaluation.md says why each value was chosen)."""

    duration_s: float = setting(10.0, Number(0.0, 600.0, open_lo=True))  # paper: 10 s, ends early on a fall
    sample_hz: float = setting(50.0, Number(1.0, 1000.0))  # descriptors, SM and fall checks are sampled at this rate
    chunk_s: float = setting(1.0, Number(0.0, 600.0, open_lo=True))  # rollout chunk: fallen individuals are dropped between chunks
    # fall: body tilt (roll or pitch) beyond this, chassis below min_height, or a knee touching the ground
    tilt_limit_rad: float = setting(TILT_LIMIT_RAD, Number(0.0, 3.1416, open_lo=True))
    min_height_m: float = setting(MIN_HEIGHT_M, Number(-1.0, 2.0))
    knee_min_height_m: float = setting(KNEE_MIN_HEIGHT_M, Number(-1.0, 2.0))
    # stability = C - SM if SM < C else 0; SM = mean over samples of Lx^2 + Ly^2 (kg^2 m^4 s^-2)
    stability_c: float = setting(0.1, _POSITIVE)
    femur_mm: float = setting(0.0, Number(0.0, 1000.0))  # the model's own range is checked when it is built
    tibia_mm: float = setting(0.0, Number(0.0, 1000.0))
    # -- robust evaluation (docs/evaluation.md): a genome's label is a statistic over `scenarios` seeded
    # scenarios; 1 = the paper's single nominal run (the ranges below are then unused)
    scenarios: int = setting(1, Number(1, 64, integer=True))
    # the first `label_scenarios` of them keep the nominal physics (start-pose noise only) and alone give
    # the descriptors, the rest only the verdict and the spread; 0 = every scenario gives the descriptors
    label_scenarios: int = setting(0, Number(0, 64, integer=True))
    # with the genome's own bytes, draws its scenarios (the run's seed by default)
    scenario_seed: int = setting(0, Number(0, 2 ** 63, integer=True, open_hi=True))
    fall_rate_max: float = setting(0.0, Number(0.0, 1.0, open_hi=True))  # fallen if more than this share fall
    # normalised fitness lost per cell of descriptor spread (std / cell width)
    spread_penalty: float = setting(0.0, _AT_LEAST_0)
    # how the spread enters the normalised fitness s (stability): "subtract" = max(0, s - penalty * spread),
    # "divide" = (1 + s) / 2 / (1 + penalty * spread), which never reaches 0, so a cell's elite is always the
    # gait that holds its label best (docs/evaluation.md, "Fitness")
    spread_rule: str = setting("subtract", Choice(("subtract", "divide"), "spread rule"))
    cell_turn_rad_s: float = setting(0.1, _POSITIVE)  # the spread's unit: one grid cell (the default 20 x 20 grid)
    cell_speed_m_s: float = setting(0.03, _POSITIVE)
    start_noise_rad: float = setting(1e-3, _ANY)  # std of the start angles about the rest pose
    friction_min: float = setting(0.7, _ANY)  # floor-and-feet sliding friction x U[min, max]
    friction_max: float = setting(1.3, _ANY)
    mass_scale_min: float = setting(0.9, _ANY)  # every body's mass x U[min, max]
    mass_scale_max: float = setting(1.1, _ANY)
    payload_max_kg: float = setting(0.5, _ANY)  # a point mass U[0, max] anywhere on the chassis plate
    servo_torque_min: float = setting(0.8, _ANY)  # every servo's strength x U[min, max] (supply voltage, heat)
    servo_torque_max: float = setting(1.0, _ANY)
    joint_wear_min: float = setting(0.9, _ANY)  # and each servo's own x U[min, 1] (wear)
    servo_kp_min: float = setting(0.8, _ANY)  # position gain x U[min, max]
    servo_kp_max: float = setting(1.2, _ANY)
    latency_max_s: float = setting(0.02, _ANY)  # control latency U[0, max]
    slope_max_rad: float = setting(0.05, _ANY)  # floor tilt U[0, max] towards a uniform heading
    leg_offset_max_mm: float = setting(5.0, _ANY)  # each foot U[-max, max] higher or lower (uneven ground)

    def to_dict(self) -> dict:
        """Every setting as plain values, for the records that must say how a fitness was measured (a run's
        config, a library's manifest, a study's report); `from_dict` reads it back."""
        return asdict(self)

    @classmethod
    def from_dict(cls, doc: dict | None, where: str | Where = "eval") -> EvalConfig:
        """The settings a config's `eval:` section (or a run's or library's record) writes, checked whole:
        unknown keys, types and bounds per key (dyretkit.schema), then the rules between keys."""
        cfg = load(cls, doc, where)
        cfg.validate(where)
        return cfg

    def validate(self, where: str | Where = "eval") -> None:
        """Every value within what a rollout can do, also for a config built in code: the per-key bounds,
        then the rules between keys and the variation bounds (robot/variation.py, imported only here: it
        brings MuJoCo)."""
        w = place(where)
        check_fields(self, w)
        if self.label_scenarios > self.scenarios:
            w.key("label_scenarios").fail(f"must lie in [0, scenarios = {self.scenarios}], got "
                                          f"{self.label_scenarios}")
        from dyretkit.robot.variation import BOUNDS as VARIATION_BOUNDS
        from dyretkit.robot.variation import LEG_OFFSET_BOUNDS_MM, PER_JOINT_BOUNDS

        ranges = {"friction": ("friction_min", "friction_max"), "mass_scale": ("mass_scale_min", "mass_scale_max"),
                  "servo_torque": ("servo_torque_min", "servo_torque_max"),
                  "servo_kp": ("servo_kp_min", "servo_kp_max")}
        for var, (lo_key, hi_key) in ranges.items():
            lo, hi = getattr(self, lo_key), getattr(self, hi_key)
            blo, bhi = VARIATION_BOUNDS[var]
            if not blo <= lo <= hi <= bhi:
                w.fail(f"{lo_key}/{hi_key} must satisfy {blo:g} <= min <= max <= {bhi:g}, got [{lo:g}, {hi:g}]")
        singles = {"start_noise_rad": VARIATION_BOUNDS["start_noise_rad"], "payload_max_kg": VARIATION_BOUNDS["payload_kg"],
                   "latency_max_s": VARIATION_BOUNDS["latency_s"], "slope_max_rad": VARIATION_BOUNDS["slope_rad"],
                   "joint_wear_min": PER_JOINT_BOUNDS, "leg_offset_max_mm": (0.0, LEG_OFFSET_BOUNDS_MM[1])}
        for key, (blo, bhi) in singles.items():
            Number(blo, bhi)(getattr(self, key), w.key(key))

    @property
    def robust(self) -> bool:
        """More than one scenario: labels are statistics over scenarios (dyretkit.evaluate.robust)."""
        return self.scenarios > 1
