"""One run: build (or reuse) the controller, drive one episode of ``PSP3Env``, measure it.

A run is fully defined by its :class:`RunSpec`; seed ``s`` seeds the env (its Eq. 17
model noise) and, for the fuzzy controllers, the training run and training noise.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import controllers
from controllers.fuzzy_ctc import FuzzyCTC
from evaluate import storage
from evaluate.measures import MEASURES, Episode, summarize
from psp3_gym.env import PSP3Env
from psp3_gym.noise import perturb_model
from psp3_gym.references import HarmonicReference, make_reference

FUZZY = ("t1-fctc", "it2-fctc")
"""Controllers trained per noise level and seed; they have a rule-learning ``method``."""


@dataclass(frozen=True)
class RunSpec:
    """One seeded episode.

    controller: registry name. method: rule learning of a fuzzy controller (``"max"``
    or ``"mean"``), None otherwise. noise: Eq. 17 alpha of the env and of the fuzzy
    training data. seed: env and training seed. reference: reference name. duration:
    reference length in s (None: the reference's own). timing: the run is executed
    alone, for the step-time measure (Table 3).
    """

    controller: str
    method: str | None
    noise: float
    seed: int
    reference: str = "ellipse"
    duration: float | None = None
    timing: bool = False

    @property
    def reference_tag(self) -> str:
        """Reference name, with ``-d<duration>`` when shortened."""
        return self.reference if self.duration is None else f"{self.reference}-d{self.duration:g}"

    @property
    def key(self) -> str:
        """Unique, file-name safe name of the run."""
        name = self.controller.replace(":", "-").replace("/", "_")
        parts = [name] + ([self.method] if self.method else []) + [self.reference_tag, f"a{self.noise:g}",
                                                                     f"s{self.seed}"]
        return "-".join(parts) + ("-timing" if self.timing else "")

    def make_reference(self) -> HarmonicReference:
        """The reference, shortened to ``duration`` if given."""
        reference = make_reference(self.reference)
        return reference if self.duration is None else dataclasses.replace(reference, duration=self.duration)


def model_path(out: Path, spec: RunSpec) -> Path:
    """File of the fuzzy controller trained for ``spec`` (shared by its timing run)."""
    name = f"{spec.controller}-{spec.method}-{spec.reference_tag}-a{spec.noise:g}-s{spec.seed}.npz"
    return Path(out) / "models" / name


def fuzzy_controller(spec: RunSpec, out: Path) -> tuple[FuzzyCTC, dict]:
    """The fuzzy controller of ``spec``: loaded from the output folder's model file, or
    trained (``training_noise = spec.noise``, ``seed = spec.seed``) and saved there.
    Returns it and a note ``{"file", "trained", "rules"}`` for the run record."""
    path = model_path(out, spec)
    note = {"file": str(path.relative_to(out)), "trained": False, "rules": None}
    if path.exists():
        try:
            return FuzzyCTC.load(path), note
        except ValueError as exc:
            warnings.warn(f"{path} is unreadable ({exc}); retraining", stacklevel=2)
    ctrl = controllers.make(spec.controller, method=spec.method)
    report = ctrl.fit(reference=spec.make_reference(), training_noise=spec.noise, seed=spec.seed)
    ctrl.save(path)
    note.update(trained=True, rules=report.summary())
    return ctrl, note


def run_episode(env: PSP3Env, controller: controllers.Controller, seed: int) -> Episode:
    """Drive one episode from ``env.reset(seed=seed)`` to its end.

    The step time is the wall time of ``predict``; for a model-based controller it also
    includes evaluating the exact ``M, C, G`` at the observed state and their Eq. 17
    perturbation (the work the env does for it; the controller acts on the env's own
    noisy model ``info["model"]``). One untimed call before the episode warms up
    compiled code and caches, as a real-time loop would.
    """
    obs, info = env.reset(seed=seed)
    robot, noise = env.robot, env.sim.noise_level
    timing_rng = np.random.default_rng(seed)
    perturb_model(*robot.dynamics(obs[0:3], obs[3:6]), noise, timing_rng)
    controller.predict(obs, model=info["model"])
    controller.reset()
    rows: dict[str, list] = {k: [] for k in ("tip", "tip_ref", "tip_error", "q", "q_ref", "tau", "step_time", "width")}
    terminated = truncated = False
    while not (terminated or truncated):
        start = time.perf_counter()
        if controller.uses_model:
            perturb_model(*robot.dynamics(obs[0:3], obs[3:6]), noise, timing_rng)
        action, _ = controller.predict(obs, model=info["model"])
        rows["step_time"].append(time.perf_counter() - start)
        rows["width"].append(getattr(controller, "torque_width", None))
        obs, _, terminated, truncated, info = env.step(action)
        for k in ("tip", "tip_ref", "tip_error", "tau"):
            rows[k].append(info[k])
        rows["q"].append(obs[0:3])
        rows["q_ref"].append(obs[6:9])
    width = None if rows["width"][0] is None else np.array(rows["width"])
    return Episode(*(np.array(rows[k]) for k in ("tip", "tip_ref", "tip_error", "q", "q_ref", "tau", "step_time")),
                   torque_width=width, terminated=bool(terminated))


def execute(spec: RunSpec, out: Path, trace: bool = False) -> dict:
    """Run ``spec`` and return its record: the spec, ``key``, ``status`` (``"ok"`` or
    ``"error"`` with the traceback in ``error``; an error never propagates), ``steps``,
    ``terminated``, the measures, ``wall_time_s``, the controller config, the fuzzy
    model note and the warnings raised. With ``trace`` the tip path is stored too."""
    out = Path(out)
    record = {**dataclasses.asdict(spec), "key": spec.key, "status": "ok", "error": None, "steps": None,
              "terminated": None, **dict.fromkeys(MEASURES), "wall_time_s": None, "config": None, "model": None,
              "warnings": []}
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ctrl = controllers.make(spec.controller, **({"method": spec.method} if spec.method else {}))
            if ctrl.requires_fit:
                ctrl, record["model"] = fuzzy_controller(spec, out)
            env = PSP3Env(noise_level=spec.noise, reference=spec.make_reference())
            episode = run_episode(env, ctrl, spec.seed)
            record.update(summarize(episode), steps=len(episode.tip_error), terminated=episode.terminated,
                          config=ctrl.config())
            if trace:
                storage.save_trace(out, spec.key, episode.tip, episode.tip_ref)
        except Exception:  # a failed run is recorded, never lost with the others
            record.update(status="error", error=traceback.format_exc())
    record["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    record["wall_time_s"] = time.perf_counter() - start
    return record
