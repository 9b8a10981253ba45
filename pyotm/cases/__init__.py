"""Validation cases and their registry (:mod:`pyotm.cases.base`): each supplies geometry, a
material, boundary conditions and the quantities to record; the solver knows nothing about them
(shared/design/ARCHITECTURE.md). ``pyotm cases`` lists them.

- :mod:`pyotm.cases.cap` — the Campbell et al. (2007) explosively driven 304L spherical cap of
  the paper, §3 (geometry in :mod:`~pyotm.cases.cap.spherical_cap`, build in
  :mod:`~pyotm.cases.cap.problem`).
- :mod:`pyotm.cases.taylor` — the Taylor bar: a copper cylinder onto a rigid wall.
- :mod:`pyotm.cases.kalthoff` — the Kalthoff–Winkler plate: edge impact, brittle eigenerosion.
"""

from .base import Case, CaseDefinition, case_names, get_case, register

__all__ = ["Case", "CaseDefinition", "case_names", "get_case", "register"]

#: the modules that register the built-in cases, in the order ``pyotm cases`` lists them
BUILTIN = ("cap", "taylor", "kalthoff")


def _load_builtin_cases() -> None:
    import importlib

    for name in BUILTIN:
        importlib.import_module(f"{__name__}.{name}")
