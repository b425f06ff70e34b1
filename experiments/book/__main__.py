"""``python -m experiments.book status|queue``: the canonical studies at one commit."""

from __future__ import annotations

import argparse
import sys

from experiments.book import queue


def main(argv: list[str] | None = None) -> int:
  ap = argparse.ArgumentParser(prog="python -m experiments.book", description=__doc__.splitlines()[0])
  sub = ap.add_subparsers(dest="cmd", required=True)
  sub.add_parser("status", help="each canonical entry: done at HEAD, stale (another commit) or missing")
  q = sub.add_parser("queue", help="run the entries not done at HEAD, in order (resumable)")
  q.add_argument("--only", action="append", default=[], metavar="NAME", help="run this entry (repeatable)")
  q.add_argument("--engine", default="", help="passed to each sweep (local:N, ray[:ADDRESS])")
  q.add_argument("--allow-dirty", action="store_true",
                 help="run with modified tracked files (a trial run: its provenance says so)")
  q.add_argument("--dry-run", action="store_true", help="print the commands and exit")
  args = ap.parse_args(argv)
  if args.cmd == "status":
    print("\n".join(queue.status_lines()))
    return 0
  commit = queue.head_commit()
  if args.dry_run:
    todo = [queue.entry(n) for n in args.only] if args.only else [
      e for e in queue.ENTRIES if queue.state(e, commit) != "done"]
    for e in todo:
      print(f"{e.name}: {' '.join(queue.command(e, commit)[2:])}")
    return 0
  try:
    return queue.run_queue(args.only, allow_dirty=args.allow_dirty, engine=args.engine)
  except (RuntimeError, KeyError, ValueError) as e:
    print(f"python -m experiments.book: {e}", file=sys.stderr)
    return 1


if __name__ == "__main__":
  sys.exit(main())
