"""Registers ``PumaImpedance-v0`` with Gymnasium without importing the simulator.

Gymnasium 1.x removed the ``gymnasium.envs`` entry-point plugin system, so
``gym.make("PumaImpedance-v0")`` in a fresh interpreter would not find the env.
The installed ``puma_impedance_env.pth`` calls :func:`install` at interpreter start:
it registers the env as soon as ``gymnasium.envs`` has been imported (now, or later
through a light import hook).  Registration only stores entry-point strings; the
simulator (Pinocchio, NumPy) is imported when the env is made.  On Gymnasium 0.x the
``gymnasium.envs`` entry point in ``pyproject.toml`` calls :func:`register_envs`.
"""

from __future__ import annotations

import sys

ENV_ID = "PumaImpedance-v0"

REGISTRATION = {
    "id": ENV_ID,
    "entry_point": "puma_impedance_env.env:PumaImpedanceEnv",
    # gym.make_vec(ENV_ID, num_envs=N) builds the batched vector env (one call steps all N)
    "vector_entry_point": "puma_impedance_env.vector_env:PumaImpedanceVectorEnv",
    "max_episode_steps": 4000,
}


def register_envs() -> None:
    """Register the project's envs with Gymnasium (idempotent)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(**REGISTRATION)


class _RegisterAfterGymnasium:
    """Meta-path finder that runs :func:`register_envs` right after ``gymnasium.envs`` executes."""

    target = "gymnasium.envs"

    def find_spec(self, fullname, path=None, target=None):  # noqa: ANN001
        if fullname != self.target:
            return None
        from importlib.machinery import PathFinder

        spec = PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return None
        loader = spec.loader
        original = loader.exec_module

        def exec_module(module):  # noqa: ANN001
            original(module)
            try:
                register_envs()
            finally:
                if self in sys.meta_path:
                    sys.meta_path.remove(self)

        loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec

    def invalidate_caches(self) -> None:
        pass


def install() -> None:
    """Arrange for :func:`register_envs` to run once Gymnasium's env registry exists."""
    if "gymnasium.envs" in sys.modules:
        register_envs()
        return
    if not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasium())
