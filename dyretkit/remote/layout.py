"""The shipped Foxglove layout (foxglove-layout.json beside this module), built with `foxglove.layouts`.

One screen for a served robot: the state (estop in red), Teleop (publishing at TELEOP_HZ, not the panel's 1 Hz default, with
button values inside the default library's reach), E-STOP and re-arm buttons, the robot in 3D (its URDF
on /robot_description posed by /tf, live and in run.mcap alike), commanded vs achieved speed and turn
rate, joint setpoints vs measured, and the event log. The same layout opens run.mcap files.

`python -m dyretkit.remote.layout` rewrites the JSON; a test keeps the file equal to what this builds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dyretkit.remote import topics
from dyretkit.robot.frames import BASE_LINK

if TYPE_CHECKING:
    import foxglove.layouts as fl

LAYOUT_FILE = Path(__file__).with_name("foxglove-layout.json")
TELEOP_HZ = 10.0  # with the 0.5 s dead-man: five messages may be lost before the robot stops
TELEOP_SPEED = 0.15  # m/s: half the default library's box, well inside its reach
TELEOP_TURN = 0.5  # rad/s


def build() -> fl.Layout:
    """The shipped Foxglove layout as `foxglove.layouts` objects (the module says what is on the screen)."""
    import foxglove.layouts as fl

    def plot(title: str, *series: tuple[str, str]) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=lab, timestamp_method="receiveTime") for v, lab in series]))

    def button(topic: str, text: str, color: str, tip: str) -> fl.PublishPanel:
        # std_msgs/msg/String, not Empty: the server's own channels define String, so the app knows the type
        # whatever it has loaded; the content is not read (any message on the topic acts)
        return fl.PublishPanel(title=text, config=fl.PublishConfig(
            topic_name=topic, datatype="std_msgs/msg/String", button_text=text, button_color=color,
            button_tooltip=tip, advanced_view=False, value=json.dumps({"data": text.lower()})))

    teleop = fl.TeleopPanel(title="Drive", config=fl.TeleopConfig(
        topic=topics.CMD_VEL, publish_rate=TELEOP_HZ,
        up_button=fl.TeleopButton(field="linear-x", value=TELEOP_SPEED),
        down_button=fl.TeleopButton(field="linear-x", value=-TELEOP_SPEED),
        left_button=fl.TeleopButton(field="angular-z", value=TELEOP_TURN),
        right_button=fl.TeleopButton(field="angular-z", value=-TELEOP_TURN),
        stop_button=fl.TeleopButton(field="linear-x", value=0.0),
        auto_send_stop_on_release=True))
    rules = [("estop", "#d32f2f", "E-STOP"), ("fault", "#d32f2f", "FAULT"), ("walking", "#388e3c", "walking"),
             ("starting", "#388e3c", "starting"), ("stopping", "#f9a825", "stopping"),
             ("standing", "#1976d2", "standing"), ("arming", "#f9a825", "arming")]
    state = fl.IndicatorPanel(title="State", config=fl.IndicatorConfig(
        path="/dyret/state.data", style="background", fallback_color="#9e9e9e", fallback_label="disarmed",
        rules=[fl.IndicatorRule(raw_value=v, operator="=", color=c, label=lab) for v, c, lab in rules]))
    controls = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=state),
        fl.SplitItem(proportion=3, content=teleop),
        fl.SplitItem(proportion=1, content=button(topics.ESTOP, "E-STOP", "#d32f2f",
                                                  "latched: the robot holds until re-armed")),
        fl.SplitItem(proportion=1, content=button(topics.REARM, "Re-arm", "#388e3c",
                                                  "clear the e-stop: arm and ramp to rest; send a zero "
                                                  "command before driving again")),
    ])
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=plot("Speed (m/s)", ("/command.twist.linear.x", "commanded"),
                                  ("/achieved.twist.linear.x", "achieved"))),
        fl.SplitItem(content=plot("Turn rate (rad/s)", ("/command.twist.angular.z", "commanded"),
                                  ("/achieved.twist.angular.z", "achieved"))),
        fl.SplitItem(content=plot("Front-left joints (rad)",
                                  *[(f"/joint_setpoints.position[{i}]", f"setpoint {i}") for i in range(3)],
                                  *[(f"/joint_states.position[{i}]", f"measured {i}") for i in range(3)])),
    ])
    robot3d = fl.ThreeDeeConfig(
        # the view follows the chassis: `base` is the URDF's root, so this works on the real robot (no
        # world frame: odom -> base_link on /tf comes from the estimate, on the robot as on the simulator)
        follow_tf=BASE_LINK, follow_mode="follow-position",
        # 30-odd link frames would hide the robot under their axes: off, one click in the panel turns them on
        scene=fl.BaseRendererSceneSettings(transforms=fl.BaseRendererTransforms(visible=False)),
        topics={
            "/robot_description": fl.BaseRendererUrdfTopicSettings(
                visible=True, control_mode="transforms", display_mode="visual", fallback_color="#90a4ae"),
            "/odom": fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=0.3),
        })
    view = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=fl.ThreeDeePanel(title="Robot", config=robot3d)),
        fl.SplitItem(proportion=1, content=fl.RawMessagesPanel(
            title="Events (state, e-stop, rejects)", config=fl.RawMessagesConfig(topic_path="/events"))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=controls),
        fl.SplitItem(proportion=2, content=view),
        fl.SplitItem(proportion=2, content=plots),
    ]))


def layout_json() -> str:
    """The layout as the JSON the Foxglove app imports, stably indented so a test can compare it with the
    committed file."""
    return json.dumps(json.loads(build().to_json()), indent=1) + "\n"


def main() -> int:
    """Rewrite foxglove-layout.json from `build()` (atomically) and print its path."""
    from dyretkit.fsutil import atomic_write_text

    atomic_write_text(LAYOUT_FILE, layout_json())
    print(LAYOUT_FILE)
    return 0


if __name__ == "__main__":
    sys.exit(main())
