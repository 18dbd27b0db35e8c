"""A zoo of controllers for ``PSP3-v0`` behind one ``predict`` interface.

``controllers.make("it2-fctc")`` builds one by name; see :mod:`controllers.registry`.
"""

from controllers.base import Controller, split_observation
from controllers.classic import CTCController, PDController
from controllers.registry import available, make

__all__ = ["Controller", "split_observation", "PDController", "CTCController", "available", "make"]
