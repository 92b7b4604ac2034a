"""``puma-impedance bench``: the simulator's speed against its peers and against its limit.

Everything runs in one process, interleaved: each repeat times one block of every case
in turn (a block lasts about ``--block-seconds``), and a case's figure is the median
over the repeats, which is robust to a machine whose load drifts.  Cases:

* ``PumaImpedance-v0`` single env (``gym.make``, random voltages of +-20 V, resets
  included when an episode ends);
* the batched vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``)
  for N = 1, 16, 64, 256 (cost per env-step), and at the largest N with
  ``randomization=True`` (per-env models: a loop of per-env ABA calls);
* ``SyncVectorEnv`` of single envs at the same N;
* Gymnasium's MuJoCo ``Reacher-v5`` and ``Pusher-v5`` as peers (skipped without mujoco);
* the limit of this design: the raw cost of the Pinocchio calls of one step (two
  ``aba``, two ``computeJointJacobians`` and one ``getJointJacobian`` on a fixed state,
  in a tight loop), and for the batched env the two ``abaInParallel`` calls per env-step;
* the controllers' ``predict`` (the FS controller with and without its corrective term,
  the voltage law) on a stored closed-loop observation, single and batched at the largest
  N (cost per env), each against the env step it drives; and a full 4 s FS episode (env +
  controller, reset included).

The targets (the project's, for its 2-core build machine, one thread) are printed with
the measured ratios; they are figures, never assertions.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import statistics
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from controllers.experiments.options import (
    check_image_file,
    check_writable_file,
    output_path,
    positive_float,
    positive_int,
    write_file,
)
from controllers.experiments.robustness import DEFAULT_CHUNK

__all__ = ["add_parser", "run", "run_bench", "TARGETS"]

ENV_ID = "PumaImpedance-v0"
PEERS = ("Reacher-v5", "Pusher-v5")
DEFAULT_NUM_ENVS = (1, 16, 64, 256)
QUICK_NUM_ENVS = (1, 4)
DEFAULT_REPEATS, QUICK_REPEATS = 15, 3
DEFAULT_BLOCK_SECONDS, QUICK_BLOCK_SECONDS = 0.1, 0.01

#: name -> (comparison, bound, what it is)
TARGETS: dict[str, tuple[str, float, str]] = {
    "batched_over_floor": ("<=", 1.4, "batched env step / its two abaInParallel calls, per env-step at the largest N"),
    "batched_over_sync": (">=", 4.0, "batched / SyncVectorEnv throughput at the largest N"),
    "single_over_reacher": (">=", 1.0, "single env / Reacher-v5 throughput"),
    "single_over_pinocchio": ("<=", 3.0, "single env step / raw Pinocchio calls of one step"),
    "fs_episode_seconds": ("<=", 0.5, "4 s FS episode wall time (s)"),
}

#: the controllers timed against the env step they drive (registered names)
BENCH_CONTROLLERS: tuple[str, ...] = ("fs", "fs_no_corrective", "voltage")
#: name -> (comparison, bound, what it is): a controller's predict costs no more than the env it drives
CONTROLLER_TARGETS: dict[str, tuple[str, float, str]] = {}
for _name in BENCH_CONTROLLERS:
    CONTROLLER_TARGETS[f"{_name}_single_over_env"] = ("<=", 1.0, f"{_name} predict / single env step")
    CONTROLLER_TARGETS[f"{_name}_batched_over_env"] = (
        "<=", 0.5, f"{_name} batched predict / batched env step, per env at the largest N"
    )  # fmt: skip
TARGETS.update(CONTROLLER_TARGETS)
#: the workloads' targets: a robustness study's episodes, and residual training against the same learner on Pendulum-v1
WORKLOAD_TARGETS: dict[str, tuple[str, float, str]] = {
    "robustness_over_single": (">=", 5.0, "robustness episodes/s: batched chunk / looping single-env episodes"),
    "ppo_over_pendulum": (">=", 0.5, "PPO agent steps/s (updates included): residual over FS / Pendulum-v1, x8 envs"),
    "sac_over_pendulum": (">=", 0.5, "SAC agent steps/s (updates included): residual over FS / Pendulum-v1, x8 envs"),
}
TARGETS.update(WORKLOAD_TARGETS)
#: envs of the RL throughput workloads, as the comparison's settings (--n-envs 8)
RL_ENVS = 8
#: PPO's settings of the throughput workload (the issue's: n_steps 2000, batch 100, 10 epochs; 64x64 networks)
PPO_SETTINGS: dict[str, Any] = {"n_steps": 2000, "batch_size": 100, "n_epochs": 10}
#: SAC's settings of the throughput workload (one update of a 256 batch per vector step, from the start)
SAC_SETTINGS: dict[str, Any] = {"batch_size": 256, "learning_starts": 0, "train_freq": 1, "gradient_steps": 1}
#: agent steps per timed learn() of each workload (full, --quick); PPO: one rollout of n_steps x envs and its update
RL_STEPS: dict[str, tuple[int, int]] = {"ppo": (PPO_SETTINGS["n_steps"] * RL_ENVS, 400), "sac": (4000, 400)}
#: episodes of the robustness workload: one chunk of the study (full, --quick), and single-env episodes per repeat
ROBUSTNESS_EPISODES: dict[str, tuple[int, int]] = {"chunk": (DEFAULT_CHUNK, 4), "single": (2, 1)}


def _target_sizes() -> dict[str, int]:
    """The size each target is defined at: N envs (1 for the single env), the chunk's episodes, the RL envs."""
    sizes = {name: DEFAULT_NUM_ENVS[-1] for name in TARGETS}
    sizes.update({name: 1 for name in ("single_over_reacher", "single_over_pinocchio", "fs_episode_seconds")})
    sizes.update({f"{name}_single_over_env": 1 for name in BENCH_CONTROLLERS})
    sizes["robustness_over_single"] = ROBUSTNESS_EPISODES["chunk"][0]
    sizes.update({f"{algo}_over_pendulum": RL_ENVS for algo in RL_STEPS})
    return sizes


#: name -> the size the target is defined at (see :func:`_size_label`)
TARGET_SIZES: dict[str, int] = _target_sizes()


def _size_label(name: str) -> str:
    """What a target's size counts: episodes per chunk, or envs N."""
    return "episodes per chunk" if name == "robustness_over_single" else "N"


def add_parser(sub: argparse._SubParsersAction) -> None:
    def sizes(ns: tuple[int, ...]) -> str:
        return " ".join(str(n) for n in ns)

    at_n = DEFAULT_NUM_ENVS[-1]
    targets = "; ".join(f"{name} {op} {bound:g} ({what})" for name, (op, bound, what) in TARGETS.items())
    p = sub.add_parser(
        "bench",
        help="benchmark the single and batched envs against peers and the Pinocchio limit",
        description="Times every case in one process, interleaved; a case's figure is the median over the repeats. "
        f"Targets: {targets}. Those at the largest N are defined at N = {at_n}: with a smaller largest N "
        "(--quick, --num-envs) their 'met' column does not apply; nor does that of the whole-job targets "
        f"({', '.join(WORKLOAD_TARGETS)}) under --quick, whose jobs are shortened.",
    )
    p.add_argument("--json", type=output_path, default=None, metavar="PATH", help="write the results to this JSON file")
    p.add_argument("--plot", type=output_path, default=None, metavar="PATH", help="save a plot of cost per env-step against N")
    p.add_argument("--overwrite", action="store_true", help="replace the files --json and --plot name if they exist")
    p.add_argument("--quick", action="store_true",
                   help=f"the short preset: {QUICK_REPEATS} repeats of {QUICK_BLOCK_SECONDS:g} s blocks, "
                   f"N = {sizes(QUICK_NUM_ENVS)} (the batched targets then do not apply)")  # fmt: skip
    p.add_argument("--repeats", type=positive_int, default=None,
                   help=f"interleaved repeats (default: {DEFAULT_REPEATS}; --quick: {QUICK_REPEATS})")
    p.add_argument("--block-seconds", type=positive_float, default=None,
                   help=f"duration of one timed block in s (default: {DEFAULT_BLOCK_SECONDS:g}; "
                   f"--quick: {QUICK_BLOCK_SECONDS:g})")  # fmt: skip
    p.add_argument("--num-envs", type=positive_int, nargs="+", default=None,
                   help=f"batch sizes N (default: {sizes(DEFAULT_NUM_ENVS)}; --quick: {sizes(QUICK_NUM_ENVS)})")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="threads of the batched env's abaInParallel (default: %(default)s)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_writable_file(args.json, "--json", args.overwrite)
    check_writable_file(args.plot, "--plot", args.overwrite)
    check_image_file(args.plot, "--plot")
    result = run_bench(
        num_envs=args.num_envs or (QUICK_NUM_ENVS if args.quick else DEFAULT_NUM_ENVS),
        repeats=args.repeats or (QUICK_REPEATS if args.quick else DEFAULT_REPEATS),
        block_seconds=args.block_seconds or (QUICK_BLOCK_SECONDS if args.quick else DEFAULT_BLOCK_SECONDS),
        threads=args.threads,
        quick=args.quick,
    )
    print(format_table(result))
    if args.json:
        write_file(args.json, json.dumps(result, indent=2), "--json", overwrite=True)  # (checked above; atomic)
        print(f"wrote {args.json}")
    if args.plot:
        plot(result, args.plot)
        print(f"wrote {args.plot}")
    return 0


# --- cases ---------------------------------------------------------------------------------
@dataclass
class _Case:
    """One timed thing: ``run(k)`` performs ``k`` units of ``env_steps`` env-steps each and returns the seconds."""

    name: str
    run: Callable[[int], float]
    env_steps: int = 1
    units: int = 1
    samples: list[float] = field(default_factory=list)

    def calibrate(self, block_seconds: float) -> None:
        self.run(1)  # warm-up
        k = 1
        while True:
            elapsed = self.run(k)
            if elapsed >= 0.2 * block_seconds or k >= 1 << 20:
                break
            k *= 4
        self.units = max(1, int(round(k * block_seconds / max(elapsed, 1e-9))))

    def sample(self) -> None:
        self.samples.append(self.run(self.units) / (self.units * self.env_steps))

    @property
    def median(self) -> float:
        """Median seconds per env-step."""
        return statistics.median(self.samples)


def _stepping_case(name: str, env: Any, actions: np.ndarray, vector: bool = False) -> _Case:
    """An env stepped with a bank of actions; a single env is reset when an episode ends, a vector env autoresets."""
    env.reset(seed=0)
    bank = list(actions)
    size = len(bank)
    state = {"i": 0}

    def run(k: int) -> float:
        step, reset = env.step, env.reset
        i = state["i"]
        t0 = time.perf_counter()
        for _ in range(k):
            _, _, terminated, truncated, _ = step(bank[i])
            i = i + 1 if i + 1 < size else 0
            if not vector and (terminated or truncated):
                reset()
        elapsed = time.perf_counter() - t0
        state["i"] = i
        return elapsed

    return _Case(name, run, env_steps=env.num_envs if vector else 1)


def _pinocchio_single_case() -> _Case:
    """The Pinocchio calls of one single-env step on a fixed state."""
    import gymnasium as gym
    import pinocchio as pin

    env = gym.make(ENV_ID)
    env.reset(seed=0)
    plant = env.unwrapped.plant
    q = plant.q.copy()
    v = np.full(6, 0.1)
    tau = np.full(6, 1.0)
    model, data, model_i, data_i = plant.model, plant.data, plant.model_implicit, plant.data_implicit
    kin = model.createData()
    joint = plant.ee_joint
    frame = pin.LOCAL_WORLD_ALIGNED

    def run(k: int) -> float:
        aba, jac, get = pin.aba, pin.computeJointJacobians, pin.getJointJacobian
        t0 = time.perf_counter()
        for _ in range(k):
            aba(model_i, data_i, q, v, tau)
            jac(model, kin, q)
            aba(model, data, q, v, tau)
            jac(model, kin, q)
            get(model, kin, joint, frame)
        return time.perf_counter() - t0

    return _Case("pinocchio/single", run)


def _pinocchio_batched_case(n: int, threads: int) -> _Case:
    """The two ``abaInParallel`` calls of one batched step, per env-step."""
    import pinocchio as pin

    from puma_impedance_env.vector_env import PumaImpedanceVectorEnv

    venv = PumaImpedanceVectorEnv(n, num_threads=threads)
    venv.reset(seed=0)
    plant = venv.plant
    q = np.ascontiguousarray(plant.q)
    v = np.full((n, 6), 0.1)
    tau = np.full((n, 6), 1.0)
    out = np.zeros((n, 6))

    def run(k: int) -> float:
        aba = pin.abaInParallel
        pool, pool_i = plant.shared_pools
        t0 = time.perf_counter()
        for _ in range(k):
            aba(threads, pool_i, q.T, v.T, tau.T, out.T)
            aba(threads, pool, q.T, v.T, tau.T, out.T)
        return time.perf_counter() - t0

    return _Case(f"pinocchio/batched/{n}", run, env_steps=n)


def _controller_predict_case(name: str, num_envs: int | None = None) -> _Case:
    """``predict`` of the registered controller ``name`` on a stored closed-loop observation.

    :param num_envs: ``None``: one env's observation (67,) (case ``"<name>/predict"``); N: a
        batch from the vector env of N envs, timed per env (``"<name>/predict/<N>"``).
    """
    import gymnasium as gym

    from controllers import make_controller

    if num_envs is None:
        env = gym.make(ENV_ID)
    else:
        env = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")
    controller = make_controller(name, env)
    obs, _ = env.reset(seed=0)
    for _ in range(20):  # a closed-loop observation past the first periods
        obs, *_ = env.step(controller.predict(obs)[0])
    stored = obs.copy()
    controller.predict(stored)

    def run(k: int) -> float:
        predict = controller.predict
        t0 = time.perf_counter()
        for _ in range(k):
            predict(stored)
        return time.perf_counter() - t0

    if num_envs is None:
        return _Case(f"{name}/predict", run)
    return _Case(f"{name}/predict/{num_envs}", run, env_steps=num_envs)


def _fs_episode() -> Callable[[], tuple[float, int]]:
    import gymnasium as gym

    from controllers import make_controller

    env = gym.make(ENV_ID)
    controller = make_controller("fs", env)

    def episode() -> tuple[float, int]:
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=0)
        steps = 0
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(controller.predict(obs)[0])
            steps += 1
            done = terminated or truncated
        return time.perf_counter() - t0, steps

    return episode


# --- workloads: whole jobs, timed a few times each, interleaved ---------------------------------
@dataclass
class _Workload:
    """A whole job: ``run()`` performs it once and returns ``(seconds, units)`` (episodes, agent steps)."""

    name: str
    run: Callable[[], tuple[float, int]]
    samples: list[float] = field(default_factory=list)

    def sample(self) -> None:
        seconds, units = self.run()
        self.samples.append(units / seconds)

    @property
    def rate(self) -> float:
        """Median units per second."""
        return statistics.median(self.samples)


def _robustness_workloads(quick: bool) -> list[_Workload]:
    """The robustness study's FS episodes (randomized plants, sensor noise): one batched chunk, and single-env episodes.

    The batched one is the study's own job (:func:`~controllers.experiments.robustness.run_chunk`);
    the single-env one is what the study did before: per episode ``run_episode``, the reference
    model and ``episode_metrics`` on one env, on the same plants (the chunk's first seeds).
    """
    import gymnasium as gym

    from controllers import make_controller
    from controllers.experiments.robustness import plan_chunks, run_chunk
    from puma_impedance_env import DomainRandomization
    from puma_impedance_env.evaluation import episode_metrics, reference_positions, run_episode

    chunk_size = ROBUSTNESS_EPISODES["chunk"][1 if quick else 0]
    singles = ROBUSTNESS_EPISODES["single"][1 if quick else 0]
    ranges = DomainRandomization()
    defaults = {name: getattr(ranges, name) for name in ranges.__dataclass_fields__}
    chunk = plan_chunks(("fs",), (True,), chunk_size, 0, chunk_size, defaults)[0]
    env = gym.make(ENV_ID, randomization=dict(chunk.randomization), sensor_noise=True)
    controller = make_controller("fs", env)
    state = {"next": 0}

    def batched() -> tuple[float, int]:
        t0 = time.perf_counter()
        run_chunk(chunk)
        return time.perf_counter() - t0, len(chunk.seeds)

    def single() -> tuple[float, int]:
        t0 = time.perf_counter()
        for _ in range(singles):
            seed = chunk.seeds[state["next"] % len(chunk.seeds)]
            state["next"] += 1
            record = run_episode(env, controller, seed=seed)
            episode_metrics(record, reference=reference_positions(record))
        return time.perf_counter() - t0, singles

    return [_Workload("robustness/batched", batched), _Workload("robustness/single", single)]


def _rl_workloads(quick: bool) -> list[_Workload]:
    """PPO and SAC ``learn`` on the residual over FS (``train``'s batched env of 8) and on ``Pendulum-v1`` x 8.

    The same algorithm settings (:data:`PPO_SETTINGS`, :data:`SAC_SETTINGS`, 64x64 MLPs, one
    torch thread, CPU) on both; the figure is agent steps per second of ``learn``, its updates
    included.  With ``--quick`` PPO's rollout is 50 steps per env (not the comparison's settings).
    """
    import tempfile
    from pathlib import Path

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    from agents.training import DEFAULT_INFO_KEYWORDS, make_training_env

    torch.set_num_threads(1)
    folder = Path(tempfile.mkdtemp(prefix="puma_bench_"))
    ppo = dict(PPO_SETTINGS, n_steps=50) if quick else dict(PPO_SETTINGS)
    steps = {algo: RL_STEPS[algo][1 if quick else 0] for algo in RL_STEPS}
    if quick:
        steps["ppo"] = ppo["n_steps"] * RL_ENVS

    def residual_env() -> Any:
        wrapper = {"base": "fs", "scale": 15.0, "action_repeat": 10}
        return make_training_env("batched", RL_ENVS, 0, wrapper, {}, folder / "monitor",
                                 {"info_keywords": DEFAULT_INFO_KEYWORDS})  # fmt: skip

    def pendulum_env() -> Any:
        return make_vec_env("Pendulum-v1", n_envs=RL_ENVS, seed=0)

    def workload(algo: str, make_env: Callable[[], Any]) -> Callable[[], tuple[float, int]]:
        env = make_env()
        if algo == "ppo":
            model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]}},
                        **ppo)  # fmt: skip
        else:
            model = SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]}, **SAC_SETTINGS)

        def run() -> tuple[float, int]:
            t0 = time.perf_counter()
            model.learn(steps[algo], reset_num_timesteps=False)
            return time.perf_counter() - t0, steps[algo]

        return run

    out = []
    for algo in ("ppo", "sac"):
        out.append(_Workload(f"{algo}/residual_fs", workload(algo, residual_env)))
        out.append(_Workload(f"{algo}/pendulum", workload(algo, pendulum_env)))
    return out


# --- the run ---------------------------------------------------------------------------------
def _machine() -> dict[str, Any]:
    import gymnasium
    import pinocchio

    info: dict[str, Any] = {
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pinocchio": pinocchio.__version__,
        "gymnasium": gymnasium.__version__,
    }
    try:
        info["load_average_1min"] = os.getloadavg()[0]
    except OSError:  # pragma: no cover - not on every platform
        pass
    for name in ("mujoco", "torch", "stable_baselines3"):  # (the peers' and the learner's versions, where installed)
        try:
            info[name] = importlib.import_module(name).__version__
        except ImportError:
            info[name] = None
    return info


def run_bench(
    num_envs: tuple[int, ...] | list[int] = DEFAULT_NUM_ENVS,
    repeats: int = 15,
    block_seconds: float = 0.1,
    threads: int = 1,
    quick: bool = False,
    log: Callable[[str], None] = print,
    workload_repeats: int | None = None,
) -> dict[str, Any]:
    """Run every case interleaved; returns the results (the JSON of ``--json``).

    :param num_envs: batch sizes N of the batched and SyncVectorEnv cases.
    :param repeats: interleaved repeats (the medians are over them).
    :param block_seconds: duration of one timed block of a case (s).
    :param threads: threads of the batched env's ``abaInParallel``.
    :param quick: the short preset: small workloads (a 4-episode robustness chunk, short RL runs), whose
        targets then do not apply.
    :param log: progress messages.
    :param workload_repeats: interleaved repeats of the workloads (robustness, RL throughput); default
        3, 1 with ``quick``.
    """
    import gymnasium as gym

    num_envs = sorted({int(n) for n in num_envs})
    if not num_envs or num_envs[0] < 1:
        raise ValueError(f"num_envs must be integers >= 1, got {num_envs}")
    if int(repeats) < 1 or not block_seconds > 0 or int(threads) < 1:
        raise ValueError(f"repeats and threads must be >= 1 and block_seconds > 0, got {repeats}, {threads}, {block_seconds}")
    rng = np.random.default_rng(0)
    cases: list[_Case] = []
    log("setting up the cases ...")
    puma_actions = rng.uniform(-20, 20, size=(1000, 6)).astype(np.float32)
    cases.append(_stepping_case("single", gym.make(ENV_ID), puma_actions))
    for n in num_envs:
        bank = rng.uniform(-20, 20, size=(max(8, 2000 // n), n, 6)).astype(np.float32)
        batched = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", num_threads=threads)
        cases.append(_stepping_case(f"batched/{n}", batched, bank, vector=True))
        sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync")
        cases.append(_stepping_case(f"sync/{n}", sync, bank, vector=True))
    big = num_envs[-1]
    randomized = gym.make_vec(
        ENV_ID, num_envs=big, vectorization_mode="vector_entry_point", num_threads=threads, randomization=True
    )
    bank = rng.uniform(-20, 20, size=(max(8, 2000 // big), big, 6)).astype(np.float32)
    cases.append(_stepping_case(f"batched_randomized/{big}", randomized, bank, vector=True))
    peers: dict[str, Any] = {}
    for peer in PEERS:
        try:
            env = gym.make(peer)
        except Exception as exc:  # mujoco (the optional extra) not installed
            peers[peer] = {"skipped": f"{type(exc).__name__}: {exc}"}
            log(f"{peer} skipped ({exc}); install the 'mujoco' extra for the peer measurement")
            continue
        low, high = env.action_space.low, env.action_space.high
        cases.append(_stepping_case(peer, env, rng.uniform(low, high, size=(1000, *low.shape)).astype(np.float32)))
    cases.append(_pinocchio_single_case())
    cases.append(_pinocchio_batched_case(num_envs[-1], threads))
    for name in BENCH_CONTROLLERS:
        cases.append(_controller_predict_case(name))
        cases.append(_controller_predict_case(name, big))
    episode = _fs_episode()
    episode()  # warm-up
    for case in cases:
        case.calibrate(block_seconds)
    log(f"timing {len(cases)} cases, {repeats} interleaved repeats of ~{block_seconds} s blocks ...")
    episodes: list[float] = []
    steps = 0
    for _ in range(repeats):
        for case in cases:
            case.sample()
        seconds, steps = episode()
        episodes.append(seconds)
    workloads = _robustness_workloads(quick) + _rl_workloads(quick)
    rounds = int(workload_repeats or (1 if quick else 3))
    log(f"timing {len(workloads)} workloads (robustness episodes, RL training), {rounds} interleaved repeats ...")
    for _ in range(rounds):
        for workload in workloads:
            workload.sample()
    rates = {w.name: w.rate for w in workloads}
    by_name = {case.name: case for case in cases}

    def entry(case: _Case) -> dict[str, float]:
        med = case.median
        return {"us_per_env_step": med * 1e6, "env_steps_per_s": 1.0 / med, "repeats": len(case.samples)}

    result: dict[str, Any] = {
        "machine": _machine(),
        "settings": {"repeats": repeats, "block_seconds": block_seconds, "threads": threads, "quick": quick,
                     "num_envs": num_envs},  # fmt: skip
        "single_env": entry(by_name["single"]),
        "batched": {str(n): entry(by_name[f"batched/{n}"]) for n in num_envs},
        "sync": {str(n): entry(by_name[f"sync/{n}"]) for n in num_envs},
        "batched_randomized": {str(num_envs[-1]): entry(by_name[f"batched_randomized/{num_envs[-1]}"])},
        "peers": {peer: peers.get(peer) or entry(by_name[peer]) for peer in PEERS},
        "pinocchio": {
            "single_step_us": by_name["pinocchio/single"].median * 1e6,
            "batched_aba_us_per_env_step": by_name[f"pinocchio/batched/{num_envs[-1]}"].median * 1e6,
            "batched_n": num_envs[-1],
        },
        "fs_controller": {"us_per_predict": by_name["fs/predict"].median * 1e6},
        "controllers": {
            name: {
                "single_us_per_predict": by_name[f"{name}/predict"].median * 1e6,
                "batched_us_per_env": by_name[f"{name}/predict/{big}"].median * 1e6,
                "batched_n": big,
            }
            for name in BENCH_CONTROLLERS
        },
        "fs_episode": {"seconds": statistics.median(episodes), "steps": steps},
        "robustness": {
            "batched_episodes_per_s": rates["robustness/batched"],
            "single_episodes_per_s": rates["robustness/single"],
            "chunk": ROBUSTNESS_EPISODES["chunk"][1 if quick else 0],
        },
        "rl": {
            algo: {
                "residual_fs_agent_steps_per_s": rates[f"{algo}/residual_fs"],
                "pendulum_agent_steps_per_s": rates[f"{algo}/pendulum"],
                "n_envs": RL_ENVS,
            }
            for algo in RL_STEPS
        },
        "workload_repeats": rounds,
    }
    result["targets"] = _targets(result)
    return result


def _targets(r: dict[str, Any]) -> dict[str, Any]:
    n = str(r["settings"]["num_envs"][-1])
    single = r["single_env"]["us_per_env_step"]
    reacher = r["peers"]["Reacher-v5"]
    values = {
        "batched_over_floor": r["batched"][n]["us_per_env_step"] / r["pinocchio"]["batched_aba_us_per_env_step"],
        "batched_over_sync": r["sync"][n]["us_per_env_step"] / r["batched"][n]["us_per_env_step"],
        "single_over_reacher": reacher["us_per_env_step"] / single if "us_per_env_step" in reacher else None,
        "single_over_pinocchio": single / r["pinocchio"]["single_step_us"],
        "fs_episode_seconds": r["fs_episode"]["seconds"],
    }
    at = {name: int(n) for name in values}
    at.update({name: 1 for name in ("single_over_reacher", "single_over_pinocchio", "fs_episode_seconds")})
    for name, c in r["controllers"].items():
        values[f"{name}_single_over_env"] = c["single_us_per_predict"] / single
        at[f"{name}_single_over_env"] = 1
        values[f"{name}_batched_over_env"] = c["batched_us_per_env"] / r["batched"][str(c["batched_n"])]["us_per_env_step"]
        at[f"{name}_batched_over_env"] = c["batched_n"]
    rob, rl = r["robustness"], r["rl"]
    values["robustness_over_single"] = rob["batched_episodes_per_s"] / rob["single_episodes_per_s"]
    at["robustness_over_single"] = rob["chunk"]
    for algo in RL_STEPS:
        e = rl[algo]
        values[f"{algo}_over_pendulum"] = e["residual_fs_agent_steps_per_s"] / e["pendulum_agent_steps_per_s"]
        at[f"{algo}_over_pendulum"] = e["n_envs"]
    quick = r["settings"]["quick"]
    out: dict[str, Any] = {}
    for name, (op, bound, what) in TARGETS.items():
        value = values[name]
        defined = TARGET_SIZES[name]
        met = None if value is None else (value <= bound if op == "<=" else value >= bound)
        if at[name] != defined or (quick and name in WORKLOAD_TARGETS):
            met = None  # measured at another size than the target's (or --quick's short workloads): does not apply
        out[name] = {"value": value, "target": f"{op} {bound:g}", "met": met, "what": what, "n": at[name],
                     "defined_at": defined}  # fmt: skip
    return out


# --- output ------------------------------------------------------------------------------------
def format_table(r: dict[str, Any]) -> str:
    """The results as a plain-text table."""
    m = r["machine"]
    lines = [
        f"machine: {m['processor']}, {m['cpus']} CPUs, Python {m['python']}, numpy {m['numpy']}, "
        f"pinocchio {m['pinocchio']}, mujoco {m['mujoco']}; load {m.get('load_average_1min', float('nan')):.2f}",
        f"medians of {r['settings']['repeats']} interleaved repeats, batched with {r['settings']['threads']} thread(s)",
        "",
        f"{'case':<28} {'us/env-step':>12} {'env-steps/s':>12}",
    ]

    def row(name: str, e: dict[str, Any]) -> None:
        if "us_per_env_step" in e:
            lines.append(f"{name:<28} {e['us_per_env_step']:>12.2f} {e['env_steps_per_s']:>12.0f}")
        else:
            lines.append(f"{name:<28} {'skipped':>12}")

    row(f"{ENV_ID} single", r["single_env"])
    for n in r["batched"]:
        row(f"batched N={n}", r["batched"][n])
        row(f"SyncVectorEnv N={n}", r["sync"][n])
    for n, e in r["batched_randomized"].items():
        row(f"batched N={n} randomized", e)
    for peer, e in r["peers"].items():
        row(peer, e)
    p = r["pinocchio"]
    lines.append(f"{'Pinocchio calls of a step':<28} {p['single_step_us']:>12.2f}")
    lines.append(f"{'abaInParallel x2, N=' + str(p['batched_n']):<28} {p['batched_aba_us_per_env_step']:>12.2f}")
    lines.append(f"{'FS controller predict':<28} {r['fs_controller']['us_per_predict']:>12.2f}")
    for name, c in r["controllers"].items():
        lines.append(f"{name + ' predict':<28} {c['single_us_per_predict']:>12.2f}")
        lines.append(f"{name + ' predict N=' + str(c['batched_n']):<28} {c['batched_us_per_env']:>12.2f}")
    lines.append(f"{'FS episode (s, 4 s sim)':<28} {r['fs_episode']['seconds']:>12.3f}")
    rob = r["robustness"]
    lines.append(f"{'robustness episodes/s':<28} {rob['batched_episodes_per_s']:>12.2f}  batched chunk of {rob['chunk']}")
    lines.append(f"{'':<28} {rob['single_episodes_per_s']:>12.2f}  single-env episodes")
    for algo, e in r["rl"].items():
        lines.append(f"{algo.upper() + ' agent steps/s':<28} {e['residual_fs_agent_steps_per_s']:>12.0f}  residual over FS, "
                     f"{e['n_envs']} batched envs")  # fmt: skip
        lines.append(f"{'':<28} {e['pendulum_agent_steps_per_s']:>12.0f}  Pendulum-v1 x {e['n_envs']}")
    width = max(26, *(len(name) for name in r["targets"]))
    lines += ["", f"{'target':<{width}} {'measured':>10} {'target':>8}  met"]
    for name, t in r["targets"].items():
        value = "n/a" if t["value"] is None else f"{t['value']:.2f}"
        met = "n/a" if t["met"] is None else ("yes" if t["met"] else "NO")
        where = f"target at {_size_label(name)} = {t['defined_at']}, measured at {t['n']}"
        if t["met"] is None and t["value"] is not None and t["n"] == t["defined_at"]:
            where += ", with --quick's shortened job"
        lines.append(f"{name:<{width}} {value:>10} {t['target']:>8}  {met:<4} ({t['what']}; {where})")
    return "\n".join(lines)


def plot(r: dict[str, Any], path: str) -> None:
    """Cost per env-step against N for the batched env and SyncVectorEnv, with the single-env and peer lines."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.add_subplot(111)
    ns = [int(n) for n in r["batched"]]
    ax.plot(ns, [r["batched"][str(n)]["us_per_env_step"] for n in ns], "o-", label="batched vector env")
    ax.plot(ns, [r["sync"][str(n)]["us_per_env_step"] for n in ns], "s-", label="SyncVectorEnv of single envs")
    for n, e in r["batched_randomized"].items():
        ax.plot([int(n)], [e["us_per_env_step"]], "x", color="tab:blue", ms=8, label="batched, randomized plants")
    ax.axhline(r["single_env"]["us_per_env_step"], color="k", ls="--", lw=1, label=f"{ENV_ID} single env")
    reacher = r["peers"].get("Reacher-v5", {})
    if "us_per_env_step" in reacher:
        ax.axhline(reacher["us_per_env_step"], color="tab:red", ls=":", lw=1.2, label="Reacher-v5 (MuJoCo)")
    ax.axhline(r["pinocchio"]["single_step_us"], color="tab:gray", ls="-.", lw=1, label="Pinocchio calls of a step")
    ax.plot([r["pinocchio"]["batched_n"]], [r["pinocchio"]["batched_aba_us_per_env_step"]], "v", color="tab:green",
            label="2 abaInParallel per env-step")  # fmt: skip
    bound = TARGETS["batched_over_floor"][1]
    ax.plot([r["pinocchio"]["batched_n"]], [bound * r["pinocchio"]["batched_aba_us_per_env_step"]], "_", color="tab:green",
            ms=14, label=f"target: {bound:g} x the abaInParallel floor")  # fmt: skip
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("number of envs N")
    ax.set_ylabel("cost per env-step (us)")
    ax.set_title("PumaImpedance-v0 step cost", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})

