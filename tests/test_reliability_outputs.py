"""Outputs never collide (with each other, with inputs, with another running writer) and
are written as a set; a full disk or a refused permission is reported in one line naming
the path and what to do."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from graspjax import cli
from graspjax import io as io_lib
from graspjax.evaluation import report

ROOT = Path(__file__).resolve().parents[1]
SCENE = 100
CAMERA = "realsense"


def _fails(capsys, argv, *needles) -> str:
  """Run ``graspjax ARGV`` in process: exit code 2, one stderr line naming every needle."""
  rc = cli.main([str(a) for a in argv])
  err = capsys.readouterr().err
  assert rc == 2, (rc, err)
  lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "%|" not in ln]
  assert len(lines) == 1 and lines[0].startswith(f"graspjax {argv[0]}: "), err
  for n in needles:
    assert n in lines[0], (n, err)
  return lines[0]


def _frame(d: Path, w=160, h=120):
  rgb = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
  cv2.imwrite(str(d / "rgb.png"), rgb)
  cv2.imwrite(str(d / "depth.png"), np.full((h, w), 600, np.uint16))
  return d / "rgb.png", d / "depth.png", f"{0.6 * w},{0.6 * w},{w / 2 - 0.5},{h / 2 - 0.5}"


def _dump_args(root, out, *extra):
  return ["dump", "--dataset", root, "--camera", CAMERA, "--scenes", SCENE, "--source", "random",
          "--image-wh", "128,96", "--quiet", "--set", "top_n=20", "--out", out, *extra]


def _evaluate_args(root, dump, out, *extra):
  return ["evaluate", "--dataset", root, "--camera", CAMERA, "--scenes", SCENE, "--dump", dump,
          "--frames", "1", "--quiet", "--out", out, *extra]


@pytest.fixture(scope="module")
def dumped(tiny_dataset, tmp_path_factory):
  """A random dump of frame 0 of scene 100 (``graspjax dump``)."""
  out = tmp_path_factory.mktemp("reliability_outputs") / "dump"
  assert cli.main([str(a) for a in _dump_args(tiny_dataset, out, "--frames", "1")]) == 0
  return out


# ------------------------------------------------------------------------ collisions


def test_predict_outputs_never_name_one_file_or_an_input(capsys, tmp_path):
  rgb, depth, K = _frame(tmp_path)
  base = ["predict", "--source", "random", "--rgb", rgb, "--depth", depth, "--intrinsics", K,
          "--image-wh", "128,96"]
  out = tmp_path / "g.npy"
  _fails(capsys, base + ["--out", out, "--viz", out], "--out and --viz both name", str(out))
  _fails(capsys, base + ["--out", out, "--glb", tmp_path / "." / "g.npy"], "--out and --glb")
  _fails(capsys, base + ["--out", out, "--viz", tmp_path / "p.png", "--glb", tmp_path / "p.png"],
         "--viz and --glb")
  _fails(capsys, base + ["--out", out, "--viz", rgb, "--overwrite"], "--viz", "also an input")
  os.link(depth, tmp_path / "depth_link.png")          # a hard link is the same file
  _fails(capsys, base + ["--out", tmp_path / "depth_link.png", "--overwrite"], "also an input")
  _fails(capsys, base + ["--out", out, "--max-drawn", "-5"], "--max-drawn", "-5")
  assert not out.exists() and not (tmp_path / "p.png").exists()
  assert cv2.imread(str(rgb)) is not None              # the input is untouched


def test_dump_and_evaluate_outputs_are_never_an_input(capsys, tmp_path, tiny_dataset, dumped):
  _fails(capsys, _dump_args(tiny_dataset, tiny_dataset, "--frames", "1"), "--out", "--dataset",
         "never go into an input's place")
  _fails(capsys, _evaluate_args(tiny_dataset, dumped, dumped), "--out", "--dump")
  _fails(capsys, _evaluate_args(tiny_dataset, dumped, tiny_dataset), "--out", "--dataset")
  assert not (dumped / "summary.json").exists() and not (Path(tiny_dataset) / "res.npy").exists()


# ---------------------------------------------------------------------------- locks


def _hold_lock(folder: Path) -> subprocess.Popen:
  """Another process that takes ``folder_lock(folder)`` and sleeps (killed by the test)."""
  code = textwrap.dedent("""
    import sys, time
    from graspjax.io import folder_lock
    with folder_lock(sys.argv[1]):
      print("locked", flush=True)
      time.sleep(600)
  """)
  proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
  assert proc.stdout.readline().strip() == b"locked"
  return proc


def test_a_folder_held_by_another_process_is_refused_and_a_kill_releases_it(capsys, tmp_path,
                                                                           tiny_dataset, dumped):
  out = tmp_path / "dump"
  holder = _hold_lock(out)
  try:
    assert (out / io_lib.LOCK_NAME).read_text().strip() == str(holder.pid)
    _fails(capsys, _dump_args(tiny_dataset, out, "--frames", "1"), f"--out {out}",
           "another running command", f"pid {holder.pid}")
    res = tmp_path / "res"
    holder2 = _hold_lock(res)
    try:
      _fails(capsys, _evaluate_args(tiny_dataset, dumped, res), f"--out {res}", f"pid {holder2.pid}")
    finally:
      holder2.kill()
      holder2.wait()
    assert sorted(p.name for p in out.iterdir()) == [io_lib.LOCK_NAME]   # nothing written
  finally:
    holder.kill()                      # SIGKILL: no cleanup runs, the kernel drops the flock
    holder.wait()
  with io_lib.folder_lock(out) as lock:
    assert lock.read_text().strip() == str(os.getpid())
  assert not (out / io_lib.LOCK_NAME).exists()


def test_two_concurrent_dumps_into_one_folder(capsys, tmp_path, tiny_dataset):
  out = tmp_path / "dump"
  first = subprocess.Popen(
    [sys.executable, "-m", "graspjax", *[str(a) for a in _dump_args(tiny_dataset, out, "--frames", "6",
                                                                     "--batch-size", "1")]],
    cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
    stderr=subprocess.PIPE, text=True)
  lock = out / io_lib.LOCK_NAME
  deadline = time.monotonic() + 120
  while time.monotonic() < deadline and first.poll() is None:
    if lock.is_file() and lock.read_text().strip() == str(first.pid):
      break
    time.sleep(0.05)
  assert first.poll() is None, first.communicate()
  # the second writer, with other settings, while the first one runs
  _fails(capsys, _dump_args(tiny_dataset, out, "--frames", "6", "--seed", "9"),
         "another running command", f"pid {first.pid}")
  _, stderr = first.communicate(timeout=300)
  assert first.returncode == 0, stderr
  record = json.loads((out / "dump_config.json").read_text())
  assert record["seed"] == 0                               # the first writer's files only
  assert len(list((out / f"scene_{SCENE:04d}" / CAMERA).glob("*.npy"))) == 6
  assert not lock.exists()


def test_folder_lock_cleans_up_a_folder_it_created_when_the_command_fails(tmp_path):
  with pytest.raises(RuntimeError), io_lib.folder_lock(tmp_path / "new" / "out"):
    raise RuntimeError("failed early")
  assert not (tmp_path / "new" / "out").exists()
  keep = tmp_path / "kept"
  keep.mkdir()
  with io_lib.folder_lock(keep):
    (keep / "result.txt").write_text("x")
  assert sorted(p.name for p in keep.iterdir()) == ["result.txt"]


# ----------------------------------------------------------------- written as a set


def test_evaluate_writes_its_files_as_a_set(capsys, tmp_path, tiny_dataset, dumped, monkeypatch):
  res = tmp_path / "res"
  real = report.atomic_write_bytes

  def disk_full_at_per_mu(path, data):  # fault injection: the disk fills up at the 4th file
    if Path(path).name == "per_mu.json":
      with io_lib.atomic_open(path, "wb") as f:
        f.write(data[:10])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return real(path, data)

  monkeypatch.setattr(report, "atomic_write_bytes", disk_full_at_per_mu)
  line = _fails(capsys, _evaluate_args(tiny_dataset, dumped, res), str(res / "per_mu.json"),
                "no space left", "free some space", "choose another folder")
  assert "Errno" not in line
  left = sorted(p.name for p in res.iterdir())
  assert left == ["per_object.json", "res.npy", "scene_ids.npy"]    # no summary.json: incomplete
  assert not report.is_complete(res)
  monkeypatch.setattr(report, "atomic_write_bytes", real)
  # the rerun is not refused ("summary.json exists"): it says so and redoes the set
  assert cli.main([str(a) for a in _evaluate_args(tiny_dataset, dumped, res)]) == 0
  assert "holds an incomplete result" in capsys.readouterr().err
  assert sorted(p.name for p in res.iterdir()) == sorted(report.OUTPUT_FILES)
  summary = json.loads((res / "summary.json").read_text())
  assert summary["files"]["per_mu.json"] == str(res / "per_mu.json")
  assert json.loads((res / "per_mu.json").read_text()) == summary["per_mu"]
  # a complete set is refused without --overwrite, as before
  _fails(capsys, _evaluate_args(tiny_dataset, dumped, res), "exists", "--overwrite")


def test_write_errors_name_the_path_and_what_to_do(tmp_path):
  for code, words in ((errno.ENOSPC, "free some space"), (errno.EDQUOT, "free some space"),
                      (errno.EACCES, "choose a folder you can write to"), (errno.EROFS, "read-only")):
    e = io_lib.explain_write_error(OSError(code, os.strerror(code)), tmp_path / "x.json")
    assert isinstance(e, OSError) and e.errno == code
    assert str(e).startswith(f"{tmp_path / 'x.json'}: ") and words in str(e) and "Errno" not in str(e)
  other = OSError(errno.EIO, "I/O error")
  assert io_lib.explain_write_error(other, tmp_path) is other


def _unshare_works(probe_dir: Path) -> str:
  """'' when this process may make a private mount namespace with a tmpfs, else why not."""
  if os.geteuid() != 0:
    return "needs root (a tmpfs mount in a private mount namespace)"
  if shutil.which("unshare") is None:
    return "unshare(1) is not installed"
  probe_dir.mkdir()
  probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=16k tmpfs {probe_dir}"],
                         capture_output=True, text=True, check=False)
  return "" if probe.returncode == 0 else f"unshare -m / mount -t tmpfs not permitted: {probe.stderr.strip()}"


def test_evaluate_on_a_full_disk_for_real(tmp_path, tiny_dataset, dumped):
  why = _unshare_works(tmp_path / "probe")
  if why:
    pytest.skip(why)
  mnt = tmp_path / "small"
  mnt.mkdir()
  out, result = mnt / "res", tmp_path / "result.json"
  argv = [str(a) for a in _evaluate_args(tiny_dataset, dumped, out)]
  script = textwrap.dedent(f"""
    import contextlib, io, json, os
    from graspjax import cli
    filler = {str(mnt / 'filler')!r}
    with open(filler, "wb") as f:   # leave 2 pages of the 64 KiB: the lock file and res.npy
      f.write(b"x" * (56 * 1024))
    runs = []
    for attempt in range(2):
      err = io.StringIO()
      with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main({argv!r})
      left = sorted(os.listdir({str(out)!r})) if os.path.isdir({str(out)!r}) else []
      runs.append({{"rc": rc, "err": err.getvalue(), "left": left}})
      if attempt == 0:
        os.remove(filler)           # free the space: the rerun must redo the whole set
    json.dump(runs, open({str(result)!r}, "w"))
  """)
  proc = subprocess.run(
    ["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs {mnt} && exec \"$0\" -c \"$1\"",
     sys.executable, script], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
    capture_output=True, text=True, timeout=600, check=False)
  assert proc.returncode == 0, proc.stderr[-3000:]
  first, second = json.loads(result.read_text())
  lines = [ln for ln in first["err"].splitlines() if ln.strip()]
  assert first["rc"] == 2 and len(lines) == 1, first
  assert lines[0].startswith(f"graspjax evaluate: {out}/") and "no space left" in lines[0], lines
  assert "Traceback" not in first["err"] and "summary.json" not in first["left"], first
  assert second["rc"] == 0, second
  assert sorted(second["left"]) == sorted(report.OUTPUT_FILES), second
