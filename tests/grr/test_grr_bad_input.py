"""Every refused input gives one clear line naming what was expected and what was found."""

from __future__ import annotations

from pathlib import Path

import pytest
from grr_fakes import balanced_rows, write_long_csv

from calibtool.errors import GrrError
from calibtool.grr.analysis import GrrSettings
from calibtool.grr.data import Design, Measurement, ZeroVariationError, build_data
from calibtool.grr.inputs import cli_tolerance, load_input
from calibtool.grr.result import analyze_study
from calibtool.pipeline.grr import grr_analyze


def _analyze(path: Path) -> None:
    grr_analyze(path)


def _one_line(err: pytest.ExceptionInfo[GrrError]) -> None:
    assert "\n" not in str(err.value)


def test_missing_trial_names_the_cell(tmp_path: Path) -> None:
    rows = [r for r in balanced_rows(3, 2, 3) if r[:3] != (3, "B", 3)]
    with pytest.raises(GrrError, match=r"part 3 × operator B has 2 trials, expected 3") as err:
        _analyze(write_long_csv(tmp_path / "m.csv", rows))
    _one_line(err)


def test_extra_trial_and_missing_cell_are_listed(tmp_path: Path) -> None:
    rows = [*balanced_rows(3, 2, 2), (1, "A", 3, 1.0)]
    rows = [r for r in rows if r[:2] != (2, "B")]
    with pytest.raises(GrrError, match=r"part 1 × operator A has 3 trials.*part 2 × operator B has 0 trials"):
        _analyze(write_long_csv(tmp_path / "m.csv", rows))


def test_one_operator(tmp_path: Path) -> None:
    with pytest.raises(GrrError, match=r"at least 2 operators, found 1 \(A\)"):
        _analyze(write_long_csv(tmp_path / "m.csv", balanced_rows(3, 1, 2)))


def test_one_part(tmp_path: Path) -> None:
    with pytest.raises(GrrError, match=r"at least 2 parts, found 1"):
        _analyze(write_long_csv(tmp_path / "m.csv", balanced_rows(1, 2, 2)))


def test_one_trial(tmp_path: Path) -> None:
    with pytest.raises(GrrError, match=r"at least 2 trials per part and operator, found 1"):
        _analyze(write_long_csv(tmp_path / "m.csv", balanced_rows(3, 2, 1)))


def test_constant_values(tmp_path: Path) -> None:
    rows = [(*r[:3], 2.5) for r in balanced_rows(3, 2, 2)]
    with pytest.raises(ZeroVariationError, match=r"all 12 values are equal \(2.5\)"):
        _analyze(write_long_csv(tmp_path / "m.csv", rows))


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity"])
def test_non_finite_value_names_the_line(tmp_path: Path, bad: str) -> None:
    rows = balanced_rows(3, 2, 2)
    rows[4] = (*rows[4][:3], bad)
    with pytest.raises(GrrError, match=rf"m.csv line 6: value '{bad}' is not finite"):
        _analyze(write_long_csv(tmp_path / "m.csv", rows))


def test_text_in_value_column(tmp_path: Path) -> None:
    rows = balanced_rows(3, 2, 2)
    path = tmp_path / "m.csv"
    path.write_text(
        "part,operator,trial,value\n1,A,1,abc\n" + "\n".join(",".join(map(str, r)) for r in rows[1:])
    )
    with pytest.raises(GrrError, match=r"line 2: value 'abc' is not a number; expected a decimal"):
        _analyze(path)


def test_missing_columns(tmp_path: Path) -> None:
    path = write_long_csv(tmp_path / "m.csv", [(1, "A", 0.1)], header="part,op,value")
    with pytest.raises(
        GrrError, match=r"needs columns part, operator, trial, value; missing operator, trial; found part, op"
    ):
        _analyze(path)


def test_study_csv_missing_column(tmp_path: Path) -> None:
    path = write_long_csv(tmp_path / "s.csv", [("r.json", 1, "A")], header="result,part,operator")
    with pytest.raises(
        GrrError, match=r"line 2: empty or missing trial; columns: result,part,operator,trial"
    ):
        _analyze(path)


def test_short_row(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    path.write_text("part,operator,trial,value\n1,A,1,0.5\n1,A\n")
    with pytest.raises(GrrError, match=r"line 3: 2 fields, expected 4"):
        _analyze(path)


def test_empty_and_missing_files(tmp_path: Path) -> None:
    (tmp_path / "e.csv").write_text("")
    with pytest.raises(GrrError, match=r"e.csv is empty"):
        _analyze(tmp_path / "e.csv")
    with pytest.raises(GrrError, match=r"input .*nope.csv not found"):
        _analyze(tmp_path / "nope.csv")
    (tmp_path / "h.csv").write_text("part,operator,trial,value\n")
    with pytest.raises(GrrError, match=r"has a header but no rows"):
        _analyze(tmp_path / "h.csv")


def test_duplicate_trial(tmp_path: Path) -> None:
    rows = balanced_rows(3, 2, 2)
    rows[1] = (*rows[0][:3], 9.0)
    with pytest.raises(GrrError, match=r"part 1 × operator A trial 1 \(2 times\)"):
        _analyze(write_long_csv(tmp_path / "m.csv", rows))


def test_nested_unbalanced() -> None:
    rows = [Measurement(f"{o}{p}", o, str(t), float(p + t)) for o in "AB" for p in range(3) for t in range(2)]
    rows = rows[:-2]  # operator B loses its third part
    with pytest.raises(GrrError, match=r"unbalanced nested study: operator B has 2 parts, expected 3"):
        build_data(rows, design=Design.AUTO)


def test_tolerance_options() -> None:
    with pytest.raises(GrrError, match=r"either a tolerance width .* or a one-sided limit, not both"):
        cli_tolerance(1.0, 2.0)
    with pytest.raises(GrrError, match=r"tolerance width must be a positive number, got -1.0"):
        cli_tolerance(-1.0, None)


def test_one_sided_limit_at_the_mean(tmp_path: Path) -> None:
    rows = [
        (p, o, t, v)
        for p, o, t, v in [
            (1, "A", 1, 1.0),
            (1, "A", 2, 2.0),
            (1, "B", 1, 1.0),
            (1, "B", 2, 2.0),
            (2, "A", 1, 3.0),
            (2, "A", 2, 4.0),
            (2, "B", 1, 3.0),
            (2, "B", 2, 4.0),
        ]
    ]
    with pytest.raises(GrrError, match=r"one-sided tolerance limit 2.5 equals the study mean"):
        grr_analyze(write_long_csv(tmp_path / "m.csv", rows), one_sided=2.5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"alpha": 1.5}, r"alpha must lie in \(0, 1\)"),
        ({"k": 0.0}, r"multiplier k must be positive"),
        ({"ci_level": 1.0}, r"ci_level must lie in \(0, 1\)"),
    ],
)
def test_bad_settings(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(GrrError, match=message):
        GrrSettings(**kwargs)  # type: ignore[arg-type]


def test_unknown_method_name(tmp_path: Path) -> None:
    with pytest.raises(GrrError, match=r"ci_method: mls, satterthwaite"):
        grr_analyze(write_long_csv(tmp_path / "m.csv", balanced_rows()), ci_method="bootstrap")


def test_constant_parameter_is_skipped_in_a_multi_parameter_file(tmp_path: Path) -> None:
    rows = [(*r[:3], "a", r[3]) for r in balanced_rows()] + [(*r[:3], "b", 1.0) for r in balanced_rows()]
    path = write_long_csv(tmp_path / "m.csv", rows, header="part,operator,trial,parameter,value")
    result = analyze_study(load_input(path))
    assert [a.name for a in result.parameters] == ["a"]
    assert result.skipped[0][0] == "b" and "all 12 values are equal" in result.skipped[0][1]
