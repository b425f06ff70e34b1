"""Every t8_<workdir> trial against its <workdir> trial: the per-image AP of the test images
both score (scenes 100-103, 130-133, 160-163, the same frames) must be identical, since the
scenes are byte-identical and the model is the same. Prints one line per trial; exits 1 on a
mismatch.

  python experiments/results/session12/check.py /work/runs
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def per_image(result: dict) -> dict:
  out = {}
  for split, block in result["images"].items():
    for scene, row in zip(block["scenes"], block["AP"]):
      for frame, ap in zip(block["frames"], row):
        out[(split, scene, frame)] = ap
  return out


def main(runs: Path) -> int:
  bad = 0
  for new_wd in sorted(runs.glob("t8_*")):
    old_wd = runs / new_wd.name[3:]
    for path in sorted((new_wd / "trials").glob("*/result.json")):
      new = per_image(json.loads(path.read_text()))
      old = per_image(json.loads((old_wd / "trials" / path.parent.name / "result.json").read_text()))
      shared = sorted(set(new) & set(old))
      diff = max((abs(new[k] - old[k]) for k in shared), default=float("nan"))
      ok = len(shared) == len(old) and diff == 0.0
      bad += not ok
      print(f"{'ok ' if ok else 'BAD'} {new_wd.name}/{path.parent.name}: {len(new)} images, "
            f"{len(shared)} shared with {old_wd.name} (of {len(old)}), max |AP diff| {diff:.6g}")
  return 1 if bad else 0


if __name__ == "__main__":
  sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "/work/runs")))
