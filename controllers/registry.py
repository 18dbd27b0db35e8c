"""Build any controller of the zoo by name."""

from __future__ import annotations

from typing import Callable

from controllers.base import Controller


def _pd(**kw):
    from controllers.classic import PDController
    return PDController(**kw)


def _ctc(**kw):
    from controllers.classic import CTCController
    return CTCController(**kw)


def _t1(**kw):
    from controllers.fuzzy_ctc import FuzzyCTC
    return FuzzyCTC(type2=False, **kw)


def _it2(**kw):
    from controllers.fuzzy_ctc import FuzzyCTC
    return FuzzyCTC(type2=True, **kw)


CONTROLLERS: dict[str, Callable[..., Controller]] = {"pd": _pd, "ctc": _ctc, "t1-fctc": _t1, "it2-fctc": _it2}
"""Controller factories by registry name."""

RL_PREFIX = "rl:"


def available() -> list[str]:
    """Registry names, plus the ``rl:PATH`` form for a trained Stable-Baselines3 model."""
    return list(CONTROLLERS) + [RL_PREFIX + "PATH"]


def make(name: str, **params) -> Controller:
    """The controller registered as ``name`` built with ``params`` (its constructor's arguments).

    ``rl:PATH`` loads a model trained by ``psp3-train`` from ``PATH``.
    """
    if isinstance(name, str) and name.startswith(RL_PREFIX):
        if params:
            raise ValueError(f"{RL_PREFIX}PATH takes no parameters (its settings are saved with the model), "
                             f"got {sorted(params)}")
        from controllers.rl.agent import RLController
        return RLController.load(name[len(RL_PREFIX):])
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid names are {', '.join(available())}")
    return CONTROLLERS[name](**params)
