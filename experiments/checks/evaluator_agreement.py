"""Does our evaluator score every image as graspnetAPI does, on randomised scenes?

Generates ``--fixtures`` randomised scenes in the official layout (tests/random_fixture.py:
boxes, cylinders, spheres, capsules and convex meshes of random sizes and poses, a random
camera trajectory, grasps near the collision, emptiness and friction boundaries, tied
scores), scores each scene's 256 images with graspjax's evaluator and with graspnetAPI's own
``eval_scene`` in its environment (``tools/graspnetapi-venv.sh``; ``$GRASPNETAPI_PYTHON``),
and prints one JSON: images compared and identical (every selected grasp, collision /
emptiness verdict, mu and P@k equal), AP of both sides, and each differing image with the
first quantity that differs. The JSON is rewritten after every scene, so a long run can be
read while it goes.

  python experiments/checks/evaluator_agreement.py --fixtures 4
  nohup python experiments/checks/evaluator_agreement.py --fixtures 40 \
    --out experiments/benchmarks/results/evaluator_agreement_cpu.json > agreement.log 2>&1 &
  python experiments/checks/evaluator_agreement.py --merge A.json B.json --out ALL.json

graspnetAPI runs with the C library's math functions (tests/conftest.py's
``ORACLE_CPU_FEATURES_OFF``: its numpy calls SVML on AVX-512 CPUs, whose ``acos`` differs by
an ulp at the friction-cone ties the evaluator decides with the C library's).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))


def summary(per_fixture: list, seconds: float) -> dict:
  """The run's JSON from the per-fixture dicts of ``random_fixture.compare_fixture``."""
  images = sum(r["images"] for r in per_fixture)
  weights = [r["images"] for r in per_fixture]
  def ap(key):
    return sum(r[key] * w for r, w in zip(per_fixture, weights)) / max(images, 1)
  return {
    "fixtures": len(per_fixture), "images": images,
    "identical": sum(r["identical"] for r in per_fixture),
    "identical_rate": sum(r["identical"] for r in per_fixture) / max(images, 1),
    "ap_ours": ap("ap_ours"), "ap_official": ap("ap_official"),
    "differ": [dict(seed=r["seed"], **d) for r in per_fixture for d in r["differ"]],
    "grasps": sum(r["grasps"] for r in per_fixture),
    "blocked": sum(r["blocked"] for r in per_fixture),
    "mu_counts": {m: sum(r["mu_counts"][m] for r in per_fixture)
                  for m in per_fixture[0]["mu_counts"]} if per_fixture else {},
    "per_fixture": [{k: r[k] for k in ("seed", "shapes", "images", "identical", "ap_ours",
                                       "ap_official", "grasps", "blocked")} for r in per_fixture],
    "seconds": round(seconds, 1),
  }


def merge(parts: list) -> dict:
  """One JSON from :func:`summary`'s JSON of runs over disjoint seeds."""
  seeds = [r["seed"] for p in parts for r in p["per_fixture"]]
  if len(set(seeds)) != len(seeds):
    raise SystemExit(f"--merge: the runs share seeds {sorted({s for s in seeds if seeds.count(s) > 1})}")
  images = sum(p["images"] for p in parts)
  def ap(key):
    return sum(p[key] * p["images"] for p in parts) / max(images, 1)
  identical = sum(p["identical"] for p in parts)
  return {
    "fixtures": sum(p["fixtures"] for p in parts), "images": images, "identical": identical,
    "identical_rate": identical / max(images, 1), "ap_ours": ap("ap_ours"),
    "ap_official": ap("ap_official"), "differ": [d for p in parts for d in p["differ"]],
    "grasps": sum(p["grasps"] for p in parts), "blocked": sum(p["blocked"] for p in parts),
    "mu_counts": {m: sum(p["mu_counts"][m] for p in parts) for m in parts[0]["mu_counts"]},
    "per_fixture": [r for p in parts for r in p["per_fixture"]],
    "seconds": round(sum(p["seconds"] for p in parts), 1),
  }


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--fixtures", type=int, default=4, help="number of randomised scenes")
  ap.add_argument("--first-seed", type=int, default=0, help="seed of the first scene")
  ap.add_argument("--frames", type=int, default=256,
                  help="images per scene (256: graspnetAPI's eval_scene; fewer: its loop body)")
  ap.add_argument("--out", default="", help="also write the JSON here")
  ap.add_argument("--official", default="",
                  help="folder for graspnetAPI's results per scene (reused when present, so a "
                       "rerun rescores only our side)")
  ap.add_argument("--merge", nargs="+", default=[], metavar="JSON",
                  help="instead of running: add up the JSON of runs over other seeds (a long "
                       "check run in parts) into one, printed and written to --out")
  args = ap.parse_args()
  if args.merge:
    out = merge([json.loads(Path(p).read_text()) for p in args.merge])
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
      from graspjax.io import atomic_write_text

      atomic_write_text(args.out, text + "\n")
    return 0

  import random_fixture as rf
  from conftest import Oracle, find_oracle_python

  from graspjax.io import atomic_write_text

  python = find_oracle_python()
  if python is None:
    print("graspnetAPI environment not found: build it with tools/graspnetapi-venv.sh or set "
          "GRASPNETAPI_PYTHON", file=sys.stderr)
    return 2
  start = time.time()
  per_fixture = []
  with tempfile.TemporaryDirectory(prefix="evaluator_agreement_") as tmp:
    oracle = Oracle(python, Path(tmp))
    for k in range(args.fixtures):
      seed = args.first_seed + k
      official = (Path(args.official) / f"seed{seed}_frames{args.frames}.pkl"
                  if args.official else None)
      r = rf.compare_fixture(Path(tmp) / f"fixture_{seed}", seed, oracle, range(args.frames),
                             official)
      per_fixture.append(r)
      out = summary(per_fixture, time.time() - start)
      print(f"seed {seed} {r['shapes']}: {r['identical']}/{r['images']} identical "
            f"(so far {out['identical']}/{out['images']})", file=sys.stderr, flush=True)
      if args.out:
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
  print(json.dumps(summary(per_fixture, time.time() - start), indent=1))
  return 0


if __name__ == "__main__":
  sys.exit(main())
