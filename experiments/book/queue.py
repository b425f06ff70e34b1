"""The canonical studies of the results book, as one resumable queue at one commit.

Every table of experiments/RESULTS.md comes from a study run by this queue: each entry is a
command run in the repository root (a ``graspjax sweep`` of a study config, mostly) whose
outputs are copied into ``experiments/results/<name>/`` beside a ``provenance.json``: the
commit it ran at, the command, the machine, the wall and CPU seconds of the run that finished
it, and what its parts took whichever run computed them (each stage's seconds in the store).
All entries of one commit share one stage store (``runs/book/<commit>/stages``), so a model
trained for the main table serves the cross-camera and noise tables, and nothing computed at
another commit is reused: every table of a commit is computed from scratch at that commit.

  python -m experiments.book status          # which entries are done at HEAD, and what
                                             # its stage store holds (finished, running)
  python -m experiments.book queue           # run what is missing, in order (resumable)
  python -m experiments.book queue --only main_small --engine local:2
  python -m experiments.book queue --commit REV   # the entries of a pinned commit, in a
                                                  # worktree of it (main may move on)

An entry is done when its provenance names the current commit; a killed queue resumes at
the entry it was running (and inside it at the first unfinished stage). The tree must be
clean (``git status`` without modified tracked files): a number in the book names a commit
anyone can check out.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from graspjax.sweep import stages

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "experiments" / "results"
RUNS = Path("runs") / "book"

EVAL_SETS = ("--set", "frames=16", "--set", "frame_stride=16")
"""Test images of every canonical table: 16 frames of each test scene, spread over its 256
camera poses (192 images per split and camera on ``small``)."""

WITH_VAL = ("--set", "splits=['seen','similar','novel','val']")
"""The studies that choose a default score the validation scenes too (the book's defaults
section reads them; their test rows are the tables)."""


@dataclasses.dataclass(frozen=True)
class Entry:
  """One canonical run.

  Attributes:
    name: its results folder, ``experiments/results/<name>/`` (named by study).
    argv: the command (``{workdir}`` and ``{stages}`` are filled in), run in the repository root.
    outputs: files or folders of the workdir copied into the results folder (a trailing
      ``?``: copied when present).
    claim: what it measures, in a few words (the book's sections refer to it).
    before: commands run first, in order (e.g. building the frame store a study reads;
      resumable, like the entry's own command).
    timed: for an entry that is not a sweep, a glob (in its workdir) of the JSON files whose
      ``seconds`` add up to what its runs cost (a sweep's stages are timed by the store).
  """

  name: str
  argv: tuple[str, ...]
  outputs: tuple[str, ...]
  claim: str
  before: tuple[tuple[str, ...], ...] = ()
  timed: str = ""


def sweep(name: str, study: str, claim: str, *sets: str, before=()) -> Entry:
  """A ``graspjax sweep`` entry of ``study`` (``experiments/configs/study_X.py:SCALE``)."""
  argv = ("graspjax", "sweep", study, "--workdir", "{workdir}", "--stages", "{stages}", "--quiet",
          *EVAL_SETS, *sets)
  return Entry(name, argv, ("results.json", "results.csv", "results.md", "plots?"), claim,
               tuple(before))


SMALL_STORE = ("graspjax", "store", "build", "--dataset", "data/synthetic_small", "--camera",
               "realsense", "--split", "train", "--out", "data/stores/small_realsense_train",
               "--quiet")
"""The frame store ``study_store.py:small`` trains from (resumable; a finished one is kept)."""


ENTRIES: tuple[Entry, ...] = (
  sweep("main_small", "experiments/configs/study_main.py:small",
        "Table I: the AVN against the comparators, Random and ground-truth AVHs, both cameras"),
  sweep("cross_small", "experiments/configs/study_cross.py:small",
        "cross-camera: train on one camera, test on each"),
  sweep("noise_small", "experiments/configs/study_noise.py:small",
        "depth noise: RGB, depth and RGB-D inputs and Fang et al. under Gaussian noise"),
  sweep("compute_small", "experiments/configs/study_compute.py:small",
        "AP against training compute for the AVN and Fang et al. (a third, one and three times "
        "their recipes)"),
  sweep("recipe_small", "experiments/configs/study_recipe.py:small",
        "the paper's L2 loss, one change of the training at a time, against the BCE recipe"),
  sweep("ablation_loss_small", "experiments/configs/study_ablation_loss.py:small",
        "the AVH loss: L2 (paper), BCE, focal"),
  sweep("ablation_views_angles_small", "experiments/configs/study_ablation_views_angles.py:small",
        "views x angles of the AVH"),
  sweep("ablation_friction_small", "experiments/configs/study_ablation_friction.py:small",
        "the label friction threshold", *WITH_VAL),
  sweep("ablation_visibility_small", "experiments/configs/study_ablation_visibility.py:small",
        "the label visibility filter"),
  sweep("ablation_encoder_small", "experiments/configs/study_ablation_encoder.py:small",
        "encoder depth"),
  sweep("ablation_fas_small", "experiments/configs/study_ablation_fas.py:small",
        "the FAS search grid", *WITH_VAL),
  sweep("occlusion_small", "experiments/configs/study_occlusion.py:small",
        "occlusion-aware FAS", *WITH_VAL),
  sweep("batch_small", "experiments/configs/study_batch.py:small",
        "global batch 8 against 32 at equal training images, square-root learning-rate rule"),
  Entry("robot_small", ("python", "-m", "experiments.book.robot", "--stages", "{stages}",
                        "--workdir", "{workdir}"), ("results.json",),
        "the paper's robot protocols in simulation: the main table's RealSense detectors and "
        "three oracles or floors, three protocol seeds (after main_small)",
        timed="*/*/seed_*/protocol.json"),
  sweep("store_small", "experiments/configs/study_store.py:small",
        "training from the frame store with device augmentation against from the PNGs",
        before=(SMALL_STORE,)),
)
"""The canonical entries, in the order the queue runs them (the paper's claims first)."""


def entry(name: str) -> Entry:
  found = [e for e in ENTRIES if e.name == name]
  if not found:
    raise KeyError(f"no canonical entry {name!r}; entries: {', '.join(e.name for e in ENTRIES)}")
  return found[0]


# ------------------------------------------------------------------------ provenance


def git(*args: str) -> str:
  return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True,
                        text=True).stdout.strip()


def head_commit() -> str:
  return git("rev-parse", "HEAD")


def tree_is_clean() -> bool:
  """No modified tracked file (untracked run folders and datasets do not count)."""
  return git("status", "--porcelain", "--untracked-files=no") == ""


def machine() -> dict:
  """The machine a run took its seconds on (CPU model, cores, memory, accelerators)."""
  cpu = platform.processor() or ""
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      if line.startswith("model name"):
        cpu = line.split(":", 1)[1].strip()
        break
  except OSError:
    pass
  try:
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
  except (ValueError, OSError, AttributeError):
    mem = float("nan")
  gpus = shutil.which("nvidia-smi") is not None
  return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": round(mem, 1),
          "accelerator": "nvidia (see nvidia-smi)" if gpus else "none", "python": platform.python_version()}


def provenance_path(name: str) -> Path:
  return RESULTS / name / "provenance.json"


def read_provenance(name: str) -> dict | None:
  path = provenance_path(name)
  if not path.is_file():
    return None
  try:
    return json.loads(path.read_text())
  except json.JSONDecodeError as e:
    raise ValueError(f"{path}: not readable JSON ({e}); delete it to rerun the entry") from e


def state(e: Entry, commit: str) -> str:
  """'done' (at ``commit``), 'stale' (done at another commit) or 'missing'."""
  prov = read_provenance(e.name)
  if prov is None:
    return "missing"
  return "done" if prov.get("commit") == commit else "stale"


# ------------------------------------------------------------------------------ runs


def workdirs(commit: str, e: Entry) -> tuple[Path, Path]:
  base = RUNS / commit[:12]
  return base / e.name, base / "stages"


def _fill(argv, workdir, stages) -> list[str]:
  return [str(a).replace("{workdir}", str(workdir)).replace("{stages}", str(stages)) for a in argv]


def command(e: Entry, commit: str, argv: tuple[str, ...] | None = None,
            tree: Path | None = None) -> list[str]:
  """The entry's command (or one of its ``before`` commands) with its folders filled in; run
  in the checkout ``tree``, its ``runs/`` folders are the repository's."""
  workdir, stages = workdirs(commit, e)
  argv = _fill(e.argv if argv is None else argv, workdir, stages)
  if argv[0] == "graspjax":  # the environment's entry point, not whatever is on PATH
    argv = [sys.executable, "-m", "graspjax.cli", *argv[1:]]
  elif argv[0] == "python":
    argv = [sys.executable, *argv[1:]]
  if tree is not None:
    argv = [str(ROOT / a) if a.startswith("runs/") else a for a in argv]
  return argv


def publish(e: Entry, workdir: Path, record: dict) -> Path:
  """Copy the entry's outputs and its provenance into experiments/results/<name>/, replacing
  an earlier one only once the new folder is complete (written beside it, then renamed)."""
  dest = RESULTS / e.name
  dest.parent.mkdir(parents=True, exist_ok=True)
  tmp = Path(tempfile.mkdtemp(prefix=f".{e.name}.", dir=dest.parent))
  try:
    for out in e.outputs:
      optional, out = out.endswith("?"), out.rstrip("?")
      src = ROOT / workdir / out
      if optional and not src.exists():
        continue
      if src.is_dir():
        shutil.copytree(src, tmp / out)
      elif src.is_file():
        shutil.copy2(src, tmp / out)
      else:
        raise FileNotFoundError(f"{src}: the entry {e.name!r} finished without writing {out}")
    (tmp / "provenance.json").write_text(json.dumps(record, indent=1) + "\n")
    old = None
    if dest.exists():
      old = dest.with_name(f".{e.name}.old")
      shutil.rmtree(old, ignore_errors=True)
      dest.rename(old)
    tmp.rename(dest)
    if old is not None:
      shutil.rmtree(old, ignore_errors=True)
  except BaseException:
    shutil.rmtree(tmp, ignore_errors=True)
    raise
  return dest


def checkout(commit: str) -> Path:
  """A worktree of ``commit`` (``runs/book/<commit>/tree``, made once, with the repository's
  ``data/`` linked in), where the queue runs the entries of a commit other than HEAD, so that
  work on main goes on meanwhile."""
  tree = ROOT / RUNS / commit[:12] / "tree"
  if not (tree / ".git").exists():
    tree.parent.mkdir(parents=True, exist_ok=True)
    git("worktree", "add", "--detach", str(tree), commit)
  data = ROOT / "data"  # the datasets the study configs name (data/...), shared, not copied
  if data.is_dir() and not (tree / "data").exists():
    (tree / "data").symlink_to(data, target_is_directory=True)
  return tree


def parse_dry_run(text: str) -> dict[str, bool]:
  """``{stage key: done}`` from a ``graspjax sweep --dry-run`` listing."""
  out: dict[str, bool] = {}
  for line in text.splitlines():
    parts = line.split()
    if len(parts) >= 2 and parts[0] in ("[done]", "[todo]"):
      out[parts[1]] = out.get(parts[1], False) or parts[0] == "[done]"
  return out


def dry_run(e: Entry, commit: str, tree: Path | None) -> dict[str, bool] | None:
  """The stages of a sweep entry at ``commit``, done or not (None for an entry that is not a
  sweep)."""
  argv = command(e, commit, tree=tree)
  if "sweep" not in argv[:4]:
    return None
  cwd = ROOT if tree is None else tree
  proc = subprocess.run([*argv, "--dry-run"], cwd=cwd, capture_output=True, text=True, check=False)
  if proc.returncode != 0:
    last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
    raise RuntimeError(f"{e.name}: the dry run exited with {proc.returncode}: {last}")
  return parse_dry_run(proc.stdout)


def json_seconds(path: Path) -> float | None:
  try:
    s = json.loads(path.read_text()).get("seconds")
  except (OSError, json.JSONDecodeError, AttributeError):
    return None
  return float(s) if isinstance(s, (int, float)) else None


def stage_seconds(keys, store: Path) -> dict[str, float | None]:
  """``{stage key: seconds}`` of the stages ``keys`` in ``store`` (their ``result.json``'s
  wall seconds; None for one without)."""
  return {k: json_seconds(store / k / "result.json") for k in sorted(keys)}


def resumed_stages(keys, store: Path) -> list[str]:
  """The stages of ``keys`` in ``store`` that a stop interrupted and a later run resumed (a
  training logs its environment once per start, ``run/environment.jsonl``): their
  ``result.json`` seconds are those of the run that finished them only."""
  out = []
  for k in sorted(keys):
    try:
      starts = sum(1 for line in (store / k / "run" / "environment.jsonl").open() if line.strip())
    except OSError:
      continue
    if starts > 1:
      out.append(k)
  return out


def entry_cost(e: Entry, commit: str, tree: Path | None) -> dict:
  """What a finished entry's parts took, whichever run of the queue computed them:
  ``cost_s`` (total seconds) and, for a sweep, ``stage_s`` (``{stage key: seconds}``, so that
  the book counts a stage that several entries share once) and ``resumed`` (the stages whose
  seconds miss the part before a stop: the figure is a lower bound when any are listed); for
  an entry with ``timed``, the ``seconds`` of those files. Empty when neither applies."""
  workdir, store = workdirs(commit, e)
  if e.timed:
    parts = [json_seconds(p) for p in sorted((ROOT / workdir).glob(e.timed))]
    return {"cost_s": round(sum(p for p in parts if p is not None), 1), "cost_parts": len(parts)}
  listing = dry_run(e, commit, tree)
  if listing is None:
    return {}
  per = stage_seconds(listing, ROOT / store)
  return {"cost_s": round(sum(v for v in per.values() if v is not None), 1),
          "stage_s": {k: None if v is None else round(v, 1) for k, v in per.items()},
          "resumed": resumed_stages(listing, ROOT / store)}


def run_entry(e: Entry, commit: str, log=print, tree: Path | None = None) -> dict:
  """Run one entry to completion and publish it; returns its provenance record. ``tree``:
  the checkout of ``commit`` to run in (None: the repository itself, at ``commit``)."""
  workdir, _ = workdirs(commit, e)
  cwd, env = ROOT, None
  if tree is not None:  # the checkout's sources, outputs in the repository's runs/
    cwd, env = tree, {**os.environ, "PYTHONPATH": f"{tree}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
  before = resource.getrusage(resource.RUSAGE_CHILDREN)
  start, started = time.time(), time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
  for step in (*e.before, e.argv):
    argv = command(e, commit, step, tree)
    log(f"[book] {e.name}: {' '.join(argv[2:] if argv[0] == sys.executable else argv)}")
    proc = subprocess.run(argv, cwd=cwd, env=env, check=False)
    if proc.returncode != 0:
      raise RuntimeError(f"{e.name}: the command exited with {proc.returncode}; rerun the queue "
                         f"to resume it (finished stages are kept in {workdir.parent / 'stages'})")
  after = resource.getrusage(resource.RUSAGE_CHILDREN)
  try:
    cost = entry_cost(e, commit, tree)
  except RuntimeError as err:  # the results stand without their stage times
    log(f"[book] {e.name}: published without its stage times ({err})")
    cost = {}
  record = {
    "name": e.name, "claim": e.claim, "commit": commit,
    "command": " && ".join(" ".join(_fill(a, f"runs/book/{commit[:12]}/{e.name}",
                                          f"runs/book/{commit[:12]}/stages"))
                           for a in (*e.before, e.argv)),
    "started": started, "wall_s": round(time.time() - start, 1),
    "cpu_s": round((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), 1),
    "machine": machine(),
    "stage_versions": stages.stage_versions(),
    "note": "wall and CPU seconds of the run that finished this entry; stages it found "
            "already done in the commit's store (by an earlier entry, or by an earlier run of "
            "this one that was stopped) cost nothing here; cost_s is what the entry's parts "
            "took, whichever run computed them",
    **cost,
  }
  publish(e, workdir, record)
  log(f"[book] {e.name}: done in {record['wall_s']:.0f} s wall, {record['cpu_s']:.0f} CPU-s")
  return record


def run_queue(only=(), allow_dirty: bool = False, engine: str = "", log=print,
              commit: str | None = None) -> int:
  """Run the entries not done at ``commit``: without one, HEAD's in the repository (whose
  tree must be clean); a given commit (HEAD's too) in its own worktree (:func:`checkout`), so
  that edits of the repository meanwhile do not reach the running entries."""
  if commit is None:
    commit, tree = head_commit(), None
  else:
    commit = git("rev-parse", "--verify", f"{commit}^{{commit}}")
    tree = checkout(commit)
  if tree is None and not tree_is_clean() and not allow_dirty:
    log("[book] the tree has modified tracked files: commit them first (the book names the "
        "commit its numbers come from), pass --commit REV to run a committed state in its own "
        "worktree, or --allow-dirty for a trial run")
    return 2
  todo = [entry(n) for n in only] if only else [e for e in ENTRIES if state(e, commit) != "done"]
  for e in todo:
    if engine:
      e = dataclasses.replace(e, argv=(*e.argv, "--engine", engine))
    run_entry(e, commit, log, tree)
  log(f"[book] {len(todo)} entr{'y' if len(todo) == 1 else 'ies'} run at {commit[:12]}")
  return 0


def stage_kind(key: str) -> str:
  """The kind of the stage ``key`` (``train-3b20d8d44543`` -> ``train``)."""
  return key.rsplit("-", 1)[0]


def _training_progress(stage_dir: Path) -> str:
  """``step S of N`` for a training stage: the last step its metrics log and the steps its
  spec asks for (what is known of them; empty when it has logged nothing)."""
  step = None
  try:
    for line in (stage_dir / "run" / "metrics.jsonl").open():
      try:
        record = json.loads(line)
      except json.JSONDecodeError:  # the line a running trainer is writing
        continue
      if isinstance(record, dict) and isinstance(record.get("step"), int):
        step = record["step"]
  except OSError:
    pass
  try:
    total = json.loads((stage_dir / "spec.json").read_text())["config"]["train"]["steps"]
  except (OSError, json.JSONDecodeError, KeyError, TypeError):
    total = None
  if step is None:
    return ""
  return f"step {step}" + (f" of {total}" if isinstance(total, int) else "")


def store_lines(store: Path) -> list[str]:
  """What a stage store holds: its finished stages by kind, and each unfinished one (running,
  or stopped and to be resumed), a training with the last step it logged."""
  try:
    name = store.relative_to(ROOT)
  except ValueError:
    name = store
  if not store.is_dir():
    return [f"store {name}: empty"]
  finished: dict[str, int] = {}
  unfinished = []
  for d in sorted(p for p in store.iterdir() if p.is_dir()):
    if (d / "result.json").is_file():
      finished[stage_kind(d.name)] = finished.get(stage_kind(d.name), 0) + 1
    else:
      progress = _training_progress(d) if stage_kind(d.name) == "train" else ""
      unfinished.append(f"    {d.name}{f'  ({progress})' if progress else ''}")
  counts = ", ".join(f"{k} {n}" for k, n in sorted(finished.items())) or "none"
  return [f"store {name}: finished {counts}; unfinished {len(unfinished)}", *unfinished]


def status_lines(commit: str | None = None) -> list[str]:
  head = head_commit()
  commit = commit or head
  lines = [f"HEAD {commit[:12]}{'' if tree_is_clean() else ' (modified tracked files)'}"
           if commit == head else f"commit {commit[:12]} (HEAD is {head[:12]})"]
  for e in ENTRIES:
    prov = read_provenance(e.name)
    s = state(e, commit)
    extra = ""
    if prov is not None:
      extra = f"  commit {prov.get('commit', '?')[:12]}, {prov.get('wall_s', 0):.0f} s wall, " \
              f"{prov.get('cpu_s', 0):.0f} CPU-s"
    lines.append(f"  {s:<8} {e.name:<30}{extra}")
  _, store = workdirs(commit, ENTRIES[0])
  if (ROOT / store).is_dir():
    lines += store_lines(ROOT / store)
  return lines
