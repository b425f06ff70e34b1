"""graspjax: RGBD-Grasp (Gou et al., ICRA 2021) in JAX.

An RGB-only Angle-View Net predicts per-cell gripper orientations (the Angle-View
Heatmap); a vmapped Fast Analytic Search turns them into 7-DoF grasps using depth.

The entry points a user starts from (loaded on first use, so ``import graspjax`` and
``graspjax --help`` stay fast):

* :func:`load_model` (``graspjax.api``): a trained run folder (the AVN or a comparator);
* :func:`predict`: grasps ``(N, 17)`` for one RGB-D frame;
* :func:`evaluate`: the GraspNet AP of a dump folder;
* :class:`GraspNetDataset` (``graspjax.data.graspnet``): a GraspNet-1Billion-layout reader;
* :class:`Grasps` (``graspjax.grasps``): the padded grasp pytree, ``Grasps.from_array(g)``.

Example::

  import graspjax
  model = graspjax.load_model("runs/demo/sweep/train/avn")
  ds = graspjax.GraspNetDataset("runs/demo/dataset", "realsense")
  g = graspjax.predict(model, ds.rgb(100, 0), ds.depth(100, 0), ds.camK(100))
  print(g.shape, graspjax.Grasps.from_array(g).num_valid())

See README.md and docs/ for the rest; conventions live in ``graspjax.geometry``.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
  "load_model": "graspjax.api",
  "predict": "graspjax.api",
  "evaluate": "graspjax.api",
  "Model": "graspjax.api",
  "GraspNetDataset": "graspjax.data.graspnet",
  "Grasps": "graspjax.grasps",
}
"""Public name -> the module that defines it (imported when the name is first used)."""

__all__ = ["GraspNetDataset", "Grasps", "Model", "__version__", "evaluate", "load_model", "predict"]


def __getattr__(name: str):
  """PEP 562: import an entry point's module on first use of its name."""
  module = _EXPORTS.get(name)
  if module is None:
    raise AttributeError(f"module 'graspjax' has no attribute {name!r}")
  value = getattr(importlib.import_module(module), name)
  globals()[name] = value
  return value


def __dir__() -> list[str]:
  return sorted(set(globals()) | set(_EXPORTS))
