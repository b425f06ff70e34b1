"""Can MJX (MuJoCo XLA) batch our grasp attempts, and is it faster here?

Builds one benchmark scene exactly as ``graspjax simulate`` does
(graspjax.sim.scene.load_scene), times C MuJoCo's ``mj_step`` on it, and tries each MJX
implementation that this machine could run (``jax``; ``cpp``; ``warp`` needs an NVIDIA
GPU): ``mjx.put_model``, then a jitted ``mjx.step`` vmapped over ``--batch`` copies. Prints
one JSON object: per implementation either its steps/s beside C MuJoCo's, with the largest
qpos difference after ``--steps`` steps, or the error that stopped it.

MJX must match the MuJoCo it wraps, so run it in an environment with ``mujoco-mjx``
(e.g. ``python -m venv .venv-mjx && .venv-mjx/bin/pip install mujoco-mjx trimesh scipy
opencv-python-headless``) and this checkout on the path:

  PYTHONPATH=. .venv-mjx/bin/python experiments/benchmarks/sim_mjx.py --dataset data/synthetic_small
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time


def time_c(m, steps: int, batch: int) -> tuple[float, object]:
  """Steps/s of C MuJoCo stepping ``batch`` copies one after another; and one final qpos."""
  import mujoco  # noqa: PLC0415

  start = time.perf_counter()
  qpos = None
  for _ in range(batch):
    d = mujoco.MjData(m)
    for _ in range(steps):
      mujoco.mj_step(m, d)
    qpos = d.qpos.copy()
  return steps * batch / (time.perf_counter() - start), qpos


def try_mjx(m, impl: str, steps: int, batch: int, qpos_c) -> dict:
  """Put ``m`` on MJX with ``impl`` and time a vmapped, scanned ``mjx.step``."""
  import jax  # noqa: PLC0415
  import numpy as np  # noqa: PLC0415

  out = {"impl": impl}
  try:
    from mujoco import mjx  # noqa: PLC0415  (absent unless mujoco-mjx is installed)

    refs: dict = {}
    kw = {"keepalive_refs": refs} if impl == "cpp" else {}
    start = time.perf_counter()
    mx = mjx.put_model(m, impl=impl, **kw)
    dx = mjx.make_data(mx, **({"impl": impl, **kw} if impl == "cpp" else {}))
    out["put_seconds"] = time.perf_counter() - start

    def rollout(d):
      return jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=steps)[0]

    run = jax.jit(jax.vmap(rollout))
    batched = jax.tree_util.tree_map(lambda x: jax.numpy.stack([x] * batch), dx)
    start = time.perf_counter()
    jax.block_until_ready(run(batched).qpos)
    out["compile_and_first_seconds"] = time.perf_counter() - start
    start = time.perf_counter()
    res = run(batched)
    jax.block_until_ready(res.qpos)
    out["steps_per_second"] = steps * batch / (time.perf_counter() - start)
    out["max_qpos_difference"] = float(np.max(np.abs(np.asarray(res.qpos[0]) - qpos_c)))
  except Exception as e:  # noqa: BLE001  (the report is which implementation fails, and why)
    out["error"] = f"{type(e).__name__}: {e}".splitlines()[0][:300]
  return out


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--dataset", required=True)
  p.add_argument("--camera", default="realsense")
  p.add_argument("--scene", type=int, default=100)
  p.add_argument("--steps", type=int, default=200)
  p.add_argument("--batch", type=int, default=8)
  p.add_argument("--impl", default="jax,cpp,warp")
  args = p.parse_args(argv)

  import mujoco  # noqa: PLC0415

  from graspjax.data.graspnet import GraspNetDataset  # noqa: PLC0415
  from graspjax.sim import scene as scene_lib  # noqa: PLC0415

  ds = GraspNetDataset(args.dataset, args.camera)
  sim, _ = scene_lib.load_scene(ds, args.scene, 0, scene_lib.SimConfig())
  m = sim.model
  kinds = sorted({mujoco.mjtGeom(int(t)).name for t in m.geom_type})
  c_rate, qpos_c = time_c(m, args.steps, args.batch)
  report = {"machine": platform.platform(), "mujoco": mujoco.__version__, "scene": args.scene,
            "ngeom": int(m.ngeom), "geom_types": kinds, "steps": args.steps,
            "batch": args.batch, "c_steps_per_second": c_rate,
            "mjx": [try_mjx(m, impl, args.steps, args.batch, qpos_c)
                    for impl in args.impl.split(",")]}
  for r in report["mjx"]:
    if "steps_per_second" in r:
      r["speedup_vs_c"] = r["steps_per_second"] / c_rate
  print(json.dumps(report, indent=1))
  return 0


if __name__ == "__main__":
  sys.exit(main())
