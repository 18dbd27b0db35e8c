"""Reinforcement learning for ``PSP3-v0`` with Stable-Baselines3 (the optional ``rl`` extra).

``psp3-train`` (:mod:`controllers.rl.train`) trains SAC, TD3 or PPO, or SB3-contrib's
RecurrentPPO, TQC or CrossQ, optionally as a residual on top of a zoo controller, and
writes one model folder (``psp3-train tune``, :mod:`controllers.rl.tune`, searches its
hyperparameters with Optuna); ``controllers.make("rl:PATH")``
(:class:`controllers.rl.agent.RLController`) turns that folder into a zoo controller.

Nothing here imports Stable-Baselines3 or torch at module level: they are imported
through :func:`require_sb3` when a model is trained or loaded, so that the rest of the
project works without the extra.
"""

from __future__ import annotations

import importlib
from types import ModuleType

INSTALL_HINT = 'pip install torch==2.13.0 && pip install -e ".[rl]"'
"""How to install the ``rl`` extra (CPU torch first, then Stable-Baselines3)."""


def require_sb3() -> ModuleType:
    """The ``stable_baselines3`` module; ImportError with the install command if it (or torch) is missing."""
    try:
        return importlib.import_module("stable_baselines3")
    except ImportError as exc:
        raise ImportError(f"reinforcement learning needs the 'rl' extra (Stable-Baselines3 and torch), "
                          f"which is not installed ({exc}); install it with: {INSTALL_HINT}") from exc
