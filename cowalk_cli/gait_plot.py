"""Paper-style gait figures: Fig. 9 (angles, errors, torques, mean ± sd) and Fig. 10 (torque-speed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from cowalk.gait_analysis import PhaseProfile, TorqueSpeedProfile, sd_ellipse
from cowalk.gait_report import GaitReport

ELLIPSE_EVERY = 5
"""Draw an sd ellipse at every fifth phase point (every 5 % of the cycle)."""


def _band(ax: Axes, profile: PhaseProfile, label: str, scale: float = 1.0) -> None:
    x = profile.phase * 100
    mean, sd = profile.mean * scale, profile.sd * scale
    (line,) = ax.plot(x, mean, label=label)
    ax.fill_between(x, mean - sd, mean + sd, color=line.get_color(), alpha=0.25, lw=0)


def _torque_speed(ax: Axes, profile: TorqueSpeedProfile, label: str) -> None:
    (line,) = ax.plot(profile.speed_mean_rad_s, profile.torque_mean_nm, label=label)
    for i in range(0, profile.phase.size, ELLIPSE_EVERY):
        mean = np.array([profile.speed_mean_rad_s[i], profile.torque_mean_nm[i]])
        ring = sd_ellipse(mean, profile.covariance[i])
        ax.fill(ring[:, 0], ring[:, 1], color=line.get_color(), alpha=0.12, lw=0)


def draw_gait_figure(report: GaitReport, path: Path, leg: str = "right") -> None:
    """Write a two-row figure for one leg: Fig. 9 (top) and Fig. 10 (bottom).

    Args:
        report: the gait report.
        path: PNG to write.
        leg: ``left`` or ``right``.
    """
    deg = 180.0 / np.pi
    fig, axes = plt.subplots(2, 4, figsize=(18, 8), constrained_layout=True)
    for col, joint in enumerate(("hip", "knee")):
        j = report.joints[f"{leg}_{joint}"]
        ax = axes[0, col]
        _band(ax, j.desired, "desired", deg)
        _band(ax, j.actual, "actual", deg)
        ax.set(title=f"{leg} {joint} angle (Fig. 9a)", xlabel="gait phase [%]", ylabel="flexion [deg]")
        ax.legend(fontsize=8)
        ax = axes[0, 2]
        _band(ax, j.total_error, f"{joint} total", deg)
        _band(ax, j.compliance_error, f"{joint} compliance", deg)
        ax = axes[0, 3]
        _band(ax, j.torque, joint)
        _torque_speed(axes[1, 2], j.torque_speed, joint)
    axes[0, 2].set(title="position error (Fig. 9b)", xlabel="gait phase [%]", ylabel="error [deg]")
    axes[0, 2].legend(fontsize=8)
    axes[0, 3].set(title="joint torque (Fig. 9c)", xlabel="gait phase [%]", ylabel="torque [N·m]")
    axes[0, 3].legend(fontsize=8)
    for pulley in ("a", "b"):
        _torque_speed(axes[1, 0], report.pulleys[f"{leg}_{pulley}"].torque_speed, f"pulley {pulley.upper()}")
    axes[1, 0].set(title="pulleys (Fig. 10a)", xlabel="speed [rad/s]", ylabel="torque [N·m]")
    axes[1, 0].legend(fontsize=8)
    axes[1, 2].set(title="joints (Fig. 10b)", xlabel="speed [rad/s]", ylabel="torque [N·m]")
    axes[1, 2].legend(fontsize=8)
    lim = axes[1, 0]
    axes[1, 1].axis("off")
    axes[1, 3].axis("off")
    stride_text = ", ".join(f"{k}: {v}" for k, v in report.strides.items())
    axes[1, 1].text(0.0, 0.8, f"strides analysed\n{stride_text}", fontsize=11, transform=axes[1, 1].transAxes)
    lim.axhline(0, color="k", lw=0.5)
    fig.suptitle(f"COWALK-Mobile 2, simulated: {leg} leg, mean ± sd over strides")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
