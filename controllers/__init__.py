"""A zoo of controllers for ``PSP3-v0`` behind one ``predict`` interface.

``controllers.make("it2-fctc")`` builds one by name, ``controllers.register(name, entry_point=...)``
adds one; see :mod:`controllers.registry`.
"""

from controllers.base import Controller, split_observation
from controllers.classic import CTCController, PDController, PDGravityController, PIDGravityController
from controllers.registry import ControllerSpec, available, make, register, spec

__all__ = ["CTCController", "Controller", "ControllerSpec", "PDController", "PDGravityController", "PIDGravityController",
           "available", "make", "register", "spec", "split_observation"]
