"""Hyperparameters: the per-algorithm file (``hyperparams.yml``) and command-line overrides."""

from __future__ import annotations

import ast
import importlib.resources
import inspect
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controllers.rl.settings import ON_POLICY
from psp3_gym.validation import integer, number

HYPERPARAMS_FILE = importlib.resources.files("controllers.rl") / "hyperparams.yml"
"""The package's default hyperparameters (a package resource, also inside an installed wheel)."""

NOISE_TYPES = ("normal", "ornstein-uhlenbeck")
"""Exploration noises of the off-policy algorithms (``noise_type``)."""

OWN_KEYS = ("n_timesteps", "n_envs", "normalize", "noise_type", "noise_std")
"""Keys handled by ``psp3-train``; all others go to the algorithm's constructor."""

_NOT_SET_HERE = ("self", "env", "seed", "verbose", "device", "action_noise", "tensorboard_log", "_init_setup_model")


def _real(low: float, high: float = float("inf"), *, low_open: bool = False) -> Callable[[str, Any], float]:
    return lambda name, value: number(name, value, low, high, low_open=low_open)


def _int(low: int) -> Callable[[str, Any], int]:
    return lambda name, value: integer(name, value, low)


AUTOMATIC_ENTROPY = ("sac", "tqc", "crossq")
"""Algorithms whose ``ent_coef`` may be automatic."""


def _automatic(value) -> bool:
    """An automatic entropy coefficient: ``"auto"`` or ``"auto_<initial value>"`` (checked by the algorithm)."""
    return isinstance(value, str) and (value == "auto" or value.startswith("auto_"))


CHECKS: dict[str, Callable[[str, Any], Any]] = {
    "learning_rate": _real(0.0, low_open=True), "gamma": _real(0.0, 1.0, low_open=True), "gae_lambda": _real(0.0, 1.0),
    "tau": _real(0.0, 1.0, low_open=True), "clip_range": _real(0.0, low_open=True), "vf_coef": _real(0.0),
    "max_grad_norm": _real(0.0, low_open=True), "target_policy_noise": _real(0.0), "target_noise_clip": _real(0.0),
    "ent_coef": _real(0.0), "batch_size": _int(1), "n_steps": _int(1), "n_epochs": _int(1), "buffer_size": _int(1),
    "learning_starts": _int(0), "train_freq": _int(1), "gradient_steps": _int(-1), "policy_delay": _int(1),
    "target_update_interval": _int(1), "top_quantiles_to_drop_per_net": _int(0),
}
"""Range checks of the numeric constructor arguments (anything else is checked by building the model)."""


@dataclass(frozen=True)
class Hyperparams:
    """Resolved hyperparameters of one run.

    Attributes:
        n_timesteps: policy steps to train for.
        n_envs: training envs stepped together.
        normalize: ``VecNormalize`` keyword arguments, or None for no normalisation.
        noise_type: exploration noise of an off-policy algorithm, or None.
        noise_std: its standard deviation, in units of the [-1, 1] action.
        kwargs: keyword arguments of the algorithm's constructor.
    """

    n_timesteps: int
    n_envs: int
    normalize: dict[str, Any] | None
    noise_type: str | None
    noise_std: float
    kwargs: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The flat form of the file (``normalize: false`` when off)."""
        own = {"n_timesteps": self.n_timesteps, "n_envs": self.n_envs,
               "normalize": False if self.normalize is None else self.normalize}
        if self.noise_type is not None:
            own.update(noise_type=self.noise_type, noise_std=self.noise_std)
        return {**own, **self.kwargs}


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``["learning_rate=1e-3", "policy_kwargs={'net_arch': [64, 64]}"]`` as a dict.

    Values are read as Python literals (numbers, booleans, None, lists, dicts, quoted
    strings); anything else is kept as a string (``policy=MlpPolicy``).
    ValueError for an item without ``=`` or with an empty key.
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"hyperparams must be given as KEY=VALUE, got {item!r}")
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            value = text
        overrides[key.strip()] = value
    return overrides


def read_file(path: str | Path | None = None, kind: str = "hyperparameter file") -> dict[str, dict[str, Any]]:
    """The hyperparameter file ``path`` (default :data:`HYPERPARAMS_FILE`), or another per-algorithm
    YAML file of that ``kind`` (named in the errors): algorithm -> mapping.

    FileNotFoundError if it is missing, ValueError if it is not such a YAML mapping.
    """
    try:
        import yaml
    except ImportError as exc:
        from controllers.rl import INSTALL_HINT
        raise ImportError(f"reading {path or HYPERPARAMS_FILE} needs PyYAML (part of the 'rl' extra): "
                          f"{INSTALL_HINT}") from exc
    path = Path(path) if path is not None else HYPERPARAMS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no {kind} at {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not valid YAML ({exc})") from exc
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ValueError(f"{kind} {path} must map each algorithm name to a mapping")
    return data


def constructor_keys(algo: str) -> list[str]:
    """Hyperparameters the algorithm's constructor accepts from the file (imports Stable-Baselines3)."""
    from controllers.rl.settings import algorithm_class

    params = inspect.signature(algorithm_class(algo).__init__).parameters
    return [name for name in params if name not in _NOT_SET_HERE]


def resolve(algo: str, overrides: dict[str, Any] | None = None, path: str | Path | None = None) -> Hyperparams:
    """``algo``'s entry of the file at ``path``, updated with ``overrides``, checked.

    ValueError naming the key and the accepted ones for an unknown key or a bad value.
    """
    entries = read_file(path)
    if algo not in entries:
        raise ValueError(f"{path or HYPERPARAMS_FILE} has no entry for {algo!r}; it has {', '.join(entries)}")
    merged = {**entries[algo], **(overrides or {})}
    accepted = constructor_keys(algo)
    unknown = [key for key in merged if key not in OWN_KEYS and key not in accepted]
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {', '.join(map(repr, unknown))} for {algo}; "
                         f"accepted: {', '.join(OWN_KEYS + tuple(accepted))}")
    for key in ("n_timesteps", "n_envs"):
        if key not in merged:
            raise ValueError(f"hyperparameter {key} is missing for {algo}")
    normalize = merged.pop("normalize", False)
    if normalize is True:
        normalize = {}
    if normalize is not False and not isinstance(normalize, dict):
        raise ValueError(f"hyperparameter normalize must be true, false or a mapping of VecNormalize "
                         f"arguments, got {normalize!r}")
    noise_type = merged.pop("noise_type", None)
    noise_std = merged.pop("noise_std", 0.1)
    if noise_type is not None:
        if algo in ON_POLICY or noise_type not in NOISE_TYPES:
            raise ValueError(f"hyperparameter noise_type must be one of {', '.join(NOISE_TYPES)} "
                             f"(off-policy algorithms only), got {noise_type!r} for {algo}")
        noise_std = number("hyperparameter noise_std", noise_std, 0.0, low_open=True)
    for key, check in CHECKS.items():
        if key in merged and not (key == "ent_coef" and algo in AUTOMATIC_ENTROPY and _automatic(merged[key])):
            merged[key] = check(f"hyperparameter {key}", merged[key])
    return Hyperparams(n_timesteps=integer("hyperparameter n_timesteps", merged.pop("n_timesteps"), 1),
                       n_envs=integer("hyperparameter n_envs", merged.pop("n_envs"), 1),
                       normalize=None if normalize is False else normalize,
                       noise_type=noise_type, noise_std=float(noise_std), kwargs=merged)
