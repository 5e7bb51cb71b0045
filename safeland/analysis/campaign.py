"""The campaign report: figures over a `safeland campaign --out RESULTS.json`, beside the paper's.

RESULTS.json (issue 3): `{"aggregate": {"trials", "success_rate", "unsafe_landings",
"false_negatives", "false_positive_interventions", "response_latency_s": {...},
"time_to_land_s": {...}, "wall_s"}, "trials": [{"seed", "scene", "people", "outcome",
"time_to_land_s", "interventions", "latencies_s", ...}]}`. Figures are recomputed from the trials
where they can be; the aggregate fills what the trials lack.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from safeland.analysis import svg
from safeland.analysis.html import fmt, page, table
from safeland.core.errors import InvalidInputError

__all__ = [
    "PAPER",
    "CampaignMetrics",
    "campaign_metrics",
    "campaign_report_html",
    "load_results",
]

#: the SafeLand paper's headline figures
PAPER: dict[str, str] = {
    "success_sim": "200/200 (100%)",
    "success_field": "95%",
    "latency": "sub-second",
    "rate": "1.3-3.2 Hz end to end (Jetson Orin)",
}
_SUCCESS = ("landed", "success", "safe_landing", "ok")


@dataclass
class CampaignMetrics:
    """The campaign figures; `to_json()` is the report's `--json` file."""

    trials: int
    successes: int
    success_rate: float
    unsafe_landings: int
    false_negatives: int
    false_positive_interventions: int
    latencies_s: list[float]
    latency_people: list[tuple[int, float]]
    #: latencies of the intrusions whose person entered before the intervention (the rest were
    #: pre-empted: the tree intervened on the person's cells first and they count as 0)
    latencies_entered_s: list[float]
    preempted: int
    time_to_land_s: list[float]
    fp_per_trial: list[int]
    outcomes: dict[str, int]
    end_to_end_hz: float | None
    wall_s: float | None
    rows: list[dict[str, Any]] = field(default_factory=list)
    #: pauses / aborts for a person really in the guard ring around the zone (not false positives)
    guard_interventions: int = 0

    def latency_stats(self, entered: bool = False) -> dict[str, float | int | None]:
        """n, p50, p95, max and the share under one second (all, or entered-only)."""
        a = np.asarray(self.latencies_entered_s if entered else self.latencies_s, dtype=np.float64)
        if a.size == 0:
            return {"n": 0, "p50": None, "p95": None, "max": None, "under_1s": None}
        return {
            "n": int(a.size),
            "p50": float(np.percentile(a, 50)),
            "p95": float(np.percentile(a, 95)),
            "max": float(a.max()),
            "under_1s": float((a < 1.0).mean()),
        }

    def time_stats(self) -> dict[str, float | None]:
        """p50 and p95 of the time to land, seconds."""
        a = np.asarray(self.time_to_land_s, dtype=np.float64)
        if a.size == 0:
            return {"p50": None, "p95": None}
        return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95))}

    def to_json(self) -> dict[str, Any]:
        """The campaign metrics JSON."""
        return {
            "trials": self.trials,
            "success_rate": round(self.success_rate, 4),
            "unsafe_landings": self.unsafe_landings,
            "false_negatives": self.false_negatives,
            "false_positive_interventions": self.false_positive_interventions,
            "response_latency_s": {
                k: (round(v, 4) if isinstance(v, float) else v)
                for k, v in self.latency_stats().items()
            },
            "response_latency_entered_s": {
                k: (round(v, 4) if isinstance(v, float) else v)
                for k, v in self.latency_stats(entered=True).items()
            },
            "preempted_intrusions": self.preempted,
            "time_to_land_s": {
                k: (round(v, 3) if v is not None else None) for k, v in self.time_stats().items()
            },
            "outcomes": self.outcomes,
            "guard_interventions": self.guard_interventions,
            "end_to_end_hz": self.end_to_end_hz,
        }


def load_results(path: str | Path) -> dict[str, Any]:
    """Read and check a campaign RESULTS.json.

    Raises:
        InvalidInputError: unreadable, not JSON, or without `aggregate` and `trials` (one line).
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise InvalidInputError(f"{p}: cannot read ({err.strerror or err})") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InvalidInputError(f"{p}: not a campaign RESULTS.json (invalid JSON: {err})") from err
    if not isinstance(data, dict) or not isinstance(data.get("trials"), list):
        raise InvalidInputError(
            f"{p}: not a campaign RESULTS.json (expected an object with 'aggregate' and 'trials')"
        )
    if not isinstance(data.get("aggregate", {}), dict):
        raise InvalidInputError(f"{p}: 'aggregate' must be an object")
    return data


def _num(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _count(v: Any) -> int:
    if isinstance(v, list):
        return len(v)
    n = _num(v)
    return int(n) if n is not None else 0


def _fp_of(trial: dict[str, Any]) -> int:
    for key in ("false_positive_interventions", "false_positives"):
        if key in trial:
            return _count(trial[key])
    n = 0
    for iv in trial.get("interventions") or ():
        if isinstance(iv, dict) and (iv.get("false_positive") or iv.get("fp")):
            n += 1
    return n


def campaign_metrics(results: dict[str, Any]) -> CampaignMetrics:
    """Figures of a campaign from its RESULTS.json content."""
    agg = results.get("aggregate") or {}
    trials = [t for t in results.get("trials") or () if isinstance(t, dict)]
    n = len(trials) or int(_num(agg.get("trials")) or 0)
    outcomes: dict[str, int] = {}
    successes = 0
    lat: list[float] = []
    lat_people: list[tuple[int, float]] = []
    lat_in: list[float] = []
    has_entered = any("latencies_entered_s" in t for t in trials)
    ttl: list[float] = []
    fps: list[int] = []
    rows = []
    unsafe = fneg = guard = 0
    rates = []
    for t in trials:
        out = str(t.get("outcome", "?"))
        outcomes[out] = outcomes.get(out, 0) + 1
        ok = bool(t.get("success", out in _SUCCESS))
        successes += ok
        people = int(_num(t.get("people")) or 0)
        ls = [v for v in (_num(x) for x in t.get("latencies_s") or ()) if v is not None]
        lat += ls
        lat_people += [(people, v) for v in ls]
        if has_entered:
            lat_in += [
                v for v in (_num(x) for x in t.get("latencies_entered_s") or ()) if v is not None
            ]
        tt = _num(t.get("time_to_land_s"))
        if ok and tt is not None:
            ttl.append(tt)
        fp = _fp_of(t)
        fps.append(fp)
        guard += sum(
            1
            for iv in t.get("interventions") or ()
            if isinstance(iv, dict) and iv.get("cause") == "guard"
        )
        unsafe += int(out == "unsafe_landing" or bool(t.get("unsafe_landing", False)))
        fneg += _count(t.get("false_negatives", 0))
        r = _num(t.get("end_to_end_hz"))
        total_ms = _num((t.get("timings_ms") or {}).get("total"))
        if r is None and total_ms is not None and total_ms > 0:
            r = 1000.0 / total_ms  # compute-bound: one frame's pipeline time, render excluded
        if r is not None:
            rates.append(r)
        rows.append(
            {
                "seed": t.get("seed", ""),
                "scene": t.get("scene", ""),
                "people": people,
                "outcome": out,
                "time_to_land_s": tt,
                "interventions": _count(t.get("interventions", [])),
                "fp": fp,
                "latencies_s": ls,
            }
        )
    if not trials:
        successes = int(round((_num(agg.get("success_rate")) or 0.0) * n))
        unsafe = _count(agg.get("unsafe_landings", 0))
        fneg = _count(agg.get("false_negatives", 0))
    if trials and not any("false_negatives" in t for t in trials):
        fneg = _count(agg.get("false_negatives", 0))  # the trials do not say: the aggregate does
    fp_known = any(
        k in t for t in trials for k in ("false_positive_interventions", "false_positives")
    )
    fp_total = sum(fps) if fp_known or not agg else _count(agg.get("false_positive_interventions"))
    if not has_entered:
        lat_in = list(lat)  # older RESULTS: every latency is an entered one
    preempted = max(len(lat) - len(lat_in), 0)
    e2e = _num(agg.get("end_to_end_hz"))
    stage_total = _num((agg.get("stage_ms_mean") or {}).get("total"))
    if e2e is None and stage_total is not None and stage_total > 0:
        e2e = 1000.0 / stage_total
    if e2e is None and rates:
        e2e = float(np.median(rates))
    return CampaignMetrics(
        trials=n,
        successes=successes,
        success_rate=successes / n if n else 0.0,
        unsafe_landings=unsafe,
        false_negatives=fneg,
        false_positive_interventions=fp_total,
        latencies_s=lat,
        latency_people=lat_people,
        latencies_entered_s=lat_in,
        preempted=preempted,
        time_to_land_s=ttl,
        fp_per_trial=fps,
        outcomes=outcomes,
        end_to_end_hz=e2e,
        wall_s=_num(agg.get("wall_s")),
        rows=rows,
        guard_interventions=guard
        if trials
        else _count((agg.get("interventions_by_cause") or {}).get("guard", 0)),
    )


def campaign_report_html(name: str, c: CampaignMetrics) -> str:
    """The campaign report page."""
    ls, ts = c.latency_stats(), c.time_stats()
    cls = "ok" if c.success_rate >= 0.999 else ("warn" if c.success_rate >= 0.95 else "bad")
    cards = [
        ("success", f"<span class='{cls}'>{c.successes}/{c.trials}</span>"),
        ("unsafe landings", str(c.unsafe_landings)),
        ("intrusions answered", str(ls["n"])),
        ("latency p95", fmt(ls["p95"], "s")),
        ("time to land p50", fmt(ts["p50"], "s", 1)),
        ("false-positive interventions", str(c.false_positive_interventions)),
        ("guard-ring interventions", str(c.guard_interventions)),
        ("timeouts", str(c.outcomes.get("timeout", 0))),
        ("false negatives", str(c.false_negatives)),
    ]
    body = f"<h1>SafeLand campaign report</h1><div class='sub'>{escape(name)}</div>"
    body += "<div class='cards'>" + "".join(
        f"<div class='card'><div class='v'>{v}</div><div class='k'>{escape(k)}</div></div>"
        for k, v in cards
    )
    body += "</div>"
    under = ls["under_1s"]
    lat_ours = (
        f"p50 {fmt(ls['p50'], 's')}, p95 {fmt(ls['p95'], 's')}, max {fmt(ls['max'], 's')} over "
        f"{ls['n']} intrusions; {under * 100:.0f}% under 1 s"
        if isinstance(under, float)
        else "no intrusion answered"
    )
    le = c.latency_stats(entered=True)
    if c.preempted:
        lat_ours += (
            f" ({c.preempted} pre-empted, counted as 0: the tree intervened on the person's map "
            "cells before their centre crossed r_safe; the "
            + (
                f"{le['n']} that entered first: p50 {fmt(le['p50'], 's')}, "
                f"max {fmt(le['max'], 's')})"
                if le["n"]
                else "others: none)"
            )
        )
    rate_ours = (
        f"{c.end_to_end_hz:.1f} Hz compute-bound (1 / mean pipeline time per frame, render "
        "excluded, on the machine that ran the campaign; truth segmenter unless it says "
        "otherwise)"
        if c.end_to_end_hz is not None
        else "not in RESULTS.json (see `safeland bench`)"
    )
    body += "<h2>Beside the paper</h2>" + table(
        ["figure", "SafeLand paper", "this campaign"],
        [
            [
                "landing success in simulation",
                PAPER["success_sim"],
                f"{c.successes}/{c.trials} ({c.success_rate * 100:.1f}%)",
            ],
            [
                "landing success in the field",
                PAPER["success_field"],
                "not measured (simulation only)",
            ],
            ["response latency", PAPER["latency"], lat_ours],
            ["end-to-end rate", PAPER["rate"], rate_ours],
            ["unsafe landings", "0", str(c.unsafe_landings)],
        ],
    )
    if c.wall_s is not None:
        body += f"<p class='note'>Campaign wall time {c.wall_s:.1f} s (shared machine).</p>"
    body += "<h2>Response latency</h2>"
    if c.latencies_s:
        hi = max(max(c.latencies_s) * 1.05, 1.1)
        body += svg.histogram(
            c.latencies_s,
            bins=24,
            x_range=(0.0, hi),
            x_label="latency (s)",
            y_label="intrusions",
            title="Latency histogram",
            height=240,
        )
        body += svg.cdf_plot(
            c.latencies_s,
            markers=[svg.Marker(1.0, "#cf222e", "1 s", dash=True)],
            x_label="latency (s)",
            y_label="fraction <= x",
            title="Latency CDF",
            height=240,
        )
        px = [float(p) for p, _ in c.latency_people]
        py = [v for _, v in c.latency_people]
        body += svg.scatter_plot(
            px,
            py,
            x_label="people in the scene",
            y_label="latency (s)",
            title="Latency against the number of people",
            height=240,
        )
    else:
        body += "<p class='note'>No intrusion was answered in this campaign.</p>"
    body += "<h2>Time to land</h2>"
    if c.time_to_land_s:
        body += svg.histogram(
            c.time_to_land_s,
            bins=20,
            x_label="time to land (s)",
            y_label="trials",
            title="Time to land (successful trials)",
            height=240,
        )
    else:
        body += "<p class='note'>No trial landed.</p>"
    body += "<h2>False-positive interventions</h2>"
    if c.fp_per_trial and any(c.fp_per_trial):
        top = max(c.fp_per_trial)
        labels = [f"{k} in a trial" for k in range(top + 1)]
        counts = [float(sum(1 for v in c.fp_per_trial if v == k)) for k in range(top + 1)]
        body += svg.bar_chart(
            labels, counts, unit="trials", title="Trials by false-positive interventions"
        )
    body += (
        f"<p class='note'>{c.false_positive_interventions} false-positive interventions in "
        f"total over {c.trials} trials.</p>"
    )
    body += "<h2>Outcomes</h2>" + table(
        ["outcome", "trials"], sorted(c.outcomes.items()), numeric=(1,)
    )
    if c.rows:
        rows = [
            [
                r["seed"],
                r["scene"],
                r["people"],
                r["outcome"],
                fmt(r["time_to_land_s"], "s", 1),
                r["interventions"],
                r["fp"],
                ", ".join(f"{v:.2f}" for v in r["latencies_s"]) or "-",
            ]
            for r in c.rows
        ]
        body += (
            "<details><summary>every trial</summary>"
            + table(
                [
                    "seed",
                    "scene",
                    "people",
                    "outcome",
                    "time to land",
                    "interventions",
                    "FP",
                    "latencies (s)",
                ],
                rows,
                numeric=(0, 2, 4, 5, 6),
            )
            + "</details>"
        )
    return page(f"SafeLand campaign: {name}", body)
