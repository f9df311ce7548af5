"""``rotenv benchmark compare``: a leaderboard of score cards (Markdown + PNG) and, for cards on one protocol
fingerprint, paired bootstrap differences over the scenes they share.

Cards on different fingerprints are never paired: two such cards are refused as a pair; among more, each is
paired only with the first card of its own fingerprint (the leaderboard groups them by fingerprint).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rotenv.agents.benchmark_card import per_scene_series
from rotenv.agents.benchmark_report import fmt, iv
from rotenv.errors import InvalidConfigError
from rotenv.reporting.intervals import paired_difference

#: the leaderboard's columns: (header, path in the card, decimals)
COLUMNS = (("ICP-C (deg)", ("headline", "icp_c_deg"), 2),
           ("ICP-C with GAR (deg)", ("headline", "gar_icp_c_deg"), 2),
           ("GAR gain (%)", ("headline", "gar_gain_pct"), 1),
           ("AR ref. view", ("accuracy", "reference", "ar"), 3),
           ("AR rotated", ("accuracy", "rotated", "ar"), 3),
           ("AR rotated, GAR", ("accuracy", "rotated", "gar_ar"), 3))


def _get(card: dict, path: tuple):
    for k in path:
        card = card[k]
    return card


def paired(a: dict, b: dict, key: str = "gar_icp_c_deg") -> dict:
    """``b - a`` of the per-scene ``key`` over the scenes both cards have, with its paired bootstrap interval;
    refused for cards on different protocol fingerprints."""
    fa, fb = a["protocol"]["fingerprint"], b["protocol"]["fingerprint"]
    if fa != fb:
        raise InvalidConfigError(f"cards {a['label']!r} ({a['protocol']['name']}, {fa[:19]}) and {b['label']!r} "
                                 f"({b['protocol']['name']}, {fb[:19]}) were made on different protocols; only cards "
                                 "with the same fingerprint compare as a pair")
    d = paired_difference(per_scene_series(a, key), per_scene_series(b, key))
    return {"a": a["label"], "b": b["label"], "key": key, "difference": d.to_dict()}


def _verdict(d: dict, key: str, a: str, b: str) -> str:
    i = iv(d)
    if not (np.isfinite(i.low) and np.isfinite(i.high)):
        return "no interval"
    if not i.excludes_zero():
        return "no difference shown (the interval holds 0)"
    lower = b if i.estimate < 0 else a
    return f"{lower} is lower ({key}: lower is better)"


def leaderboard(cards: list[dict]) -> tuple[str, list[dict]]:
    """The leaderboard's Markdown (one table per protocol fingerprint, rows ordered by the GAR headline) and the
    paired comparisons it holds."""
    if len(cards) == 2:
        paired(cards[0], cards[1])  # two cards are a pair: refused across protocols
    groups: dict[str, list[dict]] = {}
    for c in cards:
        groups.setdefault(c["protocol"]["fingerprint"], []).append(c)
    lines, pairs = [], []
    for fp, group in groups.items():
        p = group[0]["protocol"]
        lines += [f"Protocol **{p['name']}**, fingerprint `{fp[:19]}`, {len(p['seeds'])} scenes x "
                  f"{p['views_per_scene']} views, {p['width']}x{p['height']}; mean over scenes [95 % bootstrap "
                  "interval over scenes].", ""]
        header = ["pipeline", *(h for h, _, _ in COLUMNS), "failed (%)", "ms / view", "all views (min)"]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        order = sorted(group, key=lambda c: (np.inf if c["headline"]["gar_icp_c_deg"]["estimate"] is None
                                             else c["headline"]["gar_icp_c_deg"]["estimate"]))
        for c in order:
            f = c["failures"]
            failed = sum(v["count"] for r, v in f["by_reason"].items() if r != "visibility")
            cells = [c["label"], *(fmt(_get(c, path), nd) for _, path, nd in COLUMNS),
                     f"{100 * failed / f['object_views']:.1f}" if f["object_views"] else "n/a",
                     f"{c['time']['step_ms_median']:.0f}", f"{c['time']['step_s_total'] / 60:.0f}"]
            lines.append("| " + " | ".join(cells) + " |")
        if len(group) >= 2:
            base = group[0]
            lines += ["", f"Paired over the shared scenes, against {base['label']} (b - a, deg):", ""]
            for other in group[1:]:
                for key in ("icp_c_deg", "gar_icp_c_deg"):
                    pr = paired(base, other, key)
                    pairs.append(pr)
                    lines.append(f"- {other['label']} - {base['label']}, {key}: {fmt(pr['difference'])} "
                                 f"({pr['difference']['n_scenes']} scenes): "
                                 f"{_verdict(pr['difference'], key, base['label'], other['label'])}")
        lines.append("")
    return "\n".join(lines), pairs


def write_leaderboard_png(cards: list[dict], path: Path) -> Path:
    """The headline of each card, without and with GAR, with its interval (one panel per fingerprint)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rotenv.reporting.plots import save_figure

    groups: dict[str, list[dict]] = {}
    for c in cards:
        groups.setdefault(c["protocol"]["fingerprint"], []).append(c)
    fig, axs = plt.subplots(1, len(groups), figsize=(6.5 * len(groups), 0.45 * max(map(len, groups.values())) + 1.6),
                            squeeze=False)
    for ax, (fp, group) in zip(axs[0], groups.items()):
        ys = np.arange(len(group))
        for k, (key, color) in enumerate((("icp_c_deg", "C0"), ("gar_icp_c_deg", "C1"))):
            e = [iv(c["headline"][key]) for c in group]
            est = np.array([x.estimate for x in e])
            err = np.nan_to_num(np.array([[x.estimate - x.low for x in e], [x.high - x.estimate for x in e]]))
            ax.errorbar(est, ys + 0.15 * (k - 0.5), xerr=err, fmt="o", color=color, capsize=3,
                        label="no GAR" if k == 0 else "GAR")
        ax.set_yticks(ys, [c["label"] for c in group], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("headline ICP-C (deg), 95 % interval over scenes")
        ax.set_title(f"{group[0]['protocol']['name']} ({fp[7:19]})", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return save_figure(fig, Path(path))


def compare_cards(paths: list[str | Path], out_dir: str | Path | None = None) -> dict:
    """Read the cards, build the leaderboard; with ``out_dir``, write ``leaderboard.md`` and ``leaderboard.png``."""
    from rotenv.agents.benchmark import read_card
    from rotenv.io.records import check_output_dir

    if out_dir is not None:
        check_output_dir(out_dir)
    cards = [read_card(p) for p in paths]
    text, pairs = leaderboard(cards)
    out = {"markdown": text, "pairs": pairs}
    if out_dir is not None:
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        (d / "leaderboard.md").write_text(text)
        out["paths"] = {"leaderboard_md": d / "leaderboard.md",
                        "leaderboard_png": write_leaderboard_png(cards, d / "leaderboard.png")}
    return out


__all__ = ["COLUMNS", "compare_cards", "leaderboard", "paired", "write_leaderboard_png"]
