"""What the queue still has to compute at a commit: stages to run per entry, and an estimate.

  python -m experiments.book plan [--commit REV] [--timing STORE]

Each sweep entry's ``graspjax sweep --dry-run`` (run in the commit's worktree when ``--commit``
is given, like the queue) lists its stages, done or not, in the commit's store. A stage that
several entries share (a model the main table trains and the noise table reuses) is counted
once, by the first entry in queue order that needs it. The estimate multiplies the stages to
run by the median seconds of the finished stages of the same kind in that store (the
``seconds`` of their ``result.json``): seconds of whatever machine ran them, with its load at
the time; "?" where no stage of a kind has finished yet. Entries that are not sweeps (the robot
trials) and an entry's ``before`` commands are listed without an estimate. ``--timing STORE``
takes the seconds from another store (an earlier commit's) instead.
"""

from __future__ import annotations

import statistics
from pathlib import Path

from experiments.book import queue
from experiments.book.queue import dry_run
from graspjax.sweep import stages as stages_lib

KINDS = tuple(cls.kind for cls in stages_lib.STAGE_KINDS)


kind = queue.stage_kind


def median_seconds(stages: Path) -> dict[str, float]:
  """Median ``seconds`` of the finished stages of each kind in the store ``stages``."""
  seconds: dict[str, list[float]] = {}
  for result in stages.glob("*/result.json") if stages.is_dir() else ():
    s = queue.json_seconds(result)
    if s is not None:
      seconds.setdefault(kind(result.parent.name), []).append(s)
  return {k: statistics.median(v) for k, v in seconds.items()}


def tally(listings: list[tuple[str, dict[str, bool] | None]], seconds: dict[str, float]) -> list[dict]:
  """Per entry (queue order): the stages it must run that no earlier entry runs, by kind, and
  the estimate in seconds (None when a kind to run has no finished stage to time it by, or the
  entry is not a sweep)."""
  seen: set[str] = set()
  rows = []
  for name, stages in listings:
    if stages is None:
      rows.append({"name": name, "todo": None, "estimate_s": None})
      continue
    todo: dict[str, int] = {}
    for key, done in stages.items():
      if not done and key not in seen:
        todo[kind(key)] = todo.get(kind(key), 0) + 1
      seen.add(key)
    est = (sum(n * seconds[k] for k, n in todo.items())
           if all(k in seconds for k in todo) else None)
    rows.append({"name": name, "todo": todo, "estimate_s": est})
  return rows


def lines(rows: list[dict], seconds: dict[str, float], commit: str,
          source: str = "this store") -> list[str]:
  out = [f"commit {commit[:12]}: stages still to run (a shared stage counted once, by the first "
         f"entry that needs it); the estimate times them by the median seconds of the finished "
         f"stages of {source} ("
         + (", ".join(f"{k} {seconds[k]:.0f} s" for k in KINDS if k in seconds)
            or "none finished yet: --timing STORE takes another store's") + ")"]
  total, unknown = 0.0, False
  for r in rows:
    if r["todo"] is None:
      out.append(f"  {r['name']:<30} not a sweep: no estimate")
      continue
    todo = ", ".join(f"{r['todo'][k]} {k}" for k in KINDS if r["todo"].get(k)) or "nothing"
    est = "?" if r["estimate_s"] is None else f"{r['estimate_s'] / 3600:.1f} h"
    total += r["estimate_s"] or 0.0
    unknown |= r["estimate_s"] is None and bool(r["todo"])
    e = next((x for x in queue.ENTRIES if x.name == r["name"]), None)
    before = f" (after {len(e.before)} build command(s))" if e is not None and e.before else ""
    out.append(f"  {r['name']:<30} {todo}: {est}{before}")
  out.append(f"  total: {total / 3600:.1f} h of stage seconds{' and the entries marked ?' if unknown else ''}")
  return out


def main(commit_rev: str | None = None, log=print, timing: str | None = None) -> int:
  """``timing``: another stage store to take the seconds per kind from (e.g. an earlier
  commit's, before this commit's store has finished stages of every kind)."""
  commit = queue.git("rev-parse", "--verify", f"{commit_rev or 'HEAD'}^{{commit}}")
  tree = queue.checkout(commit) if commit_rev else None
  listings = [(e.name, dry_run(e, commit, tree)) for e in queue.ENTRIES]
  stages = queue.ROOT / queue.workdirs(commit, queue.ENTRIES[0])[1]
  seconds = median_seconds(Path(timing) if timing else stages)
  for line in lines(tally(listings, seconds), seconds, commit, timing or "this store"):
    log(line)
  return 0
