"""Do a dataset's grasp labels agree with the official force-closure test?

For every object of a generated dataset (``graspjax make-dataset``), samples
self-collision-free labelled grasps from ``grasp_label/XXX_labels.npz`` (``--fc`` in
force closure, ``score > 0``, and ``--neg`` without it, ``score == -1``) and
recomputes their friction coefficient with graspnetAPI's dex-net code
(``eval_utils.get_grasp_score`` on the dataset's own ``textured.obj`` /
``textured.sdf``, the grasp built exactly as ``eval_utils.collision_detection`` builds
it), in the separate graspnetAPI environment (``tools/graspnetapi-venv.sh``).
Prints the per-object and overall agreement rate (the benchmark issue asks for
>= 95%) and writes them as JSON.

  python experiments/checks/label_agreement.py data/synthetic_small --out experiments/results/label_agreement_small.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("dataset", help="dataset root (has models/ and grasp_label/)")
  ap.add_argument("--fc", type=int, default=30, help="force-closure grasps per object")
  ap.add_argument("--neg", type=int, default=10, help="tested non-force-closure grasps per object")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--out", default="", help="JSON file for the rates")
  args = ap.parse_args()

  from conftest import Oracle, find_oracle_python
  from test_synth_grasp_labels import ORACLE_LABELS, _sample

  from data_tools import grasp_labels as GL
  from graspjax.io import atomic_write_bytes

  root = Path(args.dataset)
  python = find_oracle_python()
  if python is None:
    print("graspnetAPI environment not found: build it with tools/graspnetapi-venv.sh "
          "(or set GRASPNETAPI_PYTHON)", file=sys.stderr)
    return 2
  label_files = sorted((root / "grasp_label").glob("*_labels.npz"))
  if not label_files:
    print(f"{root / 'grasp_label'}: no *_labels.npz files (is {root} a generated dataset?)",
          file=sys.stderr)
    return 2
  rng = np.random.default_rng(args.seed)
  inputs, mine, names = {}, {}, []
  for path in label_files:
    oid = path.name.split("_")[0]
    model_dir = root / "models" / oid
    if not (model_dir / "textured.sdf").is_file():
      print(f"{model_dir / 'textured.sdf'}: missing (the labels need their model files)",
            file=sys.stderr)
      return 2
    with np.load(path) as f:
      labels = {k: f[k] for k in ("points", "offsets", "scores", "collision")}
    free = ~labels["collision"]
    picks = [_sample(labels, (labels["scores"] > 0) & free, args.fc, rng),
             _sample(labels, (labels["scores"] == -1) & free, args.neg, rng)]
    g = GL.label_grasps(labels, np.concatenate(picks))
    name = f"obj{oid}"
    names.append(name)
    inputs.update({f"dir_{name}": str(model_dir), f"R_{name}": g["rotation"],
                   f"t_{name}": g["translation"], f"w_{name}": g["width"], f"d_{name}": g["depth"]})
    mine[name] = g["score"]
  inputs["names"] = names
  t0 = time.time()
  with tempfile.TemporaryDirectory(prefix="label_agreement_") as tmp:
    out = Oracle(python, Path(tmp)).run(ORACLE_LABELS, timeout=7200, **inputs)
  per_object, agree_all, fc_all = {}, [], []
  for name in names:
    agree = np.isclose(out[name]["mu"], mine[name])
    per_object[name[3:]] = {"grasps": int(len(agree)), "force_closure": int(np.sum(mine[name] > 0)),
                            "agree": float(agree.mean()) if len(agree) else float("nan")}
    agree_all.append(agree)
    fc_all.append(mine[name] > 0)
    print(f"object {name[3:]}: {agree.mean():.3f} of {len(agree)} ({np.sum(mine[name] > 0)} with force closure)")
  agree, fc = np.concatenate(agree_all), np.concatenate(fc_all)
  result = {
    "dataset": str(root), "objects": len(names), "grasps": int(len(agree)),
    "agree": float(agree.mean()), "agree_force_closure": float(agree[fc].mean()),
    "agree_no_force_closure": float(agree[~fc].mean()) if np.any(~fc) else None,
    "oracle_seconds": round(time.time() - t0, 1), "per_object": per_object,
  }
  print(f"all: label mu == graspnetAPI mu on {result['agree']:.4f} of {len(agree)} grasps "
        f"({int(fc.sum())} with force closure: {result['agree_force_closure']:.4f})")
  if args.out:
    atomic_write_bytes(Path(args.out), (json.dumps(result, indent=1) + "\n").encode())
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
