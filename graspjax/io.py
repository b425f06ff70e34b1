"""Atomic file writes: a temp file in the target's folder, then ``os.replace``.

A reader never sees a half-written file: the content goes to a temp file
``.<name>.XXXXXXXX.tmp`` next to the target (same folder, hence the same file system, so
the rename is atomic), and only a complete file replaces the target. On any exception
the temp file is removed and the old target, if any, is left untouched.

The temp file is created by :func:`tempfile.mkstemp` (mode 0600) and then given the
mode a plain ``open`` would give a new file, ``0o666`` minus the process umask (read once
at import), so atomically written files (datasets, results) are as readable as any other;
``os.replace`` keeps that mode. Callers that need other permissions set them on the open
file (``os.fchmod``) inside :func:`atomic_open`. Nothing is fsynced: the writes are
atomic against concurrent readers and crashes of this process, not against power loss.

A write that fails for want of space or permission (``ENOSPC``, ``EDQUOT``, ``EACCES``,
``EPERM``, ``EROFS``) raises :class:`WriteError`, an ``OSError`` whose one-line message
names the target and what to do (free space, choose another folder) instead of the bare
``[Errno 28] No space left on device``.

:func:`folder_lock` keeps two running commands from writing into one folder: an
``fcntl.flock`` on ``FOLDER/.graspjax.lock`` (holding the writer's pid), released by the
kernel when the process ends, however it ends.

:data:`NPY_READS` serialises numpy's reads of ``.npy`` / ``.npz`` files across threads (the
input pipeline's and the dump's readers read them).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import tempfile
import threading
from pathlib import Path
from typing import IO, Iterator

import cv2
import numpy as np

_UMASK = os.umask(0o022)
os.umask(_UMASK)

NPY_READS = threading.RLock()
"""Held around every numpy file read that may run off the main thread (``np.load``, the
``.npy`` header readers). numpy parses each array header with ``ast.literal_eval``, and
CPython 3.11's AST constructor keeps one recursion counter per interpreter: a thread switch
inside one parse (a garbage collection running a finaliser, for one) can fail another
thread's with ``SystemError: AST constructor recursion depth mismatch``. It happened to a
training whose reader threads loaded grasp tables; holding this lock (re-entrant) makes the
parses one at a time."""


LOCK_NAME = ".graspjax.lock"
"""The lock file :func:`folder_lock` creates in a folder being written."""

_SPACE = (errno.ENOSPC, errno.EDQUOT)
_PERMISSION = (errno.EACCES, errno.EPERM, errno.EROFS)


class WriteError(OSError):
  """A write that failed for want of space or permission; ``str()`` is the one-line advice
  (``errno`` is the original one)."""

  def __str__(self) -> str:
    return str(self.strerror)


class FolderLockedError(OSError):
  """Another running process holds the folder's lock (:func:`folder_lock`)."""

  def __str__(self) -> str:
    return str(self.strerror)


def explain_write_error(e: OSError, path: str | os.PathLike) -> OSError:
  """``e`` as a :class:`WriteError` naming ``path`` and what to do when it is a full disk
  or a permission problem; any other error (or one already explained) is returned as is."""
  if isinstance(e, WriteError) or e.errno not in _SPACE + _PERMISSION:
    return e
  if e.errno in _SPACE:
    advice = ("no space left on the device (or the disk quota is used up) while writing it: free "
              "some space there, or choose another folder on a disk with room")
  elif e.errno == errno.EROFS:
    advice = "the file system is read-only: choose another folder"
  else:
    advice = "permission denied: choose a folder you can write to (or fix its permissions)"
  return WriteError(e.errno, f"{path}: {advice}")


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
  """Open a temp file that replaces ``path`` when the ``with`` block succeeds.

  Args:
    path: the target file; its parent folders are created.
    mode: ``"wb"`` (binary, the default) or ``"w"`` (text, the platform's default
      encoding, as :func:`open`); any write mode :func:`os.fdopen` accepts.

  Yields:
    the open temp file object (mode ``0o666`` minus the umask, as :func:`open` creates).
    On leaving the block normally it is closed and ``os.replace``-d onto ``path``; on an
    exception (any ``BaseException``) it is closed and removed, ``path`` is left as it
    was, and the exception propagates (a full disk or a permission problem as a
    :class:`WriteError` naming ``path``).
  """
  path = Path(path)
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
  except OSError as e:
    raise explain_write_error(e, path) from e
  try:
    os.fchmod(fd, 0o666 & ~_UMASK)
    with os.fdopen(fd, mode) as f:
      yield f
    os.replace(tmp, path)
  except BaseException as e:
    with contextlib.suppress(FileNotFoundError):
      os.unlink(tmp)
    if isinstance(e, OSError):
      explained = explain_write_error(e, path)
      if explained is not e:
        raise explained from e
    raise


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "output folder") -> Iterator[Path]:
  """Hold an exclusive lock on ``folder`` while the ``with`` block writes into it.

  Creates the folder (and parents) and ``folder/.graspjax.lock``, takes a non-blocking
  ``fcntl.flock`` on it and writes this process's pid into it. The kernel drops the lock
  when the file is closed or the process dies (Ctrl-C, SIGKILL), so a killed writer
  never leaves the folder locked. On leaving the block the lock file is removed; a folder
  this call created that holds nothing else is removed too (a command that fails early
  leaves nothing behind).

  Args:
    folder: the folder to be written.
    what: how error messages name it (e.g. ``"--out"``).

  Yields: the lock file's path.

  Raises:
    FolderLockedError: another live process holds the lock; the message names the folder
      and that process's pid.
  """
  folder = Path(folder)
  created = not folder.exists()
  path = folder / LOCK_NAME
  while True:
    try:
      folder.mkdir(parents=True, exist_ok=True)
      fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_UMASK)
    except OSError as e:
      raise explain_write_error(e, path) from e
    try:
      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
      os.close(fd)
      raise FolderLockedError(
        errno.EBUSY, f"{what} {folder} is being written by another running command (pid {holder}); "
        "wait for it to finish, or choose another folder") from None
    try:  # the holder before us may have removed the file after we opened it: lock the live one
      same = os.fstat(fd).st_ino == os.stat(path).st_ino
    except FileNotFoundError:
      same = False
    if same:
      break
    os.close(fd)
  try:
    try:
      os.ftruncate(fd, 0)
      os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError as e:
      raise explain_write_error(e, path) from e
    yield path
  finally:
    with contextlib.suppress(OSError):
      os.unlink(path)
      if created and not any(folder.iterdir()):
        folder.rmdir()
    os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
  """Write ``data`` to ``path`` atomically (see :func:`atomic_open`).

  Args:
    path: the target file; its parent folders are created.
    data: the exact bytes to write (anything ``file.write`` of a binary file takes).

  Returns: ``path`` as a :class:`~pathlib.Path`.
  """
  path = Path(path)
  with atomic_open(path, "wb") as f:
    f.write(data)
  return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
  """Write ``text`` to ``path`` atomically, in text mode (see :func:`atomic_open`).

  Args:
    path: the target file; its parent folders are created.
    text: the string to write, encoded with the platform's default encoding (as
      :meth:`pathlib.Path.write_text` does without ``encoding``).

  Returns: ``path`` as a :class:`~pathlib.Path`.
  """
  path = Path(path)
  with atomic_open(path, "w") as f:
    f.write(text)
  return path


def atomic_save_npy(path: str | os.PathLike, array) -> Path:
  """``np.save`` ``array`` to ``path`` atomically (see :func:`atomic_open`).

  Args:
    path: the target file (written as given: no ``.npy`` is appended); its parent
      folders are created.
    array: passed to :func:`numpy.save` unchanged; any dtype conversion is the caller's.

  Returns: ``path`` as a :class:`~pathlib.Path`.
  """
  path = Path(path)
  with atomic_open(path, "wb") as f:
    np.save(f, array)
  return path


def atomic_write_image(path: str | os.PathLike, image_rgb) -> Path:
  """Encode an RGB image by ``path``'s suffix (``.png``, ``.jpg``, ...) and write it atomically.

  Args:
    path: the target file; its suffix picks the :func:`cv2.imencode` format; its parent
      folders are created.
    image_rgb: ``(H, W, 3)`` RGB (or ``(H, W)`` gray) array of a dtype the format takes;
      the channels are reversed to OpenCV's BGR order before encoding.

  Returns: ``path`` as a :class:`~pathlib.Path`.

  Raises:
    OSError: naming ``path``, if OpenCV cannot encode the image (e.g. unknown suffix).
  """
  path = Path(path)
  image = np.asarray(image_rgb)
  if image.ndim == 3:
    image = image[..., ::-1]
  try:
    ok, buf = cv2.imencode(path.suffix, np.ascontiguousarray(image))
  except cv2.error as e:
    raise OSError(f"could not encode {path}: {e}") from e
  if not ok:
    raise OSError(f"could not encode {path}")
  return atomic_write_bytes(path, buf.tobytes())
