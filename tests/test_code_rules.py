"""The project's code rules, run with the tests (bin/test, .ci/run): lint and DESIGN.md's import rules."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _run(tool: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / tool), *args], cwd=ROOT, capture_output=True, text=True, check=False)


def test_ruff_check_finds_nothing():
    result = _run("ruff", "check", "--no-cache", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_format_leaves_the_tree_as_it_is():
    result = _run("ruff", "format", "--check", "--no-cache", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def test_import_contracts_are_kept():
    result = _run("lint-imports", "--no-cache")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


def test_per_frame_contract_lists_every_per_frame_module():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    per_frame = next(c for c in config["contracts"] if "per-frame" in c["name"])
    offline = {"app", "synth", "__init__"}
    modules = {
        f"opal.{p.stem}"
        for p in (ROOT / "opal").iterdir()
        if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists())) and p.stem not in offline
    }
    assert set(per_frame["source_modules"]) == modules


def test_every_pytest_raises_matches_its_message():
    missing = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "raises"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "pytest"
                and not any(k.arg == "match" for k in node.keywords)
            ):
                missing.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not missing, missing


MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 80  # docstring aside
# over the limits still (issue 25 left them): each entry must stay over, so the list only shrinks;
# opal/clip.py and opal/synth/ are in the frozen splits' render key (benchmarks/splits.py)
KNOWN_LONG = {}


def _long_code() -> set[str]:
    found = set()
    for package in ("opal", "tracking", "mapping", "vocab"):
        for path in sorted((ROOT / package).rglob("*.py")):
            name = str(path.relative_to(ROOT))
            source = path.read_text(encoding="utf-8")
            if len(source.splitlines()) > MAX_MODULE_LINES:
                found.add(name)
            for node in ast.walk(ast.parse(source, name)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    first = node.body[0]
                    has_doc = (
                        isinstance(first, ast.Expr)
                        and isinstance(first.value, ast.Constant)
                        and isinstance(first.value.value, str)
                    )
                    docstring = first.end_lineno - first.lineno + 1 if has_doc else 0
                    if node.end_lineno - node.lineno + 1 - docstring > MAX_FUNCTION_LINES:
                        found.add(f"{name}:{node.name}")
    return found


def test_no_module_over_450_lines_and_no_function_over_80():
    found = _long_code()
    assert found - set(KNOWN_LONG) == set(), "over the limits"
    assert set(KNOWN_LONG) - found == set(), "now within the limits: take them off KNOWN_LONG"
