"""Small inline-SVG plots for self-contained reports (no matplotlib, no external assets).

Each function returns one `<svg>` element as a string. Data are plain sequences of floats; NaNs
are skipped. Colours are CSS strings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from html import escape

__all__ = [
    "Axes",
    "Band",
    "Marker",
    "Series",
    "bar_chart",
    "cdf_plot",
    "histogram",
    "line_plot",
    "nice_ticks",
    "scatter_plot",
]

FONT = "font-family='system-ui,Segoe UI,Helvetica,Arial,sans-serif'"


def nice_ticks(lo: float, hi: float, n: int = 6) -> list[float]:
    """About `n` round tick values covering [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return [0.0]
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(n, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    start = math.ceil(lo / step - 1e-9) * step
    out = []
    v = start
    while v <= hi + step * 1e-6:
        out.append(round(v, 10))
        v += step
    return out


def _fmt(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1000:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.0f}" if float(v).is_integer() else f"{v:.1f}"
    return f"{v:.2f}".rstrip("0").rstrip(".")


@dataclass
class Series:
    """A polyline (or points) in data coordinates."""

    xs: Sequence[float]
    ys: Sequence[float]
    color: str = "#1f6feb"
    label: str = ""
    width: float = 1.8
    points: bool = False
    step: bool = False


@dataclass(frozen=True)
class Band:
    """A vertical band [x0, x1] (e.g. a phase), drawn behind the data."""

    x0: float
    x1: float
    color: str
    label: str = ""
    opacity: float = 0.22
    #: band height as a fraction of the plot, from the bottom (1 = full height)
    height: float = 1.0


@dataclass(frozen=True)
class Marker:
    """A vertical line at x with a short label on top."""

    x: float
    color: str
    label: str = ""
    dash: bool = False


@dataclass
class Axes:
    """Data -> pixel mapping with a frame, ticks and labels."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    width: int = 860
    height: int = 300
    margin: tuple[int, int, int, int] = (28, 20, 44, 58)  # top, right, bottom, left
    x_label: str = ""
    y_label: str = ""
    title: str = ""
    y_ticks: bool = True
    parts: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        x0, x1 = self.x_range
        y0, y1 = self.y_range
        if not x1 > x0:
            self.x_range = (x0, x0 + 1.0)
        if not y1 > y0:
            self.y_range = (y0, y0 + 1.0)

    @property
    def plot_box(self) -> tuple[float, float, float, float]:
        t, r, b, left = self.margin
        return float(left), float(t), float(self.width - r), float(self.height - b)

    def px(self, x: float) -> float:
        x0, x1 = self.x_range
        left, _, right, _ = self.plot_box
        return left + (x - x0) / (x1 - x0) * (right - left)

    def py(self, y: float) -> float:
        y0, y1 = self.y_range
        _, top, _, bottom = self.plot_box
        return bottom - (y - y0) / (y1 - y0) * (bottom - top)

    def band(self, b: Band) -> None:
        left, top, right, bottom = self.plot_box
        xa, xb = max(self.px(b.x0), left), min(self.px(b.x1), right)
        if xb <= xa:
            return
        h = (bottom - top) * b.height
        self.parts.append(
            f"<rect x='{xa:.1f}' y='{bottom - h:.1f}' width='{xb - xa:.1f}' height='{h:.1f}' "
            f"fill='{b.color}' fill-opacity='{b.opacity}'><title>{escape(b.label)}</title></rect>"
        )

    def marker(self, m: Marker, row: int = 0) -> None:
        _, top, _, bottom = self.plot_box
        x = self.px(m.x)
        dash = " stroke-dasharray='4 3'" if m.dash else ""
        self.parts.append(
            f"<line x1='{x:.1f}' y1='{top:.1f}' x2='{x:.1f}' y2='{bottom:.1f}' stroke='{m.color}' "
            f"stroke-width='1.5'{dash}><title>{escape(m.label)}</title></line>"
        )
        if m.label:
            _, _, right, _ = self.plot_box
            near_end = x > right - 6.5 * len(m.label) - 6
            tx, anchor = (x - 3, "end") if near_end else (x + 3, "start")
            self.parts.append(
                f"<text x='{tx:.1f}' y='{top + 11 + 11 * row:.1f}' font-size='10' "
                f"text-anchor='{anchor}' fill='{m.color}' {FONT}>{escape(m.label)}</text>"
            )

    def series(self, s: Series) -> None:
        pts = [
            (self.px(x), self.py(y))
            for x, y in zip(s.xs, s.ys)
            if math.isfinite(x) and math.isfinite(y)
        ]
        if not pts:
            return
        if s.points:
            for x, y in pts:
                self.parts.append(
                    f"<circle cx='{x:.1f}' cy='{y:.1f}' r='3' fill='{s.color}' fill-opacity='0.7'/>"
                )
            return
        if s.step:
            stepped = [pts[0]]
            for (_, ya), (xb, yb) in zip(pts, pts[1:]):
                stepped += [(xb, ya), (xb, yb)]
            pts = stepped
        d = " ".join(f"{x:.1f},{y:.1f}" for x, y in pts)
        self.parts.append(
            f"<polyline points='{d}' fill='none' stroke='{s.color}' stroke-width='{s.width}' "
            "stroke-linejoin='round'/>"
        )

    def rect(self, x0: float, x1: float, y0: float, y1: float, color: str, tip: str = "") -> None:
        xa, xb = sorted((self.px(x0), self.px(x1)))
        ya, yb = sorted((self.py(y0), self.py(y1)))
        self.parts.append(
            f"<rect x='{xa:.1f}' y='{ya:.1f}' width='{max(xb - xa, 0.5):.1f}' "
            f"height='{max(yb - ya, 0.0):.1f}' fill='{color}'><title>{escape(tip)}</title></rect>"
        )

    def text(
        self,
        x: float,
        y: float,
        s: str,
        *,
        size: int = 11,
        color: str = "#333",
        anchor: str = "start",
    ) -> None:
        self.parts.append(
            f"<text x='{self.px(x):.1f}' y='{self.py(y):.1f}' font-size='{size}' fill='{color}' "
            f"text-anchor='{anchor}' {FONT}>{escape(s)}</text>"
        )

    def render(self, legend: Sequence[tuple[str, str]] = ()) -> str:
        left, top, right, bottom = self.plot_box
        out = [
            f"<svg xmlns='http://www.w3.org/2000/svg' width='{self.width}' height='{self.height}' "
            f"viewBox='0 0 {self.width} {self.height}' role='img'>",
            f"<rect x='0' y='0' width='{self.width}' height='{self.height}' fill='white'/>",
        ]
        grid = []
        for v in nice_ticks(*self.y_range, n=5) if self.y_ticks else ():
            if self.y_range[0] - 1e-9 <= v <= self.y_range[1] + 1e-9:
                y = self.py(v)
                grid.append(
                    f"<line x1='{left}' y1='{y:.1f}' x2='{right}' y2='{y:.1f}' stroke='#e5e5e5'/>"
                    f"<text x='{left - 6}' y='{y + 3.5:.1f}' font-size='10' text-anchor='end' "
                    f"fill='#555' {FONT}>{_fmt(v)}</text>"
                )
        for v in nice_ticks(*self.x_range, n=8):
            if self.x_range[0] - 1e-9 <= v <= self.x_range[1] + 1e-9:
                x = self.px(v)
                grid.append(
                    f"<line x1='{x:.1f}' y1='{bottom}' x2='{x:.1f}' y2='{bottom + 4}' "
                    f"stroke='#555'/><text x='{x:.1f}' y='{bottom + 15}' font-size='10' "
                    f"text-anchor='middle' fill='#555' {FONT}>{_fmt(v)}</text>"
                )
        out += grid
        out += self.parts
        out.append(
            f"<rect x='{left}' y='{top}' width='{right - left}' height='{bottom - top}' "
            "fill='none' stroke='#888'/>"
        )
        if self.title:
            ty = 16 if legend and top >= 40 else top - 10
            out.append(
                f"<text x='{left}' y='{ty}' font-size='13' font-weight='600' fill='#222' "
                f"{FONT}>{escape(self.title)}</text>"
            )
        if self.x_label:
            out.append(
                f"<text x='{(left + right) / 2:.1f}' y='{self.height - 8}' font-size='11' "
                f"text-anchor='middle' fill='#333' {FONT}>{escape(self.x_label)}</text>"
            )
        if self.y_label:
            cy = (top + bottom) / 2
            out.append(
                f"<text x='14' y='{cy:.1f}' font-size='11' text-anchor='middle' fill='#333' "
                f"transform='rotate(-90 14 {cy:.1f})' {FONT}>{escape(self.y_label)}</text>"
            )
        x = right
        for label, color in reversed(list(legend)):
            w = 22 + 6.4 * len(label)
            x -= w
            out.append(
                f"<rect x='{x:.1f}' y='{top - 19}' width='10' height='10' fill='{color}'/>"
                f"<text x='{x + 13:.1f}' y='{top - 10}' font-size='10' fill='#333' {FONT}>"
                f"{escape(label)}</text>"
            )
        out.append("</svg>")
        return "".join(out)


def _finite(vals: Sequence[float]) -> list[float]:
    return [float(v) for v in vals if v is not None and math.isfinite(float(v))]


def _range(vals: Sequence[float], *, zero: bool = False, pad: float = 0.05) -> tuple[float, float]:
    v = _finite(vals)
    if not v:
        return (0.0, 1.0)
    lo, hi = min(v), max(v)
    if zero:
        lo = min(lo, 0.0)
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    return (lo - (0 if zero and lo == 0 else pad * span), hi + pad * span)


def line_plot(
    series: Sequence[Series],
    *,
    bands: Sequence[Band] = (),
    markers: Sequence[Marker] = (),
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
    legend: Sequence[tuple[str, str]] = (),
    **axes: object,
) -> str:
    """Lines over time with background bands and vertical markers."""
    xs = [x for s in series for x in s.xs] + [b.x0 for b in bands] + [b.x1 for b in bands]
    ys = [y for s in series for y in s.ys]
    if legend and axes.get("title") and "margin" not in axes:
        axes["margin"] = (44, 20, 44, 58)  # title above, legend below it
    ax = Axes(x_range or _range(xs, pad=0.0), y_range or _range(ys, zero=True), **axes)  # type: ignore[arg-type]
    for b in bands:
        ax.band(b)
    for s in series:
        ax.series(s)
    # labels in up to three rows; a marker whose label fits in none is drawn unlabelled
    row_end = [-math.inf] * 3
    for m in sorted(markers, key=lambda m: m.x):
        x = ax.px(m.x)
        w = 6.0 * len(m.label) + 6
        row = next((r for r in range(3) if row_end[r] < x), None)
        if row is None or not m.label:
            ax.marker(Marker(m.x, m.color, "", m.dash))
            continue
        row_end[row] = x + w
        ax.marker(m, row=row)
    return ax.render(legend)


def histogram(
    values: Sequence[float],
    *,
    bins: int = 20,
    color: str = "#1f6feb",
    x_range: tuple[float, float] | None = None,
    **axes: object,
) -> str:
    """Counts of values in equal bins."""
    v = _finite(values)
    lo, hi = x_range or ((min(v), max(v)) if v else (0.0, 1.0))
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    counts = [0] * bins
    w = (hi - lo) / bins
    for x in v:
        i = min(max(int((x - lo) / w), 0), bins - 1)
        counts[i] += 1
    ax = Axes((lo, hi), (0.0, max(counts + [1]) * 1.08), **axes)  # type: ignore[arg-type]
    for i, c in enumerate(counts):
        if c:
            a, b = lo + i * w, lo + (i + 1) * w
            ax.rect(a + w * 0.04, b - w * 0.04, 0, c, color, f"{_fmt(a)}-{_fmt(b)}: {c}")
    return ax.render()


def cdf_plot(
    values: Sequence[float],
    *,
    color: str = "#1f6feb",
    markers: Sequence[Marker] = (),
    **axes: object,
) -> str:
    """Empirical cumulative distribution (fraction <= x)."""
    v = sorted(_finite(values))
    n = len(v)
    ax = Axes(_range(v, zero=True), (0.0, 1.02), **axes)  # type: ignore[arg-type]
    if n:
        xs = [v[0]] + v
        ys = [0.0] + [(i + 1) / n for i in range(n)]
        ax.series(Series(xs, ys, color=color, step=True))
    for i, m in enumerate(markers):
        ax.marker(m, row=i % 3)
    return ax.render()


def scatter_plot(
    xs: Sequence[float], ys: Sequence[float], *, color: str = "#1f6feb", **axes: object
) -> str:
    """Points (x, y)."""
    xr = _range(xs)
    ax = Axes((xr[0] - 0.5, xr[1] + 0.5), _range(ys, zero=True), **axes)  # type: ignore[arg-type]
    ax.series(Series(xs, ys, color=color, points=True))
    return ax.render()


def bar_chart(
    labels: Sequence[str],
    values: Sequence[float],
    *,
    color: str = "#1f6feb",
    unit: str = "",
    width: int = 860,
    title: str = "",
) -> str:
    """Horizontal bars with their values, one a label."""
    n = len(labels)
    row = 22
    left = 20 + 7 * max([len(s) for s in labels] + [4])
    height = 36 + row * max(n, 1) + 10
    vmax = max(_finite(values) + [1e-9])
    right = width - 90
    out = [
        f"<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' "
        f"viewBox='0 0 {width} {height}' role='img'><rect width='{width}' height='{height}' "
        "fill='white'/>"
    ]
    if title:
        out.append(
            f"<text x='10' y='18' font-size='13' font-weight='600' fill='#222' {FONT}>"
            f"{escape(title)}</text>"
        )
    for i, (lab, val) in enumerate(zip(labels, values)):
        y = 30 + i * row
        w = 0.0 if not math.isfinite(val) else (right - left) * val / vmax
        out.append(
            f"<text x='{left - 6}' y='{y + 14}' font-size='11' text-anchor='end' fill='#333' "
            f"{FONT}>{escape(lab)}</text><rect x='{left}' y='{y + 3}' width='{max(w, 0.5):.1f}' "
            f"height='{row - 6}' fill='{color}'/><text x='{left + w + 5:.1f}' y='{y + 14}' "
            f"font-size='11' fill='#333' {FONT}>{_fmt(val)} {escape(unit)}</text>"
        )
    out.append("</svg>")
    return "".join(out)
