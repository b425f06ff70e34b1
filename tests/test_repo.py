"""The README's commands, CI and the CLI stay true to each other."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_commands_exist_and_ci_runs_the_readme_test_command():
  readme = (ROOT / "README.md").read_text()
  blocks = re.findall(r"```bash\n(.*?)```", readme, flags=re.S)
  commands = [line.strip() for b in blocks for line in b.splitlines() if line.strip()]
  assert "bash scripts/demo.sh" in commands
  assert "bash scripts/test.sh" in commands
  ci = (ROOT / ".ci" / "run").read_text()
  assert "bash scripts/test.sh" in ci
  for script in ("scripts/demo.sh", "scripts/test.sh", ".ci/run"):
    proc = subprocess.run(["bash", "-n", str(ROOT / script)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_cli_help_lists_every_command_module():
  proc = subprocess.run([sys.executable, "-m", "graspjax", "--help"], capture_output=True, text=True, timeout=120)
  assert proc.returncode == 0, proc.stderr
  modules = [p.stem for p in (ROOT / "graspjax" / "commands").glob("*.py") if not p.stem.startswith("_")]
  assert "info" in modules
  for m in modules:
    assert m.replace("_", "-") in proc.stdout or m in proc.stdout, f"command module {m} not in --help"


def test_library_does_not_import_data_tools_or_experiments():
  offenders = []
  for p in (ROOT / "graspjax").rglob("*.py"):
    if p.parent.name == "commands":
      continue  # CLI handlers may drive the offline tools (make-dataset)
    text = p.read_text()
    if re.search(r"^\s*(from|import)\s+(data_tools|experiments)\b", text, flags=re.M):
      offenders.append(str(p.relative_to(ROOT)))
  assert not offenders, f"library modules import data_tools/experiments: {offenders}"


# ----------------------------------------------------------------------------- layering


def _module_name(path: Path) -> str:
  parts = list(path.relative_to(ROOT).with_suffix("").parts)
  if parts[-1] == "__init__":
    parts = parts[:-1]
  return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
  """graspjax module -> the graspjax modules it imports (at module level or inside
  functions: a lazy import is still a dependency)."""
  import ast

  modules = {_module_name(p): p for p in (ROOT / "graspjax").rglob("*.py")}
  graph = {}
  for name, path in modules.items():
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
      if isinstance(node, ast.Import):
        found |= {a.name for a in node.names}
      elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
          parts = package.split(".")[: len(package.split(".")) - node.level + 1]
          base = ".".join(parts + ([base] if base else []))
        for a in node.names:
          full = f"{base}.{a.name}"
          found.add(full if full in modules else base)
    graph[name] = {m for m in found if m in modules and m != name}
  return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
  """Strongly connected components with more than one module (Tarjan)."""
  index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

  def visit(v):
    index[v] = low[v] = counter[0]
    counter[0] += 1
    stack.append(v)
    on.add(v)
    for w in graph[v]:
      if w not in index:
        visit(w)
        low[v] = min(low[v], low[w])
      elif w in on:
        low[v] = min(low[v], index[w])
    if low[v] == index[v]:
      comp = []
      while True:
        w = stack.pop()
        on.discard(w)
        comp.append(w)
        if w == v:
          break
      if len(comp) > 1:
        out.append(sorted(comp))

  for v in sorted(graph):
    if v not in index:
      visit(v)
  return out


def test_cycle_finder_finds_a_cycle():
  assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
  assert _cycles({"a": {"b"}, "b": set()}) == []


def test_layering_library_never_imports_the_cli_viz_never_the_sweep_and_no_cycles():
  graph = import_graph()
  assert "graspjax.sweep.runner" in graph and "graspjax.inference" in graph
  cli = [m for m, deps in graph.items()
         if not m.startswith("graspjax.commands") and m not in ("graspjax.cli", "graspjax.__main__")
         and any(d == "graspjax.cli" or d.startswith("graspjax.commands") for d in deps)]
  assert not cli, f"library modules import the CLI: {cli}"
  viz = [m for m, deps in graph.items() if m.startswith("graspjax.viz")
         and any(d.startswith("graspjax.sweep") for d in deps)]
  assert not viz, f"viz modules import the sweep: {viz}"
  commands = [m for m, deps in graph.items() if m.startswith("graspjax.commands.")
              and any(d.startswith("graspjax.commands.") and d != "graspjax.commands._common"
                      for d in deps)]
  assert not commands, f"command modules import other commands: {commands}"
  assert not _cycles(graph), f"import cycles: {_cycles(graph)}"


def test_commands_are_thin():
  """A command parses, calls the library, prints: about 80 lines at most."""
  long = {p.name: n for p in (ROOT / "graspjax" / "commands").glob("*.py")
          if not p.name.startswith("_") and (n := len(p.read_text().splitlines())) > 90}
  assert not long, f"command modules over 90 lines (move the work into the library): {long}"


# ------------------------------------------------------------------------ one training loop


def _trainer_functions() -> dict[Path, list]:
  """Each registered trainer's module -> the AST of its registered train function(s)."""
  import ast

  from graspjax import registry

  out: dict[Path, list] = {}
  for target in registry.TRAINERS.values():
    module, _, name = target.partition(":")
    path = ROOT / (module.replace(".", "/") + ".py")
    tree = ast.parse(path.read_text())
    found = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == name]
    assert found, f"{target}: no function {name} in {path.relative_to(ROOT)}"
    out.setdefault(path, []).extend(found)
  return out


def test_every_trainer_runs_through_the_one_loop():
  """Every train function of registry.TRAINERS calls graspjax.training.loop.run, and no
  trainer module steps through ``config.steps`` itself (only the loop does)."""
  import ast

  functions = _trainer_functions()
  assert len(functions) == 4  # the AVN, soft-FAS, point-cloud and planar trainer modules
  for path, defs in functions.items():
    text = path.read_text()
    assert "from graspjax.training import loop" in text, path
    for fn in defs:
      calls = {ast.unparse(c.func) for c in ast.walk(fn) if isinstance(c, ast.Call)}
      assert "loop.run" in calls, f"{path.relative_to(ROOT)}:{fn.name} does not call loop.run"
    loops = [n.lineno for n in ast.walk(ast.parse(text)) if isinstance(n, ast.For)
             and "steps" in ast.unparse(n.iter)]
    assert not loops, f"{path.relative_to(ROOT)} lines {loops}: a training loop of its own"


def test_duplicates_finds_no_pair_between_the_trainers_loops():
  """``duplicates`` (where installed) pairs no lines of two trainers' loop parts (their
  train / make_trainer functions and graspjax/training/loop.py)."""
  import ast
  import shutil

  import pytest

  if shutil.which("duplicates") is None:
    pytest.skip("the duplicates tool is not installed")
  regions = {"graspjax/training/loop.py": [(1, 10**6)]}
  for path in _trainer_functions():
    tree = ast.parse(path.read_text())
    regions[str(path.relative_to(ROOT))] = [(n.lineno, n.end_lineno) for n in tree.body
                                            if isinstance(n, ast.FunctionDef)
                                            and n.name in ("train", "make_trainer")]
  proc = subprocess.run(["duplicates", "--repo", str(ROOT), "--most", "200", "--seconds", "120"],
                        capture_output=True, text=True, timeout=300, cwd=ROOT)
  rows = re.findall(r"^D\d+ (\S+):(\d+)-(\d+) ~ (\S+):(\d+)-(\d+)", proc.stdout, flags=re.M)
  assert proc.stdout.strip(), proc.stderr

  def in_loop(path, a, b):
    return any(int(a) <= hi and int(b) >= lo for lo, hi in regions.get(path, []))

  pairs = [r for r in rows if in_loop(*r[:3]) and in_loop(*r[3:])]
  assert not pairs, f"the trainers' loops repeat each other: {pairs}"


# A round of work, an issue number or a machine's own path has no place in the tree: the
# history says when a thing was done, and a path of one machine works on no other. The
# patterns are built from pieces so that this file does not match itself.
_WORK = "|".join(("sess" + "ion", "rou" + "nd", "iss" + "ue"))
UNTIED = (
  (re.compile(rf"(?<![-\w])({_WORK})s? ?#?\d+\b", re.I), "names a round of work or an issue"),
  (re.compile(r"(?<![\w.])/(work|home|Users)/\w"), "holds an absolute path of a machine"),
)


def tracked_text_files() -> list[Path]:
  out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
  files = []
  for name in out.decode().split("\0"):
    path = ROOT / name
    if name and path.is_file() and path.suffix not in {".png", ".npy", ".npz", ".glb", ".pkl", ".jpg"}:
      files.append(path)
  return files


def test_no_file_names_a_round_of_work_an_issue_or_a_machine_path():
  hits = []
  for path in tracked_text_files():
    try:
      text = path.read_text()
    except UnicodeDecodeError:
      continue
    for pattern, what in UNTIED:
      for m in pattern.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        hits.append(f"{path.relative_to(ROOT)}:{line}: {what} ({m.group(0)!r})")
  assert not hits, "\n".join(hits[:40])


def test_the_check_catches_each_kind():
  samples = ("as measured in Sess" "ion 7", "see iss" "ue #12", "rou" "nd 3 of work", "/wo" "rk/data/x",
             "cd /ho" "me/user")
  for text in samples:
    assert any(p.search(text) for p, _ in UNTIED), text
  for text in ("rounds to 3 decimals", "an issue with 2 cameras", "a/wo" "rk/b", "runs/book/x", "--rounds 3"):
    assert not any(p.search(text) for p, _ in UNTIED), text
