"""The fleet report: every flight of a library folder at once (`safeland report DIR`).

Interventions and false positives per flight, the latency distribution across flights, and the
flights ranked by how much they need a look (false negatives, late intrusions, aborts, failsafes,
link gaps, refused files). Built from the library index (`safeland.analysis.library`), so a
second report reads only what changed.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

from safeland.analysis import svg
from safeland.analysis.html import cards, fmt, page, table
from safeland.analysis.library import FlightIndex, FlightSummary, IndexChanges
from safeland.analysis.results import LatencyStats

__all__ = ["FleetReport", "build_fleet_report", "fleet_report", "fleet_report_html"]


@dataclass(frozen=True, slots=True)
class FleetReport:
    """The fleet's flights (ranked: most in need of a look first) and their totals."""

    name: str
    flights: tuple[FlightSummary, ...]

    @property
    def latencies_s(self) -> list[float]:
        """Every response latency of every flight."""
        return [x for f in self.flights for x in f.latencies_s]

    def totals(self) -> dict[str, Any]:
        """Counts over the flights (None figures count 0), the latency distribution."""
        ok = [f for f in self.flights if f.status == "ok"]

        def total(key: str) -> int:
            return sum(int(getattr(f, key) or 0) for f in ok)

        return {
            "flights": len(self.flights),
            "read": len(ok),
            "refused": len(self.flights) - len(ok),
            "formats": dict(sorted(Counter(f.format for f in self.flights).items())),
            "outcomes": dict(sorted(Counter(f.outcome for f in ok).items())),
            "interventions": total("interventions"),
            "false_positives": total("false_positives"),
            "false_negatives": total("false_negatives"),
            "late_intrusions": total("late_intrusions"),
            "aborts": total("aborts"),
            "link_gaps": total("link_gaps"),
            "failsafes": total("failsafes"),
            "with_camera": sum(1 for f in ok if f.has_camera),
            "needs_look": sum(1 for f in self.flights if f.needs_look > 0),
            "latency_s": LatencyStats.of(self.latencies_s).to_json(),
        }

    def to_json(self) -> dict[str, Any]:
        """`{"flights": [{"name", "format", "outcome", "interventions", "latency_p95_s",
        "false_positives", "needs_look", ...}], "totals": {...}}`."""
        return {"flights": [f.fleet_row() for f in self.flights], "totals": self.totals()}

    def summary_line(self) -> str:
        """One line for the terminal."""
        t = self.totals()
        lat = t["latency_s"]
        p95 = f", latency p95 {lat['p95']:.2f} s" if lat["p95"] is not None else ""
        return (
            f"fleet: {t['flights']} flight(s) ({t['refused']} refused), "
            f"{t['interventions']} intervention(s), {t['false_positives']} false positive(s), "
            f"{t['false_negatives']} false negative(s){p95}, {t['needs_look']} need a look"
        )


def build_fleet_report(name: str, summaries: Sequence[FlightSummary]) -> FleetReport:
    """Rank the flights: highest needs-a-look score first, then by name."""
    ranked = sorted(summaries, key=lambda f: (-f.needs_look, f.name))
    return FleetReport(name, tuple(ranked))


def fleet_report(
    root: str | Path,
    *,
    executor: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
) -> tuple[FleetReport, IndexChanges]:
    """Bring the folder's index up to date (new / changed flights read on `executor`) and report.

    Raises:
        InvalidInputError: a bad executor or worker count, or `root` not a folder.
    """
    ix = FlightIndex(root)
    changes = ix.update(executor=executor, workers=workers, ray_address=ray_address)
    return build_fleet_report(Path(root).resolve().name, ix.summaries()), changes


_OK, _BAD, _WARN = "#2da44e", "#cf222e", "#d4a72c"


def _per_flight_plots(r: FleetReport) -> str:
    scored = [f for f in r.flights if f.status == "ok" and f.interventions is not None]
    if not scored:
        return "<p class='note'>No flight with pipeline outputs: no interventions to count.</p>"
    names = [f.name for f in scored]
    return svg.bar_chart(
        names, [float(f.interventions or 0) for f in scored], title="Interventions per flight"
    ) + svg.bar_chart(
        names,
        [float(f.false_positives or 0) for f in scored],
        color=_BAD,
        title="False positives per flight",
    )


def _latency_plots(r: FleetReport) -> str:
    lat = r.latencies_s
    if not lat:
        return "<p class='note'>No response latencies in these flights.</p>"
    st = LatencyStats.of(lat)
    marks = [svg.Marker(1.0, _BAD, "1 s", dash=True)]
    return (
        cards(
            [
                ("latencies", str(st.n)),
                ("p50", fmt(st.p50, "s")),
                ("p95", fmt(st.p95, "s")),
                ("max", fmt(st.max, "s")),
                ("under 1 s", fmt(None if st.under_1s is None else 100 * st.under_1s, "%", 0)),
            ]
        )
        + svg.histogram(lat, bins=20, title="Response latency across flights", x_label="s")
        + svg.cdf_plot(lat, markers=marks, title="Latency CDF", x_label="s", y_label="fraction")
    )


def _ranked_table(r: FleetReport) -> str:
    rows = [
        [
            i + 1,
            f.name,
            f.format,
            f.outcome or f.status,
            fmt(f.duration_s, "s", 1),
            fmt(f.interventions),
            fmt(f.latency_p95_s, "s", 3),
            fmt(f.false_positives),
            fmt(f.false_negatives),
            fmt(f.late_intrusions),
            fmt(f.link_gaps),
            fmt(f.needs_look, "", 1),
            ", ".join(f.look_reasons) or "-",
        ]
        for i, f in enumerate(r.flights)
        if f.status == "ok"
    ]
    head = ["#", "flight", "format", "outcome", "duration", "interventions", "latency p95"]
    head += ["false pos.", "false neg.", "late", "link gaps", "needs a look", "why"]
    return table(head, rows, numeric=(0, 4, 5, 6, 7, 8, 9, 10, 11))


def fleet_report_html(r: FleetReport) -> str:
    """The fleet report page (offline: inline SVG, no URL)."""
    t = r.totals()
    refused = [f for f in r.flights if f.status != "ok"]
    body = (
        f"<h1>SafeLand fleet report</h1><div class='sub'>{escape(r.name)}: "
        f"{t['flights']} flight(s), {t['read']} read, {t['refused']} refused</div>"
        + cards(
            [
                ("flights", str(t["flights"])),
                ("interventions", str(t["interventions"])),
                ("false positives", f"<span class='warn'>{t['false_positives']}</span>"),
                ("false negatives", f"<span class='bad'>{t['false_negatives']}</span>"),
                ("late intrusions", str(t["late_intrusions"])),
                ("link gaps", str(t["link_gaps"])),
                ("need a look", f"<span class='bad'>{t['needs_look']}</span>"),
            ]
        )
        + "<h2>Flights, most in need of a look first</h2>"
        + "<p class='note'>Score: 5 per false negative or unsafe landing, 3 per late intrusion, "
        "2 per abort or failsafe, 1 per false positive or latency over 1 s, 0.5 per link gap "
        "(at most 10 counted), 1.5 for a refused file.</p>"
        + _ranked_table(r)
        + "<h2>Interventions and false positives</h2>"
        + _per_flight_plots(r)
        + "<h2>Response latency across flights</h2>"
        + _latency_plots(r)
        + "<h2>Formats and outcomes</h2>"
        + table(["format", "files"], sorted(t["formats"].items()), numeric=(1,))
        + table(["outcome", "flights"], sorted(t["outcomes"].items()), numeric=(1,))
    )
    if refused:
        body += "<h2>Refused files</h2>" + table(
            ["file", "format", "why"], [[f.name, f.format, f.message] for f in refused]
        )
    return page(f"SafeLand fleet: {r.name}", body)
