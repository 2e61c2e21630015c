"""The report directory: its files, grr.json layout, overwrite rules and atomicity."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from grr_fakes import balanced_rows, write_long_csv

from calibtool.errors import OutputError
from calibtool.pipeline.grr import grr_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _two_parameter_csv(tmp_path: Path) -> Path:
    rows = [(*r[:3], "lidar.x", r[3]) for r in balanced_rows(3, 2, 2, seed=1)]
    rows += [(*r[:3], "lidar.yaw", r[3] * 2) for r in balanced_rows(3, 2, 2, seed=2)]
    return write_long_csv(tmp_path / "m.csv", rows, header="part,operator,trial,parameter,value")


def test_report_directory_contents(tmp_path: Path) -> None:
    out = tmp_path / "report"
    calls: list[tuple[str, int, int]] = []
    result = grr_report(_two_parameter_csv(tmp_path), out, tolerance=2.0, progress=lambda *c: calls.append(c))
    assert calls == [
        ("analyse lidar.x", 0, 2),
        ("analyse lidar.yaw", 1, 2),
        ("chart lidar.x", 0, 2),
        ("chart lidar.yaw", 1, 2),
    ]
    assert result.out_dir == out
    assert sorted(p.name for p in out.iterdir()) == ["charts", "grr.html", "grr.json", "grr.md"]
    pngs = sorted(p.name for p in (out / "charts").iterdir())
    assert pngs == ["lidar.x.png", "lidar.yaw.png"]
    assert all((out / "charts" / p).read_bytes().startswith(PNG_MAGIC) for p in pngs)
    md, html = (out / "grr.md").read_text(), (out / "grr.html").read_text()
    for row in result.summary_table():
        assert f"| {row[0]} |" in md and f"| {row[4]} |" in md
    assert "](charts/lidar.x.png)" in md
    assert html.count("data:image/png;base64,") == 2 and 'src="charts/' not in html
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".report")]


def test_grr_json_layout_and_values(aiag: tuple[Path, dict], tmp_path: Path) -> None:
    grr_report(aiag[0], tmp_path / "r", tolerance=8.0, charts=False)
    doc = json.loads((tmp_path / "r" / "grr.json").read_text())
    assert doc["settings"]["alpha"] == 0.05 and doc["settings"]["k"] == 6.0
    assert doc["settings"]["ci_method"] == "mls" and "interaction" in doc["settings"]["conventions"]
    v = doc["parameters"]["value"]
    assert set(v["anova"]["full"]) == {"part", "operator", "part:operator", "repeatability", "total"}
    assert v["anova"]["reduced"]["part:operator"] is None and v["anova"]["interaction_pooled"] is True
    assert v["anova"]["full"]["total"] == {
        "df": 89,
        "ss": pytest.approx(94.6471, abs=5e-4),
        "ms": None,
        "f": None,
        "p": None,
    }
    keys = {"repeatability", "reproducibility", "operator", "part:operator", "total_grr", "part", "total"}
    for section in ("variance_components", "pct_contribution", "pct_study_var", "pct_tolerance"):
        assert set(v[section]) == keys
    assert round(v["pct_study_var"]["total_grr"], 2) == 27.86
    assert round(v["pct_tolerance"]["total_grr"], 2) == 22.68
    assert (v["ndc"], v["xbar_r"]["ndc"]) == (4, 5)
    assert {"ev", "av", "grr", "pv", "tv", "pct_grr", "ndc"} <= set(v["xbar_r"])
    assert v["ci"]["components"]["total_grr"]["sd"] == pytest.approx([0.2351, 1.0334], abs=5e-4)
    assert v["verdict"]["level"] == "unacceptable" and v["verdict"]["metric"] == "pct_tolerance"
    assert doc["summary"][0]["verdict"] == "unacceptable"
    assert doc["provenance"]["inputs"][0]["sha256"] and doc["provenance"]["inputs"][0]["size_bytes"] > 0


def test_undefined_f_is_written_as_null(tmp_path: Path) -> None:
    rows = [
        (p, o, t, p + 0.1 * i + 0.05 * p * i) for p in (1, 2, 3) for i, o in enumerate("AB") for t in (1, 2)
    ]
    grr_report(write_long_csv(tmp_path / "m.csv", rows), tmp_path / "r", charts=False)
    text = (tmp_path / "r" / "grr.json").read_text()
    inter = json.loads(text)["parameters"]["value"]["anova"]["full"]["part:operator"]
    assert inter["f"] is None and inter["p"] == 0.0
    assert "NaN" not in text and "Infinity" not in text


def test_refuses_existing_directory_without_force(tmp_path: Path) -> None:
    src = write_long_csv(tmp_path / "m.csv", balanced_rows())
    out = tmp_path / "r"
    grr_report(src, out, charts=False)
    (out / "stale.txt").write_text("old")
    with pytest.raises(OutputError, match=r"already exists; choose a new --out or pass --force"):
        grr_report(src, out, charts=False)
    grr_report(src, out, charts=False, force=True)
    assert not (out / "stale.txt").exists() and (out / "grr.json").is_file()


def test_force_does_not_replace_a_foreign_directory(tmp_path: Path) -> None:
    src = write_long_csv(tmp_path / "m.csv", balanced_rows())
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "thesis.tex").write_text("precious")
    with pytest.raises(OutputError, match=r"not a Gauge R&R report directory \(no grr.json\)"):
        grr_report(src, tmp_path / "home", force=True, charts=False)
    assert (tmp_path / "home" / "thesis.tex").read_text() == "precious"


def test_failure_leaves_nothing_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import calibtool.report.grr_charts as charts

    def boom(*_: object, **__: object) -> None:
        raise RuntimeError("renderer failed")

    src = write_long_csv(tmp_path / "m.csv", balanced_rows())
    monkeypatch.setattr(charts, "render_chart", boom)
    with pytest.raises(RuntimeError, match="renderer failed"):
        grr_report(src, tmp_path / "r")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv"]
    grr_report(src, tmp_path / "old", charts=False)
    before = (tmp_path / "old" / "grr.json").read_text()
    with pytest.raises(RuntimeError, match="renderer failed"):
        grr_report(src, tmp_path / "old", force=True)
    assert (tmp_path / "old" / "grr.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "old"]
