"""Checks on what a command will write, made before any work starts.

* :func:`check_writable`: the folder a path would land in can be created and written;
* :func:`check_output_file`: an output file is not one of the command's inputs (never,
  even with ``overwrite``), and an existing one is replaced only with ``overwrite``;
* :func:`check_distinct_outputs`: two outputs of one command never name the same file;
  :func:`check_output_folder`: an output folder is none of the command's inputs;
* digests of a command's inputs (:func:`dataset_digest`, :func:`checkpoint_digest`,
  :func:`tree_digest`), recorded beside outputs so a resumed run can tell whether what it
  reads has changed;
* :func:`environment`: the versions and machine that produced an output, recorded beside
  it (never in a key) so that results which differ between machines can be traced.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any, Iterable

from graspjax import __version__

ENVIRONMENT_PACKAGES = ("jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "grain", "numpy",
                        "scipy", "opencv-python-headless", "trimesh", "embreex", "mujoco")


# instruction sets that change which kernels XLA's CPU backend emits (and so float results)
CPU_FEATURES = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile")


def _cpu() -> tuple[str, list[str]]:
  """The CPU's model name and which of :data:`CPU_FEATURES` it has (Linux; else best effort)."""
  model, flags = "", set()
  try:
    with open("/proc/cpuinfo") as f:
      for line in f:
        if line.startswith("model name") and not model:
          model = line.partition(":")[2].strip()
        elif line.startswith("flags") and not flags:
          flags = set(line.partition(":")[2].split())
  except OSError:
    pass
  return model or platform.processor() or "unknown", [f for f in CPU_FEATURES if f in flags]


@functools.lru_cache(maxsize=None)
def _static_environment() -> dict:
  versions = {}
  for name in ENVIRONMENT_PACKAGES:
    try:
      versions[name] = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
      versions[name] = None
  cpu, features = _cpu()
  return {"graspjax": __version__, "python": platform.python_version(),
          "machine": platform.machine(), "system": platform.system(), "cpu": cpu,
          "cpu_features": features, "cpu_count": os.cpu_count(), "packages": versions}


def environment() -> dict:
  """What produced an output: graspjax, Python and package versions (None: not installed),
  the CPU model, count and instruction sets, ``XLA_FLAGS`` (it changes numerics) and, when
  the caller has imported JAX, its backend and device kinds (JAX is never imported here;
  querying an imported JAX initialises its backend, as any computation would)."""
  env = dict(_static_environment())
  env["xla_flags"] = os.environ.get("XLA_FLAGS", "")
  jax = sys.modules.get("jax")
  if jax is not None:
    try:
      env["jax_backend"] = jax.default_backend()
      env["jax_devices"] = sorted({d.device_kind for d in jax.devices()})
    except Exception as e:  # noqa: BLE001 (a broken backend must not lose a result)
      env["jax_backend"] = f"unavailable: {e}"
  return env


class OutputError(ValueError):
  """An output path that cannot or must not be written; the message names it."""


def check_writable(path: str | os.PathLike, what: str = "output") -> Path:
  """Raise :class:`OutputError` unless ``path`` (a file or folder to be) can be written:
  its nearest existing ancestor is a writable folder, and ``path`` itself is not a folder
  when a file is expected (or the reverse, checked by the callers)."""
  path = Path(path)
  probe = path.parent
  while not probe.exists():
    probe = probe.parent
  if not probe.is_dir():
    raise OutputError(f"{what} {path}: {probe} is a file, not a folder")
  if not os.access(probe, os.W_OK | os.X_OK):
    raise OutputError(f"{what} {path}: {probe} is not writable")
  if path.exists() and not os.access(path, os.W_OK):
    raise OutputError(f"{what} {path}: not writable")
  return path


def check_output_file(path: str | os.PathLike | None, what: str = "--out", overwrite: bool = False,
                      inputs: Iterable[str | os.PathLike | None] = ()) -> Path | None:
  """Check an output file before work starts (None: nothing to check).

  Refuses: the path of one of ``inputs`` (even with ``overwrite``), an existing folder,
  an existing file without ``overwrite``, an unwritable place.
  """
  if path is None or path == "":
    return None
  path = Path(path)
  for i in inputs:
    if i and Path(i).exists() and same_path(path, i):
      raise OutputError(f"{what} {path} is also an input of this command; it is never overwritten: "
                        f"choose another output path")
  if path.is_dir():
    raise OutputError(f"{what} {path} is a folder; expected a file path")
  if path.exists() and not overwrite:
    raise OutputError(f"{what} {path} exists; pass --overwrite to replace it, or choose another path")
  return check_writable(path, what)


def same_path(a: str | os.PathLike, b: str | os.PathLike) -> bool:
  """Whether ``a`` and ``b`` name one file or folder: equal once resolved (symbolic links,
  ``..``), or, when both exist, the same inode (a hard link)."""
  a, b = Path(a), Path(b)
  if a.resolve() == b.resolve():
    return True
  try:
    return os.path.samefile(a, b)
  except OSError:
    return False


def check_distinct_outputs(named: dict[str, str | os.PathLike | None]) -> None:
  """Refuse two outputs of one command that name the same file.

  Args:
    named: ``{"--out": path, "--viz": path, ...}``; empty or None entries are ignored.

  Raises: :class:`OutputError` naming both flags and the path.
  """
  items = [(k, Path(v)) for k, v in named.items() if v]
  for i, (flag_a, a) in enumerate(items):
    for flag_b, b in items[i + 1:]:
      if same_path(a, b):
        raise OutputError(f"{flag_a} and {flag_b} both name {a}: the second would overwrite the "
                          "first; give each output its own path")


def check_output_folder(path: str | os.PathLike, what: str = "--out",
                        inputs: dict[str, str | os.PathLike | None] | None = None) -> Path:
  """Refuse an output folder that is one of the command's input files or folders.

  Args:
    path: the output folder (need not exist).
    what: its flag, for the message.
    inputs: ``{"--dataset": path, ...}``; empty or None entries are ignored.

  Returns: ``path`` once :func:`check_writable` accepts it.

  Raises: :class:`OutputError` naming both flags and the path.
  """
  path = Path(path)
  for flag, i in (inputs or {}).items():
    if i and same_path(path, i):
      raise OutputError(f"{what} {path} is also the {flag} of this command: outputs never go into "
                        "an input's place; choose another folder")
  return check_writable(path, what)


def digest(obj: Any, n: int = 12) -> str:
  """Short sha1 of ``obj``'s canonical JSON (sorted keys; non-JSON values via ``str``)."""
  text = json.dumps(obj, sort_keys=True, default=str)
  return hashlib.sha1(text.encode()).hexdigest()[:n]


def file_digest(path: str | os.PathLike) -> str | None:
  """sha256 (16 hex) of a file's bytes, or None when it does not exist."""
  path = Path(path)
  return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else None


def tree_digest(root: str | os.PathLike, pattern: str = "*") -> str | None:
  """sha256 (16 hex) of the names and bytes of the files under ``root`` matching ``pattern``
  (sorted), or None when ``root`` is not a folder."""
  root = Path(root)
  if not root.is_dir():
    return None
  h = hashlib.sha256()
  for path in sorted(p for p in root.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts):
    h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
  return h.hexdigest()[:16]


def dataset_digest(path: str | os.PathLike) -> str | None:
  """Digest of a dataset: its ``dataset.json`` (a synthetic dataset's config, seed and
  counts) when present, else the sorted names under ``scenes/`` and ``models/``
  (GraspNet-1Billion); None when ``path`` does not exist."""
  path = Path(path)
  if not path.exists():
    return None
  meta = path / "dataset.json"
  if meta.is_file():
    return file_digest(meta)
  names = [p.name for sub in ("scenes", "models") if (path / sub).is_dir()
           for p in sorted((path / sub).iterdir())]
  return digest(names, 16)


def checkpoint_digest(workdir: str | os.PathLike) -> str:
  """Digest of a training workdir: its ``config.json`` and the names of its checkpoints.

  Raises :class:`FileNotFoundError` when ``workdir`` has no config.json."""
  workdir = Path(workdir)
  if not (workdir / "config.json").is_file():
    raise FileNotFoundError(f"{workdir}: no config.json (not a `graspjax train` workdir)")
  steps = sorted(p.name for p in (workdir / "checkpoints").glob("*") if p.name.isdigit())
  return digest([file_digest(workdir / "config.json"), steps], 16)
