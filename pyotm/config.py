"""Run configuration: defaults, TOML files, command-line overrides, validation.

A configuration is a two-level mapping ``{section: {key: value}}``; every key a run accepts is in
:data:`DEFAULTS` (``None`` means "not set"), except ``[material]`` and ``[drive]``, whose keys are
the parameters of the material model and of the drive law and are validated by them.
All values are SI (metres, seconds, pascals, kelvin); names carry the unit where it is not
obvious. Errors are :class:`pyotm.errors.UserError` naming the section, key and value.
"""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

from .erosion import C_UNIFORM_STRAIN, EPSILON_RULES
from .errors import UserError

DEFAULTS: dict[str, dict] = {
    "case": {"name": "cap"},
    "resolution": {"preset": "default", "spacing_m": None, "layers": None},
    "geometry": {"radius_of_curvature_m": 0.200, "in_plane_radius_m": 0.092, "thickness_m": 0.003,
                 "surface": "mid"},
    "material": {},
    "drive": {"mode": "calibrated", "surface": "exposed"},
    "erosion": {"enabled": True, "C": C_UNIFORM_STRAIN, "epsilon_rule": "geometric-mean",
                "epsilon_over_spacing": 1.2, "macroscopic_length_m": None},
    "solver": {"gamma": 1.8, "tol0": 1e-6, "cfl": 0.3, "skin": 0.15},
    "run": {"t_end_s": 40e-6, "frames": 20, "checkpoint_interval_s": 120.0, "threads": None},
}

#: sections whose keys are checked by the objects they configure, not here
FREE_SECTIONS = ("material", "drive")

_TYPES = {bool: (bool,), int: (int,), float: (int, float), str: (str,)}
_SCHEMA_TYPES = {"spacing_m": float, "layers": int, "threads": int, "macroscopic_length_m": float}


def defaults() -> dict:
    return copy.deepcopy(DEFAULTS)


def merge(config: dict, overrides: dict, source: str) -> dict:
    """``config`` updated with ``overrides`` (same two-level shape); unknown keys raise."""
    result = copy.deepcopy(config)
    if not isinstance(overrides, dict):
        raise UserError(f"{source}: the configuration must be a table of sections")
    for section, table in overrides.items():
        if section not in DEFAULTS:
            raise UserError(f"{source}: unknown section [{section}]; known: {', '.join(DEFAULTS)}")
        if not isinstance(table, dict):
            raise UserError(f"{source}: [{section}] must be a table, got {table!r}")
        for key, value in table.items():
            if section not in FREE_SECTIONS:
                _check(section, key, value, source)
            result[section][key] = value
    return result


def _check(section: str, key: str, value, source: str) -> None:
    known = DEFAULTS[section]
    if key not in known:
        raise UserError(f"{source}: unknown parameter {key!r} in [{section}]; known: {', '.join(known)}")
    default = known[key]
    expected = _SCHEMA_TYPES.get(key, type(default))
    if value is None:
        return
    if isinstance(value, bool) and expected is not bool:
        raise UserError(f"{source}: [{section}] {key} = {value!r} must be a {expected.__name__}")
    if not isinstance(value, _TYPES[expected]):
        raise UserError(f"{source}: [{section}] {key} = {value!r} must be a {expected.__name__}")


def load_toml(path) -> dict:
    """The configuration of a TOML file merged over the defaults."""
    path = Path(path)
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        raise UserError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise UserError(f"config file {path} does not parse: {error}") from None
    return merge(defaults(), data, str(path))


def validate(config: dict) -> dict:
    """Range checks of the sections this module owns; returns ``config``."""
    def need(section, key, ok, valid):
        value = config[section][key]
        if value is not None and not ok(value):
            raise UserError(f"[{section}] {key} = {value!r} is not valid: it must be {valid}")

    need("resolution", "spacing_m", lambda v: v > 0, "> 0 m")
    need("resolution", "layers", lambda v: v >= 1, "an integer >= 1")
    for key in ("radius_of_curvature_m", "in_plane_radius_m", "thickness_m"):
        need("geometry", key, lambda v: v > 0, "> 0 m")
    need("erosion", "C", lambda v: v > 0, "> 0")
    need("erosion", "epsilon_over_spacing", lambda v: v > 0, "> 0")
    need("erosion", "epsilon_rule", lambda v: v in EPSILON_RULES, f"one of {', '.join(EPSILON_RULES)}")
    need("erosion", "macroscopic_length_m", lambda v: v > 0, "> 0 m")
    need("solver", "gamma", lambda v: v > 0, "> 0")
    need("solver", "tol0", lambda v: 0 < v < 1, "in (0, 1)")
    need("solver", "cfl", lambda v: 0 < v <= 1, "in (0, 1]")
    need("solver", "skin", lambda v: v >= 0, ">= 0")
    need("run", "t_end_s", lambda v: v > 0, "> 0 s")
    need("run", "frames", lambda v: v >= 1, "an integer >= 1")
    need("run", "checkpoint_interval_s", lambda v: v > 0, "> 0 s (wall-clock)")
    need("run", "threads", lambda v: v >= 1, "an integer >= 1")
    return config


def to_toml(config: dict) -> str:
    """The configuration as TOML (unset keys are left out), readable by :func:`load_toml`."""
    lines = []
    for section, table in config.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            if value is not None:
                lines.append(f"{key} = {json.dumps(value)}")
        lines.append("")
    return "\n".join(lines)
