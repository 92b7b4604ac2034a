"""Task-space kinematics from the controller's own nominal arm model (batched over envs)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from puma_impedance_env.arm import PUMA560_LINKS, DHLink, PumaArm

__all__ = ["TaskSpaceKinematics"]


class TaskSpaceKinematics:
    """Pose ``x = [p; roll, pitch, yaw]`` and its rate from measured joints, and the map of task commands to joints.

    The controller's model is built from its own DH table (default: the nominal PUMA
    560) and is independent of the simulator's instance.  With ``J_g`` the geometric
    Jacobian and ``E`` the matrix with ``omega = E d[roll, pitch, yaw]/dt``, the
    analytical Jacobian (eq. (8)) is ``J = diag(I, E^-1) J_g``, so
    ``J^-1 v = J_g^-1 diag(I, E) v`` and ``J^T v = J_g^T diag(I, E^-T) v``: no
    analytical Jacobian needs to be formed.

    :param links: the nominal DH links.
    """

    def __init__(self, links: Sequence[DHLink] = PUMA560_LINKS) -> None:
        self.arm = PumaArm(links=tuple(links))
        self.model = self.arm.model
        self.data = self.model.createData()
        self._joint = self.arm.ee_joint_id
        self._frame = self.arm.ee_frame_id
        self._joint_frame = self.arm.ee_is_joint_frame
        self.geometric = np.zeros((1, 6, 6))
        """``J_g`` (B, 6, 6) at the last :meth:`measure`."""
        self.rate_map = np.zeros((1, 3, 3))
        """``E`` (B, 3, 3) at the last :meth:`measure`."""

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, x')`` for joint positions ``q`` (B, 6) (rad) and speeds ``dq`` (B, 6) (rad/s).

        :returns: pose (B, 6) (m, rad) and pose rate (B, 6) (m/s, rad/s).
        """
        batch = q.shape[0]
        if self.geometric.shape[0] != batch:
            self.geometric = np.zeros((batch, 6, 6))
            self.rate_map = np.zeros((batch, 3, 3))
        x = np.empty((batch, 6))
        dx = np.empty((batch, 6))
        model, data = self.model, self.data
        for b in range(batch):
            qb = q[b]
            pin.computeJointJacobians(model, data, qb)
            if self._joint_frame:
                placement = data.oMi[self._joint]
                Jg = pin.getJointJacobian(model, data, self._joint, pin.LOCAL_WORLD_ALIGNED)
            else:
                pin.updateFramePlacement(model, data, self._frame)
                placement = data.oMf[self._frame]
                Jg = pin.getFrameJacobian(model, data, self._frame, pin.LOCAL_WORLD_ALIGNED)
            self.geometric[b] = Jg
            R = placement.rotation
            r21, r22 = R[2, 1], R[2, 2]
            roll = math.atan2(r21, r22)
            pitch = math.atan2(-R[2, 0], math.sqrt(r21 * r21 + r22 * r22))
            yaw = math.atan2(R[1, 0], R[0, 0])
            x[b, :3] = placement.translation
            x[b, 3] = roll
            x[b, 4] = pitch
            x[b, 5] = yaw
            twist = Jg @ dq[b]
            cy, sy = math.cos(yaw), math.sin(yaw)
            cp, sp = math.cos(pitch), math.sin(pitch)
            wx, wy, wz = twist[3], twist[4], twist[5]
            roll_rate = (cy * wx + sy * wy) / cp
            dx[b, :3] = twist[:3]
            dx[b, 3] = roll_rate
            dx[b, 4] = -sy * wx + cy * wy
            dx[b, 5] = wz + sp * roll_rate
            # omega = E [roll', pitch', yaw']'
            self.rate_map[b] = ((cy * cp, -sy, 0.0), (sy * cp, cy, 0.0), (-sp, 0.0, 1.0))
        return x, dx

    def analytical_jacobian(self) -> np.ndarray:
        """``J = diag(I, E^-1) J_g`` (B, 6, 6) at the last :meth:`measure`."""
        J = self.geometric.copy()
        J[:, 3:] = np.linalg.solve(self.rate_map, self.geometric[:, 3:])
        return J

    def inverse_map(self, v_task: np.ndarray) -> np.ndarray:
        """``J(q)^-1 v_task`` (B, 6) at the last :meth:`measure`."""
        if v_task.shape[0] == 1:
            v = v_task[0].copy()
            v[3:] = self.rate_map[0] @ v_task[0, 3:]
            _, _, out, info = lapack.dgesv(self.geometric[0], v)
            if info != 0:
                raise np.linalg.LinAlgError("singular Jacobian: the arm is at a kinematic singularity")
            return out[None, :]
        v = v_task.copy()
        v[:, 3:] = np.einsum("bij,bj->bi", self.rate_map, v_task[:, 3:])
        return np.linalg.solve(self.geometric, v[..., None])[..., 0]

    def transpose_map(self, v_task: np.ndarray) -> np.ndarray:
        """``J(q)^T v_task`` (B, 6) at the last :meth:`measure`."""
        v = v_task.copy()
        v[:, 3:] = np.linalg.solve(np.transpose(self.rate_map, (0, 2, 1)), v_task[:, 3:][..., None])[..., 0]
        return np.einsum("bji,bj->bi", self.geometric, v)
