"""Typed configs: frozen dataclasses, dotted overrides, JSON round trip, config files.

Each component defines its own frozen dataclass next to its code (``fas.FASConfig``,
``labels.LabelConfig``, ...) and experiment configs compose them. This module only
holds the mechanism:

* :func:`apply_overrides` applies ``["fas.widths=[0.01,0.02]", "train.steps=100"]``:
  the value is parsed as JSON, then as a Python literal, else kept as a string, and
  coerced to the field's declared type; an unknown field is an error that names it
  and lists the fields that exist.
* :func:`to_dict` / :func:`from_dict` / :func:`to_json` / :func:`from_json`: a
  lossless round trip (tuples stay tuples, nested dataclasses are rebuilt).
* :func:`load_config`: a Python config file defining ``get_config()`` (optionally
  taking an ``arg`` string, as in ``experiments/configs/NAME.py:arg``).
* :func:`check_values`: values that parse but make no sense (a learning rate <= 0 or
  inf, a count < 1, ...; :data:`VALUE_RULES`, by field name) are refused, naming the field:
  every overridden field as it is set, and the whole config a file resolves to.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import importlib.util
import json
import math
import os
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints


class ConfigError(ValueError):
  """A config field is unknown or its value does not fit the declared type."""


def _is_dataclass_type(tp) -> bool:
  return isinstance(tp, type) and dataclasses.is_dataclass(tp)


_INF_WORDS = ("inf", "infinity")
_BOOL_WORDS = {"true": True, "false": False, "1": True, "0": False, "yes": True, "no": False}


def _is_number(v) -> bool:
  return isinstance(v, (int, float)) and not isinstance(v, bool)


# scalar type -> (what the error message expects, accepts(value), convert(value))
_SCALARS = {
  bool: ("a bool", lambda v: isinstance(v, bool) or (isinstance(v, int) and v in (0, 1))  # "flag=1"
         or (isinstance(v, str) and v.lower() in _BOOL_WORDS),
         lambda v: _BOOL_WORDS[v.lower()] if isinstance(v, str) else bool(v)),
  int: ("an int", lambda v: _is_number(v) and int(v) == v, int),
  float: ("a number (inf, -inf allowed; NaN is not)", lambda v: (_is_number(v) and not math.isnan(v))
          or (isinstance(v, str) and v.strip().lower().lstrip("+-") in _INF_WORDS),
          lambda v: float(v.strip().lower().replace("infinity", "inf")) if isinstance(v, str) else float(v)),
  str: ("a string", lambda v: isinstance(v, str), str),
}


def _coerce(value: Any, tp: Any, where: str) -> Any:
  """Coerce ``value`` to the annotated type ``tp``; raise ConfigError naming ``where``."""
  origin, args = get_origin(tp), get_args(tp)
  if tp in _SCALARS:
    what, accepts, convert = _SCALARS[tp]
    if not accepts(value):
      raise ConfigError(f"{where}: expected {what}, got {value!r}")
    return convert(value)
  if origin is typing.Union or origin is types.UnionType:
    if value is None and type(None) in args:
      return None
    errors = []
    for a in (a for a in args if a is not type(None)):
      try:
        return _coerce(value, a, where)
      except ConfigError as e:
        errors.append(str(e))
    raise ConfigError(f"{where}: {value!r} fits none of {tp}: " + "; ".join(errors))
  if origin is Literal:
    if value not in args:
      raise ConfigError(f"{where}: expected one of {list(args)}, got {value!r}")
    return value
  if _is_dataclass_type(tp):
    if isinstance(value, dict):
      return from_dict(tp, value, prefix=where)
    if not isinstance(value, tp):
      raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {value!r}")
    return value
  if origin in (tuple, list):
    if origin is tuple and (_is_number(value) or isinstance(value, str)):
      value = [value]  # "tags=foo" -> ("foo",)
    if not isinstance(value, (list, tuple)):
      raise ConfigError(f"{where}: expected a sequence, got {value!r}")
    if origin is tuple and args and args[-1] is not Ellipsis:
      if len(args) != len(value):
        raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
      item_types = args
    else:
      item_types = [args[0] if args else Any] * len(value)
    items = [_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, item_types))]
    return tuple(items) if origin is tuple else items
  if origin is dict:
    if not isinstance(value, dict):
      raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    return dict(value)
  return value  # Any, or a type this module does not check


def _positive(v) -> bool:
  return _is_number(v) and math.isfinite(v) and v > 0


def _count(v) -> bool:
  return _is_number(v) and int(v) == v and v >= 1


def _non_negative(v) -> bool:
  return _is_number(v) and math.isfinite(v) and v >= 0


VALUE_RULES: dict[str, tuple[str, Any]] = {
  **{name: ("a finite number > 0", _positive) for name in (
    "learning_rate", "lr", "decay_factor", "max_width", "voxel_size")},
  **{name: ("an integer >= 1", _count) for name in (
    "steps", "batch_size", "log_every", "checkpoint_every", "keep_checkpoints", "decay_every",
    "top_k", "top_n", "per_object_top", "num_views", "num_angles", "fc_chunk")},
  **{name: ("a finite number >= 0", _non_negative) for name in (
    "warmup_steps", "weight_decay", "grad_clip_norm", "eval_every", "eval_batches",
    "num_workers")},
}
"""Field name -> (what is expected, accepts(value)), whatever config class holds the
field: a learning rate must be finite and > 0 (a negative one trains by gradient ascent),
counts (steps, batch sizes, top-k, views, ...) >= 1, switches and penalties (warm-up,
weight decay, clipping, evaluation period, workers; 0 disables) >= 0. Values of other
types (None, tuples) are left to the config's own checks."""


def _check_value(name: str, value: Any, where: str) -> None:
  rule = VALUE_RULES.get(name)
  if rule is None or not _is_number(value):
    return
  what, accepts = rule
  if not accepts(value):
    raise ConfigError(f"{where}: expected {what}, got {value!r}")


def check_values(cfg, prefix: str = "") -> None:
  """Refuse values of ``cfg`` (a nested config dataclass) that :data:`VALUE_RULES` rejects.

  Raises: :class:`ConfigError` naming the dotted field, what was expected and the value.
  """
  if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
    return
  for f in dataclasses.fields(cfg):
    value = getattr(cfg, f.name)
    where = f"{prefix}{f.name}"
    if dataclasses.is_dataclass(value):
      check_values(value, where + ".")
    else:
      _check_value(f.name, value, where)


def _fields(cls) -> dict[str, Any]:
  hints = get_type_hints(cls)
  return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def to_dict(cfg) -> dict:
  """Plain-JSON dict of a (nested) config dataclass; tuples become lists."""
  out = {}
  for f in dataclasses.fields(cfg):
    v = getattr(cfg, f.name)
    if dataclasses.is_dataclass(v):
      v = to_dict(v)
    elif isinstance(v, tuple):
      v = [to_dict(x) if dataclasses.is_dataclass(x) else x for x in v]
    out[f.name] = v
  return out


LEGACY_DEFAULTS = "__legacy_defaults__"
"""Class attribute of a config dataclass: ``{field: value}`` used by :func:`from_dict` when a
saved dict lacks ``field``, i.e. was written before the field existed, and the field's
default would change what the saved config meant (``PipelineConfig.frame``: old models
were trained on centre crops)."""


def from_dict(cls, data: dict, prefix: str = ""):
  """Rebuild config class ``cls`` from :func:`to_dict` output; unknown keys are errors.

  A missing key takes the class's default, or its :data:`LEGACY_DEFAULTS` entry."""
  fields = _fields(cls)
  unknown = set(data) - set(fields)
  if unknown:
    raise ConfigError(
      f"{prefix or cls.__name__}: unknown field(s) {sorted(unknown)}; "
      f"{cls.__name__} has {sorted(fields)}"
    )
  legacy = getattr(cls, LEGACY_DEFAULTS, {})
  data = {**{k: v for k, v in legacy.items() if k not in data}, **data}
  kwargs = {}
  for name, value in data.items():
    where = f"{prefix}.{name}" if prefix else name
    kwargs[name] = _coerce(value, fields[name], where)
  return cls(**kwargs)


def to_json(cfg, indent: int = 2) -> str:
  return json.dumps(to_dict(cfg), indent=indent, sort_keys=False)


def from_json(cls, text: str):
  return from_dict(cls, json.loads(text))


def _parse_value(text: str) -> Any:
  try:
    return json.loads(text)
  except json.JSONDecodeError:
    pass
  try:
    return ast.literal_eval(text)
  except (ValueError, SyntaxError):
    return text


def set_field(cfg, dotted: str, value: Any, _prefix: str = ""):
  """Return a copy of ``cfg`` with the dotted field replaced by ``value`` (coerced)."""
  head, _, rest = dotted.partition(".")
  where = f"{_prefix}{head}"
  fields = _fields(type(cfg))
  if head not in fields:
    raise ConfigError(
      f"unknown config field {_prefix + dotted!r}: {type(cfg).__name__} has no {head!r} "
      f"(fields: {', '.join(sorted(fields))})"
    )
  if rest:
    child = getattr(cfg, head)
    if not dataclasses.is_dataclass(child):
      raise ConfigError(
        f"config field {where!r} is a {type(child).__name__}, not a section; "
        f"cannot set {_prefix + dotted!r}"
      )
    return dataclasses.replace(cfg, **{head: set_field(child, rest, value, where + ".")})
  new = dataclasses.replace(cfg, **{head: _coerce(value, fields[head], where)})
  _check_value(head, getattr(new, head), where)  # after the class's own checks (their words win)
  return new


def apply_overrides(cfg, overrides: typing.Iterable[str]):
  """Apply ``key=value`` strings (dotted keys) in order; see the module docstring."""
  for item in overrides or ():
    if "=" not in item:
      raise ConfigError(f"override {item!r} is not of the form key=value")
    key, _, text = item.partition("=")
    cfg = set_field(cfg, key.strip(), _parse_value(text.strip()))
  return cfg


def _package_name(path: Path) -> tuple[Path, str] | None:
  """``(root, dotted module name)`` of a ``.py`` file inside a package (its folder and the
  folders above it hold ``__init__.py``, e.g. ``experiments/configs/study_main.py`` ->
  ``experiments.configs.study_main`` under the repository root); None for a loose file."""
  path = path.resolve()
  parts, folder = [path.stem], path.parent
  while (folder / "__init__.py").is_file():
    parts.insert(0, folder.name)
    folder = folder.parent
  return (folder, ".".join(parts)) if len(parts) > 1 else None


def _import_config_file(p: Path) -> types.ModuleType:
  """The module of config file ``p``: a file in a package (``experiments/configs``) is
  imported under its package name, so it can import its siblings normally (``from
  experiments.configs import study_common``); a loose file is executed on its own."""
  package = _package_name(p)
  if package is not None:
    root, name = package
    if str(root) not in sys.path:
      sys.path.insert(0, str(root))
    module = importlib.import_module(name)
    if Path(module.__file__).resolve() != p.resolve():
      raise ConfigError(f"config file {p}: the module {name} is already loaded from "
                        f"{module.__file__} (another checkout on sys.path?)")
    return module
  module_spec = importlib.util.spec_from_file_location(f"_graspjax_config_{p.stem}", p)
  module = importlib.util.module_from_spec(module_spec)
  # dataclasses (and get_type_hints) look the defining module up in sys.modules; without
  # this a config file using `from __future__ import annotations` fails to load
  sys.modules[module_spec.name] = module
  module_spec.loader.exec_module(module)
  return module


def load_config(spec: str | os.PathLike, overrides: typing.Iterable[str] = ()):
  """Load ``path.py`` or ``path.py:arg`` (calls ``get_config()`` or ``get_config(arg)``)."""
  spec = str(spec)
  path, _, arg = spec.partition(".py:")
  path = path if path.endswith(".py") else path + ".py"
  p = Path(path)
  if not p.is_file():
    raise FileNotFoundError(f"config file {p} does not exist")
  module = _import_config_file(p)
  if not hasattr(module, "get_config"):
    raise ConfigError(f"config file {p} defines no get_config()")
  cfg = module.get_config(arg) if arg else module.get_config()
  cfg = apply_overrides(cfg, overrides)
  check_values(cfg)
  return cfg
