"""Issue 34, class 0: the suite passes on any machine. A value recorded on one machine (the
files in ``tests/fixtures``) is compared through :func:`recorded.assert_matches_recorded`, with
a tolerance in ulps and its reason; exact equality with a recorded value says on its line why
no arithmetic can differ (``# recorded-exact: ...``). This file tests the helper and scans
``tests/`` for comparisons that break the rule."""
from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import numpy as np
import pytest
from recorded import assert_matches_recorded, recorded_tolerance

TESTS = Path(__file__).resolve().parent
#: comparisons that are exact or carry their own tolerance instead of the rule's
COMPARERS = {"array_equal", "assert_array_equal", "assert_equal", "allclose", "assert_allclose",
             "isclose", "approx", "assert_array_almost_equal", "assert_almost_equal",
             "array_equiv"}
MARK = "# recorded-exact:"


# ------------------------------------------------------------------ the helper
def test_a_few_ulps_of_the_recorded_magnitude_pass_and_more_fail():
    r = np.array([2.333890327102618, -0.5, 1e-3])
    u = np.spacing(2.333890327102618)
    assert_matches_recorded(r + 4 * u, r, ulps=4, why="test")
    assert_matches_recorded(r, r, ulps=0, why="test")
    with pytest.raises(AssertionError, match=r"ulp"):
        assert_matches_recorded(r + 5 * u, r, ulps=4, why="test")
    with pytest.raises(AssertionError, match="shape"):
        assert_matches_recorded(r[:2], r, ulps=4, why="test")
    with pytest.raises(AssertionError):
        assert_matches_recorded(np.array([np.nan, -0.5, 1e-3]), r, ulps=1e9, why="test")
    assert recorded_tolerance(r, 4) == 4 * u  # scaled by the largest magnitude


def test_a_tolerance_without_its_reason_is_refused():
    with pytest.raises(ValueError, match="reason"):
        assert_matches_recorded(1.0, 1.0, ulps=1, why=" ")


# ------------------------------------------------------------------ the scan
def _recorded_names(tree: ast.Module) -> set[str]:
    """Module-level names bound to a fixture path or to something read from one."""
    names: set[str] = set()
    changed = True
    while changed:
        changed = False
        for node in tree.body:
            if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                    and isinstance(node.targets[0], ast.Name) \
                    and node.targets[0].id not in names and _touches(node.value, names):
                names.add(node.targets[0].id)
                changed = True
    return names


def _touches(node: ast.AST, names: set[str]) -> bool:
    for n in ast.walk(node):
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and "fixtures" in n.value:
            return True
        if isinstance(n, ast.Name) and n.id in names:
            return True
    return False


def violations(source: str, where: str = "<test>") -> list[str]:
    """Every comparison in a function that reads a recorded value and does not follow the
    rule: a call of one of COMPARERS, or ``==``/``!=`` with a recorded operand whose line
    lacks the ``# recorded-exact:`` reason."""
    tree = ast.parse(source)
    lines = source.splitlines()
    names = _recorded_names(tree)
    out = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) \
                or not _touches(fn, names):
            continue
        local = set(names)  # a local bound to a recorded value (``with np.load(F) as data``)
        for n in ast.walk(fn):
            if isinstance(n, ast.withitem) and n.optional_vars is not None \
                    and _touches(n.context_expr, local) and isinstance(n.optional_vars, ast.Name):
                local.add(n.optional_vars.id)
            elif isinstance(n, ast.Assign) and _touches(n.value, local):
                local.update(t.id for t in n.targets if isinstance(t, ast.Name))
        for n in ast.walk(fn):
            if isinstance(n, ast.Call):
                f = n.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if name in COMPARERS:
                    out.append(f"{where}:{n.lineno}: {name}() in {fn.name}, which reads a "
                               "recorded value: use assert_matches_recorded(ulps=, why=)")
            elif isinstance(n, ast.Compare) \
                    and any(isinstance(o, (ast.Eq, ast.NotEq)) for o in n.ops) \
                    and any(_touches(x, local) for x in [n.left, *n.comparators]) \
                    and MARK not in lines[n.lineno - 1]:
                out.append(f"{where}:{n.lineno}: == with a recorded value in {fn.name} "
                           f"without '{MARK} <why>' on its line")
    return out


def test_no_comparison_with_a_recorded_value_breaks_the_rule():
    found = []
    for path in sorted(TESTS.glob("*.py")):
        if path.name in {Path(__file__).name, "recorded.py"}:
            continue
        found += violations(path.read_text(), path.name)
    assert not found, "\n".join(found)


def test_the_scan_finds_the_comparison_that_failed_on_an_amd_cpu():
    """The test of issue 34 as it was (np.array_equal against frozen_mpc.npz) is caught, and
    so are an approx, an unmarked == and a tolerance of its own."""
    planted = textwrap.dedent('''
        FIXTURE = Path(__file__).parent / "fixtures" / "frozen_mpc.npz"
        EXPECTED = json.loads((FIXTURE.parent / "expected.json").read_text())
        def test_a():
            with np.load(FIXTURE) as data:
                assert np.array_equal(log.u, data["u"])
        def test_b():
            assert rmse == pytest.approx(EXPECTED["rmse"], rel=1e-12)
        def test_c():
            assert EXPECTED["rmse"] == rmse
            assert EXPECTED["sha"] == sha  # recorded-exact: a checksum of stored bytes
        def test_d():
            np.testing.assert_allclose(model.step(x), np.array(EXPECTED["gp"]), atol=1e-12)
        def test_unrelated():
            assert np.array_equal(a, b)
        ''')
    got = violations(planted)
    assert {g.split(" in ")[1].split(",")[0].split(" ")[0] for g in got} == \
        {"test_a", "test_b", "test_c", "test_d"}, got
    assert not any(":11:" in g for g in got)  # the marked checksum line passes
