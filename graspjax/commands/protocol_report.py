"""``graspjax protocol-report``: pool several ``simulate-protocol`` runs of different seeds into
one success rate with an interval that resamples seeds and then objects (scenes in clutter).

The work is :func:`data_tools.sim_protocols.pool`; bad input raises (a ValueError) and the
CLI's error boundary prints it as one line with exit code 2.
"""

from __future__ import annotations


def register(sub) -> None:
  p = sub.add_parser(
    "protocol-report", help="pool simulate-protocol runs of several seeds, with intervals",
    description="Reads OUT/protocol.json of several graspjax simulate-protocol runs (one "
    "protocol, source and camera; different --seed) and reports the pooled success rate on "
    "the objects that fit the gripper and on all, each with a 95% interval resampling seeds, "
    "then objects (single) or scenes (clutter) within each seed.")
  p.add_argument("runs", nargs="+", help="protocol.json files (or the folders holding them)")
  p.add_argument("--out", default="", help="folder for pooled.json and pooled.md (default: print)")
  p.add_argument("--overwrite", action="store_true", help="replace an earlier report in --out")
  p.set_defaults(func=run)


def run(args) -> int:
  import json
  from pathlib import Path

  from data_tools import sim_protocols as protocols
  from graspjax import outputs
  from graspjax.io import atomic_write_text

  if args.out:
    outputs.check_output_file(Path(args.out) / "pooled.json", "--out", args.overwrite)
  results = []
  for r in args.runs:
    path = Path(r)
    if path.is_dir():
      path = path / "protocol.json"
    if not path.is_file():
      raise ValueError(f"{path}: missing (expected the protocol.json of a simulate-protocol run)")
    try:
      data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
      raise ValueError(f"{path}: not valid JSON ({e})") from None
    for key in ("protocol", "config", "attempts", "successes"):
      if key not in data:
        raise ValueError(f"{path}: no {key!r} field (expected a simulate-protocol result)")
    results.append(data)
  pooled = protocols.pool(results)
  text = protocols.format_pooled(pooled)
  print(text)
  if args.out:
    atomic_write_text(Path(args.out) / "pooled.json", json.dumps(pooled, indent=1) + "\n")
    atomic_write_text(Path(args.out) / "pooled.md", text + "\n")
    print(f"wrote {Path(args.out) / 'pooled.json'}")
  return 0
