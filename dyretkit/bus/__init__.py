"""The bus abstraction: one interface for every way setpoints reach servos (loopback MuJoCo, CAN).

The bus knows joints, not primitives: it carries joint commands out and joint (and, where known, body)
state back, and reports its health. Backends are chosen by name (see `open_bus`).
"""

from dyretkit.bus.base import BodyState, Bus, BusHealth, Feedback, JointCommand, JointState

__all__ = ["Bus", "BusHealth", "BodyState", "Feedback", "JointCommand", "JointState"]
