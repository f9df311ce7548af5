"""Why (object, view) pairs of records are not valid, by reason: the visibility filter, a failed reconstruction,
a served component out of reach, ... -- so that a run that measured little or nothing says why.

Each record's ``error`` (``info["errors"]``, "" for a valid pair) falls in one of :data:`REASONS`, decided by
its text as the env writes it (:func:`rotenv.evaluation.evaluator.object_errors`).
"""
from __future__ import annotations

from collections import Counter

import pandas as pd

#: the reasons, in the order they are listed
REASONS = ("visibility", "transport", "depth source failed", "reconstruction failed",
           "reference reconstruction failed", "no result")


def reason_of(error: str, valid: bool = False) -> str:
    """The reason (one of :data:`REASONS`) a pair with record ``error`` is not valid; "" for a valid one."""
    if valid:
        return ""
    e = error if isinstance(error, str) else ""
    if e.startswith("not visible"):
        return "visibility"
    if "TransportError" in e:
        return "transport"
    if e.startswith("depth source"):
        return "depth source failed"
    if e.startswith("reference reconstruction failed"):
        return "reference reconstruction failed"
    if e.startswith("reconstruction failed"):
        return "reconstruction failed"
    return "no result"


def invalid_breakdown(df: pd.DataFrame) -> list[tuple[str, int, str]]:
    """``(reason, count, most common error text)`` per reason that occurs among the invalid pairs of ``df``,
    most frequent first (ties in :data:`REASONS` order)."""
    if not len(df):
        return []
    errors = df["error"] if "error" in df else pd.Series([""] * len(df), index=df.index)
    counts: dict[str, Counter] = {}
    for err, ok in zip(errors, df["valid"]):
        r = reason_of(err, bool(ok))
        if r:
            counts.setdefault(r, Counter())[err if isinstance(err, str) and err else "(no error text)"] += 1
    out = [(r, sum(c.values()), c.most_common(1)[0][0]) for r, c in counts.items()]
    return sorted(out, key=lambda x: (-x[1], REASONS.index(x[0])))


def _short(text: str, n: int = 200) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def validity_text(df: pd.DataFrame, what: str = "(object, view) pairs") -> str:
    """One paragraph: how many of ``df``'s pairs are valid, and the invalid ones by reason with the most common
    text of each reason other than visibility."""
    n, ok = len(df), int(df["valid"].sum()) if len(df) else 0
    parts = []
    for r, k, top in invalid_breakdown(df):
        parts.append(f"{k} {r}" + ("" if r == "visibility" else f" (e.g. \"{_short(top)}\")"))
    text = f"{ok} of {n} {what} valid"
    return text + (f"; invalid: {'; '.join(parts)}" if parts else "")


def failed_pairs(df: pd.DataFrame) -> int:
    """How many pairs are invalid for a reason other than the visibility filter (a model or a server failed)."""
    return sum(k for r, k, _ in invalid_breakdown(df) if r != "visibility")


__all__ = ["REASONS", "failed_pairs", "invalid_breakdown", "reason_of", "validity_text"]
