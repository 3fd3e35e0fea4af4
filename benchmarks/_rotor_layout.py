"""Our quadcopters' motor layout against RotorPy's rotor list, shared by the RotorPy
cross-checks (``rotorpy_crosscheck.py``, ``crazyflie_rotorpy.py``)."""

from __future__ import annotations

import numpy as np

__all__ = ["OUR_MOTORS", "rotor_order"]

# Our motors 1..4 in Crazyflie numbering (docs/quadcopter.md): front-right, rear-right,
# rear-left, front-left (body x forward, y left): the signs of their x and y and of their
# yaw reaction torque
OUR_MOTORS = ((1.0, -1.0, -1.0), (-1.0, -1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 1.0, 1.0))


def rotor_order(qp: dict) -> tuple[int, ...]:
    """RotorPy rotor index of each of our motors 1..4, matched by quadrant and spin.

    Raises:
        ValueError: when no RotorPy rotor has our motor's quadrant and spin.
    """
    keys = list(qp["rotor_pos"])
    order = []
    for sx, sy, yaw in OUR_MOTORS:
        match = [k for k, key in enumerate(keys)
                 if np.sign(qp["rotor_pos"][key][0]) == sx and np.sign(qp["rotor_pos"][key][1]) == sy
                 and np.sign(qp["rotor_directions"][k]) == yaw]
        if len(match) != 1:
            raise ValueError(f"no RotorPy rotor at quadrant ({sx:+}, {sy:+}) with spin {yaw:+}")
        order.append(match[0])
    return tuple(order)
