"""A self-contained HTML report: pictures, an interactive 3D scene and result tables.

Everything is embedded in the one file (PNG pictures as data URIs, the 3D scene as JSON
drawn by ~150 lines of plain JavaScript on a <canvas>), so the report opens from disk
with no network at view time and no viewer library. The 3D view is a painter's-algorithm
renderer of coloured points (the depth cloud) and triangles (the grippers): drag to
rotate, wheel to zoom, double-click to reset.

When the page has loaded, a script writes what it saw into ``<body>``'s data attributes:
``data-images`` = ``"<loaded>/<total>"`` (an image counts as loaded when its
naturalWidth > 0) and ``data-viewer`` = ``"ok <n>"`` with the number of non-background
pixels the 3D view drew (``"none"`` without a scene). A headless browser's DOM dump shows
both, which is how the tests check the report renders.
"""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

import cv2
import matplotlib
import numpy as np

from graspjax.io import atomic_write_bytes


def png_data_uri(image: np.ndarray) -> str:
  """``data:image/png;base64,...`` of a uint8 ``(H, W)`` or ``(H, W, 3)`` RGB image."""
  img = np.asarray(image)
  if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
    raise ValueError(f"png_data_uri: expected uint8 (H, W) or (H, W, 3), got {img.dtype} {img.shape}")
  if img.ndim == 3:
    img = img[..., ::-1]  # cv2 writes BGR
  ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
  if not ok:
    raise ValueError("png_data_uri: PNG encoding failed")
  return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode()


def colormap(values: np.ndarray, vmin: float | None = None, vmax: float | None = None,
             cmap: str = "inferno") -> np.ndarray:
  """uint8 RGB ``(..., 3)`` colours of a float array through a matplotlib colormap."""
  v = np.asarray(values, np.float64)
  lo = np.nanmin(v) if vmin is None else vmin
  hi = np.nanmax(v) if vmax is None else vmax
  t = np.clip((v - lo) / max(hi - lo, 1e-12), 0, 1)
  rgba = matplotlib.colormaps[cmap](np.nan_to_num(t))
  return (rgba[..., :3] * 255).round().astype(np.uint8)


def avh_overlay(rgb: np.ndarray, avh: np.ndarray, alpha: float = 0.6) -> np.ndarray:
  """The AVH's maximum over orientation classes per cell, upsampled over the image.

  Args:
    rgb: uint8 ``(H, W, 3)``.
    avh: float ``(G_H, G_W, V*A)`` (probabilities or logits) or ``(G_H, G_W)``.
  Returns: uint8 ``(H, W, 3)`` blend of the image and the colour-mapped cell maxima.
  """
  avh = np.asarray(avh, np.float32)
  cell = avh.max(axis=-1) if avh.ndim == 3 else avh
  h, w = rgb.shape[:2]
  heat = colormap(cv2.resize(cell, (w, h), interpolation=cv2.INTER_NEAREST))
  return (alpha * heat + (1 - alpha) * rgb.astype(np.float32)).round().astype(np.uint8)


def scene_payload(points: np.ndarray, colors: np.ndarray, mesh_vertices=None, mesh_faces=None,
                  mesh_colors=None, max_points: int = 20000, seed: int = 0) -> dict:
  """JSON-able 3D scene for the embedded viewer (positions rounded to 0.1 mm).

  Args:
    points: ``(N, 3)`` camera-frame points (m); colors: uint8 ``(N, 3)``.
    mesh_vertices: ``(M, 3)`` (m), mesh_faces: int ``(F, 3)``, mesh_colors: uint8
      ``(F, 3)`` per face (e.g. the grippers of :func:`graspjax.viz.grippers.gripper_mesh`).
    max_points: the cloud is subsampled (seeded) to at most this many points.
  """
  points = np.asarray(points, np.float64).reshape(-1, 3)
  colors = np.asarray(colors, np.uint8).reshape(-1, 3)
  if len(points) != len(colors):
    raise ValueError(f"scene_payload: {len(points)} points but {len(colors)} colours")
  keep = np.isfinite(points).all(axis=1)
  points, colors = points[keep], colors[keep]
  if len(points) > max_points:
    idx = np.sort(np.random.default_rng(seed).choice(len(points), max_points, replace=False))
    points, colors = points[idx], colors[idx]
  out = {"points": np.round(points * 1e4).astype(int).ravel().tolist(),
         "colors": colors.astype(int).ravel().tolist(), "verts": [], "faces": [], "fcolors": []}
  if mesh_vertices is not None and mesh_faces is not None and len(mesh_faces):
    out["verts"] = np.round(np.asarray(mesh_vertices, np.float64) * 1e4).astype(int).ravel().tolist()
    out["faces"] = np.asarray(mesh_faces, int).ravel().tolist()
    fc = (np.tile([[220, 40, 40]], (len(mesh_faces), 1)) if mesh_colors is None
          else np.asarray(mesh_colors, np.uint8).reshape(-1, 3)[:, :3])
    out["fcolors"] = fc.astype(int).ravel().tolist()
  return out


_VIEWER_JS = r"""
(function () {
  const S = JSON.parse(document.getElementById('scene-data').textContent);
  const cv = document.getElementById('scene'); const g = cv.getContext('2d');
  const P = S.points, C = S.colors, V = S.verts, F = S.faces, FC = S.fcolors;
  const n = P.length / 3, nf = F.length / 3;
  let cx = 0, cy = 0, cz = 0, m = 0;
  for (let i = 0; i < n; i++) { cx += P[3*i]; cy += P[3*i+1]; cz += P[3*i+2]; }
  if (n) { cx /= n; cy /= n; cz /= n; }
  for (let i = 0; i < n; i++) m = Math.max(m, Math.hypot(P[3*i]-cx, P[3*i+1]-cy, P[3*i+2]-cz));
  if (!m) m = 1;
  const YAW0 = 0.4, PITCH0 = -0.35;
  const ZOOM0 = 1.6;
  let yaw = YAW0, pitch = PITCH0, zoom = ZOOM0;
  function draw() {
    const W = cv.width, H = cv.height, f = 0.45 * Math.min(W, H) * zoom / m;
    const cyw = Math.cos(yaw), syw = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    // camera frame: x right, y down, z forward; rotate about the cloud centre
    function tf(x, y, z) {
      x -= cx; y -= cy; z -= cz;
      const x1 = cyw * x + syw * z, z1 = -syw * x + cyw * z;
      const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1;
      return [W / 2 + f * x1, H / 2 + f * y2, z2];
    }
    const items = [];
    for (let i = 0; i < n; i++) {
      const q = tf(P[3*i], P[3*i+1], P[3*i+2]); items.push([q[2], 0, i, q]);
    }
    for (let j = 0; j < nf; j++) {
      const a = tf(V[3*F[3*j]], V[3*F[3*j]+1], V[3*F[3*j]+2]);
      const b = tf(V[3*F[3*j+1]], V[3*F[3*j+1]+1], V[3*F[3*j+1]+2]);
      const c = tf(V[3*F[3*j+2]], V[3*F[3*j+2]+1], V[3*F[3*j+2]+2]);
      items.push([(a[2] + b[2] + c[2]) / 3 - 1, 1, j, [a, b, c]]);
    }
    items.sort((u, v) => v[0] - u[0]);  // far first
    g.fillStyle = '#ffffff'; g.fillRect(0, 0, W, H);
    const r = Math.max(1.5, 2 * zoom);
    for (const it of items) {
      if (it[1] === 0) {
        const i = it[2], q = it[3];
        g.fillStyle = 'rgb(' + C[3*i] + ',' + C[3*i+1] + ',' + C[3*i+2] + ')';
        g.fillRect(q[0] - r / 2, q[1] - r / 2, r, r);
      } else {
        const j = it[2], t = it[3];
        g.fillStyle = 'rgb(' + FC[3*j] + ',' + FC[3*j+1] + ',' + FC[3*j+2] + ')';
        g.strokeStyle = 'rgba(0,0,0,0.35)';
        g.beginPath(); g.moveTo(t[0][0], t[0][1]); g.lineTo(t[1][0], t[1][1]);
        g.lineTo(t[2][0], t[2][1]); g.closePath(); g.fill(); g.stroke();
      }
    }
  }
  let drag = null;
  cv.addEventListener('mousedown', e => { drag = [e.clientX, e.clientY]; });
  window.addEventListener('mouseup', () => { drag = null; });
  window.addEventListener('mousemove', e => {
    if (!drag) return;
    yaw += (e.clientX - drag[0]) * 0.01; pitch -= (e.clientY - drag[1]) * 0.01;
    pitch = Math.max(-1.5, Math.min(1.5, pitch)); drag = [e.clientX, e.clientY]; draw();
  });
  cv.addEventListener('wheel', e => { e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw(); },
                      {passive: false});
  cv.addEventListener('dblclick', () => { yaw = YAW0; pitch = PITCH0; zoom = ZOOM0; draw(); });
  draw();
  const px = g.getImageData(0, 0, cv.width, cv.height).data;
  let ink = 0;
  for (let k = 0; k < px.length; k += 4) if (px[k] < 250 || px[k+1] < 250 || px[k+2] < 250) ink++;
  document.body.dataset.viewer = 'ok ' + ink;
})();
"""

_CHECK_JS = r"""
window.addEventListener('load', function () {
  const imgs = Array.from(document.images);
  document.body.dataset.images = imgs.filter(i => i.complete && i.naturalWidth > 0).length + '/' + imgs.length;
  if (!document.getElementById('scene')) document.body.dataset.viewer = 'none';
});
"""

_CSS = """
body { font-family: system-ui, sans-serif; margin: 24px auto; max-width: 1200px; color: #222; }
figure { display: inline-block; margin: 8px; vertical-align: top; }
figure { max-width: 100%; }
figure img { min-width: 540px; max-width: 100%; border: 1px solid #ccc; }
figcaption { font-size: 13px; color: #555; max-width: 1100px; }
table { border-collapse: collapse; margin: 8px 0 16px; }
th, td { border: 1px solid #bbb; padding: 4px 10px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
canvas { border: 1px solid #ccc; cursor: grab; }
pre { background: #f5f5f5; padding: 8px; overflow-x: auto; font-size: 12px; }
"""


def html_table(header: Sequence[str], rows: Sequence[Sequence], digits: int = 1) -> str:
  """An HTML table; floats are formatted with ``digits`` decimals, None as '-'."""
  def cell(v):
    if v is None:
      return "-"
    if isinstance(v, float):
      return f"{v:.{digits}f}"
    return html.escape(str(v))

  head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
  body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
  return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def write_report(path: str | Path, title: str, figures: Sequence[tuple[str, np.ndarray]] = (),
                 tables: Sequence[tuple[str, Sequence[str], Sequence[Sequence]]] = (),
                 scene: dict | None = None, notes: Sequence[str] = (),
                 links: Sequence[tuple[str, str]] = (), details: str = "") -> Path:
  """Write the report (atomically) and return its path.

  Args:
    figures: (caption, uint8 image) pairs, embedded as PNG.
    tables: (title, header, rows) triples.
    scene: :func:`scene_payload` output for the interactive 3D view, or None.
    notes: paragraphs (plain text) shown under the title.
    links: (text, relative href) pairs, e.g. a GLB file beside the report.
    details: preformatted text (e.g. the resolved config) shown at the end.
  """
  parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
           f"<style>{_CSS}</style><script>{_CHECK_JS}</script></head><body>",
           f"<h1>{html.escape(title)}</h1>"]
  parts += [f"<p>{html.escape(n)}</p>" for n in notes]
  for t, header, rows in tables:
    parts.append(f"<h2>{html.escape(t)}</h2>" + html_table(header, rows))
  if figures:
    parts.append("<h2>Pictures</h2>")
    for caption, image in figures:
      parts.append(f"<figure><img src='{png_data_uri(image)}' alt='{html.escape(caption)}'>"
                   f"<figcaption>{html.escape(caption)}</figcaption></figure>")
  if scene is not None:
    parts.append("<h2>3D scene</h2><p>Depth point cloud and the predicted grippers (camera "
                 "frame). Drag to rotate, wheel to zoom, double-click to reset.</p>"
                 "<canvas id='scene' width='900' height='600'></canvas>"
                 "<script type='application/json' id='scene-data'>"
                 + json.dumps(scene, separators=(",", ":")) + "</script>"
                 f"<script>{_VIEWER_JS}</script>")
  if links:
    parts.append("<p>" + " &middot; ".join(
      f"<a href='{html.escape(href)}'>{html.escape(text)}</a>" for text, href in links) + "</p>")
  if details:
    parts.append(f"<h2>Details</h2><pre>{html.escape(details)}</pre>")
  parts.append("</body></html>\n")
  path = Path(path)
  atomic_write_bytes(path, "".join(parts).encode())
  return path


def find_browser() -> str | None:
  """A headless-capable Chromium on PATH (chromium, chromium-browser, google-chrome), or None."""
  for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
    p = shutil.which(name)
    if p:
      return p
  return None


def render_headless(path: str | Path, browser: str | None = None, timeout: float = 120,
                    screenshot: str | Path | None = None) -> dict:
  """Open the report in headless Chromium; return what its check scripts saw.

  Returns ``{"images": (loaded, total), "viewer": "ok <n>" | "none" | None, "dom": str}``.
  With ``screenshot``, also writes a PNG of the page there.
  """
  browser = browser or find_browser()
  if browser is None:
    raise FileNotFoundError("no chromium found: install it (scripts/install_browser.sh)")
  url = Path(path).resolve().as_uri()
  with tempfile.TemporaryDirectory() as profile:
    base = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
            "--no-first-run", "--disable-extensions", f"--user-data-dir={profile}",
            "--virtual-time-budget=10000"]
    proc = subprocess.run(base + ["--dump-dom", url], capture_output=True, text=True,
                          timeout=timeout)
    if screenshot is not None:
      subprocess.run(base + [f"--screenshot={Path(screenshot).resolve()}", "--window-size=1280,2400",
                             url], capture_output=True, timeout=timeout)
  dom = proc.stdout
  m = re.search(r'data-images="(\d+)/(\d+)"', dom)
  v = re.search(r'data-viewer="([^"]*)"', dom)
  return {"images": (int(m.group(1)), int(m.group(2))) if m else None,
          "viewer": v.group(1) if v else None, "dom": dom, "stderr": proc.stderr[-2000:]}
