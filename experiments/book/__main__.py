"""``python -m experiments.book status|plan|queue|write``: the canonical studies at one commit,
and the results book written from them."""

from __future__ import annotations

import argparse
import sys

from experiments.book import plan, queue, robot, write


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if argv[:1] == ["robot"]:  # the robot entry's own command line (experiments/book/robot.py)
    return robot.main(argv[1:])
  ap = argparse.ArgumentParser(prog="python -m experiments.book", description=__doc__.splitlines()[0])
  sub = ap.add_subparsers(dest="cmd", required=True)
  q = sub.add_parser("queue", help="run the entries not done at HEAD, in order (resumable)")
  q.add_argument("--only", action="append", default=[], metavar="NAME", help="run this entry (repeatable)")
  q.add_argument("--engine", default="", help="passed to each sweep (local:N, ray[:ADDRESS])")
  q.add_argument("--allow-dirty", action="store_true",
                 help="run with modified tracked files (a trial run: its provenance says so)")
  q.add_argument("--dry-run", action="store_true", help="print the commands and exit")
  q.add_argument("--commit", default=None, metavar="REV",
                 help="run the entries of this commit in a worktree of it (default: HEAD, here)")
  s = sub.add_parser("status", help="each canonical entry: done at HEAD (or --commit), stale or missing")
  s.add_argument("--commit", default=None, metavar="REV")
  pl = sub.add_parser("plan", help="the stages each entry still has to run at HEAD (or --commit), "
                      "and an estimate of their time")
  pl.add_argument("--commit", default=None, metavar="REV")
  pl.add_argument("--timing", default=None, metavar="STORE",
                  help="time the stages by another store's finished ones (an earlier commit's)")
  w = sub.add_parser("write", help="write experiments/RESULTS.md from the published results")
  w.add_argument("--check", action="store_true", help="exit 1 when RESULTS.md differs from its data")
  args = ap.parse_args(argv)
  if args.cmd == "write":
    if args.check:
      same = write.BOOK.is_file() and write.BOOK.read_text() == write.render()
      print("experiments/RESULTS.md is up to date" if same else
            "experiments/RESULTS.md differs from its data: run python -m experiments.book write")
      return 0 if same else 1
    changed = write.write()
    print(f"experiments/RESULTS.md {'rewritten' if changed else 'unchanged'}")
    return 0
  commit = queue.git("rev-parse", args.commit) if args.commit else queue.head_commit()
  if args.cmd == "status":
    print("\n".join(queue.status_lines(commit)))
    return 0
  if args.cmd == "plan":
    try:
      return plan.main(args.commit, timing=args.timing)
    except RuntimeError as e:
      print(f"python -m experiments.book plan: {e}", file=sys.stderr)
      return 1
  if args.dry_run:
    todo = [queue.entry(n) for n in args.only] if args.only else [
      e for e in queue.ENTRIES if queue.state(e, commit) != "done"]
    for e in todo:
      for step in (*e.before, e.argv):
        print(f"{e.name}: {' '.join(queue.command(e, commit, step)[2:])}")
    return 0
  try:
    return queue.run_queue(args.only, allow_dirty=args.allow_dirty, engine=args.engine, commit=args.commit)
  except (RuntimeError, KeyError, ValueError) as e:
    print(f"python -m experiments.book: {e}", file=sys.stderr)
    return 1


if __name__ == "__main__":
  sys.exit(main())
