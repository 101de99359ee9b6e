"""Physics variations: each changes the model it says it changes, and nothing else about its structure."""

import mujoco
import numpy as np
import pytest

from dyretkit.errors import UserError
from dyretkit.robot.build import build_model, rest_data
from dyretkit.robot.metadata import load_meta
from dyretkit.robot.variation import Variation, delayed_times, perturb_state, vary_model


def _settle(model, seconds=1.0):
    d = rest_data(model)
    mujoco.mj_step(model, d, nstep=int(seconds / model.opt.timestep))
    return d


def test_nominal_is_the_model_itself():
    m = build_model()
    assert Variation().is_nominal
    assert vary_model(m, Variation()) is m


def test_each_field_edits_its_array_and_keeps_the_structure():
    m = build_model()
    meta = load_meta()
    v = Variation(friction=0.5, payload_kg=1.0, payload_x_m=0.1, servo_torque=0.8, servo_kp=0.5,
                  slope_rad=0.1, joint_torque={"br_j2": 0.5}, blocked=("fl_j1",), leg_offset_mm={"fl": -20.0})
    mv = vary_model(m, v)
    assert mv is not m and (mv.nq, mv.nv, mv.nu, mv.ngeom) == (m.nq, m.nv, m.nu, m.ngeom)
    np.testing.assert_allclose(mv.geom_friction[:, 0], 0.5 * m.geom_friction[:, 0])
    assert mv.body_subtreemass[1] == pytest.approx(m.body_subtreemass[1] + 1.0)
    br2, fl1 = meta.joint_index("br_j2"), meta.joint_index("fl_j1")
    assert mv.actuator_forcerange[br2, 1] == pytest.approx(0.4 * m.actuator_forcerange[br2, 1])
    assert mv.actuator_forcerange[0, 1] == pytest.approx(0.8 * m.actuator_forcerange[0, 1])
    assert mv.actuator_gainprm[0, 0] == pytest.approx(0.5 * m.actuator_gainprm[0, 0])
    assert tuple(mv.actuator_ctrlrange[fl1]) == (meta.rest_pose[fl1], meta.rest_pose[fl1])
    assert np.linalg.norm(mv.opt.gravity) == pytest.approx(np.linalg.norm(m.opt.gravity))
    assert mv.opt.gravity[0] == pytest.approx(9.81 * np.sin(0.1), rel=1e-3)
    # the nominal model is untouched
    assert m.geom_friction[0, 0] != mv.geom_friction[0, 0] and m.opt.gravity[0] == 0.0


def test_payload_lowers_the_standing_robot_and_a_slope_pushes_it_downhill():
    m = build_model()
    z0 = _settle(m).qpos[2]
    assert _settle(vary_model(m, Variation(payload_kg=3.0))).qpos[2] < z0 - 1e-4
    d = _settle(vary_model(m, Variation(slope_rad=0.3, friction=0.1)), 1.0)
    assert d.qpos[0] > 0.005  # slid forward (downhill at heading 0)


def test_blocked_servo_holds_its_rest_angle_whatever_it_is_told():
    m = build_model()
    meta = load_meta()
    j = meta.joint_index("fr_j1")
    mv = vary_model(m, Variation(blocked=("fr_j1",)))
    d = rest_data(mv)
    d.ctrl[:] = meta.rest_pose
    d.ctrl[j] = meta.rest_pose[j] + 0.8
    mujoco.mj_step(mv, d, nstep=500)
    assert abs(d.qpos[7 + j] - meta.rest_pose[j]) < 0.05
    d2 = rest_data(m)
    d2.ctrl[:] = d.ctrl
    mujoco.mj_step(m, d2, nstep=500)
    assert abs(d2.qpos[7 + j] - meta.rest_pose[j]) > 0.3


def test_start_noise_moves_joints_only_and_is_seeded():
    m = build_model()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, rest_data(m), s, spec)
    a = perturb_state(m, s, 1e-3, np.random.default_rng(1))
    b = perturb_state(m, s, 1e-3, np.random.default_rng(1))
    assert np.array_equal(a, b) and not np.array_equal(a, s)
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, a, spec)
    d0 = rest_data(m)
    assert np.array_equal(d.qpos[:7], d0.qpos[:7]) and 0 < np.abs(d.qpos[7:] - d0.qpos[7:]).max() < 0.01


def test_latency_is_a_time_shift_clamped_at_the_start():
    t = np.array([0.0, 0.01, 0.05, 0.1])
    np.testing.assert_allclose(delayed_times(t, 0.04), [0.0, 0.0, 0.01, 0.06])


@pytest.mark.parametrize("doc, msg", [
    ({"friction": 0}, "variation.friction: expected a finite number in [0.05, 3], got 0"),
    ({"frcition": 1}, "unknown key(s) frcition"),
    ({"blocked": ["zz"]}, "variation.blocked[0]: unknown joint 'zz'"),
    ({"blocked": "fl_j1"}, "variation.blocked: expected a list"),
    ({"servo_kp": True}, "expected a finite number"),
    ({"payload_kg": 10 ** 400}, "expected a finite number"),
    ({"joint_torque": {"fl_j0": 2}}, "variation.joint_torque.fl_j0: expected a finite number in [0, 1.5], got 2"),
    ({"leg_offset_mm": {"xx": 1}}, "unknown leg(s) xx"),
    ([1, 2], "expected a mapping"),
])
def test_bad_variations_are_one_line(doc, msg):
    with pytest.raises(UserError) as e:
        Variation.from_dict(doc)
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_round_trip_through_a_dict():
    v = Variation(friction=0.7, blocked=("fl_j1",), joint_torque={"br_j2": 0.5})
    assert Variation.from_dict(v.to_dict()) == v


def test_a_scenario_start_state_is_drawn_from_its_seed():
    m = build_model()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, rest_data(m), s, spec)
    a = Variation(start_noise_rad=1e-4, seed=3)
    assert np.array_equal(a.start_state(m, s), Variation(start_noise_rad=1e-4, seed=3).start_state(m, s))
    assert not np.array_equal(a.start_state(m, s), Variation(start_noise_rad=1e-4, seed=4).start_state(m, s))
    assert np.array_equal(Variation(seed=9).start_state(m, s), s) and Variation(seed=9).is_nominal
