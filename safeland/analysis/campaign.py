"""The campaign report: figures over a `safeland campaign --out RESULTS.json`, beside the paper's.

The figures are `safeland.analysis.results.aggregate_trials` of the trials read back, the same
function the campaign used to write the file's `aggregate`; this module only lays them out (HTML
page, `--json`) with the per-trial series the plots need.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from typing import Any

from safeland.analysis import svg
from safeland.analysis.html import cards, fmt, page, table
from safeland.analysis.results import (
    CampaignAggregate,
    CampaignResults,
    FlaggedTrial,
    all_latencies_s,
    landed_times_s,
    load_results,
)

__all__ = [
    "PAPER",
    "CampaignMetrics",
    "campaign_metrics",
    "campaign_report_html",
    "flagged_text",
    "load_results",
]

#: the SafeLand paper's headline figures
PAPER: dict[str, str] = {
    "success_sim": "200/200 (100%)",
    "success_field": "95%",
    "latency": "sub-second",
    "rate": "1.3-3.2 Hz end to end (Jetson Orin)",
}


@dataclass(frozen=True, slots=True)
class CampaignMetrics:
    """A campaign's figures and the per-trial series of its plots; `to_json()` is `--json`.

    Attributes:
        results: the trials read back and their aggregate (`aggregate_trials`).
        end_to_end_hz: 1 / the mean pipeline time per frame (compute-bound, render excluded).
    """

    results: CampaignResults
    end_to_end_hz: float | None

    @property
    def aggregate(self) -> CampaignAggregate:
        """The campaign's aggregate."""
        return self.results.aggregate

    @property
    def latencies_s(self) -> list[float]:
        """Every intrusion's response latency (pre-empted ones are 0)."""
        return all_latencies_s(self.results.trials)

    @property
    def latency_people(self) -> list[tuple[int, float]]:
        """(people in the trial, latency) for every latency."""
        return [(t.people, v) for t in self.results.trials for v in t.latencies_s]

    @property
    def time_to_land_s(self) -> list[float]:
        """Time to land of the trials that landed (decided scoring)."""
        return landed_times_s(self.results.trials)

    @property
    def fp_per_trial(self) -> list[int]:
        """False-positive interventions of each trial."""
        return [t.false_positive_interventions for t in self.results.trials]

    def to_json(self) -> dict[str, Any]:
        """The aggregate (both success rates, late intrusions and false positives by seed), the
        guard-ring interventions and the end-to-end rate."""
        out = self.aggregate.to_json()
        out["guard_interventions"] = self.aggregate.guard_interventions
        out["end_to_end_hz"] = self.end_to_end_hz
        return out


def campaign_metrics(results: CampaignResults) -> CampaignMetrics:
    """The report's figures of a campaign read by `load_results`."""
    total_ms = results.aggregate.stage_ms_mean.get("total")
    e2e = 1000.0 / total_ms if total_ms is not None and total_ms > 0 else None
    return CampaignMetrics(results=results, end_to_end_hz=e2e)


def flagged_text(flagged: Sequence[FlaggedTrial]) -> str:
    """'seed 131 at 30.50 s; seed 7: 2 at 12.30, 40.10 s', or 'none'."""
    if not flagged:
        return "none"
    parts = []
    for f in flagged:
        times = ", ".join(f"{t:.2f}" for t in f.t_s)
        parts.append(
            f"seed {f.seed}"
            + (f": {f.count}" if f.count > 1 else "")
            + (f" at {times} s" if times else "")
        )
    return "; ".join(parts)


def _rate(n: int, total: int) -> str:
    return f"{n}/{total} ({n / total * 100 if total else 0.0:.1f}%)"


# -- the page, section by section ------------------------------------------------------------
def _cards(a: CampaignAggregate) -> str:
    ls = a.response_latency_s
    rate = a.success_rate
    cls = "ok" if rate >= 0.999 else ("warn" if rate >= 0.95 else "bad")
    return cards(
        [
            ("success", f"<span class='{cls}'>{a.successes}/{a.trials}</span>"),
            ("success, strict", f"{a.successes_strict}/{a.trials}"),
            ("unsafe landings", str(a.unsafe_landings)),
            ("intrusions answered", str(ls.n)),
            ("latency p95", fmt(ls.p95, "s")),
            ("time to land p50", fmt(a.time_to_land_s[0], "s", 1)),
            ("false-positive interventions", str(a.false_positive_interventions)),
            ("guard-ring interventions", str(a.guard_interventions)),
            ("late intrusions", str(a.late_intrusions)),
            ("timeouts", str(a.timeouts)),
            ("false negatives", str(a.false_negatives)),
        ]
    )


def _latency_text(a: CampaignAggregate) -> str:
    ls, le = a.response_latency_s, a.response_latency_entered_s
    if ls.under_1s is None:
        return "no intrusion answered"
    text = (
        f"p50 {fmt(ls.p50, 's')}, p95 {fmt(ls.p95, 's')}, max {fmt(ls.max, 's')} over "
        f"{ls.n} intrusions; {ls.under_1s * 100:.0f}% under 1 s"
    )
    preempted = max(ls.n - le.n, 0)
    if preempted:
        text += (
            f" ({preempted} pre-empted, counted as 0: the tree intervened on the person's map "
            "cells before their centre crossed r_safe; the "
            + (
                f"{le.n} that entered first: p50 {fmt(le.p50, 's')}, max {fmt(le.max, 's')})"
                if le.n
                else "others: none)"
            )
        )
    return text


def _beside_paper(c: CampaignMetrics) -> str:
    a = c.aggregate
    rate_ours = (
        f"{c.end_to_end_hz:.1f} Hz compute-bound (1 / mean pipeline time per frame, render "
        "excluded, on the machine that ran the campaign; truth segmenter unless it says "
        "otherwise)"
        if c.end_to_end_hz is not None
        else "not in RESULTS.json (see `safeland bench`)"
    )
    html = "<h2>Beside the paper</h2>" + table(
        ["figure", "SafeLand paper", "this campaign"],
        [
            ["landing success in simulation", PAPER["success_sim"], _rate(a.successes, a.trials)],
            [
                "the same, strict (late intrusions count as failures)",
                "-",
                _rate(a.successes_strict, a.trials),
            ],
            [
                "landing success in the field",
                PAPER["success_field"],
                "not measured (simulation only)",
            ],
            ["response latency", PAPER["latency"], _latency_text(a)],
            ["end-to-end rate", PAPER["rate"], rate_ours],
            ["unsafe landings", "0", str(a.unsafe_landings)],
        ],
    )
    if a.run.wall_s is not None:
        html += f"<p class='note'>Campaign wall time {a.run.wall_s:.1f} s (shared machine).</p>"
    return html


def _latency_plots(c: CampaignMetrics) -> str:
    html = "<h2>Response latency</h2>"
    lat = c.latencies_s
    if not lat:
        return html + "<p class='note'>No intrusion was answered in this campaign.</p>"
    hi = max(max(lat) * 1.05, 1.1)
    html += svg.histogram(
        lat,
        bins=24,
        x_range=(0.0, hi),
        x_label="latency (s)",
        y_label="intrusions",
        title="Latency histogram",
        height=240,
    )
    html += svg.cdf_plot(
        lat,
        markers=[svg.Marker(1.0, "#cf222e", "1 s", dash=True)],
        x_label="latency (s)",
        y_label="fraction <= x",
        title="Latency CDF",
        height=240,
    )
    pairs = c.latency_people
    html += svg.scatter_plot(
        [float(p) for p, _ in pairs],
        [v for _, v in pairs],
        x_label="people in the scene",
        y_label="latency (s)",
        title="Latency against the number of people",
        height=240,
    )
    return html + (
        "<p class='note'>Pre-empted intrusions (an intervention before the person's centre "
        "crossed r_safe) are listed with latency 0.</p>"
    )


def _time_to_land(c: CampaignMetrics) -> str:
    html = "<h2>Time to land</h2>"
    if not c.time_to_land_s:
        return html + "<p class='note'>No trial landed.</p>"
    return html + svg.histogram(
        c.time_to_land_s,
        bins=20,
        x_label="time to land (s)",
        y_label="trials",
        title="Time to land (successful trials)",
        height=240,
    )


def _flagged_table(flagged: Sequence[FlaggedTrial], times: str) -> str:
    return table(
        ["seed", "scene", "people", "outcome", "count", times],
        [
            [f.seed, f.scene, f.people, f.outcome, f.count, ", ".join(f"{t:.2f}" for t in f.t_s)]
            for f in flagged
        ],
        numeric=(0, 2, 4),
    )


def _false_positives(c: CampaignMetrics) -> str:
    a = c.aggregate
    html = "<h2>False-positive interventions</h2>"
    fps = c.fp_per_trial
    if any(fps):
        top = max(fps)
        labels = [f"{k} in a trial" for k in range(top + 1)]
        counts = [float(sum(1 for v in fps if v == k)) for k in range(top + 1)]
        html += svg.bar_chart(
            labels, counts, unit="trials", title="Trials by false-positive interventions"
        )
    html += (
        f"<p class='note'>{a.false_positive_interventions} false-positive interventions in "
        f"total over {a.trials} trials.</p>"
    )
    if a.false_positive_trials:
        html += _flagged_table(a.false_positive_trials, "intervention times (s)")
    return html


def _late_intrusions(a: CampaignAggregate) -> str:
    html = (
        "<h2>Late intrusions</h2><p class='note'>People who walked into the zone after the "
        "commit at the landing altitude, never in view since: the design accepts that risk "
        "below 2 m, so such a trial counts as landed in the success rate and as a failure in "
        "the strict one. An unsafe landing (someone in the zone at the commit) is always a "
        "failure.</p>"
    )
    if not a.late_intrusion_trials:
        return html + "<p class='note'>None.</p>"
    return html + _flagged_table(a.late_intrusion_trials, "entry times (s)")


def _trial_rows(c: CampaignMetrics) -> str:
    rows = [
        [
            t.seed,
            t.scene,
            t.people,
            t.outcome,
            fmt(t.time_to_land_s, "s", 1),
            len(t.interventions),
            t.false_positive_interventions,
            ", ".join(f"{v:.2f}" for v in t.latencies_s) or "-",
        ]
        for t in c.results.trials
    ]
    headers = [
        "seed",
        "scene",
        "people",
        "outcome",
        "time to land",
        "interventions",
        "FP",
        "latencies (s)",
    ]
    return (
        "<details><summary>every trial</summary>"
        + table(headers, rows, numeric=(0, 2, 4, 5, 6))
        + "</details>"
    )


def campaign_report_html(name: str, c: CampaignMetrics) -> str:
    """The campaign report page."""
    a = c.aggregate
    body = (
        f"<h1>SafeLand campaign report</h1><div class='sub'>{escape(name)}</div>"
        + _cards(a)
        + _beside_paper(c)
        + _latency_plots(c)
        + _time_to_land(c)
        + _false_positives(c)
        + _late_intrusions(a)
        + "<h2>Outcomes</h2>"
        + table(["outcome", "trials"], sorted(a.outcomes.items()), numeric=(1,))
        + _trial_rows(c)
    )
    return page(f"SafeLand campaign: {name}", body)
