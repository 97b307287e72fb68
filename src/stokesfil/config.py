"""Typed, validated run configuration: defaults, presets, TOML files and ``--set`` overrides.

The resolved configuration is a nested dict::

    {"name": str,
     "physics":  {"beta", "eps", "mobility", "profile", "weight", "stiffness", "gravity"},
     "initial":  {"shape", "theta0", "curvature", "path"},
     "numerics": {"n", "dt", "tol", "scheme", "geometry_iterations", "max_length_error",
                  "contact_distance", "max_unconverged_steps"},
     "run":      {"t_end", "save_every", "checkpoint_every", "checkpoint_seconds"}}

Layers, lowest first: DEFAULTS (= the ``mf`` preset plus the run safeguards), a preset from
PRESETS, the user dict (e.g. a TOML file), then ``"section.key=value"`` override strings.
Every bad input raises ConfigError with a one-line message naming ``section.key``.

Ranges that are physics, not taste: ``physics.eps`` (= D / L) is at most 0.1 because
slender-body theory has a relative error O(eps) (plus O(eps) end effects), so beyond an
aspect ratio of 10 the model, not the numerics, is the limit. ``numerics.n`` is in [8, 128],
the range where the discrete mobility has been verified positive (tests/test_physics.py);
a too fine n for the given eps is also caught at start (api.check_mobility). The
safeguards (``numerics.max_length_error``, ``contact_distance``, ``max_unconverged_steps``)
and the checkpoint cadence (``run.checkpoint_every``, ``checkpoint_seconds``) are described
in docs/robustness.md.
"""

from __future__ import annotations

import copy
import difflib
import math
import numbers
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# --------------------------------------------------------------------------------------------
# Presets: the one place to tune n, dt, t_end, save_every. Each preset is a nested dict of
# overrides on top of DEFAULTS; DEFAULTS itself is _COMMON + PRESETS[DEFAULT_PRESET].
# --------------------------------------------------------------------------------------------

_COMMON: dict = {
    "physics": {
        "mobility": "nonlocal",
        "profile": "cylinder",
        "weight": "uniform",
        "stiffness": "uniform",
        "gravity": True,
        "end_cap": 16.0,
    },
    "initial": {"shape": "straight", "curvature": 0.0, "path": ""},
    "numerics": {"scheme": "auto"},
}

PRESETS: dict[str, dict] = {
    # weakly flexible
    "wf": {
        "physics": {"beta": 0.02, "eps": 0.01},
        "initial": {"theta0": 63 * math.pi / 64},
        "numerics": {"n": 24, "dt": 2e-3, "tol": 0.0, "geometry_iterations": 0},
        "run": {"t_end": 4.0, "save_every": 0.02},
    },
    # moderately flexible (the default)
    "mf": {
        "physics": {"beta": 0.0014, "eps": 1e-4},
        "initial": {"theta0": 0.4 * math.pi},
        "numerics": {"n": 40, "dt": 1e-3, "tol": 0.0, "geometry_iterations": 0},
        "run": {"t_end": 1.0, "save_every": 0.005},
    },
    # highly flexible: the weak scheme, converged in n at 64 where the strong one is not at
    # 128 (docs/numerics.md section 3: HF period 0.2157 / 0.2159 / 0.2159 / 0.2158 at
    # n = 48 / 64 / 80 / 96, dt = 2e-4; 0.2155 / 0.2154 at n = 64 / 96, dt = 1e-4)
    "hf": {
        "physics": {"beta": 5.4e-5, "eps": 2e-5},
        "initial": {"theta0": 0.4 * math.pi},
        "numerics": {
            "n": 64,
            "dt": 1e-4,
            "tol": 0.0,
            "geometry_iterations": 1,
            "scheme": "weak",
        },
        "run": {"t_end": 2.0, "save_every": 0.002},
    },
}

DEFAULT_PRESET = "mf"


def _merged(base: Mapping, over: Mapping) -> dict:
    """Deep copy of ``base`` with the sections of ``over`` merged in (two levels)."""
    out = copy.deepcopy(dict(base))
    for section, values in over.items():
        out.setdefault(section, {}).update(copy.deepcopy(values))
    return out


# Run safeguards and checkpoint cadence (docs/robustness.md); no preset changes them.
_SAFEGUARDS: dict = {
    "numerics": {
        "max_length_error": 1e-3,
        "contact_distance": 2.0,
        "max_unconverged_steps": 10,
    },
    "run": {"checkpoint_every": 10, "checkpoint_seconds": 30.0},
}

#: Largest number of saved frames a run may ask for (run.t_end / run.save_every).
MAX_FRAMES = 1_000_000

DEFAULTS: dict = _merged(_merged(_COMMON, _SAFEGUARDS), PRESETS[DEFAULT_PRESET])


class ConfigError(ValueError):
    """Invalid configuration; the message is a single line naming the offending key."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


def _fmt(value: object, limit: int = 80) -> str:
    """Short, one-line, never-failing representation of a user value."""
    try:
        text = repr(value)
    except Exception:  # pragma: no cover - pathological __repr__
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_bool(value: object) -> bool:
    return isinstance(value, bool | np.bool_)


@dataclass(frozen=True)
class _Field:
    """One configuration key: kind, allowed-values text and an optional range check."""

    kind: str  # "float", "int", "enum", "bool", "str"
    allowed: str
    ok: Callable[[float], bool] | None = None
    choices: tuple[str, ...] = ()

    def convert(self, name: str, value: object) -> object:
        """Return the value in its canonical type, or raise ConfigError."""
        bad = ConfigError(f"{name} = {_fmt(value)}: must be {self.allowed}")
        if self.kind == "bool":
            if not _is_bool(value):
                raise bad
            return bool(value)
        if self.kind == "enum":
            if not isinstance(value, str) or value not in self.choices:
                raise bad
            return str(value)
        if self.kind == "str":
            if isinstance(value, os.PathLike):
                value = os.fspath(value)
            if not isinstance(value, str):
                raise bad
            return str(value)
        if not isinstance(value, numbers.Real) or _is_bool(value):
            raise bad
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            raise bad from None
        if self.kind == "int":
            if not number.is_integer():
                raise bad
            number = int(value) if isinstance(value, numbers.Integral) else int(number)
        elif not math.isfinite(number):
            raise bad
        if self.ok is not None and not self.ok(number):
            raise bad
        return number


def _enum(*choices: str) -> _Field:
    return _Field("enum", "one of " + ", ".join(f'"{c}"' for c in choices), choices=choices)


SCHEMA: dict[str, dict[str, _Field]] = {
    "physics": {
        "beta": _Field("float", "a number > 0", lambda v: v > 0),
        "eps": _Field(
            "float",
            "a number in (0, 0.1] (slender-body theory has an O(eps) error)",
            lambda v: 0 < v <= 0.1,
        ),
        "mobility": _enum("nonlocal", "local"),
        "profile": _enum("cylinder", "spheroid"),
        "weight": _enum("uniform", "area"),
        "stiffness": _enum("uniform", "area2"),
        "gravity": _Field("bool", "true or false"),
        "end_cap": _Field(
            "float",
            "a number in [1, 1000] (cylinder end-cap length in radii)",
            lambda v: 1 <= v <= 1000,
        ),
    },
    "initial": {
        "shape": _enum("straight", "arc", "file"),
        "theta0": _Field("float", "a finite number (radians)"),
        "curvature": _Field(
            "float", "a finite number with |curvature| < 2*pi", lambda v: abs(v) < 2 * math.pi
        ),
        "path": _Field("str", "a string (path to an .npy file of points (M, 3))"),
    },
    "numerics": {
        "n": _Field("int", "an integer in [8, 128]", lambda v: 8 <= v <= 128),
        "dt": _Field("float", "a number in (0, run.t_end]", lambda v: v > 0),
        "tol": _Field(
            "float",
            "a number in [0, 0.01] (local error tolerance of the adaptive step, in L; "
            "0 = fixed step dt)",
            lambda v: 0 <= v <= 0.01,
        ),
        "scheme": _enum("auto", "strong", "weak"),
        "geometry_iterations": _Field(
            "int",
            "an integer in [0, 4] (geometry corrections per step towards fully implicit BDF2)",
            lambda v: 0 <= v <= 4,
        ),
        "max_length_error": _Field(
            "float", "a number in (0, 1] (largest allowed max | |x_s| - 1 |)", lambda v: 0 < v <= 1
        ),
        "contact_distance": _Field(
            "float",
            "a number in [0, 100] (self-contact distance in diameters, 0 = no check)",
            lambda v: 0 <= v <= 100,
        ),
        "max_unconverged_steps": _Field(
            "int",
            "an integer in [1, 1000000] (consecutive steps whose geometry iteration fails)",
            lambda v: 1 <= v <= 1_000_000,
        ),
    },
    "run": {
        "t_end": _Field("float", "a number > 0", lambda v: v > 0),
        "save_every": _Field("float", "a number in (0, run.t_end]", lambda v: v > 0),
        "checkpoint_every": _Field(
            "int",
            "an integer in [1, 1000000] (saved frames between checkpoints)",
            lambda v: 1 <= v <= 1_000_000,
        ),
        "checkpoint_seconds": _Field(
            "float", "a number > 0 (wall-clock seconds between checkpoints)", lambda v: v > 0
        ),
    },
}

_TOP_LEVEL = ("name",)
_ALL_KEYS = [f"{sec}.{key}" for sec, keys in SCHEMA.items() for key in keys]


def _suggest(name: str) -> str:
    """' (did you mean X?)' for the closest valid name, or ''."""
    bare = name.rpartition(".")[2]
    moved = [k for k in _ALL_KEYS if k.rpartition(".")[2] == bare and k != name]
    if moved:
        return f" (did you mean {moved[0]}?)"
    close = difflib.get_close_matches(name, _ALL_KEYS + list(SCHEMA) + list(_TOP_LEVEL), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _unknown_section(section: object) -> ConfigError:
    label = section if isinstance(section, str) else _fmt(section)
    allowed = ", ".join(list(SCHEMA) + list(_TOP_LEVEL))
    hint = _suggest(section) if isinstance(section, str) else ""
    return ConfigError(f"{label}: unknown section{hint}; allowed: {allowed}")


def _unknown_key(section: str, key: object) -> ConfigError:
    label = f"{section}.{key}" if isinstance(key, str) else f"{section}.{_fmt(key)}"
    hint = _suggest(label) if isinstance(key, str) else ""
    return ConfigError(f"{label}: unknown key{hint}")


def _check_name(value: object) -> str:
    if (
        not isinstance(value, str)
        or not value.strip()
        or any(c in value for c in "/\\\0")
        or value in (".", "..")
    ):
        raise ConfigError(
            f"name = {_fmt(value)}: must be a non-empty string without path separators"
        )
    return str(value)


# --------------------------------------------------------------------------------------------
# Layers
# --------------------------------------------------------------------------------------------


def _apply(cfg: dict, user: object, origin: str) -> dict[str, object]:
    """Merge a user mapping into cfg (checking names only); return top-level extras."""
    if not isinstance(user, Mapping):
        raise ConfigError(f"{origin}: must be a table (dict) of sections, got {_fmt(user)}")
    extras: dict[str, object] = {}
    for section, values in user.items():
        if section in _TOP_LEVEL:
            extras[section] = values
            continue
        if not isinstance(section, str) or section not in SCHEMA:
            raise _unknown_section(section)
        if not isinstance(values, Mapping):
            raise ConfigError(f"{section}: must be a table of keys, got {_fmt(values)}")
        for key, value in values.items():
            if not isinstance(key, str) or key not in SCHEMA[section]:
                raise _unknown_key(section, key)
            cfg[section][key] = value
    return extras


def parse_value(text: str) -> object:
    """Parse an override value as a TOML value (``1e-3``, ``true``, ``"x"``), else bare str."""
    text = text.strip()
    try:
        parsed = tomllib.loads(f"v = {text}")
    except (tomllib.TOMLDecodeError, ValueError):
        return text
    if set(parsed) != {"v"}:
        return text
    return parsed["v"]


def parse_override(item: object) -> tuple[str, str | None, object]:
    """Split ``"section.key=value"`` into (section, key, parsed value); key None for 'name'."""
    if not isinstance(item, str) or "=" not in item:
        raise ConfigError(f"--set {_fmt(item)}: expected SECTION.KEY=VALUE")
    lhs, _, rhs = item.partition("=")
    lhs = lhs.strip()
    value = parse_value(rhs)
    if lhs in _TOP_LEVEL:
        return lhs, None, value
    section, dot, key = lhs.partition(".")
    if not dot:
        if lhs in SCHEMA:
            raise ConfigError(f"--set {_fmt(item)}: expected SECTION.KEY=VALUE")
        raise _unknown_section(lhs)
    if section not in SCHEMA:
        raise _unknown_section(section)
    if key not in SCHEMA[section]:
        raise _unknown_key(section, key)
    return section, key, value


def load_initial_path(path: str | os.PathLike) -> np.ndarray:
    """Read and validate an initial-shape .npy file: finite float (M, 3) points, M >= 4."""
    label = f"initial.path = {_fmt(os.fspath(path) if isinstance(path, os.PathLike) else path)}"
    try:
        if not os.path.isfile(path):
            raise ConfigError(f"{label}: file not found")
        arr = np.load(path, allow_pickle=False)
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(
            f"{label}: not a readable .npy file ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(arr, np.ndarray):
        if hasattr(arr, "close"):
            arr.close()
        raise ConfigError(f"{label}: not a .npy array file (an .npz archive?)")
    if arr.dtype.kind not in "fiu" or arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 4:
        raise ConfigError(
            f"{label}: must hold a real array of shape (M, 3) with M >= 4, "
            f"got dtype {arr.dtype} shape {arr.shape}"
        )
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{label}: contains non-finite values")
    with np.errstate(over="ignore", invalid="ignore"):
        steps = np.linalg.norm(np.diff(arr, axis=0), axis=1)
    if not np.all(np.isfinite(steps)) or np.sum(steps) > 1e150:
        raise ConfigError(f"{label}: coordinates too large (at most about 1e150)")
    if not np.any(steps > 0):
        raise ConfigError(f"{label}: all points coincide")
    return arr


def _validate(cfg: dict, path_base: str | None, check_files: bool = True) -> dict:
    """Type-convert and check every field and the cross-field constraints.

    check_files=False skips reading ``initial.path`` (resuming a run does not need it).
    """
    out: dict = {}
    for section, fields in SCHEMA.items():
        out[section] = {
            key: field.convert(f"{section}.{key}", cfg[section][key])
            for key, field in fields.items()
        }
    t_end = out["run"]["t_end"]
    limited = {"numerics.dt": out["numerics"]["dt"], "run.save_every": out["run"]["save_every"]}
    for name, value in limited.items():
        if value > t_end:
            raise ConfigError(
                f"{name} = {_fmt(value)}: must be a number in (0, run.t_end] "
                f"(run.t_end = {_fmt(t_end)})"
            )
    frames = t_end / out["run"]["save_every"]
    if frames > MAX_FRAMES:
        raise ConfigError(
            f"run.save_every = {_fmt(out['run']['save_every'])}: gives {frames:.3g} frames "
            f"for run.t_end = {_fmt(t_end)}; at most {MAX_FRAMES} frames per run"
        )
    initial = out["initial"]
    if initial["shape"] == "file" and check_files:
        raw = initial["path"]
        if not raw.strip():
            raise ConfigError('initial.path = "": required when initial.shape = "file"')
        try:
            full = os.path.expanduser(raw)
            if path_base is not None and not os.path.isabs(full):
                full = os.path.join(path_base, full)
            full = os.path.abspath(full)
        except Exception as exc:
            raise ConfigError(f"initial.path = {_fmt(raw)}: invalid path ({exc})") from None
        load_initial_path(full)
        initial["path"] = full
    return out


def _resolve(
    user: object,
    *,
    preset: str | None,
    overrides: list[str] | None,
    base_dir: str | os.PathLike | None,
    fallback_name: str,
    check_files: bool = True,
) -> dict:
    cfg = copy.deepcopy(DEFAULTS)
    name: str | None = None
    if preset is not None:
        if not isinstance(preset, str) or preset not in PRESETS:
            allowed = ", ".join(PRESETS)
            raise ConfigError(f"preset = {_fmt(preset)}: unknown preset; allowed: {allowed}")
        _apply(cfg, PRESETS[preset], "preset")
        name = preset
    path_base: str | None = None
    if user is not None:
        extras = _apply(cfg, user, "configuration")
        if "name" in extras:
            name = _check_name(extras["name"])
        if isinstance(user.get("initial"), Mapping) and "path" in user["initial"]:
            path_base = None if base_dir is None else os.fspath(base_dir)
    if overrides is not None:
        if isinstance(overrides, str):
            overrides = [overrides]
        try:
            items = list(overrides)
        except TypeError:
            raise ConfigError(f"overrides = {_fmt(overrides)}: must be a list of strings") from None
        for item in items:
            section, key, value = parse_override(item)
            if key is None:
                name = _check_name(value)
                continue
            cfg[section][key] = value
            if (section, key) == ("initial", "path"):
                path_base = None  # --set paths are relative to the working directory
    out = _validate(cfg, path_base, check_files)
    return {"name": name if name is not None else fallback_name, **out}


def resolve(
    user: dict | None = None,
    *,
    preset: str | None = None,
    overrides: list[str] | None = None,
    base_dir: str | None = None,
) -> dict:
    """Defaults < preset < user dict < overrides; validated, fully populated, new dict.

    ``name`` is the user's ``name`` if given, else the preset name, else ``"run"``. A
    relative ``initial.path`` from ``user`` is taken relative to ``base_dir`` (if given);
    one from ``overrides`` relative to the working directory. Raises ConfigError.
    """
    return _resolve(
        user, preset=preset, overrides=overrides, base_dir=base_dir, fallback_name="run"
    )


def resolve_stored(config: object) -> dict:
    """Re-validate a configuration read back from an output file (for resuming a run).

    Like ``resolve(config)``, but ``initial.path`` is not read again (the run state comes
    from the file's checkpoint), and keys added since the file was written get defaults.
    """
    return _resolve(
        config,
        preset=None,
        overrides=None,
        base_dir=None,
        fallback_name="run",
        check_files=False,
    )


def load_toml(path: str | os.PathLike) -> dict:
    """Read a TOML file; unreadable file or invalid TOML -> one-line ConfigError."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ConfigError(f"{os.fspath(path)}: cannot read config file ({reason})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{os.fspath(path)}: invalid TOML ({exc})") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{_fmt(path)}: cannot read config file ({exc})") from None


def from_source(
    source: dict | str | os.PathLike | None = None,
    *,
    preset: str | None = None,
    overrides: list[str] | None = None,
) -> dict:
    """Resolve from a dict, a TOML file path (name = file stem) or nothing."""
    if source is None or isinstance(source, Mapping):
        return resolve(source, preset=preset, overrides=overrides)
    if not isinstance(source, str | os.PathLike):
        raise ConfigError(f"config source {_fmt(source)}: expected a dict or a TOML file path")
    path = Path(source)
    user = load_toml(path)
    return _resolve(
        user,
        preset=preset,
        overrides=overrides,
        base_dir=str(path.resolve().parent),
        fallback_name=path.stem or "run",
    )


__all__ = [
    "DEFAULTS",
    "DEFAULT_PRESET",
    "MAX_FRAMES",
    "PRESETS",
    "SCHEMA",
    "ConfigError",
    "from_source",
    "load_initial_path",
    "load_toml",
    "parse_override",
    "parse_value",
    "resolve",
    "resolve_stored",
]
