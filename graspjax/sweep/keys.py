"""Stage keys: what a stage's result depends on, hashed.

A stage's key hashes (1) its resolved config as JSON (every default included, so a
changed library default changes the key), (2) the keys of the stages it reads (which in
turn hash theirs: the dataset's digest, the tables, the model) and (3) the declared
version of its kind's behaviour (:attr:`graspjax.sweep.stages.Stage.version`). A stage
whose key is unchanged is never run again. :func:`code_version` (a digest of the sources)
is provenance only: it is recorded beside results and named when a worker computes
another key than the sweep, never hashed into a key.
"""

from __future__ import annotations

import functools
import importlib
from pathlib import Path

import graspjax
from graspjax.outputs import checkpoint_digest, dataset_digest, digest, file_digest, tree_digest  # noqa: F401


@functools.cache
def code_version(package: str = "graspjax") -> str:
  """``VERSION+SOURCE_DIGEST`` of an installed package of this checkout (``graspjax`` or
  ``data_tools``): the sha256 of its ``.py`` files (provenance: which code ran)."""
  if package == "graspjax":
    root = Path(graspjax.__file__).resolve().parent
  else:
    root = Path(importlib.import_module(package).__file__).resolve().parent
  return f"{graspjax.__version__}+{tree_digest(root, '*.py')}"
