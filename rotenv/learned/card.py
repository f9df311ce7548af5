"""Model cards (JSON + Markdown), loss-curve plots and seeding shared by the training commands."""
from __future__ import annotations

import json
import random
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def seed_everything(seed: int, threads: int | None = None) -> None:
    """Seed Python, NumPy and torch; deterministic torch kernels (CPU training is then bit-reproducible for
    the same seed, thread count and torch build)."""
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    if threads is not None:
        torch.set_num_threads(int(threads))


def count_parameters(module) -> int:
    return int(sum(p.numel() for p in module.parameters()))


def _md_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and len(v) <= 8 and all(not isinstance(x, (dict, list)) for x in v):
        return ", ".join(_md_value(x) for x in v)
    if isinstance(v, dict):
        return "; ".join(f"{k}: {_md_value(x)}" for k, x in v.items())
    return str(v)


def _md_table(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """A Markdown table from ``{row name: {column: value}}``."""
    cols: list[str] = []
    for r in rows.values():
        cols += [c for c in r if c not in cols]
    out = ["| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name, r in rows.items():
        out.append(f"| {name} | " + " | ".join(_md_value(r.get(c, "")) for c in cols) + " |")
    return out


def write_card(folder: str | Path, card: Mapping[str, Any]) -> tuple[Path, Path]:
    """Write ``model_card.json`` and ``model_card.md``. ``card`` keys: ``title``, ``summary`` (str), and any
    sections; a section whose value is ``{row: {column: value}}`` becomes a table."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    jp = folder / "model_card.json"
    jp.write_text(json.dumps(card, indent=1, default=float) + "\n")
    lines = [f"# {card.get('title', 'model card')}", "", str(card.get("summary", "")), ""]
    for key, value in card.items():
        if key in ("title", "summary"):
            continue
        lines += [f"## {key.replace('_', ' ')}", ""]
        if isinstance(value, Mapping) and value and all(isinstance(v, Mapping) for v in value.values()):
            lines += _md_table(value)
        elif isinstance(value, Mapping):
            lines += [f"- **{k}**: {_md_value(v)}" for k, v in value.items()]
        elif isinstance(value, (list, tuple)):
            lines += [f"- {_md_value(v)}" for v in value]
        else:
            lines.append(str(value))
        lines.append("")
    mp = folder / "model_card.md"
    mp.write_text("\n".join(lines))
    return jp, mp


def plot_losses(history: Mapping[str, Sequence[float]], path: str | Path, title: str,
                x_label: str = "epoch") -> Path:
    """Loss curves (one line per key, log y when all positive) into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    for name, ys in history.items():
        ys = np.asarray(ys, dtype=float)
        if len(ys):
            ax.plot(np.arange(1, len(ys) + 1), ys, marker="o" if len(ys) < 30 else None, ms=3, label=name)
    vals = np.concatenate([np.asarray(v, float) for v in history.values() if len(v)] or [np.ones(1)])
    if np.all(vals[np.isfinite(vals)] > 0):
        ax.set_yscale("log")
    ax.set_xlabel(x_label)
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


__all__ = ["count_parameters", "plot_losses", "seed_everything", "write_card"]
