"""Automatic pre-rejection: rules that reject obviously broken takes before a person looks.

A rule set lives in ``DATASET/review.json`` (optional)::

    {"auto_reject": {"min_tracked": 0.8, "min_reachable": null, "max_ik_error_p95_m": null,
                     "max_velocity_limited": null, "min_duration_s": null, "require_success": false}}

Without the file the default applies: a take with less than 80 % of its samples tracked is
rejected. ``"auto_reject": null`` (or ``{}``) switches pre-rejection off. A take that already has a
verdict (a person judged it) is never changed by a rule. The verdict's reason names the rule, e.g.
``auto: tracked 62% < 80% (min_tracked)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

from .errors import ReviewError
from .quality import QualityFlags

RULES_FILE = "review.json"
AUTO_BY = "ardemo-quality"
"""``verdict_by`` of a rule's rejection."""


@dataclass(frozen=True)
class QualityRules:
    """Thresholds of the pre-rejection rules; None switches a rule off (fractions in 0..1, SI)."""

    min_tracked: float | None = 0.8
    min_reachable: float | None = None
    max_ik_error_p95_m: float | None = None
    max_velocity_limited: float | None = None
    min_duration_s: float | None = None
    require_success: bool = False

    @classmethod
    def off(cls) -> "QualityRules":
        return cls(min_tracked=None)

    @classmethod
    def from_json(cls, d: dict | None) -> "QualityRules":
        if not d:
            return cls.off()
        if not isinstance(d, dict):
            raise ReviewError("auto_reject must be an object of rule thresholds (or null).")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ReviewError(f"unknown auto_reject rule(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}.")
        out = {f.name: None for f in fields(cls)}
        out["require_success"] = False
        for k, v in d.items():
            if k == "require_success":
                if not isinstance(v, bool):
                    raise ReviewError("require_success must be true or false.")
            elif v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ReviewError(f"auto_reject rule {k} must be a number or null, not {v!r}.")
            out[k] = v
        return cls(**out)

    def violations(self, q: QualityFlags) -> list[str]:
        """One phrase per rule ``q`` breaks (empty: the take passes); flags that could not be
        computed (None) break no rule except ``require_success``."""
        out: list[str] = []

        def pct(x: float) -> str:
            return f"{100 * x:.0f}%"

        if self.min_tracked is not None and q.tracked_fraction is not None and q.tracked_fraction < self.min_tracked:
            out.append(f"tracked {pct(q.tracked_fraction)} < {pct(self.min_tracked)} (min_tracked)")
        if self.min_reachable is not None and q.reachable_fraction is not None and q.reachable_fraction < self.min_reachable:
            out.append(f"reachable {pct(q.reachable_fraction)} < {pct(self.min_reachable)} (min_reachable)")
        if self.max_ik_error_p95_m is not None and q.ik_error_p95_m is not None and q.ik_error_p95_m > self.max_ik_error_p95_m:
            out.append(f"IK error p95 {1000 * q.ik_error_p95_m:.1f} mm > {1000 * self.max_ik_error_p95_m:.1f} mm (max_ik_error_p95_m)")
        if (self.max_velocity_limited is not None and q.velocity_limited_fraction is not None
                and q.velocity_limited_fraction > self.max_velocity_limited):
            out.append(f"velocity-limited {pct(q.velocity_limited_fraction)} > {pct(self.max_velocity_limited)} (max_velocity_limited)")
        if self.min_duration_s is not None and q.duration_s < self.min_duration_s:
            out.append(f"duration {q.duration_s:.1f} s < {self.min_duration_s:g} s (min_duration_s)")
        if self.require_success and q.success is not True:
            out.append("the replay did not succeed (require_success)")
        return out


def load_rules(dataset_path: str | Path) -> QualityRules:
    """The rules of a dataset: ``DATASET/review.json``'s ``auto_reject``, else the default."""
    f = Path(dataset_path) / RULES_FILE
    if not f.is_file():
        return QualityRules()
    try:
        d = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise ReviewError(f"{f} is not valid JSON.") from None
    if not isinstance(d, dict) or "auto_reject" not in d:
        raise ReviewError(f"{f} must be an object with an auto_reject entry.")
    return QualityRules.from_json(d["auto_reject"])
