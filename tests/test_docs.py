"""The README and docs/ stay true to the code, and the repository stands on its own.

Every fenced command in README.md and docs/*.md that runs graspjax (``graspjax ...``,
``.venv/bin/graspjax ...``, ``python -m graspjax ...``) is checked far enough to parse:

* its subcommand exists: ``graspjax SUB --help`` exits 0 (one subprocess per subcommand,
  cached), and every ``--flag`` the command names appears in that help;
* every ``experiments/configs/...py`` path it names exists;
* every ``--set FIELD=VALUE`` names a real field of the config that subcommand resolves
  ``--set`` against (the same dataclass the command builds: a dump's DetectorConfig, the
  train config file's own class, a sweep's ExperimentConfig and its stage prefixes, ...).

Synopsis lines are allowed: ``[--frames N]``, ``(--split S | --scenes IDS)`` and ALL-CAPS
placeholders (``DIR``, ``RUN``, ``KEY=VALUE``) are read as such, and a placeholder is never
checked as a path or a field.

Last, no file of the repository points outside it (to design or dataset notes that are not
in it, or to a shared folder beside the checkout).
"""

from __future__ import annotations

import dataclasses
import functools
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROGRAM = re.compile(r"^(?:\$\s+)?(?:\.venv/bin/)?(?:graspjax|python3?\s+-m\s+graspjax|"
                     r"\.venv/bin/python3?\s+-m\s+graspjax)(?=\s|$)")
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
CONFIG_PATH = re.compile(r"experiments/configs/[\w./-]*?\.py(?::[\w-]+)?")
SET_ITEM = re.compile(r"--set[\s=]+['\"]?([^\s'\"=\]]+)=")
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
PLACEHOLDER = re.compile(r"(?:^|[._/])[A-Z][A-Z0-9_]*(?:$|[._:])")


def doc_files() -> list[Path]:
  return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def fenced_commands(text: str) -> list[str]:
  """The graspjax command lines of every fenced block (continuations joined, ``&&`` split)."""
  out = []
  for block in FENCE.findall(text):
    joined = re.sub(r"\\\n\s*", " ", block)
    for line in joined.splitlines():
      for part in line.split("&&"):
        part = " ".join(part.split())
        if PROGRAM.match(part):
          out.append(part)
  return out


def need(condition, message: str) -> None:
  """A check's failure as a plain message (no assertion rewriting noise)."""
  if not condition:
    raise AssertionError(message)


def is_placeholder(text: str) -> bool:
  """``DIR``, ``RUN``, ``study_NAME.py``, ``train.K``: words a reader replaces."""
  return bool(PLACEHOLDER.search(text))


@dataclasses.dataclass
class Command:
  text: str
  where: str
  tokens: list[str]
  """The words after the subcommand (a trailing ``# comment`` dropped)."""
  sub: str
  action: str

  def value(self, flag: str, default: str | None = None) -> str | None:
    """The word after ``flag`` (synopsis alternatives ``a|b`` give ``a``; brackets dropped)."""
    for i, t in enumerate(self.tokens[:-1]):
      if t.lstrip("[(") == flag:
        v = self.tokens[i + 1].strip("[](){}")
        return re.split(r"[|,]", v)[0]
      if t.lstrip("[(").startswith(flag + "="):
        return t.split("=", 1)[1].strip("[](){}")
    return default


def parse(text: str, where: str) -> Command:
  rest = PROGRAM.sub("", text, count=1)
  rest = re.sub(r"\s#.*$", "", rest)  # a trailing comment
  tokens = shlex.split(rest, posix=True)
  first = next((i for i, t in enumerate(tokens) if not t.startswith("-")), len(tokens))  # --debug
  sub = tokens[first] if first < len(tokens) else ""
  after = tokens[first + 1:]
  action = after[0] if after and re.fullmatch(r"[a-z][a-z-]*", after[0]) else ""
  return Command(text, where, after, sub, action)


@functools.lru_cache(maxsize=None)
def help_text(*words: str) -> str:
  proc = subprocess.run([sys.executable, "-m", "graspjax", *words, "--help"], capture_output=True,
                        text=True, timeout=120, cwd=ROOT)
  need(proc.returncode == 0, f"graspjax {' '.join(words)} --help failed: {proc.stderr[-2000:]}")
  return proc.stdout


def documented_commands() -> list[Command]:
  out = []
  for path in doc_files():
    if path.is_file():
      rel = path.relative_to(ROOT)
      out += [parse(c, str(rel)) for c in fenced_commands(path.read_text())]
  return out


# ----------------------------------------------------------------------------- --set fields


def resolve_field(cfg, dotted: str) -> None:
  """Raise AssertionError unless ``dotted`` names a field of the config dataclass ``cfg``
  (nested sections walked through their current values)."""
  node = cfg
  parts = dotted.split(".")
  for i, part in enumerate(parts):
    need(dataclasses.is_dataclass(node),
         f"{'.'.join(parts[:i])} of {type(cfg).__name__} is not a section; cannot set {dotted}")
    names = [f.name for f in dataclasses.fields(node)]
    need(part in names, f"{type(cfg).__name__} has no field {dotted!r} "
         f"({type(node).__name__} has {', '.join(names)})")
    node = getattr(node, part)


def registry():
  try:
    from graspjax import registry as reg  # noqa: PLC0415
  except ImportError:
    from graspjax import models as reg  # noqa: PLC0415
  return reg


def comparator_config(source: str):
  """The default config of a comparator's run: ``dump --source S --set`` sets its fields."""
  import importlib  # noqa: PLC0415

  reg = registry()
  module = reg.PREDICTORS[source].partition(":")[0]
  for name in reg.TRAINERS:
    mod, _, cls = name.rpartition(".")
    if mod == module and source in cls.lower():
      return getattr(importlib.import_module(mod), cls)()
  raise AssertionError(f"no config class for source {source} in {module}")


def dump_field(source: str, key: str) -> None:
  """What ``graspjax dump --source S --set key=...`` sets (inference.resolve_dump_config)."""
  from graspjax import inference  # noqa: PLC0415

  if source in registry().PREDICTORS:
    return resolve_field(comparator_config(source), key)
  config = inference.resolve_dump_config("gt" if source == "gt" else "random")
  for prefix, section in (("labels.", config.labels), ("frame.", config.frame)):
    if key.startswith(prefix):
      return resolve_field(section, key[len(prefix):])
  return resolve_field(config.detector, key)


@functools.lru_cache(maxsize=None)
def load_config(spec: str):
  from graspjax import config as config_lib  # noqa: PLC0415

  return config_lib.load_config(ROOT / spec if not Path(spec).is_absolute() else spec)


def train_configs_of_study(spec: str) -> list:
  from graspjax import sweep  # noqa: PLC0415

  study = sweep.load_study(str(ROOT / spec))
  trials = sweep.expand_trials(study)
  paths = {study.base.train_config} | {t.experiment.train_config for t in trials}
  return [load_config(p) for p in sorted(paths)]


def sweep_field(cmd: Command, key: str) -> None:
  """A sweep's ``--set``: stage prefixes (graspjax.sweep.schema), else ExperimentConfig."""
  from graspjax.data.tables import TableConfig  # noqa: PLC0415
  from graspjax.evaluation.evaluator import EvalConfig  # noqa: PLC0415
  from graspjax.sweep import ExperimentConfig  # noqa: PLC0415
  from graspjax.sweep.noise import DepthNoise  # noqa: PLC0415

  if key.startswith("train."):
    study = next((t for t in cmd.tokens if CONFIG_PATH.fullmatch(t)), None)
    if study is None or is_placeholder(study):
      return
    errors = []
    for cfg in train_configs_of_study(study):
      try:
        return resolve_field(cfg, key[len("train."):])
      except AssertionError as e:
        errors.append(str(e))
    raise AssertionError("; ".join(errors))
  if key.startswith("dump."):
    return dump_field("avn", key[len("dump."):])
  stage = {"tables.": TableConfig(), "evaluate.": EvalConfig(), "noise.": DepthNoise()}
  for prefix, cfg in stage.items():
    if key.startswith(prefix):
      return resolve_field(cfg, key[len(prefix):])
  return resolve_field(ExperimentConfig(), key)


def check_set_field(cmd: Command, key: str) -> None:
  sub = cmd.sub
  if sub in ("dump", "predict"):
    return dump_field(cmd.value("--source", "avn"), key)
  if sub == "train":
    spec = cmd.value("--config")
    if spec is None or is_placeholder(spec):
      return
    return resolve_field(load_config(spec), key)
  if sub == "sweep":
    return sweep_field(cmd, key)
  if sub == "evaluate":
    from graspjax.evaluation.evaluator import EvalConfig  # noqa: PLC0415

    return resolve_field(EvalConfig(), key)
  if sub == "labels":
    from graspjax.data.tables import TableConfig  # noqa: PLC0415

    return resolve_field(TableConfig(), key)
  if sub == "make-dataset":
    from data_tools.presets import PRESETS, get_preset  # noqa: PLC0415

    preset = cmd.value("--preset", "tiny")
    return resolve_field(get_preset(preset if preset in PRESETS else "tiny"), key)
  if sub == "show-labels":
    from graspjax import inference  # noqa: PLC0415

    return resolve_field(inference.resolve_dump_config("gt").labels, key)
  if sub == "simulate":
    from graspjax.sim.scene import SimConfig  # noqa: PLC0415

    return resolve_field(SimConfig(), key)
  if sub == "simulate-protocol":
    from data_tools.sim_protocols import ProtocolConfig  # noqa: PLC0415
    from graspjax.sim.scene import SimConfig  # noqa: PLC0415

    if key.startswith("sim."):
      return resolve_field(SimConfig(), key[len("sim."):])
    if key.startswith("detector."):
      return dump_field(cmd.value("--source", "avn"), key[len("detector."):])
    return resolve_field(ProtocolConfig(), key)
  if sub == "demo":
    from graspjax.demo import DemoConfig  # noqa: PLC0415

    return resolve_field(DemoConfig(), key)
  raise AssertionError(f"graspjax {sub} takes no --set")


# ----------------------------------------------------------------------------- the tests


def test_the_docs_hold_graspjax_commands():
  commands = documented_commands()
  assert len(commands) >= 20, f"only {len(commands)} fenced graspjax commands in README and docs/"
  assert (ROOT / "docs" / "README.md").is_file()


def test_every_documented_command_parses():
  failures = []
  for cmd in documented_commands():
    try:
      if not cmd.sub or cmd.sub.startswith("-"):
        help_text()
        continue
      top = help_text()
      need(re.search(rf"^\s+{re.escape(cmd.sub)}\s", top, re.M), f"no subcommand {cmd.sub!r}")
      words = (cmd.sub,)
      sub_help = help_text(cmd.sub)
      # a nested action (labels build) has its own help
      if cmd.action and re.search(rf"^\s+{re.escape(cmd.action)}\s", sub_help, re.M):
        words = (cmd.sub, cmd.action)
      usage = help_text(*words)
      for flag in FLAG.findall(" ".join(cmd.tokens)):
        need(re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", usage),
             f"graspjax {' '.join(words)} has no flag {flag}")
      for path in CONFIG_PATH.findall(" ".join(cmd.tokens)):
        if not is_placeholder(path):
          file = path.partition(".py:")[0].removesuffix(".py") + ".py"
          need((ROOT / file).is_file(), f"{file} does not exist")
      for key in SET_ITEM.findall(" ".join(cmd.tokens)):
        if not is_placeholder(key):
          check_set_field(cmd, key)
    except AssertionError as e:
      failures.append(f"{cmd.where}: {cmd.text}\n    {e}")
  assert not failures, "\n".join(failures)


def test_checks_catch_wrong_commands():
  """The checks above fail on what they should (so a green run means something)."""
  good = parse("graspjax dump --dataset D --camera kinect --split test --out X "
               "--set fas.widths=[0.1] --set frame.mode=resize --set labels.value=friction", "t")
  for key in SET_ITEM.findall(good.text):
    check_set_field(good, key)
  with pytest.raises(AssertionError, match="no field"):
    check_set_field(good, "fas.no_such_field")
  with pytest.raises(AssertionError, match="not a section"):
    check_set_field(good, "top_k.more")
  train = parse("graspjax train --config experiments/configs/train_tiny.py --workdir R "
                "--set optim.learning_rate=1e-3", "t")
  check_set_field(train, "optim.learning_rate")
  with pytest.raises(AssertionError):
    check_set_field(train, "optim.no_such_rate")
  sweep = parse("graspjax sweep experiments/configs/study_main.py --set train.steps=10 "
                "--set dump.top_n=100 --set noise.kind=z2 --set frames=16", "t")
  for key in SET_ITEM.findall(sweep.text):
    check_set_field(sweep, key)
  with pytest.raises(AssertionError):
    check_set_field(sweep, "evaluate.no_such_field")
  block = "```bash\n.venv/bin/graspjax make-dataset \\\n  --preset tiny --out D\n```\n"
  assert fenced_commands(block) == [".venv/bin/graspjax make-dataset --preset tiny --out D"]
  assert fenced_commands("```\npython experiments/x.py\n```\n") == []
  assert is_placeholder("experiments/configs/study_NAME.py") and not is_placeholder(
    "experiments/configs/study_main.py:small")


# Built from parts so that this file does not match itself.
OUTSIDE = re.compile("|".join([r"\bDESIGN\.md\b", r"\bGRASP" + r"NET\.md\b", r"\.\./" + "shared\\b",
                               r"\bshared" + "/tools\\b"]))
REGENERATED = {"experiments/RESULTS.md"}  # rewritten from its data by the results generator


def repository_files() -> list[Path]:
  proc = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                        capture_output=True, text=True)
  if proc.returncode == 0:
    names = proc.stdout.splitlines()
  else:  # not a git checkout
    names = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if ".venv" not in p.parts]
  return [ROOT / n for n in names
          if (n.endswith((".py", ".sh", ".md")) or n.startswith((".ci/", "tools/")))
          and n not in REGENERATED and (ROOT / n).is_file()]


def test_nothing_points_outside_the_repository():
  hits = []
  for path in repository_files():
    for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
      if OUTSIDE.search(line):
        hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
  assert not hits, "lines pointing outside the repository:\n" + "\n".join(hits)


def test_ci_builds_the_oracle_with_the_repository_script():
  ci = (ROOT / ".ci" / "run").read_text()
  assert "tools/graspnetapi-venv.sh" in ci
  script = ROOT / "tools" / "graspnetapi-venv.sh"
  proc = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
  assert proc.returncode == 0, proc.stderr
  assert "graspnetAPI==1.2.11" in script.read_text()
