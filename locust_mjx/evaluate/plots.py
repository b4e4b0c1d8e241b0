"""Figures of one evaluated episode: x-z path with the obstacle, limb torques, roll and pitch."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from locust_mjx import constants as C  # noqa: E402
from locust_mjx.env import scene  # noqa: E402


def trajectory_xz(ax, traj: dict, lay: scene.Layout, target, metrics=None) -> None:
    """The torso's x-z path over the obstacle, the target, and (given the episode's
    :class:`~locust_mjx.evaluate.metrics.JumpMetrics`) its touch-down and rest points."""
    box_pos, half = np.asarray(lay.box_pos), np.asarray(lay.box_half)
    if box_pos[2] + half[2] > 0:
        ax.add_patch(Rectangle((box_pos[0] - half[0], box_pos[2] - half[2]), 2 * half[0],
                               2 * half[2], color="tab:brown", alpha=0.6, label="obstacle"))
    ax.plot(traj["pos"][:, 0], traj["pos"][:, 2], label="torso")
    ax.plot([target[0]], [target[2]], "rx", ms=10, label="target")
    if metrics is not None:
        if np.isfinite(metrics.touchdown_x):
            i = int(np.argmin(np.abs(traj["t"] - metrics.touchdown_s)))
            ax.plot([metrics.touchdown_x], [traj["pos"][i, 2]], "v", color="tab:green",
                    label="touch-down")
        ax.plot([metrics.landing_x], [traj["pos"][-1, 2]], "o", color="tab:purple", ms=5,
                label="rest")
    ax.set(xlabel="x (m)", ylabel="z (m)", aspect="equal", title="trajectory")
    ax.set_xlim(min(-0.1, traj["pos"][:, 0].min() - 0.05), max(target[0], traj["pos"][:, 0].max()) + 0.1)
    ax.set_ylim(min(-0.02, box_pos[2] - half[2] if box_pos[2] > -0.5 else 0), None)
    ax.legend(loc="upper right", fontsize=8)


def save_episode_plots(out_dir: Path, name: str, traj: dict, lay, target, metrics=None,
                       task: str = "") -> list[Path]:
    """The x-z path (with the touch-down and rest points, titled with the task and the miss),
    the torques (every motor named) and the attitude of one episode."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(7, 3.5))
    trajectory_xz(ax, traj, lay, target, metrics)
    if metrics is not None:
        ax.set_title(f"{task}: rest {metrics.error_cm:.2f} cm from the target "
                     f"({metrics.error_pct:.1f}%)" + (", flipped" if metrics.flipped else "")
                     + (", hit" if metrics.obstacle_hit else ""), fontsize=9)
    paths.append(out_dir / f"{name}_xz.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    t = traj["t"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i, joint in enumerate(C.FORE_JOINTS):
        a1.plot(t, traj["torque"][:, i], lw=0.8, label=joint)
    a1.set(ylabel="forelimb torque (N m)", title="torques")
    a1.legend(fontsize=6, ncol=4, loc="upper right")
    a2.plot(t, traj["torque"][:, 8], color="tab:red", label=C.FEMUR)
    a2.legend(fontsize=7, loc="upper right")
    a2.set(xlabel="t (s)", ylabel="femur torque (N m)")
    paths.append(out_dir / f"{name}_torques.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, np.degrees(traj["rpy"][:, 0]), label="roll")
    ax.plot(t, np.degrees(traj["rpy"][:, 1]), label="pitch")
    ax.set(xlabel="t (s)", ylabel="deg", title="attitude")
    ax.legend()
    paths.append(out_dir / f"{name}_attitude.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def save_csv(path: Path, traj: dict) -> Path:
    """t, torso x y z, roll pitch yaw, stage, energy, 9 torques, 9 joint angles per row."""
    cols = [traj["t"][:, None], traj["pos"], traj["rpy"], traj["stage"][:, None],
            traj["energy"][:, None], traj["torque"], traj["joint_pos"]]
    header = (["t", "x", "y", "z", "roll", "pitch", "yaw", "stage", "energy"]
              + [f"torque_{i}" for i in range(9)] + [f"q_{i}" for i in range(9)])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.concatenate(cols, axis=1), delimiter=",", header=",".join(header), fmt="%.6g",
               comments="")
    return path
