"""HTML building blocks for self-contained reports: one page, inline CSS, images as data URIs."""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from html import escape
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["Raw", "cards", "fmt", "page", "png_data_uri", "table"]

SVG_NS = "http://www.w3.org/2000/svg"
_CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:920px;
color:#1d1d1f;background:#fafafa;line-height:1.4}
h1{font-size:22px;margin:0 0 4px} h2{font-size:17px;margin:28px 0 8px;border-bottom:1px solid #ddd;
padding-bottom:4px} h3{font-size:14px;margin:14px 0 6px}
.sub{color:#666;font-size:13px} .note{color:#555;font-size:13px;margin:6px 0}
table{border-collapse:collapse;font-size:13px;margin:6px 0;background:white}
th,td{border:1px solid #ddd;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f0f0f0} td.num{text-align:right;font-variant-numeric:tabular-nums}
.cards{display:flex;flex-wrap:wrap;gap:10px;margin:12px 0}
.card{background:white;border:1px solid #ddd;border-radius:6px;padding:8px 12px;min-width:120px}
.card .v{font-size:20px;font-weight:600} .card .k{font-size:12px;color:#666}
.ok{color:#1a7f37} .bad{color:#cf222e} .warn{color:#9a6700}
.snaps{display:flex;flex-wrap:wrap;gap:12px}
.snap{background:white;border:1px solid #ddd;padding:6px;font-size:12px;width:284px}
.snap img{width:280px;height:280px;image-rendering:pixelated}
.legend span{display:inline-block;margin:2px 8px 2px 0;font-size:12px}
.legend i{display:inline-block;width:10px;height:10px;margin-right:4px;vertical-align:-1px}
svg{max-width:100%;height:auto;display:block;margin:6px 0}
details summary{cursor:pointer;font-size:13px;color:#333}
"""


def fmt(v: Any, unit: str = "", nd: int = 2) -> str:
    """A number for a table cell: rounded, '-' for None / NaN."""
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        s = f"{v:.{nd}f}"
    else:
        s = str(v)
    return f"{s} {unit}".strip()


def table(
    headers: Sequence[str], rows: Sequence[Sequence[Any]], *, numeric: Sequence[int] = ()
) -> str:
    """A table; cells are escaped unless they are `Raw`."""
    head = "".join(f"<th>{escape(h)}</th>" for h in headers)
    body = []
    for r in rows:
        cells = []
        for i, c in enumerate(r):
            cls = " class='num'" if i in numeric else ""
            text = c.html if isinstance(c, Raw) else escape(str(c))
            cells.append(f"<td{cls}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def cards(items: Sequence[tuple[str, str]]) -> str:
    """A row of figure cards: (label, value); labels are escaped, values are HTML."""
    return (
        "<div class='cards'>"
        + "".join(
            f"<div class='card'><div class='v'>{v}</div><div class='k'>{escape(k)}</div></div>"
            for k, v in items
        )
        + "</div>"
    )


class Raw:
    """Already-escaped HTML for a table cell."""

    def __init__(self, html: str) -> None:
        self.html = html


def png_data_uri(rgb: npt.NDArray[np.uint8]) -> str:
    """An RGB image (H, W, 3) as a `data:image/png;base64,...` URI."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:  # pragma: no cover - cv2 encodes any uint8 image
        return ""
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def page(title: str, body: str) -> str:
    """A complete HTML document with the report CSS.

    Inline SVG needs no namespace in HTML5; dropping it leaves the page without a single URL.
    """
    body = body.replace(f" xmlns='{SVG_NS}'", "")
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>{body}</body></html>\n"
    )
