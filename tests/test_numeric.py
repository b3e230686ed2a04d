"""``common.numeric.ordered_sum`` adds left to right without compensation, and no package whose
results are part of a run, a replay, a sweep row or ``hil reproduce`` sums floats with the builtin
``sum``: CPython 3.12 compensates it (gh-100425), so 3.11, 3.12 and the compiled build would give
different doubles.  The scan runs on every interpreter, so 3.11 catches a new float ``sum`` too.

The rule for a builtin ``sum`` call: its items are integers by their form (an int literal, a
comparison, ``not``, ``len()``, ``int()``, ``bool()``, such a ``sum``, or a conditional of those),
or its start is an int literal (``sum(counts.values(), 0)``: the writer's word that the items are
ints where their form cannot show it).  A float sum is ``ordered_sum``.
"""

from __future__ import annotations

import ast
import functools
import math
import operator
from pathlib import Path
from typing import TypeGuard

import pytest

from common.numeric import ordered_sum

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "drivers", "observers", "supervisor",
            "hil/core", "hil/sim", "hil/record", "hil/reproduce", "hil/sweep")

# Plain and compensated summation give different doubles on these.
DIFFERING = ([1e16, 1.0, -1e16], [0.1] * 10, [1.0, 1e100, 1.0, -1e100])


@pytest.mark.parametrize("values", DIFFERING)
def test_ordered_sum_adds_left_to_right_without_compensation(values: list[float]) -> None:
    plain = functools.reduce(operator.add, values, 0.0)
    assert plain != math.fsum(values)  # the case tells the two apart
    assert ordered_sum(values) == plain
    assert ordered_sum(iter(values)) == plain


def test_ordered_sum_of_nothing_is_a_float_zero() -> None:
    total = ordered_sum([])
    assert total == 0.0 and isinstance(total, float) and math.copysign(1.0, total) == 1.0


def _is_sum(node: ast.AST) -> TypeGuard[ast.Call]:
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "sum"


def _integer_item(node: ast.expr) -> bool:
    """An item that is an integer by its form: a count."""
    if isinstance(node, ast.Constant):
        return type(node.value) in (int, bool)
    if isinstance(node, ast.Compare) or (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not)):
        return True
    if isinstance(node, ast.IfExp):
        return _integer_item(node.body) and _integer_item(node.orelse)
    if _is_sum(node):
        return _integer_sum(node)
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in ("len", "int", "bool"))


def _integer_sum(call: ast.Call) -> bool:
    given = [*call.args[1:], *(k.value for k in call.keywords if k.arg == "start")]
    start = given[0] if given else None
    if isinstance(start, ast.Constant) and type(start.value) is int:
        return True
    items = call.args[0] if call.args else None
    if isinstance(items, (ast.GeneratorExp, ast.ListComp, ast.SetComp)):
        return _integer_item(items.elt)
    if isinstance(items, (ast.List, ast.Tuple, ast.Set)):
        return all(_integer_item(e) for e in items.elts)
    return False


def float_sums(source: str) -> list[int]:
    """The lines of the builtin ``sum`` calls that are not clearly integer sums, and of the name ``sum``
    anywhere else (``map(sum, rows)``: nothing shows what it adds)."""
    tree = ast.parse(source)
    called = {id(n.func) for n in ast.walk(tree) if _is_sum(n)}
    found = {n.lineno for n in ast.walk(tree) if _is_sum(n) and not _integer_sum(n)}
    found |= {n.lineno for n in ast.walk(tree)
              if isinstance(n, ast.Name) and n.id == "sum" and id(n) not in called}
    return sorted(found)


def test_the_float_sum_finder_finds_them() -> None:
    floats = ["sum(xs)", "sum(xs, 0.0)", "sum((x * x for x in xs), 0.0)", "sum(hypot(a, b) for a, b in ps)",
              "sum([0.5, 1])", "sum(1.0 for x in xs)", "sum(n if ok else 0.5 for n in ns)",
              "list(map(sum, rows))"]
    for line in floats:
        assert float_sums(line) == [1], line
    integers = ["sum(1 for x in xs if x > 0)", "sum(len(d) for _, d in q)", "sum(r['n'] == 0 for r in rows)",
                "sum(not f(r) for r in rows)", "sum(bool(r.get('n')) for r in rows)", "sum([1, 2, True])",
                "sum(counts.values(), 0)", "sum(xs, start=0)", "sum(sum(s.errors.values(), 0) for s in ls)",
                "ordered_sum(xs)", "np.sum(a)", "a.sum()"]
    for line in integers:
        assert float_sums(line) == [], line


@pytest.mark.parametrize("package", PACKAGES)
def test_no_run_package_sums_floats_with_the_builtin_sum(package: str) -> None:
    found = [f"{path.relative_to(REPO)}:{line}" for path in sorted((REPO / package).rglob("*.py"))
             for line in float_sums(path.read_text(encoding="utf-8"))]
    assert found == [], ("a builtin sum() that may add floats (use common.numeric.ordered_sum; an int sum "
                         f"whose items' form does not show it gives start 0): {found}")
