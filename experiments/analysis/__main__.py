"""``python -m experiments.analysis NAME [ARGS]``: run one analysis tool (no NAME: list them)."""

from __future__ import annotations

import importlib
import sys

from experiments.analysis import TOOLS

PROG = "python -m experiments.analysis"


def usage() -> str:
  width = max(len(n) for n in TOOLS)
  lines = [f"usage: {PROG} NAME [ARGS]  ({PROG} NAME --help for a tool's options)", "", "tools:"]
  lines += [f"  {name:<{width}}  {what}" for name, what in TOOLS.items()]
  return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  if not argv or argv[0] in ("-h", "--help", "help"):
    print(usage())
    return 0
  name, rest = argv[0], argv[1:]
  if name not in TOOLS:
    print(f"{PROG}: unknown tool {name!r}\n\n{usage()}", file=sys.stderr)
    return 2
  module = importlib.import_module(f"experiments.analysis.{name}")
  sys.argv = [f"{PROG} {name}", *rest]  # argparse names the tool in its usage line
  return int(module.main(rest) or 0)


if __name__ == "__main__":
  sys.exit(main())
