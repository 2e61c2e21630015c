"""The report figures: their names and sizes, labels inside the fixed margins, what the map and
the histograms show."""

from __future__ import annotations

from dataclasses import replace
from io import BytesIO

import numpy as np
import pytest

from calibtool.report import plots
from calibtool.report.map_consistency import floor_mask
from calibtool.report.top_down import Grid, count_per_cell
from calibtool.result import CalibrationResult

BUILDERS = {
    "trajectories": plots.trajectories_figure,
    "map": plots.map_figure,
    "residuals": plots.residuals_figure,
    "sigmas": plots.sigmas_figure,
    "convergence": plots.convergence_figure,
}


def _long_names(result: CalibrationResult) -> CalibrationResult:
    """``result`` with a sensor of a long name (long parameter labels, titles and legends)."""
    long = "front_left_depth_camera_lower"
    sensors = {
        long if n == "lidar" else n: replace(s, name=long if n == "lidar" else n)
        for n, s in result.sensors.items()
    }
    assert result.report_data is not None
    data = result.report_data
    rename = {"lidar": long}
    return replace(
        result,
        sensors=sensors,
        report_data=replace(
            data,
            map_before={rename.get(k, k): v for k, v in data.map_before.items()},
            map_after={rename.get(k, k): v for k, v in data.map_after.items()},
            map_times_s={rename.get(k, k): v for k, v in data.map_times_s.items()},
            residuals={**data.residuals, f"plane:{long}": data.residuals["plane"]},
        ),
    )


def test_the_figures_keep_their_names_order_and_sizes(result: CalibrationResult) -> None:
    from matplotlib.image import imread

    assert [k for k, _, _ in plots.FIGURES] == list(BUILDERS)
    pngs = plots.render_figures(result)
    assert list(pngs) == list(BUILDERS)
    for key, png in pngs.items():
        assert png is not None and png.startswith(b"\x89PNG\r\n\x1a\n"), key
        fig = BUILDERS[key](result)
        width_in, height_in = fig.get_size_inches()
        assert imread(BytesIO(png)).shape[:2] == (round(height_in * plots.DPI), round(width_in * plots.DPI))


@pytest.mark.parametrize("key", list(BUILDERS))
@pytest.mark.parametrize("names", ["short", "long"])
def test_everything_drawn_lies_inside_its_figure(result: CalibrationResult, key: str, names: str) -> None:
    """The margins are fixed, not measured: no title, label or legend may be cut off."""
    fig = BUILDERS[key](result if names == "short" else _long_names(result))
    fig.canvas.draw()
    drawn = fig.get_tightbbox(fig.canvas.get_renderer())  # inches, everything drawn
    width_in, height_in = fig.get_size_inches()
    tol = 1.0 / plots.DPI
    assert drawn.x0 >= -tol and drawn.y0 >= -tol, (key, drawn.bounds)
    assert drawn.x1 <= width_in + tol and drawn.y1 <= height_in + tol, (
        key,
        drawn.bounds,
        width_in,
        height_in,
    )


def test_log_axes_are_labelled_in_plain_text(result: CalibrationResult) -> None:
    for fig in (plots.sigmas_figure(result), plots.convergence_figure(result)):
        fig.canvas.draw()
        labels = [t.get_text() for ax in fig.axes for t in ax.get_yticklabels(which="both") if t.get_text()]
        assert labels and not any("$" in s for s in labels)


def _images(fig) -> list:
    return [im for ax in fig.axes for im in ax.get_images()]


def test_map_shows_every_point_off_the_floor_coloured_by_its_latest_time(result: CalibrationResult) -> None:
    data = result.report_data
    assert data is not None
    fig = plots.map_figure(result)
    images = _images(fig)
    assert len(images) == 4  # two sensors, before and after
    t_max = max(float(t.max()) for t in data.map_times_s.values())
    for im in images:
        assert im.norm.vmin == 0.0 and im.norm.vmax == pytest.approx(t_max)
    # rows: sensors sorted (kinect, lidar); columns: before, after
    for im, (clouds, name) in zip(
        images,
        [
            (data.map_before, "kinect"),
            (data.map_after, "kinect"),
            (data.map_before, "lidar"),
            (data.map_after, "lidar"),
        ],
        strict=True,
    ):
        pts = clouds[name]
        keep = floor_mask(pts)
        shown = np.ma.getdata(im.get_array())[~np.ma.getmaskarray(im.get_array())]
        assert shown.max() == pytest.approx(float(data.map_times_s[name][keep].max()))
        left, right, bottom, top = im.get_extent()
        assert left < pts[keep, 0].min() and right > pts[keep, 0].max()
        assert bottom < pts[keep, 1].min() and top > pts[keep, 1].max()
    assert fig.axes[-1].get_ylabel() == "keyframe time since the log start [s]"  # the colour bar


def test_map_without_times_draws_each_cell_as_opaque_as_its_points_overlapping(
    result: CalibrationResult,
) -> None:
    assert result.report_data is not None
    untimed = replace(result, report_data=replace(result.report_data, map_times_s={}))
    fig = plots.map_figure(untimed)
    images = _images(fig)
    assert len(images) == 4 and all(
        ax.get_ylabel() != "keyframe time since the log start [s]" for ax in fig.axes
    )
    pts = result.report_data.map_after["lidar"]
    keep = floor_mask(pts)
    rgba = np.asarray(images[3].get_array())
    left, right, bottom, _ = images[3].get_extent()
    grid = Grid(left, bottom, (right - left) / rgba.shape[1], rgba.shape[:2])
    counts = count_per_cell(grid, pts[keep, :2])
    assert counts.sum() == np.count_nonzero(keep)  # every point off the floor, none subsampled away
    assert np.allclose(rgba[..., 3], 1.0 - (1.0 - plots.UNTIMED_ALPHA) ** counts)


def test_residual_histograms_count_every_finite_residual(result: CalibrationResult) -> None:
    assert result.report_data is not None
    values = np.concatenate([result.report_data.residuals["plane"], [np.nan, np.inf]])
    data = replace(result.report_data, residuals={"plane": values})
    fig = plots.residuals_figure(replace(result, report_data=data))
    (ax,) = fig.axes
    (steps,) = ax.patches
    counts, _ = np.histogram(values[np.isfinite(values)], bins=20)
    assert np.array_equal(steps.get_data().values, counts)
    assert ax.get_title().startswith("plane:\nN=400, RMS=")


def test_sigma_panels_draw_a_tolerance_line_over_each_bar(result: CalibrationResult) -> None:
    from matplotlib.collections import LineCollection

    from calibtool.result import display_value

    fig = plots.sigmas_figure(result)
    assert result.report_data is not None
    for ax in fig.axes:
        labels = [t.get_text() for t in ax.get_xticklabels()]
        params = {p.label: p for p in result.parameters() if p.label in labels}
        (lines,) = [c for c in ax.collections if isinstance(c, LineCollection)]
        got = {(round(float(s[:, 0].mean())), float(s[0, 1])) for s in lines.get_segments()}
        want = {
            (labels.index(label), display_value(tol, p.unit)[0])
            for label, p in params.items()
            if (tol := result.report_data.tolerance(p.owner, p.name)) is not None
        }
        assert want and got == want


def test_histogram_panels_keep_few_ticks(result: CalibrationResult) -> None:
    fig = plots.residuals_figure(result)
    fig.canvas.draw()
    for ax in fig.axes:
        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            shown = [v for v in axis.get_majorticklocs() if lo <= v <= hi]
            assert 2 <= len(shown) <= plots.SMALL_PANEL_TICKS + 1
