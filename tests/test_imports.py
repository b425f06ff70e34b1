"""Library modules import at their top; only the CLI imports lazily.

The command modules (``graspjax/commands/``) and ``graspjax/cli.py`` import inside their
handlers so that ``graspjax --help`` stays fast, and ``graspjax/__init__.py`` and
``graspjax/api.py`` load the Python entry points on first use. Every other module imports
at its top, except an optional dependency that may be absent (:data:`OPTIONAL`) and an
import that would close an import cycle (:data:`CYCLES`).
"""

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

OPTIONAL = {
  "ray": ("ray", "the ray engine (graspjax.engines): pip install 'graspjax[ray]'"),
  "coacd": ("coacd", ("convex decomposition of meshes without a family description "
                      "(graspjax.sim.shapes): pip install 'graspjax[sim]'")),
}
"""Top-level module -> (its distribution, why it may be absent): imported inside the function
that needs it, anywhere in the library."""

CYCLES: dict[tuple[str, str], str] = {}
"""``(importing module, imported module)`` -> the cycle a top-level import would close
(``"a imports b"``): the one import allowed inside a function of that module. None today."""

LAZY_BY_DESIGN = ("graspjax/commands/", "graspjax/cli.py", "graspjax/api.py")
"""Files (and folders) whose lazy imports are deliberate; every ``__init__.py`` too."""

HEAVY = ("jax", "mujoco", "ray", "trimesh", "torch", "cv2", "matplotlib")
"""Modules that ``import graspjax.cli`` and building its parser (``--help``) never load."""


def _module_name(path: Path) -> str:
  parts = list(path.relative_to(ROOT).with_suffix("").parts)
  if parts[-1] == "__init__":
    parts = parts[:-1]
  return ".".join(parts)


def _is_graspjax_module(name: str) -> bool:
  path = ROOT.joinpath(*name.split("."))
  return name.startswith("graspjax.") and (path.with_suffix(".py").is_file() or path.is_dir())


def _imported(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
  """Absolute names of the modules an import statement names (``from graspjax.sim import
  run`` names ``graspjax.sim.run``)."""
  if isinstance(node, ast.Import):
    return [a.name for a in node.names]
  base = node.module or ""
  if node.level:
    package = module.split(".") if is_package else module.split(".")[:-1]
    package = package[: len(package) - node.level + 1]
    base = ".".join(package + ([base] if base else []))
  names = [f"{base}.{a.name}" for a in node.names if _is_graspjax_module(f"{base}.{a.name}")]
  return names or [base]


def function_imports(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
  """``(line, imported module)`` of every import inside a function or method of ``source``,
  the text of ``module``."""
  found = []

  def visit(node: ast.AST, in_function: bool) -> None:
    for child in ast.iter_child_nodes(node):
      if in_function and isinstance(child, (ast.Import, ast.ImportFrom)):
        found.extend((child.lineno, name) for name in _imported(child, module, is_package))
      visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)))

  visit(ast.parse(source, filename=module), False)
  return found


def library_files() -> list[Path]:
  """The modules under graspjax/ that must import at their top."""
  out = []
  for p in sorted((ROOT / "graspjax").rglob("*.py")):
    rel = p.relative_to(ROOT).as_posix()
    if p.name == "__init__.py" or any(rel.startswith(x) for x in LAZY_BY_DESIGN):
      continue
    out.append(p)
  return out


def test_function_imports_finds_nested_and_relative_imports():
  source = ("import os\n"
            "def f():\n"
            "  import json\n"
            "  class C:\n"
            "    def g(self):\n"
            "      from . import io\n"
            "  return json\n")
  assert function_imports(source, "graspjax.example") == [(3, "json"), (6, "graspjax.io")]
  assert function_imports("def f():\n  from .b import c\n", "graspjax.a", is_package=True) == [
    (2, "graspjax.a.b")]


def test_library_modules_import_at_their_top():
  """Any import inside a function (``file:line module``) must be an optional dependency or a
  documented cycle."""
  offenders = []
  for path in library_files():
    module = _module_name(path)
    for line, name in function_imports(path.read_text(), module):
      if name.split(".")[0] in OPTIONAL or (module, name) in CYCLES:
        continue
      offenders.append(f"{path.relative_to(ROOT)}:{line} {name}")
  assert len(library_files()) > 50
  assert not offenders, ("imports inside functions (move them to the module's top, or list an "
                         "optional dependency / a cycle in tests/test_imports.py):\n"
                         + "\n".join(offenders))


def test_optional_modules_are_extras_and_cycles_are_explained():
  project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

  def names(requirements):
    return {r.split(";")[0].split("[")[0].split(">")[0].split("=")[0].split("<")[0].strip()
            for r in requirements}

  required = names(project["dependencies"])
  extras = set().union(*(names(v) for v in project["optional-dependencies"].values()))
  for module, (dist, reason) in OPTIONAL.items():
    assert dist in extras and dist not in required, (
      f"OPTIONAL[{module!r}]: {dist} is not an optional dependency in pyproject.toml")
    assert "pip install" in reason, f"OPTIONAL[{module!r}]: the reason names no install command"
  for (a, b), reason in CYCLES.items():
    assert a.startswith("graspjax.") and b.startswith("graspjax."), (a, b)
    assert " imports " in reason, f"CYCLES[{(a, b)!r}]: say which module imports which"


def test_cli_and_its_help_do_not_import_heavy_dependencies():
  code = ("import sys\n"
          f"heavy = {HEAVY!r}\n"
          "import graspjax.cli\n"
          "loaded = [m for m in heavy if m in sys.modules]\n"
          "assert not loaded, f'import graspjax.cli loads {loaded}'\n"
          "graspjax.cli.build_parser()\n"
          "loaded = [m for m in heavy if m in sys.modules]\n"
          "assert not loaded, f'building the CLI parser loads {loaded}'\n")
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                        cwd=ROOT, check=False)
  assert proc.returncode == 0, proc.stderr
