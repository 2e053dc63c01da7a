"""Playback of a run (a simulated posture shift, a seed-000 trial, a trajectory-optimisation solution) in meshcat.

:class:`RunFrames` holds what is played, as plain arrays (this module is of the model layer: the loaders
that read simulation results and trajectory-optimisation solutions live in
:mod:`posturemap.pipeline.playback_files`).  :class:`RunScene` adds to a
:class:`~posturemap.model.viewer.PostureViewer` scene

* the CoM's path on the floor (red) and its commanded path (blue), with a blue disc at the commanded CoM of
  the current time (the viewer's red sphere and vertical mark the actual CoM),
* the shoulder forces on the body as arrows from the shoulders (green; :data:`FORCE_SCALE` m per N),
* the muscle activations as a bar panel beside the body (bar height ``BAR_HEIGHT`` x activation; right
  side orange, left side purple),

and builds a meshcat :class:`~meshcat.animation.Animation` whose time is the run's time (meshcat's
"Animations" panel: play, pause and the time slider).  :func:`run_animation_html` writes the same animation
as a self-contained page (``meshcat.Visualizer.static_html``) with a corner label (time, UL effort) and a
side plot of the activations as bars; ``page.html#t=SECONDS`` opens it paused at that time (the seek is
repeated for a second: the page's scene commands arrive asynchronously, and a posture set after the seek would
otherwise win); ``window.posturemapReady`` turns true once the page shows its time.
"""

from __future__ import annotations

import dataclasses
import html as _html
import json
import warnings

import numpy as np

from ..infra.artifacts import atomic_write_text
from ..infra.errors import PosturemapError
from .standing import StandingModel
from .viewer import PostureViewer

with warnings.catch_warnings():     # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as mg

FORCE_SCALE = 0.002          # m of arrow per N of shoulder force (300 N: a 60-cm arrow); display choice
BAR_HEIGHT = 0.5             # m of bar at activation 1; display choice
_FLOOR_Z = 0.003             # m: the paths are drawn just above the floor plane
NODE = "run"                 # meshcat node of everything this module draws


class PlaybackError(PosturemapError, ValueError):
    """A run cannot be played (arrays of mismatched lengths, a posture of the wrong size, ...)."""


@dataclasses.dataclass(frozen=True)
class RunFrames:
    """One run's samples, in SI units; optional series are None when the run has none.

    ``t`` (n,) s, increasing; ``z`` (n, nz) NLP coordinates of the model played; ``com`` (n, 3) m, ground frame;
    ``com_command`` (n, 2) m; ``shoulder_positions`` and ``shoulder_forces`` (n, 2, 3) m and N on the body,
    ground frame, (right, left); ``activations`` (n, nm) in [0, 1] of ``muscle_names``; ``effort`` (n,) N.
    """
    title: str
    t: np.ndarray
    z: np.ndarray
    com: np.ndarray
    com_command: np.ndarray | None = None
    shoulder_positions: np.ndarray | None = None
    shoulder_forces: np.ndarray | None = None
    activations: np.ndarray | None = None
    muscle_names: tuple = ()
    effort: np.ndarray | None = None

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise PlaybackError(f"run {self.title!r}: times must be a finite increasing 1-D array")
        n = t.size
        shapes = {"z": (n, None), "com": (n, 3), "com_command": (n, 2), "shoulder_positions": (n, 2, 3),
                  "shoulder_forces": (n, 2, 3), "activations": (n, len(self.muscle_names)), "effort": (n,)}
        object.__setattr__(self, "t", t)
        for name, shape in shapes.items():
            a = getattr(self, name)
            if a is None:
                if name in ("z", "com"):
                    raise PlaybackError(f"run {self.title!r} has no {name}")
                continue
            a = np.asarray(a, dtype=float)
            if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
                raise PlaybackError(f"run {self.title!r}: {name} has shape {a.shape}, expected "
                                    f"{tuple('nz' if s is None else s for s in shape)}")
            object.__setattr__(self, name, a)
        if (self.shoulder_forces is None) != (self.shoulder_positions is None):
            raise PlaybackError(f"run {self.title!r}: shoulder forces need the shoulder positions (and back)")
        object.__setattr__(self, "muscle_names", tuple(self.muscle_names))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def resample(self, fps: float) -> RunFrames:
        """The run at ``fps`` samples a second from its first time (linear interpolation between samples:
        a trajectory-optimisation solution is sampled at its mesh nodes only)."""
        if not (np.isfinite(fps) and fps > 0):
            raise PlaybackError(f"fps must be > 0, got {fps}")
        t = self.t[0] + np.arange(int(np.floor(self.duration * fps + 1e-9)) + 1) / fps

        def interp(a):
            if a is None:
                return None
            flat = a.reshape(len(self.t), -1)
            out = np.stack([np.interp(t, self.t, flat[:, j]) for j in range(flat.shape[1])], axis=-1)
            return out.reshape((len(t),) + a.shape[1:])
        return dataclasses.replace(self, t=t, **{k: interp(getattr(self, k)) for k in (
            "z", "com", "com_command", "shoulder_positions", "shoulder_forces", "activations", "effort")})

    def labels(self) -> list[str]:
        """One line per sample: the title, the time and, when known, the UL effort."""
        eff = [""] * len(self.t) if self.effort is None else [f", UL effort {e:.0f} N" for e in self.effort]
        return [f"{self.title}: t = {t:.1f} s{e}" for t, e in zip(self.t, eff)]


def _rotation_y_to(d) -> np.ndarray:
    """Rotation taking the unit y axis to the unit vector ``d`` (meshcat's cylinders lie along y)."""
    y = np.array([0.0, 1.0, 0.0])
    v, c = np.cross(y, d), float(np.dot(y, d))
    if c < -1 + 1e-9:                                  # opposite: half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def arrow_pose(origin, force, scale: float = FORCE_SCALE) -> tuple[np.ndarray, list]:
    """(transform, scale) of a unit arrow along y placed at ``origin`` and pointing along ``force`` (N), of
    length ``scale`` |force| m; a zero force gives a 1-um arrow (a zero scale would be a singular matrix)."""
    f = np.asarray(force, dtype=float)
    n = float(np.linalg.norm(f))
    T = np.eye(4)
    T[:3, :3] = _rotation_y_to(f / n) if n > 0 else np.eye(3)
    T[:3, 3] = origin
    return T, [1.0, max(scale * n, 1e-6), 1.0]


class RunScene:
    """The run's paths, arrows and activation bars in ``viewer``'s scene (see the module docstring)."""

    def __init__(self, viewer: PostureViewer, frames: RunFrames, force_scale: float = FORCE_SCALE):
        if frames.z.shape[1] != viewer.model.kin.nz:
            raise PlaybackError(f"run {frames.title!r} has postures of {frames.z.shape[1]} coordinates, the model "
                                f"{viewer.model.name} has {viewer.model.kin.nz}")
        self.pv, self.frames, self.force_scale = viewer, frames, force_scale
        self.root = f"{viewer.root}/{NODE}"
        self._draw()

    def _draw(self) -> None:
        v, f = self.pv.viewer, self.frames
        v[self.root].delete()
        v[f"{self.root}/com_path"].set_object(mg.Line(mg.PointsGeometry(
            np.c_[f.com[:, :2], np.full(len(f.t), _FLOOR_Z)].astype(np.float32).T),
            mg.LineBasicMaterial(color=0xd02020, linewidth=2)))
        if f.com_command is not None:
            v[f"{self.root}/command_path"].set_object(mg.Line(mg.PointsGeometry(
                np.c_[f.com_command, np.full(len(f.t), 2 * _FLOOR_Z)].astype(np.float32).T),
                mg.LineBasicMaterial(color=0x1060d0, linewidth=2)))
            v[f"{self.root}/command/disc"].set_object(mg.Cylinder(0.004, 0.025),
                                                      mg.MeshLambertMaterial(color=0x1060d0))
            v[f"{self.root}/command/disc"].set_transform(_disc_upright())
        if f.shoulder_forces is not None:
            for side in ("right", "left"):
                shaft, head = mg.Cylinder(1.0, 0.008), mg.Cylinder(0.05, radiusTop=0.0, radiusBottom=0.022)
                green = mg.MeshLambertMaterial(color=0x20a040)
                v[f"{self.root}/force_{side}/shaft"].set_object(shaft, green)
                v[f"{self.root}/force_{side}/shaft"].set_transform(_translation([0, 0.5, 0]))
                v[f"{self.root}/force_{side}_head"].set_object(head, green)
        if f.activations is not None:
            for j, name in enumerate(f.muscle_names):
                node = f"{self.root}/activations/{j:02d}"
                color = 0x8040c0 if name.endswith("_l") else 0xe08020
                v[f"{node}/bar"].set_object(mg.Box([0.03, 0.03, 1.0]), mg.MeshLambertMaterial(color=color))
                v[f"{node}/bar"].set_transform(_translation([0, 0, 0.5]))
                v[node].set_transform(_translation(self._bar_base(j)))
            v[f"{self.root}/activations/frame"].set_object(_outline_box(self._bar_base(0), self._bar_base(
                len(f.muscle_names) - 1)))

    def _bar_base(self, j: int) -> np.ndarray:
        """Floor position of muscle ``j``'s bar: a row to the body's right, 5 cm apart (display choice)."""
        return np.array([-0.8 + 0.05 * j, -0.75, 0.0])

    # --- per-sample poses -----------------------------------------------------------------------
    def _poses(self, i: int):
        """(node, transform, scale) of every moving part of this scene at sample ``i``."""
        f, out = self.frames, []
        if f.com_command is not None:
            out.append(("command", _translation([*f.com_command[i], 2 * _FLOOR_Z]), None))
        if f.shoulder_forces is not None:
            for k, side in enumerate(("right", "left")):
                T, s = arrow_pose(f.shoulder_positions[i, k], f.shoulder_forces[i, k], self.force_scale)
                out.append((f"force_{side}", T, s))
                tip = T.copy()
                tip[:3, 3] = T[:3, 3] + T[:3, :3] @ np.array([0, s[1], 0])
                out.append((f"force_{side}_head", tip @ _translation([0, 0.025, 0]), None))
        if f.activations is not None:
            for j in range(len(f.muscle_names)):
                a = float(np.clip(f.activations[i, j], 0.0, 1.0))
                out.append((f"activations/{j:02d}", _translation(self._bar_base(j)), [1.0, 1.0, max(BAR_HEIGHT * a,
                                                                                                    1e-4)]))
        return out

    def display(self, i: int) -> None:
        """Show sample ``i`` (posture, CoM marker, arrows, bars)."""
        self.pv.display(self.frames.z[i], self.frames.com[i])
        for node, T, s in self._poses(i):
            if s is not None:
                T = T @ np.diag([*s, 1.0])
            self.pv.viewer[f"{self.root}/{node}"].set_transform(T)

    def animation(self, fps: float):
        """meshcat Animation of the frames (taken as sampled at ``fps``: see :meth:`RunFrames.resample`)."""
        anim = self.pv.animation(self.frames.z, fps)
        for i in range(len(self.frames.t)):
            frame = anim.at_frame(self.pv.viewer, i)
            for node, T, s in self._poses(i):
                frame[f"{self.root}/{node}"].set_transform(T)
                if s is not None:
                    frame[f"{self.root}/{node}"].set_property("scale", "vector3", s)
        return anim

    def play(self, fps: float = 10.0, repetitions: int = 1) -> None:
        """Load the animation of the frames resampled at ``fps`` into the viewer (the time slider)."""
        self.display(0)
        self.pv.viewer.set_animation(self.animation(fps), play=True, repetitions=repetitions)


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _disc_upright() -> np.ndarray:
    """A meshcat cylinder (axis y) turned to stand on its axis z: a disc on the floor."""
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    return T


def _outline_box(first, last) -> mg.LineSegments:
    """The bar panel's frame: the floor line under the bars and the line at activation 1."""
    a, b = np.asarray(first) - [0.03, 0, 0], np.asarray(last) + [0.03, 0, 0]
    top = [0, 0, BAR_HEIGHT]
    pts = np.array([a, b, a + top, b + top], dtype=np.float32)
    return mg.LineSegments(mg.PointsGeometry(pts.T), mg.LineBasicMaterial(color=0x666666))


# --- static page ---------------------------------------------------------------------------------------

_OVERLAY = """<div id="posturemap-label" style="position:fixed;left:12px;top:10px;font:15px sans-serif;
background:rgba(255,255,255,.85);padding:3px 8px;border-radius:4px"></div>
<div id="posturemap-bars" style="position:fixed;left:12px;bottom:10px;font:11px sans-serif;
background:rgba(255,255,255,.85);padding:4px 8px;border-radius:4px;max-height:70vh;overflow:auto"></div>
<script type="application/json" id="posturemap-meta">{meta}</script>
<script>(function(){{
var m=JSON.parse(document.getElementById("posturemap-meta").textContent),
lab=document.getElementById("posturemap-label"),bars=document.getElementById("posturemap-bars"),rows=[];
if(m.muscles.length){{var h="<b>activation</b><table>";m.muscles.forEach(function(n,j){{h+='<tr><td>'+n+
'</td><td><div style="width:120px;background:#eee"><div id="pm-bar-'+j+'" style="height:8px;width:0;background:'+
(/_l$/.test(n)?'#8040c0':'#e08020')+'"></div></div></td></tr>';}});bars.innerHTML=h+"</table>";
m.muscles.forEach(function(n,j){{rows.push(document.getElementById("pm-bar-"+j));}});}}else{{bars.style.display="none";}}
function show(){{var a=(window.viewer&&viewer.animator)?viewer.animator:null,t=a?a.time:0,
i=Math.max(0,Math.min(m.labels.length-1,Math.round(t*m.fps)));lab.textContent=m.labels[i];
rows.forEach(function(r,j){{r.style.width=(120*m.activations[i][j]).toFixed(1)+"px";}});}}
setInterval(show,100);
var hash=/[#&]t=([0-9.]+)/.exec(location.hash);
var held=0;
(function seek(){{var a=(window.viewer&&viewer.animator)?viewer.animator:null;
if(!a||!a.actions.length){{return setTimeout(seek,50);}}
if(hash){{var t=parseFloat(hash[1]);a.pause();a.seek(t);a.display_progress(t);
if(++held<10){{return setTimeout(seek,100);}}}}
show();window.posturemapReady=true;}})();
}})();</script>
"""


def run_animation_html(model: StandingModel, frames: RunFrames, *, fps: float = 10.0, repetitions: int = 1,
                       force_scale: float = FORCE_SCALE, **viewer_options) -> str:
    """Self-contained page playing ``frames`` resampled at ``fps`` (animation time = the run's time from its
    start).  A temporary loopback meshcat server builds the scene and is killed before returning;
    ``viewer_options`` go to :class:`~posturemap.model.viewer.PostureViewer`."""
    frames = frames.resample(fps)
    with PostureViewer(model, **viewer_options) as pv:
        RunScene(pv, frames, force_scale).play(fps, repetitions)
        page = pv.viewer.static_html()
    acts = np.zeros((len(frames.t), 0)) if frames.activations is None else np.clip(frames.activations, 0, 1)
    meta = json.dumps({"model": model.name, "model_hash": model.model_hash, "fps": fps, "title": frames.title,
                       "labels": frames.labels(), "muscles": list(frames.muscle_names),
                       "activations": np.round(acts, 3).tolist()})
    page = page.replace("<title>MeshCat</title>", f"<title>{_html.escape(frames.title)}</title>", 1)
    return page.replace("</body>", _OVERLAY.format(meta=meta.replace("</", "<\\/")) + "</body>", 1)


def write_run_html(path, model: StandingModel, frames: RunFrames, **options):
    """Write :func:`run_animation_html` to ``path`` atomically; returns the path."""
    return atomic_write_text(path, run_animation_html(model, frames, **options))


__all__ = ["BAR_HEIGHT", "FORCE_SCALE", "PlaybackError", "RunFrames", "RunScene", "arrow_pose",
           "run_animation_html", "write_run_html"]
