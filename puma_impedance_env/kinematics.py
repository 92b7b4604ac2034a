"""Task-space kinematics of the arm: the pose, its rate and the analytical Jacobian map (eqs. (8), (14), (48)).

Every law here is written once and used by the simulator (single and batched), the
controllers' nominal models and the evaluation:

* the pose ``x = [p; roll, pitch, yaw]`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (the
  paper's eq. (48)): :func:`rpy_from_rotation`, :func:`rotation_from_rpy`;
* its rate ``x' = J(q) q'`` from the tip twist ``[v; omega]`` (base-frame axes):
  ``d[roll, pitch, yaw]/dt = E^-1 omega`` with ``omega = E d[roll, pitch, yaw]/dt``
  (:func:`rpy_rate_matrix`, :func:`rpy_rate_inverse`); the analytical Jacobian is
  ``J = diag(I, E^-1) J_g`` (eq. (8)), so ``J^-1 v = J_g^-1 diag(I, E) v``;
* the angle wrap ``wrap(x) = x - 2 pi round(x / 2 pi)`` (to ``[-pi, pi]``);
* :class:`BatchedKinematics`, the forward kinematics and tip Jacobian of N
  configurations in NumPy (Pinocchio has no batched kinematics).

Where a law has a scalar kernel (Python floats, for the single env's hot path) and a
batched one (NumPy over N), the two stand side by side below and
``tests/test_core.py`` holds them equal.  SI units: m, rad, s.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin

__all__ = [
    "TAU",
    "wrap_angle",
    "wrap_angles",
    "rpy_from_rotation",
    "rotation_from_rpy",
    "rpy_rate_matrix",
    "rpy_rate_matrix_batch",
    "rpy_rate_inverse",
    "pose_and_rate",
    "pose_and_rate_batch",
    "BatchedKinematics",
    "placement_is_identity",
]

TAU = 2.0 * math.pi


# --- the angle wrap --------------------------------------------------------------------------
def wrap_angles(x: np.ndarray) -> np.ndarray:
    """Angles (or angle differences) mapped to ``[-pi, pi]`` (rad): ``x - 2 pi round(x / 2 pi)`` (a new array).

    Where every ``|x| < pi`` this is ``x + 0`` exactly (``round`` gives zeros), computed so.
    """
    x = np.asarray(x)
    if x.size and np.abs(x).max() < math.pi:  # (a NaN takes the general path)
        return x + 0.0
    return x - TAU * np.round(x / TAU)


def wrap_angle(x: float) -> float:
    """:func:`wrap_angles` of one float, bit for bit (``round`` is half-to-even in both); NaN and inf pass through."""
    if -math.pi < x < math.pi:  # (the common case; NaN fails the test)
        return x + 0.0
    if not math.isfinite(x):
        return x
    n = round(x / TAU)
    return x + 0.0 if n == 0 else x - TAU * n


# --- roll, pitch, yaw ----------------------------------------------------------------------------
def rpy_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """``[roll, pitch, yaw]`` (rad) of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (eq. (48)); pitch in [-pi/2, pi/2]."""
    r = np.asarray(rotation, dtype=float)
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = math.atan2(-r[2, 0], math.hypot(r[2, 1], r[2, 2]))
    yaw = math.atan2(r[1, 0], r[0, 0])
    return np.array([roll, pitch, yaw])


def rotation_from_rpy(rpy: Sequence[float]) -> np.ndarray:
    """Rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` from ``[roll, pitch, yaw]`` (rad), eq. (48)."""
    roll, pitch, yaw = (float(v) for v in rpy)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_rate_matrix(rpy: Sequence[float]) -> np.ndarray:
    """Matrix ``E`` with ``omega = E d[roll, pitch, yaw]/dt`` (omega in the base frame, rad/s)."""
    _, pitch, yaw = (float(v) for v in rpy)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def rpy_rate_matrix_batch(rpy: np.ndarray, out: np.ndarray) -> np.ndarray:
    """:func:`rpy_rate_matrix` of every row of ``rpy`` (N, 3) (rad), written into ``out`` (N, 3, 3).

    The batched kernel of :func:`rpy_rate_matrix` (``tests/test_core.py`` holds them equal).
    """
    pitch, yaw = rpy[:, 1], rpy[:, 2]
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp = np.cos(pitch)
    np.multiply(cy, cp, out=out[:, 0, 0])
    np.negative(sy, out=out[:, 0, 1])
    np.multiply(sy, cp, out=out[:, 1, 0])
    out[:, 1, 1] = cy
    np.sin(pitch, out=out[:, 2, 0])
    np.negative(out[:, 2, 0], out=out[:, 2, 0])
    out[:, :2, 2] = 0.0
    out[:, 2, 1] = 0.0
    out[:, 2, 2] = 1.0
    return out


def rpy_rate_inverse(rpy: Sequence[float]) -> np.ndarray:
    """Matrix ``E^-1`` with ``d[roll, pitch, yaw]/dt = E^-1 omega`` (omega in the base frame, rad/s).

    Singular at ``pitch = +-pi/2`` (the representation singularity).
    """
    _, pitch, yaw = (float(v) for v in rpy)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp = math.cos(pitch)
    tp = math.tan(pitch)
    return np.array([[cy / cp, sy / cp, 0.0], [-sy, cy, 0.0], [cy * tp, sy * tp, 1.0]])


# --- the pose and its rate: scalar and batched kernels ---------------------------------------
def pose_and_rate(
    p: Sequence[float], rotation: Sequence[Sequence[float]], twist: Sequence[float]
) -> tuple[float, ...]:
    """``(x, x')`` as 12 floats from the tip position ``p`` (m), rotation (3 x 3, rows) and twist ``[v; omega]``.

    ``roll = atan2(R21, R22)``, ``pitch = atan2(-R20, sqrt(R21^2 + R22^2))``,
    ``yaw = atan2(R10, R00)``; the angle rates are ``E^-1 omega``:
    ``roll' = (cy wx + sy wy) / cp``, ``pitch' = cy wy - sy wx``, ``yaw' = wz + sp roll'``.
    The scalar kernel of :func:`pose_and_rate_batch`.
    """
    px, py, pz = p
    (r00, _, _), (r10, _, _), (r20, r21, r22) = rotation
    vx, vy, vz, wx, wy, wz = twist
    roll = math.atan2(r21, r22)
    pitch = math.atan2(-r20, math.sqrt(r21 * r21 + r22 * r22))
    yaw = math.atan2(r10, r00)
    cy, sy = math.cos(yaw), math.sin(yaw)
    roll_rate = (cy * wx + sy * wy) / math.cos(pitch)
    return (
        px, py, pz, roll, pitch, yaw,
        vx, vy, vz, roll_rate, cy * wy - sy * wx, wz + math.sin(pitch) * roll_rate,
    )  # fmt: skip


def pose_and_rate_batch(
    p: np.ndarray,
    r00: np.ndarray,
    r10: np.ndarray,
    r20: np.ndarray,
    r21: np.ndarray,
    r22: np.ndarray,
    twist: np.ndarray,
    out: np.ndarray,
    work: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`pose_and_rate` over a batch, written into ``out`` (N, 12) (``[x, x']`` per row).

    :param p: tip positions (N, 3) (m).
    :param r00: entry ``R[0, 0]`` of every tip rotation (N,); likewise ``r10, r20, r21, r22``.
    :param twist: tip twists ``[v; omega]`` (N, 6) (m/s, rad/s, base axes).
    :param out: where to write, (N, 12) (may be a view into a larger array).
    :param work: scratch (6, N) (allocated if not given).
    :returns: ``out``.
    """
    if work is None:
        work = np.empty((6, len(r00)))
    t1, t2 = work[0], work[1]
    cos, sin = work[2:4].T, work[4:6].T  # (N, 2): [pitch, yaw]
    out[:, :3] = p
    roll, pitch, yaw = out[:, 3], out[:, 4], out[:, 5]
    np.arctan2(r21, r22, out=roll)
    np.multiply(r21, r21, out=t1)
    np.multiply(r22, r22, out=t2)
    np.add(t1, t2, out=t1)
    np.sqrt(t1, out=t1)
    np.negative(r20, out=t2)
    np.arctan2(t2, t1, out=pitch)
    np.arctan2(r10, r00, out=yaw)
    wx, wy, wz = twist[:, 3], twist[:, 4], twist[:, 5]
    np.cos(out[:, 4:6], out=cos)
    np.sin(out[:, 4:6], out=sin)
    cp, cy = cos[:, 0], cos[:, 1]
    sp, sy = sin[:, 0], sin[:, 1]
    out[:, 6:9] = twist[:, :3]
    roll_rate = out[:, 9]
    np.multiply(cy, wx, out=t1)
    np.multiply(sy, wy, out=t2)
    np.add(t1, t2, out=t1)
    np.divide(t1, cp, out=roll_rate)
    np.multiply(cy, wy, out=t1)
    np.multiply(sy, wx, out=t2)
    np.subtract(t1, t2, out=out[:, 10])
    np.multiply(sp, roll_rate, out=t1)
    np.add(wz, t1, out=out[:, 11])
    return out


# --- batched forward kinematics ---------------------------------------------------------------
_SWAP01 = np.array([1, 0, 2, 3])


def _homogeneous(placement: pin.SE3) -> np.ndarray:
    """``S H S`` with ``H`` the 4 x 4 matrix of ``placement`` and ``S`` the swap of columns 0 and 1.

    :class:`BatchedKinematics` stores a placement ``T`` (3 x 4) as ``T S``; then
    ``(T H) S = (T S) (S H S)``.
    """
    H = np.eye(4)
    H[:3, :3] = placement.rotation
    H[:3, 3] = placement.translation
    return H[np.ix_(_SWAP01, _SWAP01)].copy()


def placement_is_identity(placement: pin.SE3) -> bool:
    """True if ``placement`` is exactly the identity (then the tip is the last joint's frame)."""
    return bool(np.array_equal(placement.rotation, np.eye(3)) and not np.any(placement.translation))


class BatchedKinematics:
    """World placements of the joints and the tip Jacobian for N configurations of a serial revolute arm.

    Every joint must be a revolute joint about its local z axis (``JointModelRZ``,
    as in the PUMA model) and each joint's parent the previous one.  Joint ``j``'s
    world placement is ``T_j = T_{j-1} H_j Rz(q_j)`` with ``H_j`` its fixed placement;
    the rotation by ``q_j`` acts on the first two columns only, which are stored as
    one complex number per row, ``(c1 + i c0)``, so it is one complex multiplication
    by ``cos q_j + i sin q_j``.  The results equal Pinocchio's to rounding (about 1e-16
    relative; ``tests/test_core.py``).

    :param model: the Pinocchio model (only its joint placements are read).
    :param tip_placement: placement of the tip frame in the last joint's frame.
    :param batch: number of configurations ``N``.
    """

    def __init__(self, model: pin.Model, tip_placement: pin.SE3, batch: int) -> None:
        nj = model.njoints - 1
        for j in range(1, nj + 1):
            kind = model.joints[j].shortname()
            if kind != "JointModelRZ" or model.parents[j] != j - 1:
                raise ValueError(
                    f"batched kinematics needs a serial chain of revolute-z joints; joint {j} is {kind} "
                    f"with parent {model.parents[j]}"
                )
        self.batch = int(batch)
        self.njoints = nj
        self._H = [_homogeneous(model.jointPlacements[j]) for j in range(1, nj + 1)]
        first = model.jointPlacements[1]
        # the first joint hangs from the base: T_1 S = H_1 S (rows not swapped)
        self._T1 = np.column_stack([first.rotation, first.translation])[:, _SWAP01].copy()
        # T[j, n] is [R c1, R c0, R c2, p] of joint j+1 (3 x 4): columns 0 and 1 swapped
        self.T = np.zeros((nj, batch, 3, 4))
        rot = self.T.view(np.complex128)  # (nj, N, 3, 2): element 0 is (R c1) + i (R c0)
        self._rot = [rot[j, :, :, 0] for j in range(nj)]
        self._flat = [self.T[j].reshape(3 * batch, 4) for j in range(nj)]
        self._phase = np.zeros((batch, nj), dtype=np.complex128)
        self._phase_col = [self._phase[:, j : j + 1] for j in range(nj)]
        self._cos = self._phase.real
        self._sin = self._phase.imag
        if placement_is_identity(tip_placement):
            self._tip_H = None
            tip = self.T[nj - 1]
        else:
            self._tip_H = _homogeneous(tip_placement)
            tip = np.zeros((batch, 3, 4))
        self._tip = tip
        self._tip_flat = tip.reshape(3 * batch, 4)
        self.axes = self.T[:, :, :, 2]
        """Joint axes ``z_j`` in the base frame, (nj, N, 3) (a view)."""
        self.origins = self.T[:, :, :, 3]
        """Joint origins ``p_j`` (m), (nj, N, 3) (a view)."""
        self.tip_position = tip[:, :, 3]
        """Tip position (m), (N, 3) (a view)."""
        self._d = np.zeros((nj, batch, 3))
        self._w = np.zeros((nj, batch, 3))
        self._b = np.zeros((nj, batch))
        self._G = np.zeros((batch, 3, 3))
        self._twist = np.zeros((batch, 6))
        self._pose_work = np.zeros((6, batch))

    def rotation(self, i: int, k: int) -> np.ndarray:
        """Entry ``R[i, k]`` of the tip rotation matrix for every env, (N,) (a view).

        :param i: row (0-2).
        :param k: column (0-2).
        """
        return self._tip[:, i, (1, 0, 2)[k]]

    def tip_rotation(self) -> np.ndarray:
        """Tip rotation matrices (N, 3, 3) (a new array)."""
        return self._tip[:, :, (1, 0, 2)].copy()

    def forward(self, q: np.ndarray) -> None:
        """Compute the placements (:attr:`T`, :attr:`axes`, :attr:`origins`, :attr:`tip_position`).

        :param q: joint positions (rad), (N, nj).
        """
        np.cos(q, out=self._cos)
        np.sin(q, out=self._sin)
        H, flat, rot, phase = self._H, self._flat, self._rot, self._phase_col
        np.copyto(self.T[0], self._T1)
        np.multiply(rot[0], phase[0], out=rot[0])
        for j in range(1, self.njoints):
            np.dot(flat[j - 1], H[j], out=flat[j])
            np.multiply(rot[j], phase[j], out=rot[j])
        if self._tip_H is not None:
            np.dot(flat[-1], self._tip_H, out=self._tip_flat)

    def _lever(self) -> np.ndarray:
        """``p_tip - p_j`` (m), (nj, N, 3)."""
        return np.subtract(self.tip_position, self.origins, out=self._d)

    def jacobian_x(self, out: np.ndarray) -> np.ndarray:
        """Row 0 of the tip Jacobian at the last :meth:`forward`: ``d x_tip / d q_j = (z_j x (p_tip - p_j))_x``.

        :param out: where to write it, (nj, N) (m/rad).
        :returns: ``out``.
        """
        d = self._lever()
        z = self.axes
        np.multiply(z[..., 1], d[..., 2], out=out)
        np.multiply(z[..., 2], d[..., 1], out=self._b)
        np.subtract(out, self._b, out=out)
        return out

    def jacobian(self, out: np.ndarray) -> np.ndarray:
        """The geometric tip Jacobian ``[v; omega] = J_g q'`` (base axes) at the last :meth:`forward`.

        Column ``j`` is ``[z_j x (p_tip - p_j); z_j]``.

        :param out: where to write it, (N, 6, nj).
        :returns: ``out``.
        """
        d = self._lever().transpose(1, 2, 0)  # (N, 3, nj)
        z = self.axes.transpose(1, 2, 0)
        np.multiply(z[:, 1], d[:, 2], out=out[:, 0])
        out[:, 0] -= z[:, 2] * d[:, 1]
        np.multiply(z[:, 2], d[:, 0], out=out[:, 1])
        out[:, 1] -= z[:, 0] * d[:, 2]
        np.multiply(z[:, 0], d[:, 1], out=out[:, 2])
        out[:, 2] -= z[:, 1] * d[:, 0]
        out[:, 3:] = z
        return out

    def twist(self, dq: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Tip twist ``J(q) q' = [v; omega]`` (m/s, rad/s, base axes) at the last :meth:`forward`.

        ``omega = sum_j w_j`` and ``v = sum_j w_j x (p_tip - p_j)`` with ``w_j = z_j q'_j``;
        the cross products come from ``G = sum_j w_j (p_tip - p_j)^T`` (one stacked matmul).

        :param dq: joint speeds (rad/s), (N, nj).
        :param out: where to write the twist, (N, 6).
        :returns: ``out``.
        """
        d = self._lever()
        w = np.multiply(self.axes, dq.T[:, :, None], out=self._w)
        np.add.reduce(w, axis=0, out=out[:, 3:])
        G = np.matmul(w.transpose(1, 2, 0), d.transpose(1, 0, 2), out=self._G)
        np.subtract(G[:, 1, 2], G[:, 2, 1], out=out[:, 0])
        np.subtract(G[:, 2, 0], G[:, 0, 2], out=out[:, 1])
        np.subtract(G[:, 0, 1], G[:, 1, 0], out=out[:, 2])
        return out

    def pose_and_rate(self, dq: np.ndarray, out: np.ndarray, twist: np.ndarray | None = None) -> np.ndarray:
        """``[x, x']`` (N, 12) at the last :meth:`forward` and the joint speeds ``dq`` (:func:`pose_and_rate_batch`).

        :param dq: joint speeds (rad/s), (N, nj).
        :param out: where to write, (N, 12) (may be a view into a larger array).
        :param twist: :meth:`twist` of ``dq``, if already computed.
        """
        if twist is None:
            twist = self.twist(dq, out=self._twist)
        r = self.rotation
        return pose_and_rate_batch(
            self.tip_position, r(0, 0), r(1, 0), r(2, 0), r(2, 1), r(2, 2), twist, out, self._pose_work
        )
