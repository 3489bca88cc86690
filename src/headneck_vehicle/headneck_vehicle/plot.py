"""The figure of an import: the trunk acceleration over the drive (ROS-free, matplotlib Agg)."""

from pathlib import Path

import numpy as np


def plot_trunk(d: np.ndarray, rate: float, path: Path, title: str) -> Path:
    """Write ``path`` (PNG): trunk x, y, z acceleration (m/s^2, vehicle frame, gravity removed)
    of ``d`` (m, 6) sampled at ``rate`` (Hz) against time from the first sample (s)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = np.arange(d.shape[0]) / rate
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 6))
    for ax, j, name in zip(axes, range(3), ('x (forward)', 'y (left)', 'z (up)')):
        ax.plot(t, d[:, j], lw=0.6)
        ax.set_ylabel(f'{name}\nm/s$^2$')
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel('time from the first sample, s')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
