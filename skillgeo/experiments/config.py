"""YAML experiment configs validated into frozen dataclasses.

A config file has three top-level keys besides the experiment's own section::

    name: arm3            # run-folder prefix
    experiment: arm3      # which experiment (`skillgeo.experiments.registry.EXPERIMENTS`)
    seed: 0               # all randomness derives from it
    arm3: {...}           # that experiment's fields (its dataclass)

Unknown keys, wrong types and out-of-range values raise `ConfigError` naming the
key (dotted path) and what is allowed.  Field constraints live in the dataclass
field metadata: ``field(default=..., metadata={"range": (lo, hi)})`` or
``metadata={"choices": (...)}``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from skillgeo.experiments.registry import EXPERIMENTS

__all__ = ["ConfigError", "ExperimentConfig", "load_config", "parse_config", "apply_overrides", "to_dict",
           "config_to_dict"]


class ConfigError(ValueError):
    """A config key is unknown, of the wrong type, or out of range."""


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    name: str
    experiment: str
    seed: int
    params: Any  # the experiment's section dataclass


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value, tp, key: str):
    """Check/convert `value` to the annotated type `tp` (int, float, bool, str, tuples, Optional)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"{key}: expected {' or '.join(_type_name(a) for a in args)}, got {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is tuple:  # an unparameterised tuple: a list of plain scalars
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, (int, float, str, bool)) for v in value):
            raise ConfigError(f"{key}: expected a list of numbers or strings, got {value!r}")
        return tuple(value)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported field type {tp}")  # pragma: no cover


def _check_constraints(value, f: dataclasses.Field, key: str):
    md = f.metadata
    vals = value if isinstance(value, tuple) else (value,)
    if "choices" in md:
        for v in vals:
            if v not in md["choices"]:
                raise ConfigError(f"{key}: {v!r} is not allowed; choose one of {list(md['choices'])}")
    if "range" in md and value is not None:
        lo, hi = md["range"]
        for v in vals:
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise ConfigError(f"{key}: {v!r} is out of range; allowed [{lo}, {hi}]")


def from_dict(cls, data, prefix: str):
    """Build dataclass `cls` from a mapping, rejecting unknown keys with a clear message."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix}: expected a mapping of fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}: unknown key; allowed keys are {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        key = f"{prefix}.{name}"
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = from_dict(tp, data[name], key)
            continue
        v = _coerce(data[name], tp, key)
        _check_constraints(v, f, key)
        kwargs[name] = v
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{prefix}: {e}") from None


def to_dict(obj) -> Any:
    """A dataclass (nested) as plain YAML/JSON-friendly data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def parse_config(data: dict) -> ExperimentConfig:
    """Validate a config mapping (as read from YAML)."""
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a mapping at the top level, got {type(data).__name__}")
    exp = data.get("experiment")
    if exp not in EXPERIMENTS:
        raise ConfigError(f"experiment: {exp!r} is not allowed; choose one of {sorted(EXPERIMENTS)}")
    allowed = {"name", "experiment", "seed", exp}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key; allowed top-level keys are {sorted(allowed)}")
    name = _coerce(data.get("name", exp), str, "name")
    if not name or any(c in name for c in "/\\ "):
        raise ConfigError(f"name: must be a non-empty word without slashes or spaces, got {name!r}")
    seed = _coerce(data.get("seed", 0), int, "seed")
    if seed < 0:
        raise ConfigError(f"seed: {seed} is out of range; allowed [0, None]")
    params = from_dict(EXPERIMENTS[exp].config, data.get(exp), exp)
    return ExperimentConfig(name=name, experiment=exp, seed=seed, params=params)


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply `key.sub=value` overrides (values parsed as YAML scalars/lists) to a config mapping."""
    data = yaml.safe_load(yaml.safe_dump(data))  # deep copy
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            if node.get(p) is None:
                node[p] = {}
            node = node[p]
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {p} is not a section")
        node[parts[-1]] = yaml.safe_load(raw)
    return data


def load_config(path, overrides: list[str] = ()) -> ExperimentConfig:
    """Read a YAML file, apply overrides, validate."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from None
    return parse_config(apply_overrides(data or {}, list(overrides)))


def config_to_dict(cfg: ExperimentConfig) -> dict:
    """The resolved config as a YAML mapping (what the runner writes as config.yaml)."""
    return {"name": cfg.name, "experiment": cfg.experiment, "seed": cfg.seed, cfg.experiment: to_dict(cfg.params)}

