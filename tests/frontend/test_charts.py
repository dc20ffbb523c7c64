"""The SVG line chart the pages and the closed-loop bench draw: round y grid lines that enclose the data,
and every x label printed when the labels fit side by side."""

import re

from frontend import charts


def _texts(svg: str) -> list[str]:
    return re.findall(r"<text[^>]*>([^<]*)</text>", svg)


def test_the_y_grid_is_round_numbers_and_its_end_lines_enclose_every_value():
    values = [-42.0, 98.0, 128.0, 897.1, None, 305.0]
    lo, hi, step = charts.nice_range(values, count=5)
    assert (lo, hi, step) == (-200.0, 1000.0, 200.0)
    svg = str(charts.line_chart(series=[charts.Series("online", values, points=True)],
                                x_labels=[str(i) for i in range(len(values))], label="Return",
                                y_min=lo, y_max=hi, y_step=step, y_format="{:.0f}"))  # fmt: skip
    labels = _texts(svg)
    # Both end lines are drawn and labelled, so the highest and lowest points sit inside the grid.
    assert labels[:7] == ["-200", "0", "200", "400", "600", "800", "1000"]


def test_a_flat_or_empty_series_still_gets_an_axis():
    assert charts.nice_range([None, None]) == (0.0, 1.0, 0.25)
    lo, hi, step = charts.nice_range([3.0, 3.0])
    assert lo < 3.0 < hi and step > 0


def test_short_x_labels_all_print_and_long_ones_are_thinned_evenly():
    tenths = [f"{k * 30}k" for k in range(1, 11)]
    svg = str(charts.line_chart(series=[charts.Series("a", [float(k) for k in range(10)])], x_labels=tenths,
                                label="Return", y_min=0, y_max=10, y_step=5))  # fmt: skip
    assert all(t in _texts(svg) for t in tenths)

    long = [f"run {k} · {k * 100} labels" for k in range(1, 11)]
    svg = str(charts.line_chart(series=[charts.Series("a", [float(k) for k in range(10)])], x_labels=long,
                                label="Runs", y_min=0, y_max=10, y_step=5))  # fmt: skip
    shown = [t for t in _texts(svg) if t.startswith("run ")]
    assert len(shown) == 7 and shown[0] == long[0] and shown[-1] == long[-1]
