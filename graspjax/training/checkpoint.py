"""Checkpoints: a small wrapper around Orbax's CheckpointManager (its v1 API is coming; keep
Orbax behind this module).

Layout. Checkpoint ``s`` of a run lives in ``DIRECTORY/s`` with two items: ``state`` (the
train state pytree: step, params, optimizer state, batch statistics; one zarr array folder
per leaf, ``state/params.Dense_0.kernel/``, so a predictor that restores only ``params`` and
``batch_stats`` never opens the optimizer's files) and, optionally, ``data`` (the grain
data-iterator state, ``grain.checkpoint.CheckpointSave``: one JSON file per JAX process,
so a killed run resumes at the same batch). ``DIRECTORY/s/graspjax_digests.json`` holds
the size and CRC-32 of every file of both items; restores check the files they read
against it, because a zstd chunk with a flipped byte decodes without an error.

Paths go through ``etils.epath``: ``gs://bucket/run`` (or any other object-store URL)
stays what it is, a local path becomes absolute.

Saving is asynchronous by default: :meth:`Checkpointer.save` returns once the arrays are
copied off the devices and a background thread writes them; the next ``save``,
:meth:`Checkpointer.wait_until_finished` and :meth:`Checkpointer.close` wait for it.
Orbax writes each checkpoint into ``s.orbax-checkpoint-tmp`` and renames it when
complete (the digest file is written inside that temporary folder, so it is part of the
same rename); a process killed at any moment, SIGKILL included, loses at most the
checkpoint in flight, and the older ones stay intact. Every process calls every method;
Orbax's renames, metadata and deletions run on process 0 only, and so do the digests.

Damage. A checkpoint whose folder is empty, whose pytree metadata is missing, or whose
array files are missing, truncated or corrupted is refused with :class:`CheckpointError`,
one line naming the run, the step, the file and what to do;
:meth:`Checkpointer.restore_latest_intact` falls back to the newest intact checkpoint and
logs one line per damaged one it skipped. Orbax's log records, its Python warnings, asyncio's
"Task exception was never retrieved" records of its tasks and the ``RuntimeError: Event
loop is closed`` / "Exception ignored in <coroutine ...>" reports of the asyncio loops it
abandons on an error are kept from the user (every
failure still surfaces, as the exception this module raises); set
``GRASPJAX_CHECKPOINT_DEBUG=1`` to see them.
"""

from __future__ import annotations

import errno
import inspect
import json
import logging
import os
import re
import sys
import warnings
import zlib
from typing import Any

import grain
import jax
import orbax.checkpoint as ocp
from etils import epath

from graspjax import io

DIGESTS_NAME = "graspjax_digests.json"
"""The file in a checkpoint's folder holding ``{"files": {relative path: [bytes, crc32]}}``."""

STATE_ITEM = "state"
DATA_ITEM = "data"

_TMP_SUFFIX = ".orbax-checkpoint-tmp"
_MARKER = "graspjax"  # key of this module's entry in Orbax's per-step custom metadata
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_LOG = logging.getLogger(__name__)


class CheckpointError(RuntimeError):
  """A checkpoint that cannot be restored or saved; ``str()`` is one line.

  Attributes:
    run: the run folder (the parent of ``checkpoints/``), as text.
    step: the checkpoint's step, or None.
    file: the damaged file or item relative to the step folder (``state/params.x/0.0``),
      or None.
    problem: what is wrong with it (``missing``, ``truncated: 57 of 120 bytes``, ...).
    damaged: True when the checkpoint itself is damaged (an older one may serve),
      False for a mismatch with the caller's state or a failed save.
  """

  def __init__(self, message: str, *, run: str = "", step: int | None = None,
               file: str | None = None, problem: str = "", damaged: bool = False):
    super().__init__(message)
    self.run, self.step, self.file, self.problem, self.damaged = run, step, file, problem, damaged


def checkpoint_path(directory: str | os.PathLike | epath.Path) -> epath.Path:
  """``directory`` as an ``epath.Path``: a URL-like path (``gs://bucket/run``) unchanged, a
  local one made absolute (``~`` expanded). Touches no file system."""
  text = os.fspath(directory)
  if _URL.match(text):
    return epath.Path(text)
  return epath.Path(os.path.abspath(os.path.expanduser(text)))


def run_folder(directory: epath.Path) -> epath.Path:
  """The run a checkpoint folder belongs to: its parent when it is called ``checkpoints``."""
  return directory.parent if directory.name == "checkpoints" else directory


# ------------------------------------------------------------------------- quiet Orbax


def _debug() -> bool:
  return os.environ.get("GRASPJAX_CHECKPOINT_DEBUG", "") not in ("", "0")


_QUIETED = ("orbax", "tensorstore")  # the packages whose reports are kept from the user


def _from_orbax(filename: str) -> bool:
  return any(f"{os.sep}{name}{os.sep}" in filename for name in _QUIETED)


class _OrbaxRecords(logging.Filter):
  """Drops Orbax's absl log records (its failures reach the caller as exceptions)."""

  def filter(self, record: logging.LogRecord) -> bool:
    return not _from_orbax(record.pathname)


class _OrbaxTaskRecords(logging.Filter):
  """Drops asyncio's "Task exception was never retrieved" records of Orbax's tasks: when one
  array of a restore fails, Orbax raises the first failure and leaves the others' in their
  tasks, which asyncio logs, with a traceback each, whenever they are collected."""

  def filter(self, record: logging.LogRecord) -> bool:
    exc = record.exc_info[1] if record.exc_info else None
    tb = getattr(exc, "__traceback__", None)
    while tb is not None:
      if _from_orbax(tb.tb_frame.f_code.co_filename):
        return False
      tb = tb.tb_next
    return True


class _OrbaxCoroutine:
  """Matches the message of Python's "coroutine 'NAME' was never awaited" warning when NAME
  names a coroutine function of a loaded Orbax or TensorStore module: the coroutines a failed
  restore leaves unscheduled in its abandoned loop are collected at no fixed time, and the
  warning's location is whatever code ran then. Used as a warnings-filter message pattern
  (the filter calls its ``match``)."""

  _MESSAGE = re.compile(r"coroutine '([\w.<>]+)' was never awaited")

  def __init__(self):
    self._seen: dict[str, bool] = {}

  def match(self, text: str) -> bool:
    found = self._MESSAGE.match(text)
    if found is None:
      return False
    name = found.group(1)
    if name not in self._seen:
      self._seen[name] = any(_defines_coroutine(module, name)
                             for key, module in list(sys.modules.items())
                             if key.split(".")[0] in _QUIETED)
    return self._seen[name]


def _defines_coroutine(module, qualname: str) -> bool:
  """Whether ``module.<qualname>`` is a coroutine function written in Orbax or TensorStore."""
  target = module
  for part in qualname.split("."):
    target = getattr(target, part, None)
    if target is None:
      return False
  code = getattr(target, "__code__", None)
  return (code is not None and bool(code.co_flags & inspect.CO_COROUTINE)
          and _from_orbax(code.co_filename))


def _abandoned_loop_report(unraisable) -> bool:
  """True for the reports asyncio and tensorstore print when Orbax abandons a loop on an
  error: ``RuntimeError: Event loop is closed`` and exceptions left in its coroutines."""
  value = unraisable.exc_value
  if isinstance(value, RuntimeError) and "Event loop is closed" in str(value):
    return True
  code = getattr(unraisable.object, "cr_code", None)
  return code is not None and _from_orbax(code.co_filename)


def install_noise_filters() -> None:
  """Keep Orbax's log records, warnings and abandoned-loop reports from the user (a no-op
  with ``GRASPJAX_CHECKPOINT_DEBUG=1``). Idempotent, and called by every save and restore,
  since a test runner may swap ``sys.unraisablehook`` or the warnings filters between calls.
  Everything else passes through to the hooks and handlers that were there before."""
  if _debug():
    return
  absl = logging.getLogger("absl")
  if not any(isinstance(f, _OrbaxRecords) for f in absl.filters):
    absl.addFilter(_OrbaxRecords())
  if not any(isinstance(f[1], _OrbaxCoroutine) for f in warnings.filters):
    warnings.filterwarnings("ignore", module=r"orbax(\.|$)")
    # filterwarnings compiles its message; the filter itself calls any pattern's `match`.
    warnings.filterwarnings("ignore", message="coroutine ", category=RuntimeWarning)
    action, _, *rest = warnings.filters[0]
    warnings.filters[0] = (action, _OrbaxCoroutine(), *rest)
  tasks = logging.getLogger("asyncio")
  if not any(isinstance(f, _OrbaxTaskRecords) for f in tasks.filters):
    tasks.addFilter(_OrbaxTaskRecords())
  previous = sys.unraisablehook
  if getattr(previous, "_graspjax_filter", False):
    return

  def hook(unraisable):
    if not _abandoned_loop_report(unraisable):
      previous(unraisable)

  hook._graspjax_filter = True
  sys.unraisablehook = hook


# ------------------------------------------------------------------------- digests


def _crc32(path: epath.Path) -> tuple[int, int]:
  """(bytes, CRC-32) of a file, read in 4 MiB blocks."""
  size, crc = 0, 0
  with path.open("rb") as f:
    while block := f.read(1 << 22):
      size += len(block)
      crc = zlib.crc32(block, crc)
  return size, crc


def _strip_tmp(part: str) -> str:
  i = part.find(_TMP_SUFFIX)
  return part if i < 0 else part[:i]


def _files_under(folder: epath.Path) -> list[epath.Path]:
  """Every file below ``folder`` (a walk of ``iterdir``: epath has no recursive glob)."""
  files = []
  for p in folder.iterdir():
    files.extend(_files_under(p) if p.is_dir() else [p])
  return sorted(files)


def write_digests(step_folder: epath.Path) -> None:
  """Write ``step_folder/DIGESTS_NAME`` with the size and CRC-32 of every file of its items
  (``state/``, ``data/``; Orbax's own step metadata and commit markers are left out, they
  change at the final commit). Paths are recorded without Orbax's temporary suffixes."""
  files = {}
  for item in sorted(p for p in step_folder.iterdir() if p.is_dir()):
    for f in _files_under(item):
      rel = "/".join(_strip_tmp(part) for part in f.relative_to(step_folder).parts)
      if f.name != "commit_success.txt":
        files[rel] = list(_crc32(f))
  # Inside Orbax's temporary step folder: it appears with the folder's rename, not before.
  (step_folder / DIGESTS_NAME).write_text(json.dumps({"format": 1, "files": files}))


# ------------------------------------------------------------------------- the manager


def _iterator_for_orbax(data_iterator):
  """The grain iterator inside ``data_iterator`` (graspjax.data.pipeline.DeviceIterator)."""
  return getattr(data_iterator, "grain_iterator", data_iterator)


def _first_line(text, limit: int = 240) -> str:
  """The first non-blank line of ``text``, cut at ``limit`` characters."""
  line = next((s.strip() for s in str(text).splitlines() if s.strip()), "")
  return line if len(line) <= limit else line[:limit] + " ..."


def _one_line(text, limit: int = 400) -> str:
  """All of ``text`` on one line (runs of white space as one space), cut at ``limit``."""
  line = " ".join(str(text).split())
  return line if len(line) <= limit else line[:limit] + " ..."


_FILE_PATTERNS = (
  re.compile(r'local file "([^"]+)"'),
  re.compile(r"'path': '([^']+)'"),
  re.compile(r"File not found: (\S+?)\.?(?:\s|$)"),
  re.compile(r'"([^"]+)"'),
  re.compile(r"'([^']+)'"),
)


class Checkpointer:
  """Save / restore train state + data iterator under ``directory``.

  Args:
    directory: checkpoint root, local or URL-like (``gs://...``); created by the first
      save, never by a restore. Step ``s`` lives in ``directory/s``.
    max_to_keep: how many recent checkpoints to keep (older ones are deleted).
    async_save: write checkpoints in a background thread (``save`` returns once the
      arrays are off the devices); False waits inside ``save``.
  """

  def __init__(self, directory: str | os.PathLike | epath.Path, max_to_keep: int = 3,
               async_save: bool = True):
    install_noise_filters()
    self.directory = checkpoint_path(directory)
    self.run = str(run_folder(self.directory))
    self.async_save = async_save
    self._in_flight: int | None = None  # the save wait_until_finished waits for
    self._saving: int | None = None  # the step the post-finalization hook digests
    options = ocp.CheckpointManagerOptions(
      max_to_keep=max_to_keep, create=False, enable_async_checkpointing=True,
      async_options=ocp.AsyncOptions(post_finalization_callback=self._after_finalize),
    )
    handlers = {STATE_ITEM: ocp.PyTreeCheckpointHandler(use_ocdbt=False),
                DATA_ITEM: grain.checkpoint.CheckpointHandler()}
    self._manager = ocp.CheckpointManager(self.directory, options=options, item_handlers=handlers)

  # -------------------------------------------------------------- listing

  def all_steps(self) -> list[int]:
    """Every step with a checkpoint folder, oldest first (a save in flight is listed from
    its start; damaged folders are listed too: :meth:`latest_step` skips broken ones)."""
    return sorted(int(s) for s in self._manager.all_steps())

  def latest_step(self) -> int | None:
    """The newest complete checkpoint's step (its folder holds the state's metadata), or
    None. Its array files are checked only by a restore (see :meth:`restore_latest_intact`)."""
    for step in reversed(self.all_steps()):
      if self._structure_problem(step) is None:
        return step
    return None

  # -------------------------------------------------------------- saving

  def save(self, step: int, state: Any, data_iterator=None) -> None:
    """Write checkpoint ``step``: the ``state`` pytree plus, when given, the state of
    ``data_iterator`` (each process writes its own). Every process calls it.

    Waits for the previous save first. Asynchronous when ``async_save``: the arrays are
    written after it returns (:meth:`wait_until_finished` waits). A folder of this step or
    a later one left by an abandoned run (e.g. a damaged checkpoint that a resume skipped)
    is deleted first.

    Raises: :class:`CheckpointError` when this or the previous save failed (a full disk
    names the folder and says to free space).
    """
    self.wait_until_finished()
    install_noise_filters()
    step = int(step)
    items = {STATE_ITEM: ocp.args.PyTreeSave(state)}
    if data_iterator is not None:
      items[DATA_ITEM] = grain.checkpoint.CheckpointSave(_iterator_for_orbax(data_iterator))
    try:
      for stale in [s for s in self.all_steps() if s >= step]:
        self._manager.delete(stale)
      self._in_flight = self._saving = step
      self._manager.save(step, args=ocp.args.Composite(**items), force=True,
                         custom_metadata={_MARKER: {"digests": DIGESTS_NAME}})
    except Exception as e:
      self._in_flight = None
      raise self._save_error(step, e) from e
    if not self.async_save:
      self.wait_until_finished()

  def _after_finalize(self) -> None:
    """Orbax's hook between its finalize and the rename: process 0 writes the digests."""
    if jax.process_index() != 0 or self._saving is None:
      return
    step = self._saving
    candidates = sorted(self.directory.glob(f"{step}{_TMP_SUFFIX}*"))
    folder = candidates[-1] if candidates else self.directory / str(step)
    write_digests(folder)

  def wait_until_finished(self) -> None:
    """Block until the save in flight (if any) is written.

    Raises: :class:`CheckpointError` when it failed.
    """
    step, self._in_flight = self._in_flight, None
    try:
      self._manager.wait_until_finished()
    except Exception as e:
      raise self._save_error(step, e) from e

  def _save_error(self, step: int | None, e: BaseException) -> CheckpointError:
    text = str(e)
    code = getattr(e, "errno", None)
    found = re.search(r"os_error_code='?(\d+)", text)
    if code is None and found:
      code = int(found.group(1))
    if code is None and "No space left" in text:
      code = errno.ENOSPC
    what = f"checkpoint {step}" if step is not None else "a checkpoint"
    explained = io.explain_write_error(OSError(code, text), self.directory) if code else None
    if isinstance(explained, io.WriteError):
      reason = str(explained)
    else:
      reason = f"{self.directory}: {_first_line(text) or type(e).__name__}"
    return CheckpointError(f"could not save {what} of {self.run}: {reason}", run=self.run,
                           step=step, problem=reason)

  # -------------------------------------------------------------- checks

  def _existing(self, step: int | None) -> int:
    """``step`` (None: :meth:`latest_step`) when its folder is listed, else FileNotFoundError."""
    steps = self.all_steps()
    if step is None:
      if not steps:
        raise FileNotFoundError(f"no checkpoint in {self.directory}")
      latest = self.latest_step()
      return steps[-1] if latest is None else latest  # all broken: check() says how
    if int(step) not in steps:
      raise FileNotFoundError(f"no checkpoint {step} in {self.directory} (it holds "
                              f"{', '.join(map(str, steps)) or 'none'})")
    return int(step)

  def _damaged(self, step: int, file: str, problem: str) -> CheckpointError:
    where = self.directory / str(step)
    return CheckpointError(
      f"checkpoint {step} of {self.run} is damaged ({file}: {problem}): delete {where} to "
      f"resume from an older checkpoint, or restore another step",
      run=self.run, step=step, file=file, problem=problem, damaged=True)

  def _structure_problem(self, step: int) -> tuple[str, str] | None:
    """(file, problem) when checkpoint ``step``'s folder lacks what every restore reads."""
    folder = self.directory / str(step)
    if not folder.is_dir():
      return f"{step}/", "missing"
    if not any(folder.iterdir()):
      return f"{step}/", "the folder is empty"
    metadata = folder / STATE_ITEM / "_METADATA"
    if not metadata.exists():
      return f"{STATE_ITEM}/_METADATA", "missing (the state's pytree metadata)"
    return None

  def _tree_metadata(self, step: int) -> dict:
    path = f"{STATE_ITEM}/_METADATA"
    try:
      tree = json.loads((self.directory / str(step) / path).read_text())["tree_metadata"]
    except (OSError, ValueError, KeyError, TypeError) as e:
      raise self._damaged(step, path, f"unreadable ({_first_line(e) or type(e).__name__})") from e
    if not isinstance(tree, dict) or not tree:
      raise self._damaged(step, path, "holds no arrays")
    return tree

  def _digests(self, step: int) -> dict | None:
    """The step's digest table, None for a checkpoint written without one."""
    folder = self.directory / str(step)
    path = folder / DIGESTS_NAME
    if not path.exists():
      try:
        meta = json.loads((folder / "_CHECKPOINT_METADATA").read_text())
        expected = _MARKER in (meta.get("custom_metadata") or {})
      except (OSError, ValueError, AttributeError):
        expected = False
      if expected:
        raise self._damaged(step, DIGESTS_NAME, "missing (the save did not finish)")
      return None
    try:
      files = json.loads(path.read_text())["files"]
      if not isinstance(files, dict):
        raise TypeError("no file table")
    except (OSError, ValueError, KeyError, TypeError) as e:
      raise self._damaged(step, DIGESTS_NAME, f"unreadable ({_first_line(e)})") from e
    return files

  def check(self, step: int, subtrees: set[str] | None = None, data: bool = False) -> None:
    """Raise :class:`CheckpointError` (``damaged``) unless checkpoint ``step`` is intact in
    what a restore of ``subtrees`` (top-level keys of the state; None: all) and, with
    ``data``, of the iterator state would read."""
    problem = self._structure_problem(step)
    if problem is not None:
      raise self._damaged(step, *problem)
    tree = self._tree_metadata(step)
    top = {str(v["key_metadata"][0]["key"]) for v in tree.values() if v.get("key_metadata")}
    if subtrees is not None:
      missing = sorted(set(subtrees) - top)
      if missing:
        raise CheckpointError(
          f"checkpoint {step} of {self.run} has no {', '.join(missing)} in its state (it holds "
          f"{', '.join(sorted(top))}): was it written by another kind of model?",
          run=self.run, step=step, file=STATE_ITEM, problem="missing subtree")
    folder = self.directory / str(step)
    if data and not (folder / DATA_ITEM).is_dir():
      raise self._damaged(step, f"{DATA_ITEM}/", "missing (the data iterator's state)")
    files = self._digests(step)
    if files is None:
      return

    def wanted(rel: str) -> bool:
      parts = rel.split("/")
      if parts[0] == DATA_ITEM:
        return data
      if parts[0] != STATE_ITEM or len(parts) < 3 or subtrees is None:
        return parts[0] == STATE_ITEM
      head = parts[1].split(".")[0]
      return head not in top or head in subtrees

    for rel, (size, crc) in sorted(files.items()):
      if not wanted(rel):
        continue
      path = folder / rel
      if not path.exists():
        raise self._damaged(step, rel, "missing")
      try:
        actual_size, actual_crc = _crc32(path)
      except OSError as e:
        raise self._damaged(step, rel, f"unreadable ({e.strerror or e})") from e
      if actual_size < size:
        raise self._damaged(step, rel, f"truncated to {actual_size} of {size} bytes")
      if actual_size != size or actual_crc != crc:
        raise self._damaged(step, rel, "corrupted: its CRC-32 differs from the saved one")

  # -------------------------------------------------------------- restoring

  def _restore_error(self, step: int, e: BaseException) -> CheckpointError:
    """One-line :class:`CheckpointError` for an Orbax / tensorstore / grain failure."""
    text = str(e)
    if isinstance(e, KeyError) and "was not found in the checkpoint" in text:
      item = re.search(r'Item "([^"]+)"', text)
      return self._damaged(step, f"{item.group(1) if item else '?'}/", "missing")
    folder = str(self.directory / str(step))
    found = [m for pattern in _FILE_PATTERNS for m in pattern.findall(text)
             if m == folder or m.startswith(folder + "/")]
    # the most specific path named (a data file rather than its array or item folder)
    rel = max(found, key=len)[len(folder):].strip("/") or f"{step}/" if found else None
    lowered = text.lower()
    if rel is None and isinstance(e, (ValueError, TypeError)) and (
        "structure" in lowered or "shape" in lowered or "dtype" in lowered or "key" in lowered):
      return CheckpointError(
        f"checkpoint {step} of {self.run} does not match the state this command builds "
        f"({_one_line(text)}): was it written by another model or config?",
        run=self.run, step=step, file=STATE_ITEM, problem="mismatch")
    if isinstance(e, FileNotFoundError) or "not_found" in lowered or "not found" in lowered:
      problem = "missing"
    elif "out_of_range" in lowered or "byte range" in lowered:
      problem = "truncated"
    elif any(word in lowered for word in ("data_loss", "decod", "corrupt", "error while reading")):
      problem = "corrupted or truncated"
    else:
      problem = f"unreadable: {_first_line(text, 120) or type(e).__name__}"
    return self._damaged(step, rel or f"{step}/", problem)

  def _restore_items(self, step: int, items: dict) -> dict:
    """Orbax's restore of ``items`` with its failures as :class:`CheckpointError`."""
    install_noise_filters()
    try:
      with warnings.catch_warnings():
        if not _debug():
          warnings.simplefilter("ignore")
        return self._manager.restore(step, args=ocp.args.Composite(**items))
    except CheckpointError:
      raise
    except Exception as e:
      raise self._restore_error(step, e) from e

  def restore(self, step: int | None, abstract_state: Any, data_iterator=None) -> Any:
    """Restore checkpoint ``step`` (None: the latest) into the structure of ``abstract_state``.

    Args:
      step: the step, or None for :meth:`latest_step`.
      abstract_state: pytree of ``jax.ShapeDtypeStruct`` with ``sharding`` set (e.g.
        from ``jax.eval_shape`` + the run's shardings); arrays come back sharded so.
      data_iterator: when given, its state is restored in place from the same step.

    Returns: the restored state pytree.

    Raises:
      FileNotFoundError: there is no checkpoint.
      CheckpointError: the checkpoint is damaged (``damaged``) or does not match
        ``abstract_state``; one line naming the run, the step and the file.
    """
    self.wait_until_finished()  # a save in flight is listed before its folder exists
    step = self._existing(step)
    self.check(step, data=data_iterator is not None)
    restore_args = ocp.checkpoint_utils.construct_restore_args(abstract_state)
    items = {STATE_ITEM: ocp.args.PyTreeRestore(item=abstract_state, restore_args=restore_args)}
    if data_iterator is not None:
      items[DATA_ITEM] = grain.checkpoint.CheckpointRestore(_iterator_for_orbax(data_iterator))
    return self._restore_items(step, items)[STATE_ITEM]

  def restore_latest_intact(self, abstract_state: Any,
                            data_iterator=None) -> tuple[int | None, Any]:
    """Restore the newest intact checkpoint: newest first, falling back to older ones.

    Logs one warning line per damaged checkpoint skipped (``checkpoint 300 of RUN is
    damaged (state/...: truncated ...); resuming from 200``). Changes nothing on disk.

    Returns: ``(step, state)``, or ``(None, None)`` when there is no checkpoint.

    Raises: :class:`CheckpointError` when every checkpoint is damaged (naming the run and
    each step's damaged file) or one does not match ``abstract_state``.
    """
    skipped: list[CheckpointError] = []
    for step in reversed(self.all_steps()):
      try:
        state = self.restore(step, abstract_state, data_iterator)
      except CheckpointError as e:
        if not e.damaged:
          raise
        skipped.append(e)
        continue
      for e in skipped:
        _LOG.warning("checkpoint %d of %s is damaged (%s: %s); resuming from %d",
                     e.step, self.run, e.file, e.problem, step)
      return step, state
    if not skipped:
      return None, None
    listed = "; ".join(f"checkpoint {e.step}: {e.file}: {e.problem}" for e in skipped)
    raise CheckpointError(
      f"every checkpoint of {self.run} is damaged ({listed}): delete {self.directory} to "
      f"start the run again", run=self.run, step=skipped[0].step, file=skipped[0].file,
      problem=skipped[0].problem, damaged=True)

  def restore_params(self, step: int | None, abstract: dict) -> dict:
    """Only the given top-level subtrees of checkpoint ``step``'s state (None: the latest).

    Args:
      abstract: ``{name: abstract subtree}`` with names of the saved state's fields, e.g.
        ``{'params': ..., 'batch_stats': ...}`` (``jax.ShapeDtypeStruct`` leaves with
        ``sharding``). No other file of the checkpoint is opened: a predictor never reads
        the optimizer state.

    Returns: ``{name: restored subtree}``.

    Raises: FileNotFoundError (no checkpoint), :class:`CheckpointError` (damaged in these
    subtrees, or a subtree the checkpoint does not hold).
    """
    self.wait_until_finished()  # a save in flight is listed before its folder exists
    step = self._existing(step)
    abstract = dict(abstract)
    self.check(step, subtrees={name for name, tree in abstract.items() if jax.tree.leaves(tree)})
    items = {STATE_ITEM: ocp.args.PyTreeRestore(
      item=abstract, restore_args=ocp.checkpoint_utils.construct_restore_args(abstract),
      partial_restore=True)}
    return dict(self._restore_items(step, items)[STATE_ITEM])

  # -------------------------------------------------------------- closing

  def close(self) -> None:
    """Wait for the save in flight, then release Orbax's threads.

    Raises: :class:`CheckpointError` when the save in flight failed.
    """
    try:
      self.wait_until_finished()
    finally:
      self._manager.close()

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()


def abstract_with_sharding(tree: Any, shardings: Any) -> Any:
  """``jax.ShapeDtypeStruct`` tree of ``tree`` (arrays or abstract) carrying ``shardings``."""
  return jax.tree_util.tree_map(
    lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s), tree, shardings
  )


def restore_on_first_device(directory, abstract: Any, step: int | None = None) -> Any:
  """Restore the ``step`` (None: latest) checkpoint of ``directory`` onto the first local
  device, shaped like ``abstract`` (e.g. ``jax.eval_shape`` of the run's init function).

  Reads only what ``abstract`` holds: with a dict of some of the state's fields (e.g.
  ``{'params', 'batch_stats'}``) the other fields' files are never opened. Raises
  FileNotFoundError (no checkpoint) or :class:`CheckpointError` (damaged).
  """
  sharding = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
  shardings = jax.tree_util.tree_map(lambda _: sharding, abstract)
  placed = abstract_with_sharding(abstract, shardings)
  with Checkpointer(directory) as ckpt:
    if isinstance(placed, dict):
      return ckpt.restore_params(step, placed)
    return ckpt.restore(step, placed)


def restore_variables(directory, abstract_state: Any, step: int | None = None) -> dict:
  """``{'params', 'batch_stats'}`` of the ``step`` (None: latest) checkpoint of ``directory``,
  on the first local device: what a predictor needs, and nothing else is read (a damaged
  optimizer state does not stop ``predict`` or ``dump``).

  ``abstract_state``: the run's state as ``jax.eval_shape`` of its init gives it (any pytree
  with ``params`` and ``batch_stats`` attributes)."""
  return restore_on_first_device(directory, {"params": abstract_state.params,
                                             "batch_stats": abstract_state.batch_stats}, step)
