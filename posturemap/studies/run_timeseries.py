"""Time-series plots of one run each: joint angles against the map's commanded ones, UL effort, activations, CoM.

:func:`plot_run` draws one run (a simulated shift, a seed-000 feedback run, a trajectory-optimisation solution:
:func:`posturemap.pipeline.playback_files.load_run`) into one PNG of four panels, with its data as CSV beside it:

* (a) joint angles (deg) of the right leg and the trunk, solid, against the joint-angle map's angles at the
  commanded CoM, dashed (seed 002, Figure 8 for the forward shift);
* (b) upper-limb effort (N): the sum over both shoulders of |F| plus the walker's hand force (Eq. 15; Figure 9);
* (c) muscle activations (0-1) of the right side, solid, and the left, dashed (no figure of the paper);
* (d) CoM AP and ML offsets from the start (cm), actual solid and commanded dashed (Figure 7).

:func:`main` (a study: ``main(results, subject_dir)``) writes ``figures/run_<condition>_<target>.png`` (+ ``.csv``
and the caption) for each of seed 002's 15 runs found in ``<subject>/simulations/``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from posturemap.infra.artifacts import atomic_write_csv
from posturemap.model.standing import human_model
from posturemap.pipeline.folders import subject_source
from posturemap.pipeline.playback_files import (
    PlayedRun,
    commanded_joint_angles,
    load_run,
)
from posturemap.posture.polymap import PolynomialMap, load_map
from posturemap.simulation.protocol import CONDITIONS, TARGETS

from ._common import (
    figure_path,
    plt,
    pretty_joint,
    run_as_script,
    savefig,
    write_figure_caption,
)

FIGURES = {"joints": "Fig. 8", "effort": "Fig. 9", "com": "Fig. 7"}      # Audu et al. 2014's figure of each panel
_EVERY_S = 0.1          # s between the CSV's rows


def shown_joints(names) -> list[str]:
    """The joints plotted: the right leg's and the trunk's (the left leg mirrors the right in the sagittal shifts)."""
    return [n for n in names if n.endswith("_r")] + [n for n in names if n.startswith("trunk")]


def plot_run(run: PlayedRun, joint_map: PolynomialMap | None, png) -> list[Path]:
    """Draw ``run`` into ``png`` (and ``<png stem>.csv`` beside it); returns both paths.

    ``joint_map``: the subject's CoM -> joint-angle map (dashed commanded angles), None to leave them out.
    """
    png = Path(png)
    f = run.frames
    names = list(run.joint_names)
    shown = shown_joints(names)
    idx = [names.index(n) for n in shown]
    angles = np.degrees(f.z[:, 6:][:, idx])
    cmd = None
    if joint_map is not None and f.com_command is not None:
        full = commanded_joint_angles(joint_map, f.com_command)
        cmd = np.degrees(full[:, [list(joint_map.output_names).index(n) for n in shown]])
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
    ax = axes[0, 0]
    for k, n in enumerate(shown):
        line, = ax.plot(f.t, angles[:, k], lw=1.1, label=pretty_joint(n))
        if cmd is not None:
            ax.plot(f.t, cmd[:, k], lw=1.0, ls="--", color=line.get_color())
    ax.set_ylabel("joint angle (deg)")
    ax.set_title(f"(a) joint angles, right leg and trunk; dashed: the map at the commanded CoM ({FIGURES['joints']})",
                 fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    ax = axes[0, 1]
    if f.effort is not None:
        ax.plot(f.t, f.effort, color="k", lw=1.1)
    ax.set_ylabel("UL effort (N)")
    ax.set_title(f"(b) upper-limb effort: sum of |F| at both shoulders + walker hand force ({FIGURES['effort']})",
                 fontsize=9)
    ax = axes[1, 0]
    if f.activations is not None:
        for j, n in enumerate(f.muscle_names):
            if n.endswith("_l"):
                continue
            line, = ax.plot(f.t, f.activations[:, j], lw=1.0, label=n.removesuffix("_r"))
            if n.endswith("_r") and n[:-2] + "_l" in f.muscle_names:
                ax.plot(f.t, f.activations[:, f.muscle_names.index(n[:-2] + "_l")], lw=0.8, ls="--",
                        color=line.get_color())
        ax.legend(fontsize=6, ncol=4)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("activation (0-1)")
    ax.set_title("(c) muscle activations, right solid, left dashed (no figure in the paper)", fontsize=9)
    ax = axes[1, 1]
    c0 = f.com[0, :2]
    for k, (axis, color) in enumerate((("AP (anterior +)", "tab:blue"), ("ML (left +)", "tab:orange"))):
        ax.plot(f.t, 100 * (f.com[:, k] - c0[k]), color=color, lw=1.1, label=f"CoM {axis}")
        if f.com_command is not None:
            ax.plot(f.t, 100 * (f.com_command[:, k] - c0[k]), color=color, lw=1.0, ls="--",
                    label=f"commanded {axis}")
    ax.set_ylabel("CoM offset from the start (cm)")
    ax.set_title(f"(d) CoM, actual solid, commanded dashed ({FIGURES['com']})", fontsize=9)
    ax.legend(fontsize=7)
    for a in axes.ravel():
        a.grid(alpha=0.3)
    for a in axes[1]:
        a.set_xlabel("time (s)")
    fig.suptitle(f"{f.title} ({run.source.name})", fontsize=11)
    savefig(fig, png)
    step = max(1, int(round(_EVERY_S / np.median(np.diff(f.t))))) if len(f.t) > 1 else 1
    header = (["t_s"] + [f"{n}_deg" for n in shown] + ([f"map_{n}_deg" for n in shown] if cmd is not None else [])
              + ["effort_N"] + [f"{n}_activation" for n in f.muscle_names] + ["com_x_m", "com_y_m"]
              + (["command_x_m", "command_y_m"] if f.com_command is not None else []))
    rows = []
    for i in range(0, len(f.t), step):
        rows.append([f.t[i], *angles[i], *(cmd[i] if cmd is not None else []),
                     f.effort[i] if f.effort is not None else float("nan"),
                     *(f.activations[i] if f.activations is not None else []), *f.com[i, :2],
                     *(f.com_command[i] if f.com_command is not None else [])])
    csv = atomic_write_csv(png.with_suffix(".csv"), header, rows)
    return [png, csv]


def caption(run: PlayedRun) -> str:
    return (f"{run.frames.title}: (a) joint angles vs the joint-angle map's at the commanded CoM (cf. seed 002 "
            f"{FIGURES['joints']}), (b) UL effort ({FIGURES['effort']}), (c) muscle activations, (d) CoM vs "
            f"commanded ({FIGURES['com']}); ours, from {run.source.name}.")


def main(results: Path, subject_dir: Path, *, conditions=CONDITIONS, targets=TARGETS) -> list[Path]:
    """The study's files for the runs of ``conditions`` x ``targets`` (default all 15)."""
    results, subject_dir = Path(results), Path(subject_dir)
    folder = subject_dir / "simulations"
    paths = [folder / f"{c}_{t}.npz" for c in conditions for t in targets]
    missing = [p.name for p in paths if not p.exists()]
    if missing:
        raise FileNotFoundError(f"{folder} lacks {', '.join(missing)}: run the posture-shift stage first "
                                "(posturemap simulate)")
    model = human_model(subject_source(subject_dir))
    jmap = load_map(subject_dir / "joint_angle_map.json", expected_kind="joint_angle_map",
                    expected_model_hash=model.model_hash)
    written = []
    for p in paths:
        run = load_run(p, model)
        png = figure_path(results, subject_dir.name, f"run_{p.stem}.png")
        written += plot_run(run, jmap, png)
        written.append(write_figure_caption(png, caption(run)))
    return written


if __name__ == "__main__":
    run_as_script(main, __doc__, "audu2014")
