"""Playback of a run: frames, arrows, the animation page, and the page in headless Chromium at two times."""

import io

import matplotlib.image as mpimg
import numpy as np
import pytest

from posturemap.model import playback as P
from posturemap.model.standing import human_model
from posturemap.model.viewer import scene_commands
from posturemap.posture.solver import neutral_posture

from .headless_chromium import Browser, find_chromium, load_and_shoot

SHOULDERS = np.array([[0.0, -0.2, 1.4], [0.0, 0.2, 1.4]])


@pytest.fixture(scope="module")
def human():
    return human_model()


@pytest.fixture(scope="module")
def frames(human):
    """A 3-s run: the neutral posture bending into a crouch (hips, knees, ankles) with growing shoulder forces."""
    z0 = neutral_posture(human).z
    bend = np.zeros_like(z0)
    for j, name in enumerate(human.joint_names):
        if name.startswith(("hip_flexion", "knee_flexion")):
            bend[6 + j] = 0.9
        elif name.startswith("ankle_dorsiflexion"):
            bend[6 + j] = 0.4
    t = np.linspace(0.0, 3.0, 7)
    s = t / 3.0
    z = z0 + s[:, None] * bend
    com = np.array([human.com(zi) for zi in z])
    forces = np.zeros((len(t), 2, 3))
    forces[:, :, 2] = 100 + 200 * s[:, None]                       # N, upward on the body
    names = ("vaslat_r", "vaslat_l")
    return P.RunFrames(title="test run", t=t, z=z, com=com, com_command=com[:, :2] + [0.01, 0.0],
                       shoulder_positions=np.repeat(SHOULDERS[None], len(t), axis=0), shoulder_forces=forces,
                       activations=np.c_[s, 1 - s], muscle_names=names, effort=forces[:, :, 2].sum(axis=1))


def test_resample_interpolates_between_samples(frames):
    r = frames.resample(4.0)
    np.testing.assert_allclose(r.t, np.arange(13) / 4.0)
    np.testing.assert_allclose(r.activations[:, 0], r.t / 3.0, atol=1e-12)    # linear in, linear out
    np.testing.assert_allclose(r.shoulder_forces[5, 1, 2], 100 + 200 * 1.25 / 3.0)
    assert r.labels()[2] == "test run: t = 0.5 s, UL effort 267 N"
    with pytest.raises(P.PlaybackError, match="fps"):
        frames.resample(0.0)


def test_mismatched_series_are_refused_naming_them(frames):
    with pytest.raises(P.PlaybackError, match="shoulder_forces has shape"):
        P.RunFrames(title="x", t=frames.t, z=frames.z, com=frames.com, shoulder_positions=frames.shoulder_positions,
                    shoulder_forces=frames.shoulder_forces[:-1])
    with pytest.raises(P.PlaybackError, match="increasing"):
        P.RunFrames(title="x", t=frames.t[::-1], z=frames.z, com=frames.com)
    with pytest.raises(P.PlaybackError, match="activations"):
        P.RunFrames(title="x", t=frames.t, z=frames.z, com=frames.com, activations=frames.activations,
                    muscle_names=("one",))


@pytest.mark.parametrize("force", [[0, 0, 300.0], [40.0, -30.0, 0.0], [0, -120.0, 0], [0, 0, -50.0]])
def test_arrow_starts_at_the_shoulder_and_points_along_the_force(force):
    T, s = P.arrow_pose([0.1, 0.2, 1.3], force, 0.002)
    tip = T[:3, 3] + T[:3, :3] @ [0, s[1], 0]
    np.testing.assert_allclose(tip, np.array([0.1, 0.2, 1.3]) + 0.002 * np.array(force), atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    T0, s0 = P.arrow_pose([0, 0, 1], [0, 0, 0])
    assert 0 < s0[1] < 1e-5 and np.allclose(T0[:3, :3], np.eye(3))


@pytest.fixture(scope="module")
def page(human, frames, tmp_path_factory):
    path = tmp_path_factory.mktemp("playback") / "run.html"
    P.write_run_html(path, human, frames, fps=2.0)
    return path


def test_page_holds_the_paths_arrows_bars_and_a_timed_animation(page, frames):
    text = page.read_text()
    cmds = scene_commands(text)
    objects = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    root = "/meshcat/audu2014/run"
    com_line = objects[f"{root}/com_path"]["object"]["geometries"][0]["data"]["attributes"]["position"]
    xyz = np.frombuffer(com_line["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(xyz[:, :2], frames.resample(2.0).com[:, :2], atol=1e-6)   # 7 samples at 2 fps
    assert np.all(xyz[:, 2] > 0) and np.all(xyz[:, 2] < 0.01)                          # on the floor
    assert f"{root}/command_path" in objects and f"{root}/activations/01/bar" in objects
    anim = [c for c in cmds if c["type"] == "set_animation"][0]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    scale = {tr["name"]: tr for tr in clips[f"{root}/force_right"]["tracks"]}[".scale"]
    lengths = np.asarray(scale["keys"][-1]["value"])
    assert scale["keys"][-1]["time"] == pytest.approx(6)                     # frame 6 (of fps 2): t = 3 s
    assert lengths[1] == pytest.approx(P.FORCE_SCALE * 300.0)               # 300 N at the end
    bar = {tr["name"]: tr for tr in clips[f"{root}/activations/00"]["tracks"]}[".scale"]
    assert bar["keys"][-1]["value"][2] == pytest.approx(P.BAR_HEIGHT * 1.0)
    assert "test run: t = 3.0 s, UL effort 600 N" in text                   # the corner label's last line


def _body(png: bytes) -> np.ndarray:
    img = mpimg.imread(io.BytesIO(png), format="png")
    h, w = img.shape[:2]
    return img[int(0.05 * h):int(0.95 * h), int(0.35 * w):int(0.75 * w), :3]   # the body, not the overlays


@pytest.mark.slow          # ~25 s on the shared machine: Chromium's software WebGL compiles meshcat's shaders
def test_headless_chromium_shows_two_postures_without_console_errors(page, tmp_path):
    exe = find_chromium()
    if exe is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium): the page cannot be loaded headless")
    shots = {}
    with Browser(exe) as browser:
        for t in (0.0, 3.0):
            png, errors, label = load_and_shoot(browser, f"{page.as_uri()}#t={t}")
            assert errors == [], errors
            assert label.startswith(f"test run: t = {t:.1f} s")
            shots[t] = png
            (tmp_path / f"run_t{t:.0f}.png").write_bytes(png)
    a, b = _body(shots[0.0]), _body(shots[3.0])
    assert a.std() > 0.02 and b.std() > 0.02                   # a scene was drawn, not a blank canvas
    changed = np.mean(np.abs(a - b).max(axis=-1) > 0.1)
    assert changed > 0.01, f"only {changed:.2%} of the body region changed between t = 0 and 3 s"
