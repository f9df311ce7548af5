"""A score card as Markdown (``card.md``) and as a figure (``card.png``), from its ``card.json`` content."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rotenv.reporting.intervals import Interval


def iv(d: dict) -> Interval:
    """An interval of a card (a dict, nulls for NaN) as an :class:`Interval`."""
    f = lambda x: np.nan if x is None else float(x)  # noqa: E731
    return Interval(f(d["estimate"]), f(d["low"]), f(d["high"]), int(d["n_scenes"]), float(d["confidence"]),
                    str(d["statistic"]))


def fmt(d: dict, nd: int = 2) -> str:
    return iv(d).format(nd)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def card_markdown(card: dict) -> str:
    """The card as Markdown: every figure with its 95 % interval over scenes."""
    p, h, m, acc = card["protocol"], card["headline"], card["metrics"], card["accuracy"]
    lines = [f"# Score card: {card['label']}", "",
             f"Protocol **{p['name']}**, fingerprint `{p['fingerprint'][:19]}`, {len(p['seeds'])} scenes "
             f"(seeds {p['seeds'][0]}..{p['seeds'][-1]}), {p['views_per_scene']} views per scene, "
             f"{p['width']}x{p['height']}, rotation_mode {p['rotation_mode']}, render_profile {p['render_profile']}. "
             "Every figure: mean over scenes of one value per scene, [95 % bootstrap interval over scenes].", "",
             "## Headline", "",
             "Mean over the rotated views of the per-view median ICP-C (deg) over valid objects.", ""]
    lines += _table(["ICP-C (deg)", "with GAR (deg)", "GAR gain (%)"],
                    [[fmt(h["icp_c_deg"]), fmt(h["gar_icp_c_deg"]), fmt(h["gar_gain_pct"], 1)]])
    lines += ["", "## ICP-C against the angle (deg)", ""]
    rows = [[a, f"{r['angle_deg']:+g}", fmt(r["icp_c_deg"]), fmt(r["gar_icp_c_deg"])]
            for a, curve in card["per_axis"].items() for r in curve]
    rows += [["corner", r["view"], fmt(r["icp_c_deg"]), fmt(r["gar_icp_c_deg"])] for r in card["corners"]]
    lines += _table(["axis", "angle / view", "ICP-C", "with GAR"], rows)
    lines += ["", "## Drift, penetration, canonical stability (rotated views)", ""]
    names = [("ICP-C (deg)", "icp_c_deg"), ("rotation error (deg)", "rot_err_deg"),
             ("translation drift", "trans_drift"), ("scale drift", "scale_drift"),
             ("tilt error vs truth (deg)", "tilt_err_deg"), ("PenRate change", "pen_rate_delta")]
    lines += _table(["figure", "without GAR", "with GAR"], [[n, fmt(m[k], 3), fmt(m[f"gar_{k}"], 3)] for n, k in names])
    lines += [f"\nRot_can (deg): {fmt(m['rot_can_deg'])}", "", "## Per symmetry class (rotated views)", ""]
    lines += _table(["symmetry", "valid / object views", "ICP-C", "with GAR", "trans. drift", "scale drift", "Rot_can"],
                    [[s, f"{b['valid']} / {b['object_views']}", fmt(b["icp_c_deg"]), fmt(b["gar_icp_c_deg"]),
                      fmt(b["trans_drift"], 3), fmt(b["scale_drift"], 3), fmt(b["rot_can_deg"])]
                     for s, b in card["per_symmetry"].items()])
    lines += ["", "## Accuracy against the truth (BOP 2019 average recalls)", "",
              "AR_MSSD (below 0.05..0.50 of the diameter), AR_MSPD (below 5..50 px x width/640), AR = their mean "
              "(BOP's AR without VSD); targets: every object view the visibility filter keeps.", ""]
    lines += _table(["views", "AR_MSSD", "AR_MSPD", "AR", "AR_MSSD GAR", "AR_MSPD GAR", "AR GAR"],
                    [[w, *(fmt(acc[w][f"{pre}{k}"], 3) for pre in ("", "gar_") for k in ("ar_mssd", "ar_mspd", "ar"))]
                     for w in ("reference", "rotated")])
    wc, f, t = card["worst_case"], card["failures"], card["time"]
    lines += ["", "## Worst case", "",
              f"Seeded search (budget {wc['budget']}, seed {wc['seed']}, scene seed {wc['episode_seed']}) for the "
              f"largest mean {wc['metric']}: {wc['value']:.2f} at roll {wc['roll_deg']:+.1f}, pitch "
              f"{wc['pitch_deg']:+.1f}, yaw {wc['yaw_deg']:+.1f} deg ({wc['n_valid']} valid object(s)).", "",
              "## Failures", "", f"{f['valid']} of {f['object_views']} object views valid."]
    for r, c in f["by_reason"].items():
        lines.append(f"- {r}: {c['count']} ({100 * c['fraction']:.1f} %)")
    lines += ["", "## Time", "",
              f"Per view (env step: render, pipeline, metrics): median {t['step_ms_median']:.0f} ms, "
              f"mean {t['step_ms_mean']:.0f} ms over {t['views']} views ({t['step_s_total'] / 60:.1f} min in all, one "
              "process; resets and the search aside)."]
    pv = card["provenance"]
    lines += ["", "## Provenance", "",
              f"rotenv {pv['rotenv_version']}, commit {pv.get('git_commit') or 'unknown'}"
              f"{' (uncommitted changes)' if pv.get('git_dirty') else ''}; {pv['date_utc']}; "
              f"{pv['machine'].get('platform')}, {pv['machine'].get('cpus')} CPUs.", ""]
    for role, c in pv["components"].items():
        if c:
            lines.append(f"- {role}: `{c}`")
    for role, w in pv["weights"].items():
        lines.append(f"- {role} weights {w['path']}: sha256 {w['sha256']}")
    if pv["served"]:
        lines.append(f"- served: `{pv['served']}`")
    return "\n".join(lines) + "\n"


def write_card_md(card: dict, path: Path) -> Path:
    Path(path).write_text(card_markdown(card))
    return Path(path)


def _band(ax, xs, ivs, label, color) -> None:
    est = np.array([iv(d).estimate for d in ivs])
    lo = np.array([iv(d).low for d in ivs])
    hi = np.array([iv(d).high for d in ivs])
    ax.plot(xs, est, "o-", color=color, label=label, ms=3)
    ax.fill_between(xs, lo, hi, color=color, alpha=0.2, lw=0)


def write_card_png(card: dict, path: Path) -> Path:
    """ICP-C against the angle per axis and at the corners, without and with GAR, with 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rotenv.reporting.plots import save_figure

    axes_names = list(card["per_axis"])
    fig, axs = plt.subplots(1, len(axes_names) + 1, figsize=(4 * (len(axes_names) + 1), 3.4), sharey=True)
    for ax, a in zip(axs, axes_names):
        curve = card["per_axis"][a]
        xs = [r["angle_deg"] for r in curve]
        _band(ax, xs, [r["icp_c_deg"] for r in curve], "no GAR", "C0")
        _band(ax, xs, [r["gar_icp_c_deg"] for r in curve], "GAR", "C1")
        ax.set_xlabel(f"{a} (deg)")
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("ICP-C (deg)")
    ax = axs[-1]
    xs = np.arange(len(card["corners"]))
    for k, (key, c) in enumerate((("icp_c_deg", "C0"), ("gar_icp_c_deg", "C1"))):
        e = [iv(r[key]) for r in card["corners"]]
        est = np.array([x.estimate for x in e])
        err = np.array([[x.estimate - x.low for x in e], [x.high - x.estimate for x in e]])
        ax.errorbar(xs + 0.15 * (k - 0.5), est, yerr=np.nan_to_num(err), fmt="o", color=c, ms=3, capsize=2)
    ax.set_xticks(xs, [r["view"].replace(",", "\n").replace("roll=", "r").replace("pitch=", "p").replace("yaw=", "y")
                       for r in card["corners"]], fontsize=6)
    ax.set_xlabel("corners")
    ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    h = card["headline"]
    fig.suptitle(f"{card['label']} on {card['protocol']['name']}: ICP-C {fmt(h['icp_c_deg'])}, "
                 f"GAR {fmt(h['gar_icp_c_deg'])} deg (95 % intervals over scenes)", fontsize=9)
    return save_figure(fig, Path(path))


__all__ = ["card_markdown", "fmt", "iv", "write_card_md", "write_card_png"]
