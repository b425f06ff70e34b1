"""Stage keys hash declared versions, not source digests: this test is what keeps them honest.

It runs one tiny trial with a stage of every kind (noisy copy, grasp tables, train, dump,
evaluate) through the library and compares a fingerprint of each stage's outputs with the
one stored in ``tests/stage_fingerprints.json`` for that kind's declared
:attr:`graspjax.sweep.stages.Stage.version`. An edit that changes what a stage writes
without bumping its kind's version fails here, naming the kind; bump the version in
graspjax/sweep/stages.py in the same change and store the new fingerprint with

    .venv/bin/python tests/test_stage_versions.py --update

Integer and byte outputs (noisy depth, tables) are compared exactly; floating-point
summaries (parameters, grasps, AP) with a tolerance far above the float noise between CPUs
and far below what a change of behaviour moves them by.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
STORE = Path(__file__).with_name("stage_fingerprints.json")
KINDS = ("noisy", "tables", "train", "dump", "evaluate")
RTOL = 2e-3


def _study(dataset: Path):
  from graspjax import sweep as sweep_lib

  base = sweep_lib.ExperimentConfig(
    dataset=str(dataset), train_config=str(ROOT / "experiments/configs/train_tiny.py"),
    train_set=("steps=6", "log_every=3", "eval_every=0", "checkpoint_every=6", "progress=false",
               "data.batch_size=2", "mesh_shape=[1]", "data.num_workers=0", "data.image_wh=[64,32]",
               "labels.grid=[8,16]", "model.width=8", "model.decoder_widths=[16,8]",
               "eval_split=test_seen"),  # the test preset has no validation scene
    train_camera="realsense", test_camera="realsense", splits=("seen",), frames=1,
    test_depth_noise=0.003, noise_seed=1, dump_set=("top_n=50",))
  # avn: noisy, tables and train; gt: the dump and evaluation kinds, on no trained model
  trials = (sweep_lib.Trial("avn", ("source=avn",), (("method", "avn"),)),
            sweep_lib.Trial("gt", ("source=gt",), (("method", "gt"),)))
  return sweep_lib.StudyConfig(name="stage_versions", base=base, trials=trials,
                               tables=(sweep_lib.TableSpec("AP", rows=("method",), cols=("split",)),))


def _sha(arrays: dict) -> str:
  h = hashlib.sha256()
  for k in sorted(arrays):
    a = np.ascontiguousarray(arrays[k])
    h.update(k.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
  return h.hexdigest()


def _noisy(out: Path) -> dict:
  """The noise the stage added, exactly: for each depth PNG it rewrote, the noisy minus the
  clean depth on the pixels valid in the clean frame (0 elsewhere). With integer depth the
  rounded noise does not depend on the clean depth's values, only on the frame's seed, the
  noise model and which pixels are valid, so the fingerprint follows the stage's behaviour
  and not the renderer's last millimetre (which moves with the versions of its libraries)."""
  import cv2

  noise = {}
  for p in sorted(out.glob("scenes/*/*/depth/*.png")):
    if p.is_symlink():
      continue
    clean_path = (p.parent.parent / "rgb").resolve().parent / "depth" / p.name  # the original
    noisy = cv2.imread(str(p), cv2.IMREAD_UNCHANGED).astype(np.int32)
    clean = cv2.imread(str(clean_path), cv2.IMREAD_UNCHANGED).astype(np.int32)
    noise[str(p.relative_to(out))] = np.where(clean > 0, noisy - clean, 0)
  return {"noise_sha256": _sha(noise), "files": len(noise)}


def _tables(out: Path) -> dict:
  arrays = {}
  for p in sorted(out.glob("*.npz")):
    with np.load(p) as z:
      arrays.update({f"{p.name}:{k}": z[k] for k in z.files})
  return {"sha256": _sha(arrays), "files": len(list(out.glob("*.npz")))}


def _train(run: Path) -> dict:
  import jax

  from graspjax.avn import trainer

  model = trainer.restore_for_inference(run)
  leaves = [np.asarray(x, np.float64) for x in jax.tree.leaves(model.variables)]
  losses = [json.loads(l)["loss"] for l in (run / "metrics.jsonl").read_text().splitlines()
            if json.loads(l).get("kind") == "train"]
  return {"abs_sum": float(sum(np.abs(x).sum() for x in leaves)),
          "sum": float(sum(x.sum() for x in leaves)), "leaves": len(leaves),
          "losses": [float(v) for v in losses]}


def _dump(out: Path) -> dict:
  rows = [np.load(p) for p in sorted(out.glob("scene_*/*/*.npy"))]
  allrows = np.concatenate(rows) if rows else np.zeros((0, 17))
  return {"files": len(rows), "rows": int(len(allrows)),
          "column_sums": [float(v) for v in allrows.astype(np.float64).sum(0)]}


def _evaluate(out: Path) -> dict:
  summary = json.loads((out / "summary.json").read_text())
  res = np.load(out / "res.npy")
  return {"res_sum": float(res.astype(np.float64).sum()), "res_shape": list(res.shape),
          "summary": {k: summary[k] for k in sorted(summary)
                      if isinstance(summary[k], (int, float)) and k != "seconds"}}


FINGERPRINT = {"noisy": _noisy, "tables": _tables, "train": _train, "dump": _dump,
               "evaluate": _evaluate}


def fingerprints(dataset: Path, workdir: Path) -> dict:
  """kind -> {"version", "stages": {trial-independent stage label -> fingerprint}}."""
  from graspjax import sweep as sweep_lib
  from graspjax.sweep import stages as stages_lib

  sweep = sweep_lib.Sweep(_study(dataset), workdir, progress=False)
  sweep.run()
  ctx = stages_lib.Context(sweep.stage_root, sweep.backend)
  out: dict = {k: {"version": None, "stages": {}} for k in KINDS}
  for plan in sweep.plans:
    for stage in plan.stages():
      if plan.trial.name == "avn" and stage.kind in ("dump", "evaluate"):
        continue  # they read the trained model: the gt trial checks these kinds on their own
      label = f"{plan.trial.name}:{stage.kind}" if stage.kind in ("dump", "evaluate") else stage.kind
      if stage.kind == "tables":
        label = f"tables:{stage.camera}:{len(out['tables']['stages'])}"
        if any(v.get("key") == stage.key for v in out["tables"]["stages"].values()):
          continue
      out[stage.kind]["version"] = stage.version
      out[stage.kind]["stages"][label] = {"key": stage.key, **FINGERPRINT[stage.kind](stage.output(ctx))}
  for v in out.values():
    for fp in v["stages"].values():
      fp.pop("key")
  return out


def _close(a, b, path="") -> list[str]:
  """Where two fingerprints differ (floats within RTOL, everything else exactly)."""
  if isinstance(a, dict) and isinstance(b, dict):
    keys = sorted(set(a) | set(b))
    return [d for k in keys for d in (_close(a.get(k), b.get(k), f"{path}.{k}") if k in a and k in b
                                      else [f"{path}.{k}: only in one"])]
  if isinstance(a, list) and isinstance(b, list):
    if len(a) != len(b):
      return [f"{path}: {len(a)} != {len(b)} entries"]
    return [d for i, (x, y) in enumerate(zip(a, b)) for d in _close(x, y, f"{path}[{i}]")]
  if isinstance(a, float) or isinstance(b, float):
    ok = np.isclose(float(a), float(b), rtol=RTOL, atol=1e-6)
    return [] if ok else [f"{path}: {b} -> {a}"]
  return [] if a == b else [f"{path}: {b!r} -> {a!r}"]


@pytest.mark.filterwarnings("ignore")
def test_every_stage_kind_writes_what_its_version_says(tiny_dataset, tmp_path):
  stored = json.loads(STORE.read_text())
  got = fingerprints(tiny_dataset, tmp_path / "sweep")
  problems = []
  for kind in KINDS:
    assert got[kind]["stages"], f"the tiny trial ran no {kind} stage"
    want = stored.get(kind)
    if want is None or want["version"] != got[kind]["version"]:
      problems.append(f"{kind}: version {got[kind]['version']} has no stored fingerprint (stored: "
                      f"{None if want is None else want['version']}); store it with --update")
      continue
    diff = _close(got[kind]["stages"], want["stages"])
    if diff:
      problems.append(f"{kind} stage outputs changed without a version bump ({'; '.join(diff[:4])}): "
                      f"bump {kind.capitalize()}Stage.version in graspjax/sweep/stages.py and run "
                      f"tests/test_stage_versions.py --update")
  assert not problems, "\n".join(problems)


def test_fingerprint_comparison_catches_what_it_must():
  base = {"sha256": "ab", "files": 3, "sums": [1.0, 2.0]}
  assert _close(base, dict(base)) == []
  assert _close({**base, "sums": [1.0 + 1e-5, 2.0]}, base) == []          # float noise
  assert _close({**base, "sums": [1.05, 2.0]}, base)                       # a behaviour change
  assert _close({**base, "sha256": "ac"}, base)                            # bytes
  assert _close({**base, "files": 4}, base)
  assert _close({"a": 1}, {"b": 1})


if __name__ == "__main__":  # --update: store the fingerprints of the current code
  if sys.argv[1:] != ["--update"]:
    sys.exit("usage: python tests/test_stage_versions.py --update")
  import os
  import tempfile

  os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=8")
  sys.path.insert(0, str(ROOT))
  from data_tools.make_dataset import make_dataset
  from data_tools.presets import get_preset

  with tempfile.TemporaryDirectory() as tmp:
    root = Path(os.environ.get("GRASPJAX_TEST_DATASET") or Path(tmp) / "dataset")
    make_dataset(root, get_preset("test"), seed=0, workers=2, progress=False)
    fps = fingerprints(root, Path(tmp) / "sweep")
  STORE.write_text(json.dumps(fps, indent=1, sort_keys=True) + "\n")
  print(f"wrote {STORE}: " + ", ".join(f"{k} v{v['version']}" for k, v in fps.items()))
