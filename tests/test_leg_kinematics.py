"""The legs' closed-form kinematics (dyretkit.estimate.kinematics) against MuJoCo's own: the shipped legs, the
extended ones, and legs with link offsets the shipped model does not have (every DyRET link offset but the
hip's lies along z, so a sign or an index slip on an x or y offset is invisible on the shipped model alone);
and the shape check that keeps the closed form off a model it does not describe."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

from dyretkit.estimate.kinematics import LegKinematics, foot_load
from dyretkit.robot.build import build_model
from dyretkit.robot.metadata import load_meta

LEGS = ("fl", "fr", "bl", "br")


def _ids(m, leg: str) -> tuple[int, int, int, int, int]:
    body = mujoco.mjtObj.mjOBJ_BODY
    return (mujoco.mj_name2id(m, body, f"{leg}_hip"), mujoco.mj_name2id(m, body, f"{leg}_femur"),
            mujoco.mj_name2id(m, body, f"{leg}_tibia"), mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot"),
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_knee"))


def _offset_legs():
    """The shipped model (a copy: build_model's is shared) with a different offset, every component non-zero,
    on each of each leg's hip, femur and tibia bodies, foot and knee: still an x hinge then two y hinges."""
    m = copy.deepcopy(build_model())
    rng = np.random.default_rng(7)
    for leg in LEGS:
        hip, femur, tibia, foot, knee = _ids(m, leg)
        for arr, i in ((m.body_pos, hip), (m.body_pos, femur), (m.body_pos, tibia), (m.geom_pos, foot),
                       (m.site_pos, knee)):
            arr[i] += rng.uniform(0.01, 0.04, 3) * rng.choice([-1.0, 1.0], 3)
        # the knee site sat at the tibia's origin, which the compiler marks to skip its offset
        m.site_sameframe[knee] = m.geom_sameframe[foot] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
    return m


def _kinematics(case: str):
    """(the kinematics under test, the MuJoCo model it must agree with, built independently of it)."""
    if case == "shipped":
        return LegKinematics(), build_model(0.0, 0.0)
    if case == "extended":
        return LegKinematics(20.0, 15.0), build_model(20.0, 15.0)
    m = _offset_legs()
    return LegKinematics(model=m), m


@pytest.mark.parametrize("case", ["shipped", "extended", "offsets"])
def test_the_closed_form_legs_are_mujocos_kinematics(case):
    """At random joint angles (the abductions exactly 0 every fourth pose: the rest pose's) and body
    orientations, the closed-form feet, knees and foot Jacobians (body frame, and world frame from a
    quaternion not of unit norm, which is normalised first as MuJoCo does) equal MuJoCo's mj_kinematics
    positions and mj_jacGeom Jacobians within 1e-9, and each foot's load (`loads`, and `foot_load` of the
    Jacobian) is numpy's solve of J^T F = -tau on MuJoCo's Jacobian."""
    kin, m = _kinematics(case)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(11)
    for n in range(40):
        q = rng.uniform(-1.5, 1.5, 12)
        if n % 4 == 0:
            q[0::3] = 0.0
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        d.qpos[:] = m.qpos0
        d.qpos[:3] = 0.0
        d.qpos[3:7] = quat
        d.qpos[7:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        R = d.xmat[1].reshape(3, 3)
        feet, knees, jac_body = kin.legs(q)
        jac_world = kin.jacobians(q, quat * 2.5)
        feet_z = kin.feet_z(q.tolist())
        poses = kin.leg_poses(q.tolist())
        effort = rng.normal(size=12)
        assert np.array_equal(kin.feet(q), feet)
        loads_world, loads_body = kin.loads(q, effort, quat * 2.5), kin.loads(q, effort)
        for i, leg in enumerate(kin.meta.legs):
            # a pose carries its abduction's cosine and sine (the estimator's rolling foot reads them)
            assert poses[i][3:] == (math.cos(float(q[3 * i])), math.sin(float(q[3 * i])))
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_knee")
            jp = np.zeros((3, m.nv))
            mujoco.mj_jacGeom(m, d, jp, None, g)
            J = jp[:, m.jnt_dofadr[1 + 3 * i]: m.jnt_dofadr[1 + 3 * i] + 3]
            np.testing.assert_allclose(R @ feet[i], d.geom_xpos[g], rtol=0, atol=1e-9)
            np.testing.assert_allclose(R @ knees[i], d.site_xpos[s], rtol=0, atol=1e-9)
            np.testing.assert_allclose(jac_world[i], J, rtol=0, atol=1e-9)
            np.testing.assert_allclose(R @ jac_body[i], J, rtol=0, atol=1e-9)
            assert abs(feet_z[i] - feet[i, 2]) < 1e-12
            # each foot's load along z: the force its efforts balance, F = -J^-T tau, in the world (MuJoCo's
            # Jacobian) and the body frame
            tau = effort[3 * i: 3 * i + 3]
            assert abs(loads_world[i] + np.linalg.solve(J.T, tau)[2]) <= 1e-9 * max(1.0, abs(loads_world[i]))
            want = -np.linalg.solve((R.T @ J).T, tau)[2]
            assert abs(loads_body[i] - want) <= 1e-9 * max(1.0, abs(want))
            got = foot_load(tuple(jac_body[i].ravel()), *effort[3 * i: 3 * i + 3])
            assert got is not None and abs(got - want) <= 1e-9 * max(1.0, abs(want))


def test_a_foot_load_is_cramers_rule_and_none_for_a_leg_whose_load_cannot_be_read():
    """With the identity Jacobian (det exactly 1) the load is minus the third effort; a singular Jacobian
    (det exactly 0, a leg stretched straight) or a non-finite one gives None, never a division."""
    assert foot_load((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), 3.0, 5.0, 7.0) == -7.0
    assert foot_load((2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.5), 3.0, 5.0, 7.0) == -7.0 / 0.5
    assert foot_load((0.0,) * 9, 3.0, 5.0, 7.0) is None
    assert foot_load((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, math.inf), 3.0, 5.0, 7.0) is None
    assert foot_load((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, math.nan), 3.0, 5.0, 7.0) is None


def _spec_without_sensors():
    """The shipped MJCF as a spec whose sensors are gone (they name the sites and bodies a case renames)."""
    spec = mujoco.MjSpec.from_file(str(load_meta().mjcf))
    for s in list(spec.sensors):
        spec.delete(s)
    return spec


def _renamed(kind: str, name: str):
    spec = _spec_without_sensors()
    getattr(spec, kind)(name).name = name + "_renamed"
    return spec.compile()


def _edited(edit):
    m = copy.deepcopy(build_model())
    hip, femur, tibia, foot, knee = _ids(m, "br")
    edit(m, hip, femur, tibia, foot, knee, m.body_jntadr[tibia])
    return m


NOT_THE_SHAPE = {
    # the last leg's elements: a missing one's id is -1, which indexes the model's last element (br's own)
    "no knee site": lambda: _renamed("site", "br_knee"),
    "no foot geom": lambda: _renamed("geom", "br_foot"),
    "foot on the femur": lambda: _edited(lambda m, h, f, t, g, k, j: m.geom_bodyid.__setitem__(g, f)),
    "femur on the chassis": lambda: _edited(lambda m, h, f, t, g, k, j: m.body_parentid.__setitem__(f, 1)),
    "knee slides": lambda: _edited(lambda m, h, f, t, g, k, j: m.jnt_type.__setitem__(j, mujoco.mjtJoint.mjJNT_SLIDE)),
    "knee about z": lambda: _edited(lambda m, h, f, t, g, k, j: m.jnt_axis.__setitem__(j, [0.0, 0.0, 1.0])),
    "knee a hair off y": lambda: _edited(lambda m, h, f, t, g, k, j: m.jnt_axis.__setitem__(j, [0.0, 1.0 - 1e-9, 0.0])),
    "knee hinge off the tibia origin": lambda: _edited(
        lambda m, h, f, t, g, k, j: m.jnt_pos.__setitem__(j, [0.0, 0.0, 0.01])),
}


@pytest.mark.parametrize("case", sorted(NOT_THE_SHAPE))
def test_a_model_whose_legs_are_not_the_closed_forms_shape_is_refused(case):
    """Each way a leg can differ from "an x hinge, then two y hinges exactly, with unrotated links and the
    foot and knee on the tibia" is refused at construction, rather than giving wrong feet every tick."""
    with pytest.raises(ValueError, match="leg br: .*closed-form kinematics does not apply"):
        LegKinematics(model=NOT_THE_SHAPE[case]())


def test_legs_whose_elements_come_first_in_the_model_are_accepted():
    """Without the IMU's site the front-left knee is site 0: an id of 0 is an element, not a missing one
    (the legs are the shipped model's)."""
    spec = _spec_without_sensors()
    spec.delete(spec.site("imu"))
    m = spec.compile()
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "fl_knee") == 0
    q = np.random.default_rng(3).uniform(-1.0, 1.0, 12)
    for got, want in zip(LegKinematics(model=m).legs(q), LegKinematics().legs(q), strict=True):
        assert np.array_equal(got, want)
