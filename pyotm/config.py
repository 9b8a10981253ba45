"""Run configuration: defaults, TOML files, command-line overrides, validation.

A configuration is a two-level mapping ``{section: {key: value}}``. The sections every case shares
are those of :data:`DEFAULTS` (``[case]``, ``[material]``, ``[solver]``, ``[run]``); a case adds its
own (``[resolution]``, ``[geometry]``, ...) and the values of shared keys left unset here (``[run]
t_end_s``), through its :class:`~pyotm.cases.base.CaseDefinition`. Every key a run accepts is in
the defaults of its case (``None`` means "not set"), except ``[material]`` and ``[drive]``, whose
keys are the parameters of the material model and of the drive law and are validated by them.
All values are SI (metres, seconds, pascals, kelvin); names carry the unit where it is not
obvious. Errors are :class:`pyotm.errors.UserError` naming the section, key and value.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path

from .errors import UserError

#: the case of a configuration that names none (``[case] name``)
DEFAULT_CASE = "cap"
#: the sections every case shares; a case supplies ``[run] t_end_s``
DEFAULTS: dict[str, dict] = {
    "case": {"name": DEFAULT_CASE},
    "material": {},
    "solver": {"gamma": 1.8, "tol0": 1e-6, "cfl": 0.3, "skin": 0.15, "support": "isotropic",
               "pressure": "local"},
    "run": {"t_end_s": None, "frames": 20, "checkpoint_interval_s": 120.0, "threads": None,
            "rebalance_imbalance": 0.25},
}

#: sections whose keys are checked by the objects they configure, not here
FREE_SECTIONS = ("material", "drive")
#: keys of the free sections, beyond those of the defaults, whose values are strings; every other
#: key of a free section is a parameter of the material model or of the drive law: a real number
FREE_STRING_KEYS = {"material": ("erosion_energy",), "drive": ()}

_TYPES = {bool: (bool,), int: (int,), float: (int, float), str: (str,)}
_TYPE_NAMES = {bool: "true or false", int: "an integer", float: "a finite number",
               str: "a string"}
#: types of the shared keys whose default is None (a case adds those of its own keys)
_SCHEMA_TYPES = {"t_end_s": float, "threads": int}
#: upper bounds of the counts, far above any use, so that a typo cannot ask for 10^18 frames
MAX_FRAMES = 100_000
MAX_THREADS = 4096


class ParameterError(UserError):
    """A parameter of the configuration has a value of the wrong type or out of its range.

    ``section``, ``key``, ``value`` and ``requirement`` (what a valid value is, e.g.
    ``"a finite number > 0 s"``) let the command line name its own option instead.
    """

    def __init__(self, section: str, key: str, value, requirement: str, source: str | None = None):
        self.section, self.key, self.value, self.requirement = section, key, value, requirement
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}[{section}] {key} = {_show(value)} is not valid: it must be "
                         f"{requirement}")


def _show(value) -> str:
    """A value as the user wrote it: TOML-like, and short."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if hasattr(value, "isoformat"):
        return f"{value.isoformat()} (a TOML date or time)"
    kinds = {list: "an array", dict: "a table"}
    text = (repr(value) if isinstance(value, (str, int))
            else f"{value!r} ({kinds.get(type(value), type(value).__name__)})")
    return text if len(text) <= 60 else text[:57] + "..."


def is_finite_number(value) -> bool:
    """A real number (int or float, not bool) that is neither infinite nor NaN."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _definition(name, source: str | None = None):
    from .cases import get_case
    return get_case(name, source)


def defaults(case: str | None = None) -> dict:
    """The full default configuration of ``case`` (default :data:`DEFAULT_CASE`): the shared
    sections with the case's values, and the case's own sections."""
    definition = _definition(DEFAULT_CASE if case is None else case)
    own = {s: t for s, t in definition.defaults.items() if s not in DEFAULTS}
    result = {"case": {"name": definition.name}, **copy.deepcopy(own)}
    for section in ("material", "solver", "run"):
        unknown = set(definition.defaults.get(section, {})) - set(DEFAULTS[section])
        if unknown and section not in FREE_SECTIONS:
            raise ValueError(f"case {definition.name!r} sets unknown shared key(s) {sorted(unknown)}")
        result[section] = {**copy.deepcopy(DEFAULTS[section]),
                           **copy.deepcopy(definition.defaults.get(section, {}))}
    return result


def merge(config: dict, overrides: dict, source: str) -> dict:
    """``config`` updated with ``overrides`` (same two-level shape); unknown sections and keys
    (those not in ``config``, the configuration of one case) raise, and so does a ``[case]
    name`` other than ``config``'s."""
    result = copy.deepcopy(config)
    if not isinstance(overrides, dict):
        raise UserError(f"{source}: the configuration must be a table of sections")
    for section, table in overrides.items():
        if section not in config:
            raise UserError(f"{source}: unknown section [{section}] for the case "
                            f"{config['case']['name']!r}; known: {', '.join(config)}")
        if not isinstance(table, dict):
            raise UserError(f"{source}: [{section}] must be a table, got {table!r}")
        for key, value in table.items():
            _check(config, section, key, value, source)
            if section == "case" and key == "name" and value != config["case"]["name"]:
                _definition(value, source)  # an unknown case is named as such
                raise ParameterError("case", "name", value, f"{config['case']['name']!r}, the "
                                     f"case being configured", source)
            result[section][key] = value
    return result


def expected_type(section: str, key: str, config: dict | None = None) -> type:
    """The type a value of ``[section] key`` must have (float: any finite real number) in a
    configuration of the case of ``config`` (default: :data:`DEFAULT_CASE`)."""
    name = DEFAULT_CASE if config is None else config["case"]["name"]
    known = defaults(name).get(section, {})
    if key in known:
        return {**_SCHEMA_TYPES, **_definition(name).types}.get(key, type(known[key]))
    return str if key in FREE_STRING_KEYS.get(section, ()) else float


def _check(config: dict, section: str, key: str, value, source: str) -> None:
    """Type check of one value; the keys of the free sections are left to their objects."""
    if section not in FREE_SECTIONS and key not in config[section]:
        raise UserError(f"{source}: unknown parameter {key!r} in [{section}]; known: "
                        f"{', '.join(config[section])}")
    if value is None and section not in FREE_SECTIONS:
        return
    expected = expected_type(section, key, config)
    ok = isinstance(value, _TYPES[expected]) and (expected is bool or not isinstance(value, bool))
    if ok and expected is float:
        ok = math.isfinite(value)
    if not ok:
        raise ParameterError(section, key, value, _TYPE_NAMES[expected], source)


def load_toml(path, case: str | None = None) -> dict:
    """The configuration of a TOML file merged over the defaults of its case: the file's
    ``[case] name``, else ``case``, else :data:`DEFAULT_CASE`; a file that names another case
    than ``case`` is refused."""
    path = Path(path)
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        raise UserError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise UserError(f"config file {path} does not parse: {error}") from None
    except UnicodeDecodeError as error:
        raise UserError(f"config file {path} does not parse: it is not UTF-8 text ({error.reason} "
                        f"at byte {error.start})") from None
    except OSError as error:
        raise UserError(f"cannot read config file {path}: {error.strerror or error}") from None
    named = data.get("case", {}).get("name") if isinstance(data.get("case"), dict) else None
    if named is not None and not isinstance(named, str):
        raise ParameterError("case", "name", named, "a string", str(path))
    if named is not None and case is not None and named != case:
        raise ParameterError("case", "name", named, f"{case!r}, the case the command runs "
                             f"(or leave [case] out)", str(path))
    name = named or case or DEFAULT_CASE
    _definition(name, str(path))
    return merge(defaults(name), data, str(path))


def check(config: dict, section: str, key: str, ok, valid: str) -> None:
    """Refuse (ParameterError) a set value of ``[section] key`` for which ``ok(value)`` is false;
    ``valid`` says what a valid value is. A number must be finite whatever ``ok`` says."""
    value = config[section][key]
    if value is None:
        return
    if expected_type(section, key, config) is float and not is_finite_number(value):
        raise ParameterError(section, key, value, f"a finite number {valid}")
    if not ok(value):
        raise ParameterError(section, key, value, valid)


def validate(config: dict) -> dict:
    """Range checks of the shared sections, then of the case's own (its definition's
    ``validate``); returns ``config``."""
    definition = _definition(config["case"]["name"])
    need = lambda section, key, ok, valid: check(config, section, key, ok, valid)  # noqa: E731
    need("solver", "gamma", lambda v: v > 0, "> 0")
    need("solver", "tol0", lambda v: 0 < v < 1, "in (0, 1)")
    need("solver", "cfl", lambda v: 0 < v <= 1, "in (0, 1]")
    need("solver", "skin", lambda v: v >= 0, ">= 0")
    from .solver import PRESSURES, SUPPORTS
    need("solver", "support", lambda v: v in SUPPORTS, f"one of {', '.join(map(repr, SUPPORTS))}")
    need("solver", "pressure", lambda v: v in PRESSURES,
         f"one of {', '.join(map(repr, PRESSURES))}")
    if config["run"]["t_end_s"] is None:
        raise ParameterError("run", "t_end_s", None, "set (the case gives no end time)")
    need("run", "t_end_s", lambda v: v > 0, "> 0 s")
    need("run", "frames", lambda v: 1 <= v <= MAX_FRAMES, f"an integer in [1, {MAX_FRAMES}]")
    need("run", "checkpoint_interval_s", lambda v: v > 0, "> 0 s (wall-clock)")
    need("run", "threads", lambda v: 1 <= v <= MAX_THREADS, f"an integer in [1, {MAX_THREADS}]")
    need("run", "rebalance_imbalance", lambda v: v >= 0, ">= 0")
    definition.validate(config)
    return config


def to_toml(config: dict) -> str:
    """The configuration as TOML (unset keys are left out), readable by :func:`load_toml`.

    Floats are written with ``repr`` (they read back bit for bit; TOML's ``inf`` and ``nan``
    where a value is not finite), strings as TOML basic strings.
    """
    lines = []
    for section, table in config.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            if value is not None:
                lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_key(key: str) -> str:
    return key if key and all(c.isascii() and (c.isalnum() or c in "-_") for c in key) \
        else json.dumps(key)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else
                                                          ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        # a JSON string is a TOML basic string, once DEL (which TOML wants escaped) is
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"{type(value).__name__} value {value!r} has no TOML form here")
