"""benchmarks/study_friction_cone.py (docs/decisions/0026): the payload robot's fall on p0066 is the heading
the turning gait accumulates meeting the model's square friction pyramid. On the model's pyramidal cone a
walk is the same from headings a quarter turn apart and not from others; on an elliptic cone it is the
same from any heading. Real MuJoCo rollouts of one gait, about 2 s in all."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from script_support import load_script

ROOT = Path(__file__).resolve().parents[1]
LIB = str(ROOT / "primitives" / "dyret-default" / "3.0.0")


@pytest.fixture(scope="module")
def study():
    return load_script("benchmarks/study_friction_cone.py")


def _apart(study, cone: str | None, headings: tuple[float, ...], seconds: float = 3.0) -> list[float]:
    """How far (max over the heading-free section) each walk from `headings[1:]` is from the one from
    `headings[0]` after `seconds`."""
    model, params, state0 = study._setup("p0066", "payload", cone, LIB)
    ends, _, fall, _ = study.walk(model, params, np.stack([study.turned(state0, y) for y in headings]), seconds)
    assert not np.isfinite(fall).any()
    sec = study.section(ends[:, -1])
    return [float(np.abs(sec[i] - sec[0]).max()) for i in range(1, len(headings))]


def test_the_models_floor_grips_by_heading_a_square_not_a_circle(study):
    quarter, other = _apart(study, None, (0.0, math.pi / 2, 0.3))
    assert quarter < 1e-9  # the pyramid's symmetry: the same walk, to rounding
    assert other > 1e-2  # another heading, another walk (0.77 on this one)


def test_an_elliptic_cone_walks_the_same_from_every_heading(study):
    assert max(_apart(study, "elliptic", (0.0, math.pi / 2, 0.3))) < 1e-9


def test_the_section_factors_out_position_and_heading(study):
    model, params, state0 = study._setup("p0066", "nominal", "elliptic", LIB)
    moved = study.turned(state0, 1.0)
    moved[1:3] += (0.5, -0.25)
    a, b = study.section(np.stack([state0, moved]))
    np.testing.assert_allclose(a, b, atol=1e-12)
    assert study.main(["cone", "sideways", "info"]) == 2  # the study's switch takes a cone it knows
