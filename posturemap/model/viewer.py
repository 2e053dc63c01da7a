"""Meshcat display of standing postures: a thin adapter over Pinocchio's MeshcatVisualizer.

:class:`PostureViewer` shows postures (NLP coordinates ``z``) of a
:class:`~posturemap.model.StandingModel` in a live meshcat viewer, with a floor
grid, the two sole outlines and a centre-of-mass marker (a sphere and its
vertical to the floor).  :func:`animation_html` packs a sequence of postures
into one self-contained HTML page (meshcat's static HTML with an embedded
animation) that any browser opens without a server.

A viewer starts meshcat's server as a subprocess listening on loopback only (``host``, default
``127.0.0.1``: :mod:`posturemap.model.meshcat_server`; meshcat's own server would serve its page on every
interface) and kills it on :meth:`PostureViewer.close` (or leaving a ``with`` block).
"""

from __future__ import annotations

import base64
import contextlib
import html as _html
import io
import json
import os
import re
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import umsgpack

with warnings.catch_warnings():     # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

from ..infra.artifacts import apply_umask_path
from .meshcat_server import LOOPBACK
from .standing import StandingModel

FLOOR_NODE = "floor"
_EYE = np.eye(4)


def visual_model(model: StandingModel, package_dirs=None) -> pin.GeometryModel:
    """Visual GeometryModel of ``model``; meshes are looked up in ``package_dirs``, by default in
    the folders above the URDF file the model was loaded from (this resolves example-robot-data's
    ``package://example-robot-data/...`` URIs)."""
    if package_dirs is None:
        source = Path(model.source) if model.source else None
        package_dirs = [str(p) for p in source.resolve().parents] if source and source.is_file() else []
    return pin.buildGeomFromUrdfString(model.model, model.urdf_text, pin.GeometryType.VISUAL,
                                       package_dirs=[str(p) for p in package_dirs])


def _lines(points, color) -> mg.LineSegments:
    return mg.LineSegments(mg.PointsGeometry(np.asarray(points, dtype=np.float32).T), mg.LineBasicMaterial(color=color))


def start_meshcat_server(host: str = LOOPBACK):
    """meshcat's server in a subprocess listening on ``host`` only; returns (process, zmq_url, web_url)."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])          # the folder holding the posturemap package
    env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    # stdin: a pipe only this process holds; the server exits when it closes, however this process ends
    proc = subprocess.Popen([sys.executable, "-u", "-m", "posturemap.model.meshcat_server", "--host", str(host),
                             "--exit-with-stdin"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, start_new_session=True)
    urls = {}
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8").strip()
        if not line and proc.poll() is not None:
            err = proc.stderr.read().decode("utf-8", "replace").strip().splitlines()
            proc.wait()
            raise RuntimeError(f"the meshcat server could not start on {host!r} (exit code {proc.returncode}): "
                               + (err[-1] if err else "no message"))
        for key in ("zmq_url", "web_url"):
            if line.startswith(key + "="):
                urls[key] = line.split("=", 1)[1]
    return proc, urls["zmq_url"], urls["web_url"]


def _shutdown(viewer: meshcat.Visualizer) -> None:
    """Close the client socket and kill the server subprocess that ``viewer`` started."""
    window = viewer.window
    with contextlib.suppress(Exception):
        window.zmq_socket.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is not None:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
        window.server_proc = None


class PostureViewer:
    """Live meshcat display of a standing model.

    ``viewer``: an existing ``meshcat.Visualizer`` (left running on :meth:`close`); if None a
    local server is started listening on ``host`` (default loopback) and killed on :meth:`close`.
    """

    def __init__(self, model: StandingModel, viewer: meshcat.Visualizer | None = None, open_browser: bool = False,
                 *, package_dirs=None, show_com: bool = True, show_soles: bool = True, floor_half_size: float = 1.0,
                 host: str = LOOPBACK):
        self.model = model
        self.visual_model = visual_model(model, package_dirs)
        self.root = model.name
        self.show_com = show_com
        self._owns_server = viewer is None
        if viewer is None:
            proc, zmq_url, _ = start_meshcat_server(host)
            try:
                with contextlib.redirect_stdout(io.StringIO()):   # meshcat prints its URL; see url()
                    viewer = meshcat.Visualizer(zmq_url=zmq_url)
            except BaseException:
                proc.kill()
                proc.wait()
                raise
            viewer.window.server_proc = proc                     # ours: killed by close()
        self.viewer = viewer
        try:
            self.viz = MeshcatVisualizer(model.model, None, self.visual_model)
            self.viz.initViewer(viewer=viewer, open=False)
            self.viz.loadViewerModel(rootNodeName=self.root)
            self._draw_scene(show_soles, floor_half_size)
            if open_browser:
                viewer.open()
        except BaseException:
            self.close()
            raise

    # --- scene ------------------------------------------------------------------------------
    def _draw_scene(self, show_soles: bool, h: float) -> None:
        v = self.viewer
        v["/Grid"].set_property("visible", False)          # replaced by our own floor grid, in metres
        v[f"{FLOOR_NODE}/plane"].set_object(mg.Box([2 * h, 2 * h, 0.002]),
                                            mg.MeshLambertMaterial(color=0xdddddd, opacity=0.6, transparent=True))
        v[f"{FLOOR_NODE}/plane"].set_transform(pin.SE3(np.eye(3), np.array([0, 0, -0.002])).homogeneous)
        ticks = np.linspace(-h, h, int(round(2 * h / 0.1)) + 1)      # 10-cm grid
        grid = [p for t in ticks for p in ([t, -h, 0], [t, h, 0], [-h, t, 0], [h, t, 0])]
        v[f"{FLOOR_NODE}/grid"].set_object(_lines(grid, 0x888888))
        if show_soles:
            seg = [np.r_[c, 0.001] for poly in self.model.sole_polygons()
                   for a, b in zip(poly, np.roll(poly, -1, axis=0)) for c in (a, b)]
            v[f"{self.root}/soles"].set_object(_lines(seg, 0x1060d0))
        v["/Cameras/default/rotated/<object>"].set_property("position", [2.4, 1.1, -1.8])   # 3/4 view, front-left
        if self.show_com:
            v[f"{self.root}/com/marker"].set_object(mg.Sphere(0.02), mg.MeshLambertMaterial(color=0xd02020))
            v[f"{self.root}/com/line"].set_object(mg.Line(mg.PointsGeometry(np.array([[0, 0, 0], [0, 0, 1.0]],
                                                  dtype=np.float32).T), mg.LineBasicMaterial(color=0xd02020)))

    def _com(self, z, com) -> np.ndarray:
        c = self.model.com(z) if com is None else np.asarray(com, dtype=float).ravel()
        return np.r_[c, self.model.com(z)[2]] if c.size == 2 else c

    def _com_poses(self, com):
        """(marker transform, line transform, line scale) for a CoM at ``com``."""
        marker, line = _EYE.copy(), _EYE.copy()
        marker[:3, 3] = com
        line[:2, 3] = com[:2]
        return marker, line, [1.0, 1.0, max(float(com[2]), 1e-6)]

    # --- display ----------------------------------------------------------------------------
    def display(self, z, com=None) -> None:
        """Show posture ``z``; the CoM marker goes to ``com`` (3-D, or floor x, y at the model's
        CoM height), by default to the model's CoM."""
        self.viz.display(self.model.q_from_z(z))
        if self.show_com:
            marker, line, scale = self._com_poses(self._com(z, com))
            self.viewer[f"{self.root}/com/marker"].set_transform(marker)
            line[:3, :3] = np.diag(scale)
            self.viewer[f"{self.root}/com/line"].set_transform(line)

    def animation(self, postures, fps: float = 4) -> Animation:
        """meshcat Animation with posture ``i`` at time ``i / fps``."""
        anim = Animation(default_framerate=fps)
        m, gm = self.model.model, self.visual_model
        data, gdata = m.createData(), gm.createData()
        for i, z in enumerate(postures):
            frame = anim.at_frame(self.viewer, i)
            pin.forwardKinematics(m, data, self.model.q_from_z(z))
            pin.updateGeometryPlacements(m, data, gm, gdata)
            for gid, g in enumerate(gm.geometryObjects):
                node = frame[self.viz.getViewerNodeName(g, pin.GeometryType.VISUAL)]
                node.set_transform(gdata.oMg[gid].homogeneous)
                if not np.allclose(g.meshScale, 1.0):
                    node.set_property("scale", "vector3", [float(s) for s in g.meshScale])
            if self.show_com:
                marker, line, scale = self._com_poses(self._com(z, None))
                frame[f"{self.root}/com/marker"].set_transform(marker)
                frame[f"{self.root}/com/line"].set_transform(line)
                frame[f"{self.root}/com/line"].set_property("scale", "vector3", scale)
        return anim

    def url(self) -> str:
        return self.viewer.url()

    def close(self) -> None:
        """Kill the meshcat server if this viewer started it (idempotent)."""
        if self._owns_server and getattr(self, "viewer", None) is not None:
            _shutdown(self.viewer)
            self._owns_server = False

    def __enter__(self) -> PostureViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- static HTML -----------------------------------------------------------------------------

_LABEL_SNIPPET = """<div id="posturemap-label" style="position:fixed;left:12px;top:10px;font:15px sans-serif;
background:rgba(255,255,255,.8);padding:3px 8px;border-radius:4px"></div>
<script type="application/json" id="posturemap-meta">{meta}</script>
<script>(function(){{var m=JSON.parse(document.getElementById("posturemap-meta").textContent),
el=document.getElementById("posturemap-label");setInterval(function(){{var t=(window.viewer&&viewer.animator)?
viewer.animator.time:0,i=Math.max(0,Math.min(m.labels.length-1,Math.round(t*m.fps)));el.textContent=m.labels[i];}},100);}})();
</script>
"""


def animation_html(model: StandingModel, postures, *, fps: float = 4, labels=None, repetitions: int = 1,
                   **viewer_options) -> str:
    """Self-contained HTML page animating ``postures`` (sequence of z) at ``fps`` postures a second.

    A temporary local meshcat server builds the scene and is killed before returning.
    ``labels`` (one per posture) are shown in a corner as the animation plays.
    ``viewer_options`` go to :class:`PostureViewer` (``package_dirs``, ``show_com``, ...).
    """
    postures = [np.asarray(z, dtype=float) for z in postures]
    if not postures:
        raise ValueError("animation_html needs at least one posture")
    labels = [f"posture {i}" for i in range(len(postures))] if labels is None else [str(s) for s in labels]
    if len(labels) != len(postures):
        raise ValueError(f"{len(labels)} labels for {len(postures)} postures")
    with PostureViewer(model, **viewer_options) as pv:
        pv.display(postures[0])
        pv.viewer.set_animation(pv.animation(postures, fps), play=True, repetitions=repetitions)
        page = pv.viewer.static_html()
    meta = json.dumps({"model": model.name, "model_hash": model.model_hash, "fps": fps, "labels": labels})
    snippet = _LABEL_SNIPPET.format(meta=meta.replace("</", "<\\/"))
    page = page.replace("<title>MeshCat</title>", f"<title>{_html.escape(model.name)} postures</title>", 1)
    return page.replace("</body>", snippet + "</body>", 1)


def write_static_html(path, model: StandingModel, postures, **options) -> Path:
    """Write :func:`animation_html` to ``path`` atomically (temp file in the same folder + os.replace)."""
    path = Path(path)
    page = animation_html(model, postures, **options)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(page)
            f.flush()
            os.fsync(f.fileno())
        apply_umask_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def scene_commands(page: str) -> list[dict]:
    """Decode the meshcat commands embedded in a static HTML page (for checks and tests)."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)', page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
