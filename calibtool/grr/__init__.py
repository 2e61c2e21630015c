"""Gauge R&R statistics for calibration studies (pure numpy / scipy).

A study compares repeated calibrations of several *parts* (robots or sensor mountings) by several
*operators* (calibration methods or sessions). Modules, from the inside out:

* :mod:`~calibtool.grr.data`: long rows -> balanced crossed or nested arrays, with every refusal;
* :mod:`~calibtool.grr.anova`, :mod:`~calibtool.grr.components`, :mod:`~calibtool.grr.ci`: the
  ANOVA method (Minitab's conventions), variance components, percentages, ndc, MLS intervals;
* :mod:`~calibtool.grr.xbar_r`, :mod:`~calibtool.grr.constants`: the AIAG Average-and-Range method,
  an independent code path;
* :mod:`~calibtool.grr.verdict`, :mod:`~calibtool.grr.bias`: AIAG acceptance, bias against truth;
* :mod:`~calibtool.grr.analysis`, :mod:`~calibtool.grr.result`: one parameter, a whole study;
* :mod:`~calibtool.grr.longcsv`, :mod:`~calibtool.grr.study`, :mod:`~calibtool.grr.sources`,
  :mod:`~calibtool.grr.urdf`, :mod:`~calibtool.grr.inputs`: the input files.
"""

from calibtool.grr.analysis import GrrSettings, ParameterAnalysis, analyze
from calibtool.grr.ci import CiMethod
from calibtool.grr.components import Tolerance
from calibtool.grr.data import CrossedData, Design, Measurement, NestedData, build_data
from calibtool.grr.inputs import load_input
from calibtool.grr.result import GrrStudyResult, SummaryRow, analyze_study
from calibtool.grr.verdict import Verdict, VerdictLevel

__all__ = [
    "CiMethod",
    "CrossedData",
    "Design",
    "GrrSettings",
    "GrrStudyResult",
    "Measurement",
    "NestedData",
    "ParameterAnalysis",
    "SummaryRow",
    "Tolerance",
    "Verdict",
    "VerdictLevel",
    "analyze",
    "analyze_study",
    "build_data",
    "load_input",
]
