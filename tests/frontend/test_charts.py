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


def test_a_legend_too_long_for_one_row_wraps_instead_of_running_off_the_chart():
    names = [
        "true reward (3 seeds)",
        "online, fresh runs (3 seeds)",
        "online, runs go on (3 seeds)",
        "mistake (1 seed)",
    ]
    svg = str(charts.line_chart(series=[charts.Series(n, [1.0, 2.0]) for n in names], x_labels=["a", "b"],
                                label="Return", y_min=0, y_max=3, y_step=1, width=560))  # fmt: skip
    keys = {m.group(3): (float(m.group(1)), float(m.group(2)))
            for m in re.finditer(r'<text x="([\d.]+)" y="([\d.]+)" fill="[^"]+">([^<]*)</text>', svg)}  # fmt: skip
    assert set(names) <= set(keys)
    assert all(keys[n][0] + 6.2 * len(n) <= 560 for n in names)  # each key ends inside the chart
    assert len({keys[n][1] for n in names}) == 2  # on two rows
    # The plot starts below the second row: the top grid line is under the lowest key.
    grid_top = min(float(y) for y in re.findall(r'<line x1="40" x2="544" y1="([\d.]+)"', svg))
    assert grid_top > max(y for _, y in keys.values())
