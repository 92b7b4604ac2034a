"""How much of the batched env's step a compiled kinematics would remove: Numba kernels of its two hottest laws.

The batched env's non-ABA work is NumPy over the batch; its largest parts are the forward
kinematics (:meth:`~puma_impedance_env.kinematics.BatchedKinematics.forward`, called at
every contact update of a sub-step) and the tip twist with the pose and its rate
(:meth:`~puma_impedance_env.kinematics.BatchedKinematics.pose_and_rate`, once per step).
This script writes both laws as Numba kernels (one loop over the envs, plain 3 x 4
placements ``T_j = T_{j-1} H_j Rz(q_j)``), checks them against the library's (the largest
difference is reported: rounding only, since NumPy's ``dot`` goes through BLAS, whose fused
multiply-adds round differently from the loop), and measures in one run, median of
``--repeats`` interleaved blocks, one thread:

* each law, NumPy against Numba, at N = 8 and N = 256;
* how often a step of the bench's workload (random +-20 V actions, the arms reaching their
  walls) calls each law (counted over the timed steps);
* the batched env step and its floor, the two ``abaInParallel`` calls, at N = 256.

From these: the env step with both laws compiled (the step minus the calls' measured
savings) over the floor, against the target of 1.4.  Needs Numba (``pip install numba``),
which the project does not depend on.

    python benchmarks/compiled_kinematics.py [--json docs/bench/compiled_kinematics.json] [--overwrite]

The output holds timings: it differs from run to run, like ``docs/bench/bench.json``.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from controllers.experiments.options import check_writable_file, run_script, write_file
from puma_impedance_env.vector_env import PumaImpedanceVectorEnv

SIZES = (8, 256)
ACTION_BANK = 64
#: env steps before the timed ones: by then every arm has reached its wall (two kinematics updates per step)
WARM_UP = 1500


def forward_kernel(q: np.ndarray, H: np.ndarray, tip_H: np.ndarray, T: np.ndarray, tip: np.ndarray) -> None:
    """Joint placements ``T`` (nj, N, 3, 4) and the tip's (N, 3, 4) of configurations ``q`` (N, nj).

    ``H`` (nj, 4, 4): each joint's fixed placement in its parent's frame (joint 0's in the base);
    ``tip_H`` (4, 4): the tip frame in the last joint's frame.  ``Rz(q)`` mixes columns 0 and 1.
    (The trigonometry is most of its cost at N = 256: NumPy's ``cos``/``sin`` over the batch
    before the loop were measured no faster.)
    """
    nj, n_envs = H.shape[0], q.shape[0]
    for n in range(n_envs):
        for j in range(nj):
            c, s = math.cos(q[n, j]), math.sin(q[n, j])
            for r in range(3):
                if j == 0:
                    m0, m1, m2, m3 = H[0, r, 0], H[0, r, 1], H[0, r, 2], H[0, r, 3]
                else:
                    x0, x1, x2, x3 = T[j - 1, n, r, 0], T[j - 1, n, r, 1], T[j - 1, n, r, 2], T[j - 1, n, r, 3]
                    m0 = x0 * H[j, 0, 0] + x1 * H[j, 1, 0] + x2 * H[j, 2, 0] + x3 * H[j, 3, 0]
                    m1 = x0 * H[j, 0, 1] + x1 * H[j, 1, 1] + x2 * H[j, 2, 1] + x3 * H[j, 3, 1]
                    m2 = x0 * H[j, 0, 2] + x1 * H[j, 1, 2] + x2 * H[j, 2, 2] + x3 * H[j, 3, 2]
                    m3 = x0 * H[j, 0, 3] + x1 * H[j, 1, 3] + x2 * H[j, 2, 3] + x3 * H[j, 3, 3]
                T[j, n, r, 0] = m0 * c + m1 * s
                T[j, n, r, 1] = m1 * c - m0 * s
                T[j, n, r, 2] = m2
                T[j, n, r, 3] = m3
        for r in range(3):
            x0, x1, x2, x3 = T[nj - 1, n, r, 0], T[nj - 1, n, r, 1], T[nj - 1, n, r, 2], T[nj - 1, n, r, 3]
            for k in range(4):
                tip[n, r, k] = x0 * tip_H[0, k] + x1 * tip_H[1, k] + x2 * tip_H[2, k] + x3 * tip_H[3, k]


def pose_and_rate_kernel(T: np.ndarray, tip: np.ndarray, dq: np.ndarray, out: np.ndarray) -> None:
    """``[x, x']`` (N, 12): the tip twist ``sum_j [z_j x (p - p_j); z_j] q'_j`` and eq. (48)'s angles and rates."""
    nj, n_envs = T.shape[0], T.shape[1]
    for n in range(n_envs):
        px, py, pz = tip[n, 0, 3], tip[n, 1, 3], tip[n, 2, 3]
        vx = vy = vz = wx = wy = wz = 0.0
        for j in range(nj):
            zx, zy, zz = T[j, n, 0, 2] * dq[n, j], T[j, n, 1, 2] * dq[n, j], T[j, n, 2, 2] * dq[n, j]
            dx, dy, dz = px - T[j, n, 0, 3], py - T[j, n, 1, 3], pz - T[j, n, 2, 3]
            wx += zx
            wy += zy
            wz += zz
            vx += zy * dz - zz * dy
            vy += zz * dx - zx * dz
            vz += zx * dy - zy * dx
        r00, r10, r20, r21, r22 = tip[n, 0, 0], tip[n, 1, 0], tip[n, 2, 0], tip[n, 2, 1], tip[n, 2, 2]
        roll = math.atan2(r21, r22)
        pitch = math.atan2(-r20, math.sqrt(r21 * r21 + r22 * r22))
        yaw = math.atan2(r10, r00)
        cy, sy = math.cos(yaw), math.sin(yaw)
        roll_rate = (cy * wx + sy * wy) / math.cos(pitch)
        out[n, 0], out[n, 1], out[n, 2], out[n, 3], out[n, 4], out[n, 5] = px, py, pz, roll, pitch, yaw
        out[n, 6], out[n, 7], out[n, 8] = vx, vy, vz
        out[n, 9], out[n, 10], out[n, 11] = roll_rate, cy * wy - sy * wx, wz + math.sin(pitch) * roll_rate


_COMPILED: dict[str, Callable[..., None]] = {}


def compiled() -> dict[str, Callable[..., None]]:
    """The two kernels compiled by Numba (once per process), by name.

    :raises SystemExit: without Numba.
    """
    if not _COMPILED:
        try:
            import numba
        except ImportError as exc:
            raise SystemExit(f"this benchmark needs Numba (pip install numba): {exc}") from exc
        for kernel in (forward_kernel, pose_and_rate_kernel):
            _COMPILED[kernel.__name__] = numba.njit(nogil=True)(kernel)
    return _COMPILED


def _matrix(placement: pin.SE3) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3] = placement.rotation
    H[:3, 3] = placement.translation
    return H


class _Laws:
    """Both laws for N envs, NumPy (the library's) and Numba, on one fixed state."""

    def __init__(self, n: int) -> None:
        venv = PumaImpedanceVectorEnv(n)
        venv.reset(seed=0)
        plant = venv.simulator.plant
        model = plant.model
        self.kin = plant.kinematics
        rng = np.random.default_rng(n)
        self.q = rng.uniform(-math.pi, math.pi, (n, 6))
        self.dq = rng.uniform(-2.0, 2.0, (n, 6))
        self.H = np.array([_matrix(model.jointPlacements[j]) for j in range(1, model.njoints)])
        self.tip_H = _matrix(model.frames[plant.arm.ee_frame_id].placement)
        self.T = np.zeros((6, n, 3, 4))
        self.tip = np.zeros((n, 3, 4))
        self.out_numpy = np.zeros((n, 12))
        self.out_numba = np.zeros((n, 12))
        kernels = compiled()
        self._forward, self._pose = kernels["forward_kernel"], kernels["pose_and_rate_kernel"]

    def forward_numpy(self) -> None:
        self.kin.forward(self.q)

    def forward_numba(self) -> None:
        self._forward(self.q, self.H, self.tip_H, self.T, self.tip)

    def pose_numpy(self) -> None:
        self.kin.pose_and_rate(self.dq, out=self.out_numpy)

    def pose_numba(self) -> None:
        self._pose(self.T, self.tip, self.dq, self.out_numba)

    def difference(self) -> float:
        """Largest difference of every result (placements, tip rotation, ``[x, x']``) between the two."""
        self.forward_numpy()
        self.forward_numba()
        self.pose_numpy()
        self.pose_numba()
        kin = self.kin
        rotation = kin.tip_rotation()
        pairs = (
            (kin.axes, self.T[:, :, :, 2]),
            (kin.origins, self.T[:, :, :, 3]),
            (kin.tip_position, self.tip[:, :, 3]),
            (rotation, self.tip[:, :, :3]),
            (self.out_numpy, self.out_numba),
        )
        return float(max(np.abs(a - b).max() for a, b in pairs))


class _Counter:
    """Counts the calls of a bound method it replaces on an instance."""

    def __init__(self, owner: Any, name: str) -> None:
        self.calls = 0
        method = getattr(owner, name)

        def counted(*args: Any, **kwargs: Any) -> Any:
            self.calls += 1
            return method(*args, **kwargs)

        setattr(owner, name, counted)


def _timer(fn: Callable[[], None], block_seconds: float) -> Callable[[], float]:
    """A block of calls of ``fn`` sized to about ``block_seconds``; each call of the result times one block (s per call)."""
    fn()
    k, t0 = 1, time.perf_counter()
    fn()
    k = max(1, int(block_seconds / max(time.perf_counter() - t0, 1e-9)))

    def block() -> float:
        t0 = time.perf_counter()
        for _ in range(k):
            fn()
        return (time.perf_counter() - t0) / k

    return block


class _Stepping:
    """The batched env of N stepped with the bench's random actions, its kinematics calls counted, and its floor."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.venv = venv = PumaImpedanceVectorEnv(n)
        venv.reset(seed=0)
        self.bank = np.random.default_rng(0).uniform(-20.0, 20.0, (ACTION_BANK, n, 6))
        for i in range(WARM_UP):
            venv.step(self.bank[i % ACTION_BANK])
        kin = venv.simulator.plant.kinematics
        self.counters = {"forward": _Counter(kin, "forward"), "pose_and_rate": _Counter(kin, "pose_and_rate")}
        self.steps = 0
        plant = venv.simulator.plant
        self._pools = plant.shared_pools
        self._aba = (np.ascontiguousarray(plant.q), np.full((n, 6), 0.1), np.full((n, 6), 1.0), np.zeros((n, 6)))

    def step(self) -> None:
        self.venv.step(self.bank[self.steps % ACTION_BANK])
        self.steps += 1

    def floor(self) -> None:
        pool, pool_i = self._pools
        q, v, tau, acc = self._aba
        pin.abaInParallel(1, pool_i, q.T, v.T, tau.T, acc.T)
        pin.abaInParallel(1, pool, q.T, v.T, tau.T, acc.T)

    def restart_counts(self) -> None:
        self.steps = 0
        for counter in self.counters.values():
            counter.calls = 0

    def calls_per_step(self) -> dict[str, float]:
        return {law: counter.calls / self.steps for law, counter in self.counters.items()}


def run(repeats: int, block_seconds: float) -> dict[str, Any]:
    """Every measurement of the module doc, interleaved; times in us."""
    cases: dict[str, Callable[[], float]] = {}
    laws = {n: _Laws(n) for n in SIZES}
    stepping = {n: _Stepping(n) for n in SIZES}
    for n in SIZES:
        law, env = laws[n], stepping[n]
        cases[f"forward/numpy/{n}"] = _timer(law.forward_numpy, block_seconds)
        cases[f"forward/numba/{n}"] = _timer(law.forward_numba, block_seconds)
        cases[f"pose_and_rate/numpy/{n}"] = _timer(law.pose_numpy, block_seconds)
        cases[f"pose_and_rate/numba/{n}"] = _timer(law.pose_numba, block_seconds)
        cases[f"env_step/{n}"] = _timer(env.step, block_seconds)
        cases[f"floor/{n}"] = _timer(env.floor, block_seconds)
        env.restart_counts()  # (count the timed steps only)
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, block in cases.items():
            samples[name].append(block())
    us = {name: 1e6 * statistics.median(s) for name, s in samples.items()}
    sizes: dict[str, Any] = {}
    for n, env in stepping.items():
        per_step = env.calls_per_step()
        saving = {law: us[f"{law}/numpy/{n}"] - us[f"{law}/numba/{n}"] for law in per_step}
        step_us, floor_us = us[f"env_step/{n}"], us[f"floor/{n}"]
        saved = sum(per_step[law] * saving[law] for law in per_step)
        sizes[str(n)] = {
            "largest_difference": laws[n].difference(),
            "us_per_call": {
                f"{law}/{kind}": us[f"{law}/{kind}/{n}"] for law in per_step for kind in ("numpy", "numba")
            },
            "calls_per_step": per_step,
            "env_step_us_per_env_step": step_us / n,
            "floor_us_per_env_step": floor_us / n,
            "saving_us_per_env_step": saved / n,
            "step_over_floor": step_us / floor_us,
            "compiled_step_over_floor": (step_us - saved) / floor_us,
        }
    return {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": importlib.metadata.version("numba"),
            "pinocchio": pin.__version__,
        },
        "settings": {"repeats": repeats, "block_seconds": block_seconds, "threads": 1, "warm_up_steps": WARM_UP},
        "target": {"step_over_floor": 1.4, "defined_at": max(SIZES)},
        "sizes": sizes,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    parser.add_argument("--repeats", type=int, default=15, help="interleaved blocks per case (default: %(default)s)")
    parser.add_argument("--block-seconds", type=float, default=0.1, help="seconds per block (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.block_seconds > 0:
        parser.error("--repeats must be >= 1 and --block-seconds > 0")
    check_writable_file(args.json, "--json", args.overwrite)
    compiled()  # (a clear message without Numba, before anything is built)
    result = run(args.repeats, args.block_seconds)
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        write_file(args.json, text + "\n", "--json", overwrite=True)
    return 0


if __name__ == "__main__":
    run_script(main)
