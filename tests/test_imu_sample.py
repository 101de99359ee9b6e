"""The simulated IMU's true reading (`SimRobot.imu_sample`) is what MuJoCo's own IMU sensors read at the
same site: gyro, accelerometer and frame orientation, checked on a copy of the model that has them."""

from __future__ import annotations

import mujoco
import numpy as np

from dyretkit.robot.build import build_model
from dyretkit.robot.physics import SimRobot


def _with_imu_sensors(tmp_path) -> mujoco.MjModel:
    """The robot through build_model's own pipeline (leg lengths, servo damping, keyframe) from a copy of
    the MJCF that also has MuJoCo's IMU sensors at the IMU site."""
    from dyretkit.robot import build
    from dyretkit.robot.metadata import load_meta

    meta = load_meta()
    text = meta.mjcf.read_text()
    extra = "".join(f'<{kind} name="t_{kind}" site="imu"/>' for kind in ("gyro", "accelerometer"))
    extra += '<framequat name="t_framequat" objtype="site" objname="imu"/>'
    copy = tmp_path / meta.mjcf.name
    copy.write_text(text.replace("<sensor>", "<sensor>" + extra, 1))
    for f in meta.mjcf.parent.iterdir():  # meshes or includes the MJCF names, if any
        if f.name != meta.mjcf.name and not (tmp_path / f.name).exists():
            (tmp_path / f.name).symlink_to(f)
    damping = tuple((j, float(b)) for j, b in zip(meta.joints, meta.servo_damping, strict=True) if b)
    return build._build_cached(str(copy), 0.0, 0.0, tuple(meta.rest_pose.tolist()), damping)


def test_the_imu_reading_is_what_mujocos_imu_sensors_read_while_walking(tmp_path):
    ours = SimRobot(build_model())
    ref_model = _with_imu_sensors(tmp_path)
    ref = SimRobot(ref_model)
    assert ref_model.nq == ours.model.nq and ref_model.nu == ours.model.nu
    adr = {n: ref_model.sensor_adr[ref_model.sensor(f"t_{k}").id]
           for n, k in (("gyro", "gyro"), ("acc", "accelerometer"), ("quat", "framequat"))}
    rng = np.random.default_rng(0)
    rest = ours.data.ctrl.copy()
    worst = np.zeros(3)
    for k in range(150):
        ours.set_targets(rest + 0.3 * np.sin(0.2 * k + rng.uniform(0, 0.1, 12)))
        ours.step(0.01 - ours.timestep)
        # MuJoCo's sensors at the state the last physics step starts from, which the reading describes
        spec_ = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.zeros(mujoco.mj_stateSize(ours.model, spec_))
        mujoco.mj_getState(ours.model, ours.data, state, spec_)
        mujoco.mj_setState(ref_model, ref.data, state, spec_)
        mujoco.mj_forward(ref_model, ref.data)
        ours.step(ours.timestep)
        got = ours.imu_sample()
        sd = ref.data.sensordata
        worst = np.maximum(worst, [np.abs(got.angular_velocity - sd[adr["gyro"]:adr["gyro"] + 3]).max(),
                                   np.abs(got.linear_acceleration - sd[adr["acc"]:adr["acc"] + 3]).max(),
                                   min(np.abs(got.orientation - sd[adr["quat"]:adr["quat"] + 4]).max(),
                                       np.abs(got.orientation + sd[adr["quat"]:adr["quat"] + 4]).max())])
        assert got.t_ns == round((ours.data.time - ours.timestep) * 1e9)
    # gyro and orientation exactly; the accelerometer to within the implicit integrator's correction: after
    # mj_step, implicitfast leaves in qacc the acceleration it integrated (the trajectory's own dv/dt), where
    # MuJoCo's sensor reads the explicit one computed before it (docs/model.md, "The IMU")
    assert worst[0] < 1e-9 and worst[2] < 1e-9, worst
    assert worst[1] < 0.5, worst
    assert np.abs(ours.imu_sample().angular_velocity).max() > 0.01  # it moved: the check compared something


def test_at_rest_the_accelerometer_reads_gravity_up_in_the_body_frame():
    robot = SimRobot()
    robot.step(1.0)
    imu = robot.imu_sample()
    assert abs(imu.linear_acceleration[2] - 9.81) < 0.05
    assert np.abs(imu.angular_velocity).max() < 0.01
    assert abs(np.linalg.norm(imu.orientation) - 1.0) < 1e-12
