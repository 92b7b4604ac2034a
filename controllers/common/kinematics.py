"""Task-space kinematics from the controller's own nominal arm model (batched over envs)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from puma_impedance_env.arm import PUMA560_LINKS, DHLink, PumaArm

__all__ = ["TaskSpaceKinematics"]


class TaskSpaceKinematics:
    """Pose ``x = [p; roll, pitch, yaw]``, its rate and the analytical Jacobian from measured joints.

    The controller's model is built from its own DH table (default: the nominal PUMA
    560) and is independent of the simulator's instance.

    :param links: the nominal DH links.
    """

    def __init__(self, links: Sequence[DHLink] = PUMA560_LINKS) -> None:
        self.arm = PumaArm(links=tuple(links))
        self.model = self.arm.model
        self.data = self.model.createData()
        self._joint = self.arm.ee_joint_id
        self._frame = self.arm.ee_frame_id
        self._joint_frame = self.arm.ee_is_joint_frame

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, x', J_a)`` for joint positions ``q`` (B, 6) and speeds ``dq`` (B, 6).

        :returns: pose (B, 6) (m, rad), pose rate (B, 6) and analytical Jacobian (B, 6, 6).
        """
        batch = q.shape[0]
        x = np.empty((batch, 6))
        J = np.empty((batch, 6, 6))
        model, data = self.model, self.data
        for b in range(batch):
            qb = np.asarray(q[b], dtype=np.float64)
            pin.computeJointJacobians(model, data, qb)
            if self._joint_frame:
                placement = data.oMi[self._joint]
                Jg = pin.getJointJacobian(model, data, self._joint, pin.LOCAL_WORLD_ALIGNED)
            else:
                pin.updateFramePlacement(model, data, self._frame)
                placement = data.oMf[self._frame]
                Jg = pin.getFrameJacobian(model, data, self._frame, pin.LOCAL_WORLD_ALIGNED)
            R = placement.rotation
            roll = math.atan2(R[2, 1], R[2, 2])
            pitch = math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2]))
            yaw = math.atan2(R[1, 0], R[0, 0])
            x[b, :3] = placement.translation
            x[b, 3] = roll
            x[b, 4] = pitch
            x[b, 5] = yaw
            cy, sy = math.cos(yaw), math.sin(yaw)
            cp, tp = math.cos(pitch), math.tan(pitch)
            J[b, :3] = Jg[:3]
            wx, wy, wz = Jg[3], Jg[4], Jg[5]
            J[b, 3] = (cy * wx + sy * wy) / cp
            J[b, 4] = -sy * wx + cy * wy
            J[b, 5] = wz + tp * (cy * wx + sy * wy)
        dx = np.einsum("bij,bj->bi", J, dq)
        return x, dx, J
