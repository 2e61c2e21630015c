"""Random-effects ANOVA tables of a Gauge R&R study (crossed and nested), as Minitab computes them.

Crossed, full model ``y = mu + P_i + O_j + (PO)_ij + e_ijk`` (a parts, b operators, n trials):
part and operator are tested against the part x operator mean square, the interaction against the
repeatability mean square. The interaction is pooled into repeatability when its p-value is
``>= alpha`` (Minitab's rule) unless ``keep_interaction``; the reduced table then tests part and
operator against the pooled error mean square with ``(a-1)(b-1) + ab(n-1)`` degrees of freedom.

Nested ``y = mu + O_j + P(O)_i(j) + e``: operator tested against part(operator), part(operator)
against repeatability.

An F ratio whose denominator mean square is 0 is reported as None (its p-value is 0 when the
numerator is positive, None when both are 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from calibtool.grr.data import CrossedData, NestedData

PART = "part"
OPERATOR = "operator"
INTERACTION = "part:operator"
PART_IN_OPERATOR = "part(operator)"
REPEATABILITY = "repeatability"
TOTAL = "total"


@dataclass(frozen=True)
class AnovaRow:
    """One source of variation: degrees of freedom, sum of squares, mean square, F and p (or None)."""

    df: int
    ss: float
    ms: float | None = None
    f: float | None = None
    p: float | None = None

    def to_dict(self) -> dict[str, float | int | None]:
        """Plain data for grr.json."""
        return {"df": self.df, "ss": self.ss, "ms": self.ms, "f": self.f, "p": self.p}


@dataclass(frozen=True)
class AnovaTable:
    """Rows by source name, in display order."""

    rows: dict[str, AnovaRow]

    def ms(self, source: str) -> float:
        """Mean square of ``source``."""
        value = self.rows[source].ms
        if value is None:
            raise KeyError(f"ANOVA row {source} has no mean square")
        return value

    def df(self, source: str) -> int:
        """Degrees of freedom of ``source``."""
        return self.rows[source].df


@dataclass(frozen=True)
class CrossedAnova:
    """Full and (when the interaction is pooled) reduced tables; ``model`` is the one used."""

    full: AnovaTable
    reduced: AnovaTable | None
    interaction_pooled: bool
    shape: tuple[int, int, int]

    @property
    def model(self) -> AnovaTable:
        """The table the variance components come from."""
        return self.reduced if self.reduced is not None else self.full


@dataclass(frozen=True)
class NestedAnova:
    """The nested table (operator, part(operator), repeatability, total)."""

    table: AnovaTable
    shape: tuple[int, int, int]


def f_test(ms_num: float, df_num: int, ms_den: float, df_den: int) -> tuple[float | None, float | None]:
    """(F, p) of ``ms_num / ms_den`` with (df_num, df_den) degrees of freedom; see module doc for 0."""
    if ms_den <= 0.0:
        return None, (0.0 if ms_num > 0.0 else None)
    f = ms_num / ms_den
    return f, float(stats.f.sf(f, df_num, df_den))


def _row(ss: float, df: int) -> AnovaRow:
    return AnovaRow(df=df, ss=ss, ms=ss / df)


def _tested(row: AnovaRow, den: AnovaRow) -> AnovaRow:
    ms, ms_den = row.ss / row.df, den.ss / den.df
    f, p = f_test(ms, row.df, ms_den, den.df)
    return AnovaRow(df=row.df, ss=row.ss, ms=ms, f=f, p=p)


def _crossed_sums(values: np.ndarray) -> dict[str, AnovaRow]:
    a, b, n = values.shape
    grand = values.mean()
    part_means = values.mean(axis=(1, 2))
    op_means = values.mean(axis=(0, 2))
    cell_means = values.mean(axis=2)
    inter = cell_means - part_means[:, None] - op_means[None, :] + grand
    return {
        PART: _row(float(b * n * np.sum((part_means - grand) ** 2)), a - 1),
        OPERATOR: _row(float(a * n * np.sum((op_means - grand) ** 2)), b - 1),
        INTERACTION: _row(float(n * np.sum(inter**2)), (a - 1) * (b - 1)),
        REPEATABILITY: _row(float(np.sum((values - cell_means[:, :, None]) ** 2)), a * b * (n - 1)),
        TOTAL: AnovaRow(df=a * b * n - 1, ss=float(np.sum((values - grand) ** 2))),
    }


def crossed_anova(data: CrossedData, alpha: float = 0.05, keep_interaction: bool = False) -> CrossedAnova:
    """Full and reduced crossed ANOVA of ``data`` with Minitab's F-tests and pooling rule."""
    s = _crossed_sums(data.values)
    inter = _tested(s[INTERACTION], s[REPEATABILITY])
    full = AnovaTable(
        {
            PART: _tested(s[PART], s[INTERACTION]),
            OPERATOR: _tested(s[OPERATOR], s[INTERACTION]),
            INTERACTION: inter,
            REPEATABILITY: s[REPEATABILITY],
            TOTAL: s[TOTAL],
        }
    )
    pooled = not keep_interaction and (inter.p is None or inter.p >= alpha)
    reduced = None
    if pooled:
        error = _row(inter.ss + s[REPEATABILITY].ss, inter.df + s[REPEATABILITY].df)
        reduced = AnovaTable(
            {
                PART: _tested(s[PART], error),
                OPERATOR: _tested(s[OPERATOR], error),
                REPEATABILITY: error,
                TOTAL: s[TOTAL],
            }
        )
    shape = (int(data.values.shape[0]), int(data.values.shape[1]), data.n_trials)
    return CrossedAnova(full=full, reduced=reduced, interaction_pooled=pooled, shape=shape)


def nested_anova(data: NestedData) -> NestedAnova:
    """Nested ANOVA of ``data`` (parts within operators)."""
    values = data.values
    b, a, n = values.shape
    grand = values.mean()
    op_means = values.mean(axis=(1, 2))
    part_means = values.mean(axis=2)
    op = _row(float(a * n * np.sum((op_means - grand) ** 2)), b - 1)
    part = _row(float(n * np.sum((part_means - op_means[:, None]) ** 2)), b * (a - 1))
    rep = _row(float(np.sum((values - part_means[:, :, None]) ** 2)), a * b * (n - 1))
    table = AnovaTable(
        {
            OPERATOR: _tested(op, part),
            PART_IN_OPERATOR: _tested(part, rep),
            REPEATABILITY: rep,
            TOTAL: AnovaRow(df=a * b * n - 1, ss=float(np.sum((values - grand) ** 2))),
        }
    )
    return NestedAnova(table=table, shape=(b, a, n))
