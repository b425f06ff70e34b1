"""``graspjax demo``: the whole pipeline on the tiny synthetic benchmark, into report.html.

The demo is one study of :mod:`graspjax.sweep` (:func:`demo_study`), so a rerun with
the same ``--out`` reuses every stage already done:

1. build (or reuse) the ``tiny`` synthetic benchmark (what ``graspjax make-dataset`` does);
2. train a small AVN on its RGB frames (:func:`graspjax.avn.trainer.train`);
3. dump grasps for the test scenes (:func:`graspjax.inference.dump`) from three candidate
   sources: the AVN's AVH (AVN(RGB)+FAS), random orientations (Random+FAS) and the
   ground-truth AVH (GT-AVH+FAS, an orientation oracle);
4. score them with our GraspNet AP evaluator (:func:`graspjax.evaluation.scoring.score_dump`);
5. write ``OUT/report.html``: the AP table, an RGB frame with the predicted grasps drawn
   (and the random candidates' grasps beside it), the predicted AVH heatmap, and the 3D
   scene (depth cloud + grippers) in an embedded viewer; ``OUT/scene.glb`` beside it.

Deterministic for a given ``seed`` (training, random candidates and the report's
sampling are all seeded).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import platform
import time
from pathlib import Path
from typing import NamedTuple

import cv2
import jax
import numpy as np

from graspjax import config as config_lib
from graspjax import geometry, inference
from graspjax import sweep as sweep_lib
from graspjax.data import graspnet
from graspjax.data.frames import network_frame
from graspjax.io import atomic_write_text
from graspjax.viz import grippers, report

METHODS = (("AVN(RGB)+FAS", "avn"), ("Random+FAS", "random"), ("GT-AVH+FAS", "gt"))


class DemoResult(NamedTuple):
  """What :func:`run_demo` made: the report, the sweep behind it and the next steps."""

  report: Path
  sweep: sweep_lib.Sweep
  next_steps: list[str]


@dataclasses.dataclass(frozen=True)
class DemoConfig:
  """What the demo runs. ``--set`` on the command line overrides any field."""

  out: str = "runs/demo"
  """Output folder: report.html, scene.glb, and the sweep's stages under sweep/."""
  dataset: str = ""
  """Dataset to reuse ('' = OUT/dataset, built with ``make-dataset --preset {preset}``)."""
  preset: str = "tiny"
  dataset_set: tuple[str, ...] = ("cameras=['realsense']",)
  """``make-dataset --set`` overrides when the demo builds the dataset (one camera: faster)."""
  seed: int = 0
  camera: str = "realsense"
  splits: tuple[str, ...] = ("seen", "similar", "novel")
  frames: int = 16
  """Test frames dumped and scored per test scene (0 = all 256): frames 0, S, ...,
  (frames - 1) * S for ``frame_stride`` S, i.e. spread over the scene's camera poses."""
  frame_stride: int = 16
  train_config: str = "experiments/configs/train_tiny.py"
  """Train config file (relative to the repository root)."""
  train_set: tuple[str, ...] = ()
  dump_set: tuple[str, ...] = ()
  evaluate_set: tuple[str, ...] = ()
  max_grasps_drawn: int = 15
  """Best grasps (after the detector's NMS) drawn in the pictures and the 3D scene."""
  max_points: int = 15000
  """Points of the depth cloud in the 3D view."""


QUICK = ("frames=2", "splits=['seen','novel']",
         "train_set=['steps=20','eval_every=0','checkpoint_every=20','log_every=5']",
         "dump_set=['top_n=200']")
"""Overrides of ``--quick``: a shortened run (20 train steps, 2 frames of 2 test scenes)
for the end-to-end test. The pipeline is the same; the numbers mean little."""


def demo_study(cfg: DemoConfig) -> sweep_lib.StudyConfig:
  """The demo as a sweep study: three candidate sources on the test camera."""
  dataset = cfg.dataset or str(Path(cfg.out) / "dataset")
  base = sweep_lib.ExperimentConfig(
    dataset=dataset, dataset_preset="" if cfg.dataset else cfg.preset, dataset_seed=cfg.seed,
    dataset_set=() if cfg.dataset else tuple(cfg.dataset_set),
    train_config=cfg.train_config, train_set=tuple(cfg.train_set), train_camera=cfg.camera,
    seed=cfg.seed, test_camera=cfg.camera, splits=tuple(cfg.splits), frames=cfg.frames,
    frame_stride=cfg.frame_stride,
    dump_set=tuple(cfg.dump_set), evaluate_set=tuple(cfg.evaluate_set))
  return sweep_lib.StudyConfig(
    name="demo", base=base,
    trials=tuple(sweep_lib.Trial(name, (f"source={src}",), (("method", name),))
                 for name, src in METHODS),
    tables=(sweep_lib.TableSpec("AP", rows=("method",), cols=("split", "metric")),))


def _table_rows(results: list[dict], splits) -> tuple[list[str], list[list]]:
  header = ["method"] + [f"{s} {m}" for s in list(splits) + ["mean"] for m in sweep_lib.METRICS]
  rows = []
  records = sweep_lib.results_to_records(results)
  for r in results:
    row = [r["trial"]]
    for s in list(splits) + ["mean"]:
      rec = next((x for x in records if x["trial"] == r["trial"] and x["split"] == s), None)
      row += [None if rec is None else float(rec[m]) for m in sweep_lib.METRICS]
    rows.append(row)
  return header, rows


def predict_avh(checkpoint: Path, rgb: np.ndarray, depth: np.ndarray,
                K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """The trained AVN's AVH for one frame, as the detector sees it.

  The frame is cut and resized to the network's input exactly as ``graspjax dump`` does
  (:func:`graspjax.data.frames.network_frame`). Returns ``(avh, rgb_network)``: float
  ``(G_H, G_W, V*A)`` confidences and the uint8 network image they cover.
  """
  model = inference.load_model(checkpoint)
  rgb_n, depth_n, K_n = network_frame(rgb, depth, K, tuple(int(x) for x in model.config.data.image_wh),
                                     model.config.data.frame)
  return np.asarray(model.predict_avh(rgb_n, depth_n, K_n), np.float32), rgb_n


def _frame_for_report(dataset_path: Path, camera: str, splits) -> tuple[int, int, str]:
  for split in splits:
    scenes = graspnet.split_scene_ids(dataset_path, split)
    if scenes:
      return scenes[0], 0, split
  raise sweep_lib.SweepError(f"{dataset_path}: no scene of splits {list(splits)}")


def _dump_grasps(dump_dir: Path, scene: int, camera: str, frame: int) -> np.ndarray:
  path = dump_dir / f"scene_{scene:04d}" / camera / f"{frame:04d}.npy"
  if not path.is_file():
    raise sweep_lib.SweepError(f"the dump has no {path}")
  g = np.load(path).astype(np.float64).reshape(-1, 17)
  return g[np.argsort(-g[:, 0], kind="stable")]


def build_report(cfg: DemoConfig, sweep: sweep_lib.Sweep, results: list[dict], seconds: float,
                 command: str = "graspjax demo") -> Path:
  """Write ``OUT/report.html`` (and ``OUT/scene.glb``) from a finished demo sweep."""
  out = Path(cfg.out)
  plans = {p.trial.name: p for p in sweep.plans}
  avn_plan = plans[METHODS[0][0]]
  ctx = sweep.context()
  dataset_path = Path(avn_plan.dataset.path)
  scene, frame, split = _frame_for_report(dataset_path, cfg.camera, cfg.splits)
  ds = graspnet.GraspNetDataset(dataset_path, cfg.camera)
  rgb = np.ascontiguousarray(ds.rgb(scene, frame))
  depth = np.asarray(ds.depth(scene, frame), np.float32)
  K = np.asarray(ds.camK(scene), np.float64)
  figures, notes = [], []
  drawn = {}
  for name, _ in METHODS:
    plan = plans[name]
    g = _dump_grasps(plan.dump.output(ctx), scene, cfg.camera, frame)
    g = g[g[:, 1] > 0] if len(g) else g
    drawn[name] = g[: cfg.max_grasps_drawn]
    img = grippers.grasp_picture(rgb, g, K, top=cfg.max_grasps_drawn,
                                 title=f"{name}: scene {scene} ({split}), frame {frame} ({cfg.camera})")
    figures.append((f"{name}: the {len(drawn[name])} best of {len(g)} grasps on scene {scene} "
                    f"({split}), frame {frame} ({cfg.camera}); colour = score (colour bar), "
                    f"number = rank", img))
  checkpoint = avn_plan.train.output(ctx) if avn_plan.train is not None else None
  if checkpoint is not None:
    avh, rgb_n = predict_avh(checkpoint, rgb, depth, K)
    scale = max(1, 480 // rgb_n.shape[1])
    big = cv2.resize(rgb_n, (rgb_n.shape[1] * scale, rgb_n.shape[0] * scale),
                     interpolation=cv2.INTER_LINEAR)
    figures.insert(1, (f"Predicted AVH on the network's view of the frame: per grid cell the "
                       f"highest of the {avh.shape[-1]} orientation-class confidences "
                       f"({avh.shape[0]}x{avh.shape[1]} cells; bright = confident)",
                       report.avh_overlay(big, avh)))
  points = np.asarray(geometry.depth_to_points(depth, K)).reshape(-1, 3)
  colors = rgb.reshape(-1, 3)
  valid = depth.reshape(-1) > 0
  g = drawn[METHODS[0][0]]
  mesh_v = mesh_f = mesh_c = None
  links = []
  if len(g):
    R = g[:, 4:13].reshape(-1, 3, 3)
    t = g[:, 13:16]
    mesh = grippers.gripper_mesh(R, t, g[:, 1], g[:, 3], scores=g[:, 0])
    mesh_v, mesh_f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    mesh_c = np.asarray(mesh.visual.face_colors)[:, :3]
    grippers.scene_glb(out / "scene.glb", points[valid], colors[valid], grasps=g)
    links.append(("scene.glb (3D scene for any glTF viewer)", "scene.glb"))
  scene_json = report.scene_payload(points[valid], colors[valid], mesh_v, mesh_f, mesh_c,
                                    max_points=cfg.max_points, seed=cfg.seed)
  header, rows = _table_rows(results, cfg.splits)
  notes.append(f"Command: {command}. Seed {cfg.seed}. Wall time {seconds:.0f} s on "
               f"{platform.node() or 'this machine'} ({platform.machine()}, "
               f"{multiprocessing.cpu_count()} CPU cores, JAX {_jax_backend()}).")
  notes.append("AP in percent, GraspNet-1Billion metric as implemented by graspjax.evaluation, "
               f"on the synthetic '{cfg.preset}' benchmark's {cfg.camera} test frames. "
               "Random+FAS: random orientations searched by the same FAS; GT-AVH+FAS: the "
               "ground-truth AVH (binary: labelled orientations, unranked) in place of the "
               "network: an orientation oracle, not an AP upper bound (AP also scores the "
               "grasps' order).")
  notes += next_steps(cfg, sweep)
  details = json.dumps({"demo": config_lib.to_dict(cfg),
                        "trials": {r["trial"]: r["metrics"] for r in results}}, indent=2)
  return report.write_report(out / "report.html", "graspjax demo: RGBD-Grasp on the tiny benchmark",
                             figures=figures, tables=[("Grasp AP", header, rows)], scene=scene_json,
                             notes=notes, links=links, details=details)


def next_steps(cfg: DemoConfig, sweep: sweep_lib.Sweep) -> list[str]:
  """Where the demo's trained model and grasp tables are, and the exact ``graspjax
  predict`` command for one of its test frames."""
  ctx = sweep.context()
  plan = {p.trial.name: p for p in sweep.plans}[METHODS[0][0]]
  dataset = Path(plan.dataset.path)
  lines = []
  if plan.train is not None:
    lines.append(f"Trained AVN: {plan.train.output(ctx)}")
  for camera, stage in plan.tables.items():
    lines.append(f"Grasp tables ({camera}): {stage.output(ctx)}")
  scene, frame, _ = _frame_for_report(dataset, cfg.camera, cfg.splits)
  cam = dataset / "scenes" / f"scene_{scene:04d}" / cfg.camera
  if plan.train is not None:
    lines.append(
      f"Next: graspjax predict --checkpoint {plan.train.output(ctx)} --rgb {cam}/rgb/{frame:04d}.png "
      f"--depth {cam}/depth/{frame:04d}.png --intrinsics {cam}/camK.npy --out grasps.npy --viz grasps.png")
  return lines


def _jax_backend() -> str:
  try:
    return jax.default_backend()
  except Exception:  # noqa: BLE001
    return "unavailable"


def run_demo(cfg: DemoConfig, backend=None, dataset_builder=None, progress: bool = True,
             command: str = "graspjax demo") -> DemoResult:
  """Run the demo (resumable); returns report.html's path, the sweep and the next steps.

  ``dataset_builder`` builds the tiny benchmark when it is missing (the CLI passes
  :func:`data_tools.build.build_preset`); ``backend`` replaces the library (tests)."""
  t0 = time.time()
  out = Path(cfg.out)
  out.mkdir(parents=True, exist_ok=True)
  atomic_write_text(out / "demo_config.json", json.dumps(config_lib.to_dict(cfg), indent=2) + "\n")
  sweep = sweep_lib.Sweep(demo_study(cfg), out / "sweep", backend=backend,
                          dataset_builder=dataset_builder, progress=progress)
  results = sweep.run()
  path = build_report(cfg, sweep, results, time.time() - t0, command=command)
  return DemoResult(path, sweep, next_steps(cfg, sweep))


def repo_root() -> Path:
  """The checkout this package runs from (where experiments/ lives)."""
  return Path(__file__).resolve().parents[1]


def resolve_train_config(cfg: DemoConfig) -> DemoConfig:
  """Make a relative ``train_config`` point into the checkout when it is not in the cwd."""
  p = Path(cfg.train_config.partition(".py:")[0] if ".py:" in cfg.train_config else cfg.train_config)
  if not p.is_absolute() and not p.exists() and (repo_root() / p).exists():
    return dataclasses.replace(cfg, train_config=str(repo_root() / cfg.train_config))
  return cfg

