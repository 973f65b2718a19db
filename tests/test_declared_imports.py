"""Every third-party module the code, the tests, the benchmarks and the missions import is declared in
pyproject.toml (dependencies or an extra), so a fresh ``pip install -e '.[test]'`` has it.

The imports are read with ``ast`` from every file (``import x``, ``from x import y`` at any depth,
``importlib.import_module("x")`` and ``pytest.importorskip("x")`` with a literal name); the
standard library and the repository's own modules are left out; each other module is mapped to
the distributions that provide it (``importlib.metadata.packages_distributions``: ``zenoh`` is
``eclipse-zenoh``, ``serial`` is ``pyserial``).
"""

from __future__ import annotations

import ast
import importlib.metadata
import re
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("heli_sitl", "autopilot", "tests", "bench", "missions")


def _norm(name: str) -> str:
    """A distribution name in its canonical form (PEP 503)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def declared() -> set[str]:
    """The distributions pyproject.toml asks for, in its dependencies and all its extras."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        reqs += extra
    names = set()
    for req in reqs:
        m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", req)
        assert m, f"pyproject.toml: cannot read the requirement {req!r}"
        names.add(_norm(m.group(1)))
    return names


def imported(tree: ast.AST) -> Iterator[tuple[str, int]]:
    """(top-level module, line) of every absolute import in ``tree``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0], node.lineno
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "importorskip") and isinstance(node.args[0].value, str):
                yield node.args[0].value.split(".")[0], node.lineno


def sources() -> list[Path]:
    return sorted(p for d in SCANNED for p in (ROOT / d).rglob("*.py"))


def local_modules(files: list[Path]) -> set[str]:
    """The repository's own importable names: its packages, and the modules outside a package
    (tests, benchmarks and missions import their helpers by file name)."""
    names = {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()}
    return names | {p.stem for p in files if not (p.parent / "__init__.py").is_file()}


def undeclared(
    imports: dict[str, list[str]], declared_dists: set[str], provides: dict[str, list[str]], local: set[str]
) -> list[str]:
    """One line per third-party module whose distribution is not declared."""
    out = []
    for module, where in sorted(imports.items()):
        if module in sys.stdlib_module_names or module in local or module == "__future__":
            continue
        dists = {_norm(d) for d in provides.get(module, [])}
        if not dists:  # not installed: declared under its own name, or unknown
            if _norm(module) not in declared_dists:
                out.append(f"{module} (not installed, not declared) imported at {', '.join(where[:3])}")
        elif not dists & declared_dists:
            out.append(f"{module} (from {', '.join(sorted(dists))}) imported at {', '.join(where[:3])}")
    return out


def scan(files: list[Path]) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for module, line in imported(tree):
            found.setdefault(module, []).append(f"{path.relative_to(ROOT)}:{line}")
    return found


def test_every_third_party_import_is_declared_in_pyproject():
    files = sources()
    assert len(files) > 100 and any(p.parts[-2] == "tests" for p in files)
    problems = undeclared(
        scan(files), declared(), importlib.metadata.packages_distributions(), local_modules(files)
    )
    assert not problems, "imported but not declared in pyproject.toml:\n" + "\n".join(problems)


def test_the_check_finds_an_undeclared_import_under_another_name_and_a_missing_one(tmp_path):
    # as a new reader module or test would bring them: zenoh is provided by eclipse-zenoh, which is
    # declared; pexpect (an installed test client) and pyulog (not installed) are declared here only
    # when pyproject.toml says so
    code = (
        "import zenoh\nfrom pexpect import spawn\n\ndef f():\n    import pyulog.core\n"
        "import importlib\nimportlib.import_module('dask.distributed')\n"
    )
    tree = ast.parse(code)
    found: dict[str, list[str]] = {}
    for module, line in imported(tree):
        found.setdefault(module, []).append(f"new.py:{line}")
    assert set(found) == {"zenoh", "pexpect", "pyulog", "importlib", "dask"}
    provides = {"zenoh": ["eclipse-zenoh"], "pexpect": ["pexpect"]}
    problems = undeclared(found, {"eclipse-zenoh"}, provides, set())
    assert [p.split(" ")[0] for p in problems] == ["dask", "pexpect", "pyulog"]
    assert "new.py:5" in problems[2]
    # declared under their distribution names, all pass; the real pyproject.toml declares pexpect
    assert not undeclared(found, {"eclipse-zenoh", "pexpect", "pyulog", "dask"}, provides, set())
    assert "pexpect" in declared() and "eclipse-zenoh" in declared()
