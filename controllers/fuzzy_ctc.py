"""Fuzzy computed-torque controllers: type-1 (``t1-fctc``) and interval type-2 (``it2-fctc``).

Fuzzy approximators of the 21 elements of ``M`` (9), ``C`` (9) and ``G`` (3) replace the
model (paper Sec. 3, DESIGN section 3). Their outputs stay intervals; the torque interval
follows from interval arithmetic (Corollary 1) and only its midpoint is applied.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from controllers.base import Controller
from controllers.classic import CTCController, _check_gain, _matvec, servo_acceleration
from controllers.fuzzy import IntervalFuzzySystem
from controllers.rule_learning import RuleReport, fit_fuzzy_system
from psp3_gym.noise import perturb_model
from psp3_gym.references import make_reference

FILE_FORMAT = "psp3-fuzzy-ctc-1"


def fuzzy_inputs(observation: np.ndarray) -> np.ndarray:
    """The approximators' inputs ``(q1-q2, q1-q3, dq1-dq2, dq1-dq3)`` (m, m/s), (..., 4)."""
    obs = np.asarray(observation, dtype=np.float64)
    return obs[..., [0, 0, 3, 3]] - obs[..., [1, 2, 4, 5]]


def record_training_data(reference="ellipse", training_noise: float = 0.0, seed: int = 0,
                         kp: float = 100.0, kd: float = 10.0, env_kwargs: dict | None = None):
    """Run the CTC on ``reference`` in a noise-free loop and record the approximators' data.

    Returns ``X`` (T, 4) inputs and ``Y`` (T, 21) targets: the env's model at each
    observed state (``M`` row-major, ``C`` row-major, ``G``) with Eq. 17 noise of level
    ``training_noise`` drawn from ``numpy.random.default_rng(seed)``.
    """
    from psp3_gym.env import PSP3Env

    env = PSP3Env(noise_level=0.0, reference=reference, **(env_kwargs or {}))
    ctc = CTCController(kp, kd)
    obs, info = env.reset(seed=seed)
    observations, Ms, Cs, Gs = [], [], [], []
    done = False
    while not done:
        model = info["model"]
        observations.append(obs)
        Ms.append(model["M"]), Cs.append(model["C"]), Gs.append(model["G"])
        action, _ = ctc.predict(obs, model=model)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    M, C, G = perturb_model(np.array(Ms), np.array(Cs), np.array(Gs), training_noise, np.random.default_rng(seed))
    Y = np.concatenate([M.reshape(-1, 9), C.reshape(-1, 9), G], axis=1)
    return fuzzy_inputs(np.array(observations)), Y


class FuzzyCTC(Controller):
    """CTC whose ``M, C, G`` come from fuzzy approximators learned from noisy model data.

    Args:
        type2: interval type-2 (``it2-fctc``) if True, type-1 (``t1-fctc``) if False; the
            type-1 controller is the same system with zero blur and zero consequent spread.
        kp, kd: servo gains, 1/s^2 and 1/s (paper: 100, 10).
        n_sets: Gaussian sets per input (paper: 2, so 16 rules).
        blur_fraction: IT2 mean blur as a fraction of the sub-domain length (paper: 0.1).
        spread_factor: IT2 consequent half-width per unit of training noise and of ``|c|``.
        method: rule learning, ``"max"`` (the paper's look-up table: each rule keeps its
            highest-degree sample) or ``"mean"`` (degree-weighted mean per rule).
        uncertainty_threshold: flag steps whose torque-interval width exceeds this, N.

    After each step ``torque_interval`` holds the (lower, upper) torque (N) and
    ``uncertainty_exceeded`` whether any width exceeded the threshold.
    """

    uses_model = False
    requires_fit = True
    methods = ("max", "mean")

    def __init__(self, type2: bool = True, kp: float = 100.0, kd: float = 10.0, n_sets: int = 2,
                 blur_fraction: float = 0.1, spread_factor: float = 1.0, method: str = "max",
                 uncertainty_threshold: float | None = None):
        if method not in self.methods:
            raise ValueError(f"method must be one of {', '.join(map(repr, self.methods))}, got {method!r}")
        if not isinstance(n_sets, (int, np.integer)) or n_sets < 1:
            raise ValueError(f"n_sets must be an integer >= 1, got {n_sets!r}")
        self.type2 = bool(type2)
        self.kp, self.kd = _check_gain("kp", kp), _check_gain("kd", kd)
        self.n_sets, self.method = int(n_sets), method
        self.blur_fraction = _check_gain("blur_fraction", blur_fraction) if self.type2 else 0.0
        self.spread_factor = _check_gain("spread_factor", spread_factor) if self.type2 else 0.0
        self.uncertainty_threshold = None if uncertainty_threshold is None else \
            _check_gain("uncertainty_threshold", uncertainty_threshold)
        self.system: IntervalFuzzySystem | None = None
        self.training: dict = {}
        self.torque_interval: tuple[np.ndarray, np.ndarray] | None = None
        self.uncertainty_exceeded = False

    @property
    def name(self) -> str:  # type: ignore[override]
        return "it2-fctc" if self.type2 else "t1-fctc"

    def fit(self, reference="ellipse", training_noise: float = 0.0, seed: int = 0,
            env_kwargs: dict | None = None) -> RuleReport:
        """Learn the approximators from a noise-free CTC run on ``reference`` whose recorded
        matrices carry Eq. 17 noise of level ``training_noise`` (seeded by ``seed``)."""
        X, Y = record_training_data(reference, training_noise, seed, self.kp, self.kd, env_kwargs)
        ref = make_reference(reference)
        return self.fit_data(X, Y, training_noise, settings={
            "reference": ref.name, "reference_duration": ref.duration, "seed": int(seed),
            "env_kwargs": env_kwargs or {}})

    def fit_data(self, X: np.ndarray, Y: np.ndarray, training_noise: float, settings: dict | None = None) -> RuleReport:
        """Learn the approximators from recorded inputs ``X`` (T, 4) and targets ``Y`` (T, 21)."""
        self.system, report = fit_fuzzy_system(
            X, Y, n_sets=self.n_sets, blur_fraction=self.blur_fraction, noise_level=float(training_noise),
            spread_factor=self.spread_factor, method=self.method)
        self.training = {"training_noise": float(training_noise), **(settings or {})}
        return report

    def model_intervals(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper approximations of the 21 model elements at ``observation``."""
        if self.system is None:
            raise RuntimeError(f"{self.name} is not fitted: call fit() or FuzzyCTC.load() first")
        return self.system.evaluate(fuzzy_inputs(observation))

    def _act(self, observation, model):
        lower, upper = self.model_intervals(observation)
        servo, dq = servo_acceleration(observation, self.kp, self.kd)
        lead = lower.shape[:-1]
        mid = 0.5 * (lower + upper)
        torque = (_matvec(mid[..., 0:9].reshape(lead + (3, 3)), servo)
                  + _matvec(mid[..., 9:18].reshape(lead + (3, 3)), dq) + mid[..., 18:21])
        if self.system.is_type1:
            spread = np.zeros_like(torque)
        else:  # Corollary 1: spread = sum |a_i| s_i
            rad = 0.5 * (upper - lower)
            spread = (_matvec(rad[..., 0:9].reshape(lead + (3, 3)), np.abs(servo))
                      + _matvec(rad[..., 9:18].reshape(lead + (3, 3)), np.abs(dq)) + rad[..., 18:21])
        self.torque_interval = (torque - spread, torque + spread)
        self.uncertainty_exceeded = self.uncertainty_threshold is not None and \
            bool(np.any(2 * spread > self.uncertainty_threshold))
        return torque

    @property
    def torque_width(self) -> np.ndarray | None:
        """Width of the last torque interval, N: a live measure of model uncertainty."""
        return None if self.torque_interval is None else self.torque_interval[1] - self.torque_interval[0]

    def config(self) -> dict:
        return {"name": self.name, "kp": self.kp, "kd": self.kd, "n_sets": self.n_sets,
                "blur_fraction": self.blur_fraction, "spread_factor": self.spread_factor, "method": self.method,
                "uncertainty_threshold": self.uncertainty_threshold, "training": self.training}

    def save(self, path: str | Path) -> Path:
        """Write the fitted controller (rules and settings) to ``path`` (.npz)."""
        if self.system is None:
            raise RuntimeError(f"{self.name} is not fitted: nothing to save")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f"system_{k}": np.asarray(v) for k, v in self.system.to_dict().items()}
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=path.name, suffix=".tmp", delete=False) as fh:
            np.savez(fh, format=np.array(FILE_FORMAT), config=np.array(json.dumps(self.config())), **arrays)
        os.replace(fh.name, path)  # atomic: a reader never sees a half-written file
        return path

    @classmethod
    def load(cls, path: str | Path) -> "FuzzyCTC":
        """Read a controller written by :meth:`save`; ValueError if the file is not one."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["format"]) != FILE_FORMAT:
                    raise ValueError(f"format {str(data['format'])!r}")
                config = json.loads(str(data["config"]))
                system = {k[len("system_"):]: data[k] for k in data.files if k.startswith("system_")}
        except FileNotFoundError:
            raise
        except Exception as exc:
            raise ValueError(f"{path} is not a fuzzy CTC file written by FuzzyCTC.save ({exc})") from exc
        training = config.pop("training")
        ctrl = cls(type2=config.pop("name") == "it2-fctc", **config)
        ctrl.system = IntervalFuzzySystem.from_dict(system)
        ctrl.training = training
        return ctrl
