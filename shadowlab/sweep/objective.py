"""Objectives: arithmetic expressions of numeric table columns, parsed safely.

An objective such as ``acne + leak`` or ``mae + 0.1 * visibility_s * 1e3`` is parsed with
:mod:`ast` and only this grammar is accepted: numbers, column names, ``+ - * / **``,
unary ``-``/``+``, parentheses and the functions ``abs sqrt log log10 min max`` (``min``
and ``max`` of two or more arguments, element-wise). Anything else (attributes,
subscripts, strings, comparisons, other calls) is refused before any evaluation; the
expression is evaluated on pandas columns, never by Python's ``eval``.
"""
from __future__ import annotations

import ast
from functools import reduce

import numpy as np

from ..vocab.errors import ParameterError, closest
from .table import pandas

MAX_LENGTH = 1000
FUNCTIONS = {"abs": np.abs, "sqrt": np.sqrt, "log": np.log, "log10": np.log10}
REDUCERS = {"min": np.minimum, "max": np.maximum}
_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_UNARY = {ast.USub: np.negative, ast.UAdd: np.positive}

#: Numeric columns every sweep table has (metrics of shadowlab.measure.metrics.compare, the
#: comparison with the other reference, the contact gap, timings and variation values).
METRIC_COLUMNS = ("acne", "leak", "mae", "rmse", "penumbra_mae", "penumbra_rmse", "edge_mae", "edge_rmse",
                  "edge_misclassified", "penumbra_width", "reference_penumbra_width", "pixels", "covered_pixels",
                  "lit_pixels", "shadowed_pixels", "penumbra_pixels", "edge_pixels", "other_mae", "other_acne",
                  "other_leak", "gap_world", "gap_texels", "acne_ndotl_0_10", "acne_ndotl_10_20",
                  "acne_ndotl_20_35", "acne_ndotl_35_50", "acne_ndotl_50_75", "acne_ndotl_75_100")
TIMING_COLUMNS = ("visibility_s", "metrics_s", "light_pass_s", "camera_pass_s", "reference_s")
VARIATION_COLUMNS = ("view", "azimuth_deg", "elevation_deg", "light_x", "light_y", "light_z", "light_size",
                     "resolution", "image_width", "image_height", "reference_samples", "reference_seed")
KNOWN_COLUMNS = METRIC_COLUMNS + TIMING_COLUMNS + VARIATION_COLUMNS


class Objective:
    """A parsed objective: ``names`` are the columns it reads; :meth:`evaluate` on a DataFrame."""

    def __init__(self, text: str, tree: ast.Expression, names: tuple):
        self.text, self.tree, self.names = text, tree, names

    def evaluate(self, df):
        """The objective of every row (a float Series; NaN where a column is undefined)."""
        pd = pandas()
        missing = [n for n in self.names if n not in df.columns and n not in KNOWN_COLUMNS]
        if missing:
            raise ParameterError(f"objective '{self.text}': column '{missing[0]}' is not in the table"
                                 f"{closest(missing[0], df.columns)}")
        # A known metric no cell defined (e.g. penumbra_mae of hard techniques) is NaN throughout.
        cols = {n: pd.to_numeric(df[n], errors="coerce").astype("float64").to_numpy() if n in df.columns
                else np.full(len(df), np.nan) for n in self.names}
        with np.errstate(all="ignore"):
            value = _eval(self.tree.body, cols)
        return pd.Series(np.broadcast_to(np.asarray(value, dtype=np.float64), (len(df),)), index=df.index)


def parse_objective(text: str, columns) -> Objective:
    """Check ``text`` against the grammar above and ``columns`` (the allowed names)."""
    if not isinstance(text, str) or not text.strip():
        raise ParameterError("the objective is empty: give an expression of metric columns, e.g. 'acne + leak'")
    if len(text) > MAX_LENGTH:
        raise ParameterError(f"the objective is longer than {MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ParameterError(f"objective '{text}': not an expression ({exc.msg})") from None
    allowed = set(columns)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            if node.id in FUNCTIONS or node.id in REDUCERS:
                continue
            if node.id not in allowed:
                raise ParameterError(f"objective '{text}': unknown column '{node.id}'{closest(node.id, allowed)}; "
                                     f"numeric columns include {', '.join(METRIC_COLUMNS[:9])}")
            names.append(node.id)
        elif isinstance(node, ast.Call):
            ok = isinstance(node.func, ast.Name) and not node.keywords and (
                (node.func.id in FUNCTIONS and len(node.args) == 1) or
                (node.func.id in REDUCERS and len(node.args) >= 2))
            if not ok:
                raise ParameterError(f"objective '{text}': only {', '.join(FUNCTIONS)} (one argument) and "
                                     f"{', '.join(REDUCERS)} (two or more) may be called")
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ParameterError(f"objective '{text}': {node.value!r} is not a number")
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _BINARY:
                raise ParameterError(f"objective '{text}': operator {type(node.op).__name__} is not allowed "
                                     "(use + - * / **)")
        elif isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNARY:
                raise ParameterError(f"objective '{text}': operator {type(node.op).__name__} is not allowed")
        elif not isinstance(node, (ast.Expression, ast.Load, ast.operator, ast.unaryop)):
            raise ParameterError(f"objective '{text}': {type(node).__name__} is not allowed (numbers, columns, "
                                 "+ - * / **, parentheses and abs sqrt log log10 min max only)")
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and (node.id in FUNCTIONS or node.id in REDUCERS):
            if not any(isinstance(c, ast.Call) and c.func is node for c in ast.walk(tree)):
                raise ParameterError(f"objective '{text}': '{node.id}' is a function, call it: {node.id}(...)")
    return Objective(text.strip(), tree, tuple(dict.fromkeys(names)))


def _eval(node, cols):
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        return cols[node.id]
    if isinstance(node, ast.BinOp):
        return _BINARY[type(node.op)](_eval(node.left, cols), _eval(node.right, cols))
    if isinstance(node, ast.UnaryOp):
        return _UNARY[type(node.op)](_eval(node.operand, cols))
    args = [_eval(a, cols) for a in node.args]
    if node.func.id in FUNCTIONS:
        return FUNCTIONS[node.func.id](args[0])
    return reduce(REDUCERS[node.func.id], args)
