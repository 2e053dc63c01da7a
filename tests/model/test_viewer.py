"""Meshcat display adapter: static animation HTML and a live headless viewer, no processes left behind."""

import contextlib
import io
import os
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

with warnings.catch_warnings():     # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.visualizer

from posturemap.model import viewer as V
from posturemap.model.standing import human_model, load_robot
from posturemap.posture.solver import neutral_posture

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def human():
    return human_model()


@pytest.fixture(scope="module")
def postures(human):
    z0 = neutral_posture(human).z
    rng = np.random.default_rng(0)
    z1, z2 = z0.copy(), z0.copy()
    z1[6:] += rng.uniform(-0.15, 0.15, z0.size - 6)     # the viewer needs no closed-chain posture
    z2[6:] += rng.uniform(-0.15, 0.15, z0.size - 6)
    return [z0, z1, z2]


@pytest.fixture
def server_procs(monkeypatch):
    """Every meshcat server started during the test; asserts afterwards that all of them are dead."""
    procs = []

    def recorder(original):
        def recording(*args, **kwargs):
            out = original(*args, **kwargs)
            procs.append(out[0])
            return out
        return recording

    monkeypatch.setattr(meshcat.visualizer, "start_zmq_server_as_subprocess",
                        recorder(meshcat.visualizer.start_zmq_server_as_subprocess))
    monkeypatch.setattr(V, "start_meshcat_server", recorder(V.start_meshcat_server))   # the viewer's own
    yield procs
    alive = [p.pid for p in procs if p.poll() is None]
    for p in procs:                     # never leave one behind, even when the check fails
        if p.poll() is None:
            p.kill()
            p.wait()
    assert not alive, f"meshcat servers left running: {alive}"


def _placements(model, z):
    gm = V.visual_model(model)
    data, gdata = model.model.createData(), gm.createData()
    pin.forwardKinematics(model.model, data, model.q_from_z(z))
    pin.updateGeometryPlacements(model.model, data, gm, gdata)
    return {g.name: gdata.oMg[i].homogeneous for i, g in enumerate(gm.geometryObjects)}


def test_static_html_animation(human, postures, tmp_path, server_procs):
    out = V.write_static_html(tmp_path / "postures.html", human, postures, fps=4,
                              labels=["neutral", "perturbed 1", "perturbed 2"])
    assert out.is_file() and out.stat().st_size > 100_000
    assert [p.name for p in tmp_path.iterdir()] == ["postures.html"]      # no temp file left
    page = out.read_text()
    assert "perturbed 2" in page and human.model_hash in page
    cmds = V.scene_commands(page)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    root = f"/meshcat/{human.name}"
    for name in ("femur_r_0", "tibia_l_0", "torso_0", "pelvis_0", "foot_r_0"):
        assert f"{root}/visuals/{name}" in objects
    for extra in ("soles", "com/marker", "com/line"):
        assert f"{root}/{extra}" in objects
    assert {"/meshcat/floor/plane", "/meshcat/floor/grid"} <= objects

    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert {f"{root}/visuals/{g}" for g in _placements(human, postures[0])} <= set(clips)
    femur = {t["name"]: t["keys"] for t in clips[f"{root}/visuals/femur_r_0"]["tracks"]}
    assert clips[f"{root}/visuals/femur_r_0"]["fps"] == 4
    assert [k["time"] for k in femur[".position"]] == [0, 1, 2]
    for i, z in enumerate(postures):     # keyframe i is posture i
        T = _placements(human, z)["femur_r_0"]
        np.testing.assert_allclose(femur[".position"][i]["value"], T[:3, 3], atol=1e-9)
        x, y, zq, w = femur[".quaternion"][i]["value"]
        np.testing.assert_allclose(pin.Quaternion(w, x, y, zq).toRotationMatrix(), T[:3, :3], atol=1e-9)
    com = {t["name"]: t["keys"] for t in clips[f"{root}/com/marker"]["tracks"]}
    np.testing.assert_allclose(com[".position"][1]["value"], human.com(postures[1]), atol=1e-9)
    assert len(server_procs) == 1


def test_live_display_and_close(human, postures, server_procs):
    with V.PostureViewer(human) as pv:
        assert pv.url().startswith("http://127.0.0.1:")
        pv.display(postures[1])
        pv.display(postures[2], com=[0.05, 0.01])
        cmds = V.scene_commands(pv.viewer.static_html())
    assert pv.viewer.window.server_proc is None
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in cmds if c["type"] == "set_transform"}
    T = _placements(human, postures[2])["tibia_r_0"]
    np.testing.assert_allclose(transforms[f"/meshcat/{human.name}/visuals/tibia_r_0"], T, atol=1e-6)
    marker = transforms[f"/meshcat/{human.name}/com/marker"][:3, 3]
    np.testing.assert_allclose(marker, [0.05, 0.01, human.com(postures[2])[2]], atol=1e-6)
    pv.close()                                   # idempotent
    assert len(server_procs) == 1


def _listening(proc) -> set:
    import psutil
    return {c.laddr.ip for c in psutil.Process(proc.pid).net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}


def test_viewer_listens_on_loopback_only_unless_told(human, server_procs):
    # meshcat's own server serves its page on 0.0.0.0 and [::]; ours listens on the host asked, loopback by default
    with V.PostureViewer(human) as pv:
        assert _listening(server_procs[-1]) == {"127.0.0.1"}
        assert pv.url().startswith("http://127.0.0.1:")
    with V.PostureViewer(human, host="0.0.0.0") as pv:     # the explicit choice (posturemap view --host)
        assert _listening(server_procs[-1]) == {"0.0.0.0"}
    assert len(server_procs) == 2


def test_external_viewer_is_left_running(human, postures, server_procs):
    with contextlib.redirect_stdout(io.StringIO()):
        vis = meshcat.Visualizer()
    try:
        with V.PostureViewer(human, viewer=vis, show_com=False) as pv:
            pv.display(postures[0])
        assert vis.window.server_proc.poll() is None       # the caller's server: not ours to kill
    finally:
        V._shutdown(vis)


def test_errors_close_the_server(human, postures, tmp_path, server_procs):
    with pytest.raises(ValueError, match="labels"):
        V.animation_html(human, postures, labels=["one"])
    with pytest.raises(ValueError, match="entries"):
        V.write_static_html(tmp_path / "bad.html", human, [postures[0], postures[0][:10]])
    assert list(tmp_path.iterdir()) == []
    assert len(server_procs) == 1             # the second call started one; the fixture checks it is dead


def test_mesh_robot(server_procs):
    talos = load_robot(ROOT / "models" / "robots" / "talos.toml")
    gm = V.visual_model(talos)
    meshes = [g.meshPath for g in gm.geometryObjects if g.meshPath.lower().endswith(".stl")]
    assert meshes and all(os.path.isfile(p) for p in meshes)
    z = np.zeros(talos.kin.nz)
    z[2], z[6:] = 1.0, talos.reference_joints
    cmds = V.scene_commands(V.animation_html(talos, [z, z]))
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {f"/meshcat/talos/visuals/{g.name}" for g in gm.geometryObjects} <= objects


_PARENT = """
import sys, time
from posturemap.model.viewer import start_meshcat_server
proc, zmq_url, web_url = start_meshcat_server()
print(proc.pid, zmq_url, web_url, flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"       # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGKILL"])
def test_the_meshcat_server_dies_with_its_parent(sig, tmp_path):
    """The viewer's server was left listening on 127.0.0.1:6000/7000 when the viewer's process got SIGTERM,
    SIGHUP (the terminal closed) or SIGKILL: it exits when the pipe only its parent holds closes."""
    import signal
    import socket
    import subprocess
    import sys
    import time
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True, env=env)
    try:
        pid, zmq_url, web_url = parent.stdout.readline().split()
        pid, port = int(pid), int(web_url.rsplit(":", 1)[1].split("/")[0])
        assert _alive(pid)
        socket.create_connection(("127.0.0.1", port), timeout=5).close()      # listening
        parent.send_signal(getattr(signal, sig))
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(pid), f"the meshcat server {pid} outlived its parent ({sig})"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        with contextlib.suppress(NameError, ProcessLookupError):
            if _alive(pid):
                os.kill(pid, 9)
