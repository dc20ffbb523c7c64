"""Server-side SVG charts for the PM dashboard: no JavaScript, drawn from numbers, every mark titled.

Each function returns safe SVG markup sized by its viewBox (it scales to its container).
Text is escaped; a ``<title>`` on each bar, point and line gives its exact value on hover.
"""

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from django.utils.html import escape
from django.utils.safestring import SafeString, mark_safe

INK = "#1d2330"
MUTED = "#667085"
GRID = "#e3e6eb"
ACCENT = "#2f6fed"
OK = "#1a7f4b"
WARN = "#b54708"
ERR = "#c0262d"
PALETTE = {"a": "#2f6fed", "b": "#7c4dff", "equal": "#12a594", "cant_tell": "#98a2b3"}
FONT = 'font-family="system-ui, -apple-system, Segoe UI, Roboto, DejaVu Sans, sans-serif"'


@dataclass
class Series:
    """One line (and/or its points) of a line chart; None values leave a gap."""

    name: str
    values: Sequence[float | None]
    color: str = ACCENT
    line: bool = True
    points: bool = False
    dashed: bool = False
    width: float = 2.0
    titles: Sequence[str] = field(default_factory=list)


def _fmt(value: float, pattern: str) -> str:
    return pattern.format(value)


def _svg(width: int, height: int, label: str, body: list[str]) -> SafeString:
    return mark_safe(
        f'<svg class="chart" viewBox="0 0 {width} {height}" role="img" aria-label="{escape(label)}" '
        f'xmlns="http://www.w3.org/2000/svg" {FONT} font-size="11" preserveAspectRatio="xMidYMid meet">'
        f"<title>{escape(label)}</title>{''.join(body)}</svg>"
    )


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    step = (hi - lo) / (n - 1)
    return [lo + i * step for i in range(n)]


def _x_label_indices(count: int, most: int = 7) -> list[int]:
    """Which of count x labels to print: all of them when they are at most ``most``, else evenly spaced ones."""
    if count <= most:
        return list(range(count))
    step = (count - 1) / (most - 1)
    return sorted({round(i * step) for i in range(most)})


def line_chart(
    *,
    series: Sequence[Series],
    x_labels: Sequence[str],
    label: str,
    y_min: float = 0.0,
    y_max: float = 1.0,
    target: float | None = None,
    target_label: str = "target",
    band: tuple[float, float] | None = None,
    band_label: str = "",
    width: int = 560,
    height: int = 230,
    y_format: str = "{:.1f}",
    x_title: str = "",
    y_step: float | None = None,
) -> SafeString:
    """Lines over a shared x axis, with an optional horizontal target line and shaded band.

    Grid lines fall every ``y_step`` (default 0.1, or 0.2 for ranges wider than 0.8).
    """
    left, right, bottom = 40, 16, 30 + (12 if x_title else 0)
    # The legend: a key per series (and the band), wrapped onto more rows where a row is full.
    keys = [(s, s.name) for s in series] + ([(None, band_label.split(":")[0])] if band is not None else [])
    legend, lx, ly = [], float(left), 12.0
    for s, name in keys:
        w = 34 + 6.2 * len(name)
        if lx > left and lx + w - 10 > width - right:
            lx, ly = float(left), ly + 16
        legend.append((s, name, lx, ly))
        lx += w
    top = 14 + ly
    plot_w, plot_h = width - left - right, height - top - bottom
    count = max(len(x_labels), 1)

    def x(i: int) -> float:
        return left + (plot_w * (i + 0.5) / count)

    def y(v: float) -> float:
        v = min(max(v, y_min), y_max)
        return top + plot_h * (1 - (v - y_min) / (y_max - y_min))

    body = []
    step = y_step or (0.2 if y_max - y_min > 0.8 else 0.1)
    grid = [round(k * step, 6) for k in range(math.ceil(y_min / step - 1e-9), math.floor(y_max / step + 1e-9) + 1)]
    for t in grid:
        body.append(f'<line x1="{left}" x2="{width - right}" y1="{y(t):.1f}" y2="{y(t):.1f}" stroke="{GRID}"/>')
        body.append(
            f'<text x="{left - 6}" y="{y(t) + 4:.1f}" text-anchor="end" fill="{MUTED}">{escape(_fmt(t, y_format))}</text>'
        )
    # Every x label when they fit side by side (about 7 px a character), else at least 7 spread evenly.
    widest = max((len(t) for t in x_labels), default=1)
    for i in _x_label_indices(len(x_labels), most=max(7, int(plot_w // (7 * widest + 10)))):
        body.append(
            f'<text x="{x(i):.1f}" y="{top + plot_h + 18}" text-anchor="middle" fill="{MUTED}">{escape(x_labels[i])}</text>'
        )
    if x_title:
        body.append(
            f'<text x="{left + plot_w / 2:.1f}" y="{height - 4}" text-anchor="middle" fill="{INK}">{escape(x_title)}</text>'
        )
    if band is not None:
        lo, hi = band
        body.append(
            f'<rect class="band" x="{left}" y="{y(hi):.1f}" width="{plot_w}" height="{max(1.0, y(lo) - y(hi)):.1f}" '
            f'fill="{ACCENT}" fill-opacity="0.10"><title>{escape(band_label)}</title></rect>'
        )
    if target is not None:
        body.append(
            f'<path class="target" d="M{left} {y(target):.1f} H{width - right}" stroke="{ERR}" stroke-width="1.5" '
            f'stroke-dasharray="6 4" fill="none"><title>{escape(target_label)}</title></path>'
        )
        body.append(
            f'<text x="{width - right}" y="{y(target) - 5:.1f}" text-anchor="end" fill="{ERR}">{escape(target_label)}</text>'
        )
    for s in series:
        if s.line:
            d, pen_up = [], True
            for i, v in enumerate(s.values):
                if v is None:
                    pen_up = True
                    continue
                d.append(f"{'M' if pen_up else 'L'}{x(i):.1f} {y(v):.1f}")
                pen_up = False
            if d:
                dash = ' stroke-dasharray="4 3"' if s.dashed else ""
                body.append(
                    f'<path class="series" d="{" ".join(d)}" stroke="{s.color}" stroke-width="{s.width}" fill="none" '
                    f'stroke-linejoin="round" stroke-linecap="round"{dash}><title>{escape(s.name)}</title></path>'
                )
        if s.points:
            for i, v in enumerate(s.values):
                if v is None:
                    continue
                title = s.titles[i] if i < len(s.titles) else f"{s.name}: {_fmt(v, y_format)}"
                body.append(
                    f'<circle cx="{x(i):.1f}" cy="{y(v):.1f}" r="3.2" fill="#fff" stroke="{s.color}" stroke-width="1.8">'
                    f"<title>{escape(title)}</title></circle>"
                )
    for s, name, lx, ly in legend:
        if s is None:  # the band's key
            body.append(
                f'<rect x="{lx:.1f}" y="{ly - 5:g}" width="18" height="10" fill="{ACCENT}" fill-opacity="0.12"/>'
            )
        else:
            dash = ' stroke-dasharray="4 3"' if s.dashed else ""
            body.append(f'<path d="M{lx:.1f} {ly:g} h18" stroke="{s.color}" stroke-width="{s.width}"{dash}/>')
            if s.points:
                body.append(
                    f'<circle cx="{lx + 9:.1f}" cy="{ly:g}" r="3" fill="#fff" stroke="{s.color}" stroke-width="1.6"/>'
                )
        body.append(f'<text x="{lx + 24:.1f}" y="{ly + 4:g}" fill="{INK}">{escape(name)}</text>')
    return _svg(width, height, label, body)


def bar_chart(
    *,
    values: Sequence[float],
    x_labels: Sequence[str],
    label: str,
    titles: Sequence[str] = (),
    color: str = ACCENT,
    width: int = 560,
    height: int = 230,
    y_format: str = "{:.0f}",
) -> SafeString:
    """Vertical bars, one per bucket, with a light grid and sparse x labels."""
    left, right, top, bottom = 44, 12, 14, 30
    plot_w, plot_h = width - left - right, height - top - bottom
    ticks = _nice_ticks(max([*values, 1]))
    nice = ticks[-1]
    count = max(len(values), 1)
    slot = plot_w / count
    gap = min(4.0, slot * 0.2)
    body = []
    for t in ticks:
        yy = top + plot_h * (1 - t / nice)
        body.append(f'<line x1="{left}" x2="{width - right}" y1="{yy:.1f}" y2="{yy:.1f}" stroke="{GRID}"/>')
        body.append(
            f'<text x="{left - 6}" y="{yy + 4:.1f}" text-anchor="end" fill="{MUTED}">{escape(_fmt(t, y_format))}</text>'
        )
    for i, v in enumerate(values):
        h = plot_h * v / nice
        title = titles[i] if i < len(titles) else f"{x_labels[i]}: {_fmt(v, y_format)}"
        body.append(
            f'<rect class="bar" x="{left + i * slot + gap / 2:.1f}" y="{top + plot_h - h:.1f}" width="{max(1.0, slot - gap):.1f}" '
            f'height="{h:.1f}" rx="1.5" fill="{color}"><title>{escape(title)}</title></rect>'
        )
    for i in _x_label_indices(len(x_labels), most=8):
        body.append(
            f'<text x="{left + (i + 0.5) * slot:.1f}" y="{height - 10}" text-anchor="middle" fill="{MUTED}">{escape(x_labels[i])}</text>'
        )
    return _svg(width, height, label, body)


def hbar_chart(
    *, rows: Sequence[tuple[str, float, str]], label: str, width: int = 560, row_height: int = 30
) -> SafeString:
    """Horizontal bars (label, value, colour) with the count and share at the end of each bar."""
    left, right = 110, 110
    total = sum(v for _, v, _ in rows) or 1
    hi = max([v for _, v, _ in rows] + [1])
    height = row_height * len(rows) + 8
    body = []
    for i, (name, v, color) in enumerate(rows):
        yy = 4 + i * row_height
        w = (width - left - right) * v / hi
        body.append(
            f'<text x="{left - 10}" y="{yy + row_height / 2 + 4:.1f}" text-anchor="end" fill="{INK}">{escape(name)}</text>'
        )
        body.append(
            f'<rect class="bar" x="{left}" y="{yy + 5}" width="{max(1.0, w):.1f}" height="{row_height - 10}" rx="3" fill="{color}">'
            f"<title>{escape(f'{name}: {v:,.0f} ({v / total:.1%})')}</title></rect>"
        )
        body.append(
            f'<text x="{left + w + 8:.1f}" y="{yy + row_height / 2 + 4:.1f}" fill="{MUTED}">'
            f"{escape(f'{v:,.0f} · {v / total:.0%}')}</text>"
        )
    return _svg(width, height, label, body)


@dataclass
class Point:
    """One dot of a scatter chart."""

    x: float
    y: float
    size: float
    title: str
    color: str = ACCENT
    text: str = ""


def scatter_chart(
    *,
    points: Sequence[Point],
    label: str,
    x_label: str,
    y_label: str,
    x_range: tuple[float, float] = (0.0, 1.0),
    y_range: tuple[float, float] = (0.0, 1.0),
    x_ref: float | None = None,
    y_ref: float | None = None,
    width: int = 560,
    height: int = 260,
) -> SafeString:
    """Dots on two axes (dot area by ``size``), with optional dashed reference lines."""
    left, right, top, bottom = 44, 14, 14, 40
    plot_w, plot_h = width - left - right, height - top - bottom
    (x0, x1), (y0, y1) = x_range, y_range

    def px(v: float) -> float:
        return left + plot_w * (min(max(v, x0), x1) - x0) / (x1 - x0)

    def py(v: float) -> float:
        return top + plot_h * (1 - (min(max(v, y0), y1) - y0) / (y1 - y0))

    body = []
    for t in _ticks(y0, y1):
        body.append(f'<line x1="{left}" x2="{width - right}" y1="{py(t):.1f}" y2="{py(t):.1f}" stroke="{GRID}"/>')
        body.append(f'<text x="{left - 6}" y="{py(t) + 4:.1f}" text-anchor="end" fill="{MUTED}">{t:.0%}</text>')
    for t in _ticks(x0, x1, 6):
        body.append(f'<text x="{px(t):.1f}" y="{height - 24}" text-anchor="middle" fill="{MUTED}">{t:.0%}</text>')
    body.append(
        f'<text x="{left + plot_w / 2:.1f}" y="{height - 6}" text-anchor="middle" fill="{INK}">{escape(x_label)}</text>'
    )
    body.append(
        f'<text x="12" y="{top + plot_h / 2:.1f}" text-anchor="middle" fill="{INK}" '
        f'transform="rotate(-90 12 {top + plot_h / 2:.1f})">{escape(y_label)}</text>'
    )
    if x_ref is not None:
        body.append(
            f'<path d="M{px(x_ref):.1f} {top} V{top + plot_h}" stroke="{WARN}" stroke-dasharray="5 4" fill="none"/>'
        )
    if y_ref is not None:
        body.append(
            f'<path d="M{left} {py(y_ref):.1f} H{width - right}" stroke="{WARN}" stroke-dasharray="5 4" fill="none"/>'
        )
    biggest = max([p.size for p in points] + [1])
    for p in sorted(points, key=lambda p: -p.size):
        r = 3 + 9 * (p.size / biggest) ** 0.5
        body.append(
            f'<circle class="dot" cx="{px(p.x):.1f}" cy="{py(p.y):.1f}" r="{r:.1f}" fill="{p.color}" fill-opacity="0.55" '
            f'stroke="{p.color}" stroke-width="1.2"><title>{escape(p.title)}</title></circle>'
        )
        if p.text:
            anchor, dx = ("end", -r - 4) if px(p.x) > width - 90 else ("start", r + 4)
            body.append(
                f'<text x="{px(p.x) + dx:.1f}" y="{py(p.y) + 4:.1f}" text-anchor="{anchor}" fill="{p.color}">{escape(p.text)}</text>'
            )
    return _svg(width, height, label, body)


def nice_step(span: float, *, count: int = 5, multiples: Sequence[float] = (1, 2, 5)) -> float:
    """A grid step of m x 10^k (m one of multiples, or 10) giving about count lines over span; 0.5 if span is empty."""
    if not span or not math.isfinite(span) or span <= 0:
        return 0.5
    raw = span / count
    power = 10 ** math.floor(math.log10(raw))
    return next(m * power for m in (*multiples, 10) if m * power >= raw)


def nice_range(values: Sequence[float | None], *, count: int = 4) -> tuple[float, float, float]:
    """(low, high, step) for a y axis over values: a nice_step grid whose end lines enclose every value.

    None values are skipped; with none known the range is (0, 1) in quarters, and a flat series gets
    a unit either side.
    """
    known = [v for v in values if v is not None]
    if not known:
        return 0.0, 1.0, 0.25
    lo, hi = min(known), max(known)
    if hi - lo < 1e-9:
        lo, hi = lo - 1.0, hi + 1.0
    step = nice_step(hi - lo, count=count)
    return step * (lo // step), step * -((-hi) // step), step


def _nice_ticks(value: float, n: int = 4) -> list[float]:
    """Round grid values from 0 to at least value: steps of 1, 2, 2.5 or 5 x 10^k, about n of them."""
    if value <= 0:
        return [0.0, 1.0]
    step = nice_step(value, count=n, multiples=(1, 2, 2.5, 5))
    return [i * step for i in range(math.ceil(value / step - 1e-9) + 1)]
