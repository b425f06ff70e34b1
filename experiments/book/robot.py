"""The paper's robot trials in simulation, as a canonical entry of the results book.

  python -m experiments.book robot --stages STAGES --workdir WORKDIR [--dry-run]

For each detector, ``graspjax simulate-protocol`` runs the paper's two protocols on RealSense
(docs/simulation.md): single objects (9 models, 20 drops each, from scene 100's cameras) and
clutter (scenes 100, 101, 130, 131, 160, 161, each cleared until empty or 3 failures in a
row), three protocol seeds. The trained detectors (the AVN, GG-CNN, Chu et al., Fang et al.
with its collision detector) are the main table's RealSense models of seeds 0-2, found in the
commit's stage store by planning ``study_main.py:small`` (seed s runs protocol seed s), so
the ``main_small`` entry must have run first; Random+FAS, the friction-ranked ground-truth
heatmap and the label oracle need no training. ``graspjax protocol-report`` then pools each
protocol and detector over its seeds, resampling seeds and then objects (single) or scenes
(clutter), on the objects that fit the gripper and on all. Every run is kept, so a killed
entry resumes at the first missing one; ``WORKDIR/results.json`` lists the pooled results.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from experiments.book import queue
from graspjax import sweep as sweep_lib
from graspjax.io import atomic_write_bytes

STUDY = "experiments/configs/study_main.py:small"
DATASET = "data/synthetic_small"
CAMERA = "realsense"
IMAGE_WH = "128,96"  # the small AVN's input size: the grid of the untrained sources
SEEDS = (0, 1, 2)
PROTOCOLS = {"single": ("--scenes", "100"), "clutter": ("--scenes", "100,101,130,131,160,161")}
TRAINED = (  # (main-table row, source, extra arguments)
  ("AVN(RGB)+FAS", "avn", ()),
  ("GG-CNN", "ggcnn", ()),
  ("Chu et al.", "chu", ()),
  ("Fang et al. (point cloud) + collision detector", "pointnet",
   ("--set", "detector.decode.collision_detection=true")),
)
UNTRAINED = (("Random+FAS", "random"), ("GT-AVH(mu-ranked)+FAS", "gt_friction"),
             ("label grasps, lowest mu first (oracle)", "oracle_labels"))


def checkpoints(stages: Path) -> dict[tuple[str, int], Path]:
  """``{(main-table row, seed): trained run folder}`` of the RealSense rows of ``TRAINED``,
  as the main table's sweep keys them (the dataset must exist; nothing is built)."""
  sweep = sweep_lib.Sweep(sweep_lib.load_study(STUDY), stages / ".robot_plan",
                          [a for a in queue.EVAL_SETS if a != "--set"], stages=stages,
                          progress=False)
  wanted = {row for row, _, _ in TRAINED}
  out = {}
  for trial, plan in zip(sweep.trials, sweep.plan(build=False)):
    labels = dict(trial.labels)
    if labels.get("camera") == CAMERA and labels.get("method") in wanted and plan.train:
      out[labels["method"], int(labels["seed"])] = stages / plan.train.key / "out"
  return out


def runs(stages: Path, workdir: Path) -> list[tuple[str, str, int, list[str]]]:
  """``(protocol, detector, seed, command)`` of every run."""
  found = checkpoints(stages)
  out = []
  for protocol, scenes in PROTOCOLS.items():
    for row, source, extra in TRAINED:
      for seed in SEEDS:
        ckpt = found.get((row, seed))
        if ckpt is None:
          raise KeyError(f"{STUDY} has no RealSense {row!r} row of seed {seed}")
        out.append((protocol, row, seed, _command(protocol, scenes, source, seed, workdir, row,
                                                  ("--checkpoint", str(ckpt), *extra))))
    for row, source in UNTRAINED:
      for seed in SEEDS:
        out.append((protocol, row, seed, _command(protocol, scenes, source, seed, workdir, row,
                                                  ("--image-wh", IMAGE_WH))))
  return out


def slug(row: str) -> str:
  return "".join(c if c.isalnum() else "_" for c in row.lower()).strip("_")


def _command(protocol, scenes, source, seed, workdir: Path, row: str, extra) -> list[str]:
  out = workdir / protocol / slug(row) / f"seed_{seed}"
  return [sys.executable, "-m", "graspjax.cli", "simulate-protocol", "--protocol", protocol,
          "--dataset", DATASET, "--camera", CAMERA, *scenes, "--source", source, *extra,
          "--seed", str(seed), "--out", str(out), "--quiet"]


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(prog="python -m experiments.book robot", description=__doc__.splitlines()[0])
  ap.add_argument("--stages", required=True, help="the commit's stage store (main_small's trainings)")
  ap.add_argument("--workdir", required=True)
  ap.add_argument("--dry-run", action="store_true", help="print the commands and exit")
  args = ap.parse_args(argv)
  stages, workdir = Path(args.stages), Path(args.workdir)
  todo = runs(stages, workdir)
  trained = {Path(c[c.index("--checkpoint") + 1]) for *_, c in todo if "--checkpoint" in c}
  missing = sorted(str(p) for p in trained if not (p.parent / "result.json").is_file())  # finished
  if args.dry_run:
    print("\n".join(" ".join(c[2:]) for *_, c in todo))
    return 0
  if missing:
    print(f"experiments.book robot: {len(missing)} trained model(s) are not in {stages} (first: "
          f"{missing[0]}); run the main_small entry first", file=sys.stderr)
    return 1
  for i, (protocol, row, seed, cmd) in enumerate(todo, 1):
    if not (Path(cmd[cmd.index("--out") + 1]) / "protocol.json").is_file():
      print(f"[robot] {i}/{len(todo)}: {protocol}, {row}, seed {seed}", flush=True)
      subprocess.run(cmd, check=True)
  pooled = []
  for protocol in PROTOCOLS:
    for row in [r for r, *_ in TRAINED] + [r for r, _ in UNTRAINED]:
      folder = workdir / protocol / slug(row)
      subprocess.run([sys.executable, "-m", "graspjax.cli", "protocol-report",
                      *(str(folder / f"seed_{s}") for s in SEEDS), "--out", str(folder),
                      "--overwrite"], check=True, stdout=subprocess.DEVNULL)
      pooled.append({"protocol": protocol, "detector": row,
                     **json.loads((folder / "pooled.json").read_text())})
  atomic_write_bytes(workdir / "results.json",
                     (json.dumps({"study": "robot_small", "pooled": pooled}, indent=1) + "\n").encode())
  return 0


if __name__ == "__main__":
  sys.exit(main())
