"""The loss-curve figure of a training run (redrawn after every epoch)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from dexemg_cli.io_utils import atomic_output  # noqa: E402


def plot_loss_curve(history: list[dict], path: Path) -> Path:
    """Train L1 and validation MAE (rad) per epoch, written as PNG via a temporary file."""
    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.plot(epochs, [h["train_loss_rad"] for h in history], marker="o", label="train L1")
    val = [(h["epoch"], h["val_mae_rad"]) for h in history if h.get("val_mae_rad") is not None]
    if val:
        ax.plot(*zip(*val, strict=True), marker="s", label="validation MAE")
    ax.set_xlabel("epoch")
    ax.set_ylabel("rad")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        with atomic_output(path, force=True, suffix=".partial.png") as tmp:
            fig.savefig(tmp)  # the suffix tells matplotlib the format
    finally:
        plt.close(fig)
    return path
