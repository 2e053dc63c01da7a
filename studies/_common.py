"""Shared plotting set-up for the studies (headless matplotlib)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PRETTY = {
    "hip_flexion": "Hip flex", "hip_adduction": "Hip add", "hip_rotation": "Hip rot (int)",
    "knee_flexion": "Knee flex", "ankle_dorsiflexion": "Ankle dorsiflex", "subtalar_inversion": "Subtalar inv",
    "trunk_flexion": "Trunk flex (pitch)", "trunk_bending": "Trunk bend (roll, left +)",
}


def pretty_joint(name: str) -> str:
    for key, label in PRETTY.items():
        if name.startswith(key):
            side = name[len(key) + 1:]
            return f"{label} {'R' if side == 'r' else 'L' if side == 'l' else ''}".strip()
    return name


def savefig(fig, path):
    import os
    import tempfile
    path = str(path)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=os.path.dirname(path) or ".")
    os.close(fd)
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
    plt.close(fig)
