"""The firmware stays inside MicroPython's subset, and the boards' main.py wire up under the stub modules."""

from __future__ import annotations

import ast
import importlib.util
import pathlib
import subprocess
import sys

import pytest

from firmware.host import install

ROOT = pathlib.Path(__file__).resolve().parents[2] / "firmware"
SOURCES = sorted(p for d in ("common", "ir_transmitter", "motor_board") for p in (ROOT / d).glob("*.py"))
CPYTHON_ONLY = {"typing", "dataclasses", "enum", "abc", "__future__", "collections", "functools", "threading"}


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_cpython_only_constructs(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        assert not isinstance(node, ast.JoinedStr), f"{path.name}:{node.lineno}: f-string"
        assert not isinstance(node, (ast.Match, ast.AnnAssign, ast.AsyncFunctionDef)), f"{path.name}:{node.lineno}"
        if isinstance(node, ast.FunctionDef):
            assert node.returns is None and all(a.annotation is None for a in node.args.args), \
                f"{path.name}:{node.lineno}: annotations"
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            assert not CPYTHON_ONLY & {n.split(".")[0] for n in names}, f"{path.name}:{node.lineno}: {names}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_mpy_cross_compiles_it(path, tmp_path):
    """MicroPython's own compiler (the mpy-cross package of the dev extra) accepts every file."""
    subprocess.run([sys.executable, "-m", "mpy_cross", "-o", str(tmp_path / "out.mpy"), str(path)], check=True)


@pytest.mark.parametrize("board", ["ir_transmitter", "motor_board"])
def test_main_imports_under_the_stub_modules(board):
    install()
    spec = importlib.util.spec_from_file_location(f"{board}_main", ROOT / board / "main.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert callable(module.run)
