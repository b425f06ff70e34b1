"""graspjax.io: atomic writes (temp file in the same folder + os.replace)."""

import numpy as np
import pytest

from graspjax import io as gio


def _leftovers(folder):
  return [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]


def test_atomic_open_binary_writes_content_and_creates_parents(tmp_path):
  path = tmp_path / "a" / "b" / "x.bin"
  with gio.atomic_open(path) as f:
    f.write(b"\x00\x01hello")
  assert path.read_bytes() == b"\x00\x01hello"
  assert _leftovers(path.parent) == []


def test_atomic_open_text_mode(tmp_path):
  path = tmp_path / "x.txt"
  with gio.atomic_open(path, "w") as f:
    f.write("line 1\nline 2\n")
  assert path.read_text() == "line 1\nline 2\n"
  assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("mode, old, new", [("wb", b"old", b"new"), ("w", "old", "new")])
def test_exception_keeps_old_file_and_removes_temp(tmp_path, mode, old, new):
  path = tmp_path / "x.dat"
  (path.write_bytes if mode == "wb" else path.write_text)(old)
  with pytest.raises(RuntimeError, match="boom"):
    with gio.atomic_open(path, mode) as f:
      f.write(new)
      raise RuntimeError("boom")
  assert (path.read_bytes() if mode == "wb" else path.read_text()) == old
  assert sorted(p.name for p in tmp_path.iterdir()) == ["x.dat"]


def test_exception_without_old_file_leaves_nothing(tmp_path):
  with pytest.raises(KeyboardInterrupt):
    with gio.atomic_open(tmp_path / "x.dat") as f:
      f.write(b"partial")
      raise KeyboardInterrupt
  assert list(tmp_path.iterdir()) == []


def test_write_bytes_and_text_replace_existing(tmp_path):
  path = tmp_path / "x"
  path.write_bytes(b"old content that is longer")
  assert gio.atomic_write_bytes(path, b"new") == path
  assert path.read_bytes() == b"new"
  assert gio.atomic_write_text(str(path), "text\n") == path
  assert path.read_text() == "text\n"
  assert _leftovers(tmp_path) == []


def test_atomic_save_npy_round_trip(tmp_path):
  arr = np.arange(24, dtype=np.float32).reshape(2, 3, 4) / 7
  path = gio.atomic_save_npy(tmp_path / "sub" / "a.npy", arr)
  back = np.load(path)
  assert back.dtype == np.float32 and np.array_equal(back, arr)
  # dtype is the caller's: no conversion inside
  path = gio.atomic_save_npy(tmp_path / "b.npy", arr.astype(np.float16))
  assert np.load(path).dtype == np.float16


def test_atomic_write_image_round_trip_keeps_rgb_order(tmp_path):
  cv2 = pytest.importorskip("cv2")
  rgb = np.zeros((8, 10, 3), np.uint8)
  rgb[..., 0] = 200  # red
  rgb[2:5, 3:7, 1] = 100  # some green
  rgb[0, 0] = (1, 2, 3)
  path = gio.atomic_write_image(tmp_path / "img.png", rgb)
  bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
  assert bgr is not None and np.array_equal(bgr[..., ::-1], rgb)
  assert _leftovers(tmp_path) == []


def test_atomic_write_image_bad_suffix_names_path(tmp_path):
  path = tmp_path / "img.notaformat"
  with pytest.raises(OSError, match="img.notaformat"):
    gio.atomic_write_image(path, np.zeros((4, 4, 3), np.uint8))
  assert list(tmp_path.iterdir()) == []


def test_files_get_the_mode_open_would_give(tmp_path):
  import os
  import stat

  umask = os.umask(0o022)
  os.umask(umask)
  gio.atomic_write_bytes(tmp_path / "a.bin", b"x")
  with open(tmp_path / "b.bin", "wb") as f:
    f.write(b"x")
  mode = stat.S_IMODE((tmp_path / "a.bin").stat().st_mode)
  assert mode == stat.S_IMODE((tmp_path / "b.bin").stat().st_mode) == 0o666 & ~umask


def test_numpy_reads_in_threads_parse_one_header_at_a_time(tmp_path, monkeypatch):
  """The readers' numpy loads (grasp dumps, dataset .npy, lazy .npz members, grasp tables'
  small fields) hold :data:`graspjax.io.NPY_READS`, so no two threads parse an array header
  at once (CPython 3.11's AST constructor is not safe for that); plain ``np.load`` from the
  same threads does overlap, so the check can fail."""
  import ast
  import threading
  import time

  from graspjax import grasps as grasps_lib
  from graspjax.data import graspnet

  np.save(tmp_path / "dump.npy", np.zeros((3, 17), np.float32))
  np.save(tmp_path / "camK.npy", np.eye(3, dtype=np.float32))
  np.savez(tmp_path / "members.npz", a=np.arange(4.0), b=np.ones((2, 2)))
  inside, most, guard = [0], [0], threading.Lock()
  parse = ast.literal_eval

  def slow_parse(text):
    with guard:
      inside[0] += 1
      most[0] = max(most[0], inside[0])
    time.sleep(0.002)  # a thread switch in the middle of a parse
    try:
      return parse(text)
    finally:
      with guard:
        inside[0] -= 1

  monkeypatch.setattr(ast, "literal_eval", slow_parse)
  reads = {
    "dump": lambda: grasps_lib.read_dump(tmp_path / "dump.npy", validate=False),
    "dataset npy": lambda: graspnet._load_npy(tmp_path / "camK.npy", (3,), 2, "intrinsics"),
    "lazy npz": lambda: graspnet.LazyNpz(tmp_path / "members.npz").load("a"),
    "np.load": lambda: np.load(tmp_path / "dump.npy"),
  }
  errors = []

  def run(read):
    try:
      for _ in range(5):
        read()
    except Exception as e:  # noqa: BLE001 - reported below
      errors.append(e)

  for name, read in reads.items():
    most[0] = 0
    threads = [threading.Thread(target=run, args=(read,)) for _ in range(6)]
    for t in threads:
      t.start()
    for t in threads:
      t.join()
    assert not errors, (name, errors[:1])
    if name == "np.load":
      assert most[0] > 1, "the instrumentation saw no overlap: the test cannot fail"
    else:
      assert most[0] == 1, (name, most[0])
