"""report.html: self-contained, every figure embedded, status and parameters in words and tables."""

from __future__ import annotations

import base64
import re
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

from calibtool.report.html import report_html
from calibtool.report.plots import FIGURES, render_figures
from calibtool.result import CalibrationResult

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: dict[str, str] = {}
        self.rows = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.images[a["alt"] or ""] = a["src"] or ""
        if tag == "td" and a.get("class") == "name":
            self.rows += 1


def test_report_embeds_every_figure(written: tuple[CalibrationResult, Path]) -> None:
    _, run = written
    text = (run / "report.html").read_text()
    assert len(text) > 50_000
    parser = _Images()
    parser.feed(text)
    assert set(parser.images) == {key for key, _, _ in FIGURES}
    for src in parser.images.values():
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png.startswith(PNG_SIGNATURE) and len(png) > 5_000
    assert not re.search(r'src="(?!data:)', text), "the page must not depend on other files for images"


def test_report_states_status_and_every_parameter(written: tuple[CalibrationResult, Path]) -> None:
    result, run = written
    text = (run / "report.html").read_text()
    assert "Status: degenerate" in text
    assert "z of lidar: no floor seen; stays at its prior" in text
    assert "left at their prior: <code>lidar.z</code>" in text
    assert "only weakly determined: <code>lidar.yaw</code>" in text
    for p in result.parameters():
        assert f'<td class="name">{p.label}</td>' in text
    assert '<tr class="observable over">' in text  # kinect.yaw sigma 0.36 deg > 0.2 deg tolerance
    assert 'href="calibration.yaml"' in text


def test_report_without_plot_data_says_so(result: CalibrationResult) -> None:
    bare = replace(result, trajectories=(), report_data=None, convergence=())
    figures = render_figures(bare)
    assert figures["sigmas"] is not None  # sigmas come from the covariances alone
    assert all(figures[k] is None for k in ("trajectories", "map", "residuals", "convergence"))
    text = report_html(bare, figures, {k: c for k, c, _ in FIGURES})
    assert text.count("No data for this figure.") == 4
    assert text.count("data:image/png;base64,") == 1


def test_figures_rendered_in_processes_are_the_same_bytes(result: CalibrationResult) -> None:
    one = render_figures(result)
    assert render_figures(result, jobs=2) == one
    assert render_figures(result, ["map", "sigmas"], jobs=2) == {k: one[k] for k in ("map", "sigmas")}


def test_figures_with_jobs_are_drawn_in_other_processes(result: CalibrationResult, monkeypatch) -> None:
    import os

    import calibtool.report.plots as plots

    def pid_png(_: CalibrationResult) -> bytes:
        return str(os.getpid()).encode()

    monkeypatch.setattr(plots, "FIGURES", tuple((k, c, pid_png) for k, c, _ in plots.FIGURES))
    assert set(render_figures(result, jobs=1).values()) == {str(os.getpid()).encode()}
    pids = set(render_figures(result, jobs=2).values())
    assert str(os.getpid()).encode() not in pids and 1 <= len(pids) <= 2


def test_map_has_a_panel_pair_per_sensor_coloured_by_time(result: CalibrationResult) -> None:
    from io import BytesIO

    from matplotlib.image import imread

    from calibtool.report.plots import map_png

    def shape(r: CalibrationResult) -> tuple[int, ...]:
        png = map_png(r)
        assert png is not None and png.startswith(PNG_SIGNATURE)
        return imread(BytesIO(png)).shape

    timed = shape(result)
    assert result.report_data is not None
    one = replace(
        result,
        report_data=replace(
            result.report_data,
            map_before={"lidar": result.report_data.map_before["lidar"]},
            map_after={"lidar": result.report_data.map_after["lidar"]},
        ),
    )
    assert timed[0] > 1.8 * shape(one)[0]  # two sensors: two rows of panels
    untimed = replace(result, report_data=replace(result.report_data, map_times_s={}))
    assert map_png(untimed) != map_png(result)  # the times colour the points (and add the colour bar)


def test_report_tables_the_map_residual_in_mm_next_to_the_map(
    written: tuple[CalibrationResult, Path],
) -> None:
    _, run = written
    text = (run / "report.html").read_text()
    table = text[text.index('<div id="map-consistency">') :]
    assert text.index('id="fig-map"') < text.index('<div id="map-consistency">')
    row = table[table.index('<td class="name">lidar</td>') :].split("</tr>")[0]
    assert re.findall(r"<td>([^<]*)</td>", row) == ["41.2", "12.3", "118.0", "31.1", "3987"]
    assert "capped at 250 mm" in table


def test_report_without_map_consistency_has_no_table(result: CalibrationResult) -> None:
    bare = replace(result, map_consistency={})
    text = report_html(bare, {"map": None}, {"map": "map"})
    assert "map-consistency" not in text
