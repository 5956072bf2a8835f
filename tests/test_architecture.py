"""The layers hold (issue 13): the core — geometry, kinematics, identify and the stage maths —
imports no shell module and no shell library.

Two independent checks: import-linter's contracts in ``pyproject.toml`` (the static import
graph, indirect imports included), and what a fresh interpreter really loads when it imports
the core (catches imports a static analysis cannot see, and ``__init__`` side effects)."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORE = ("cobot_calib.geometry", "cobot_calib.kinematics", "cobot_calib.identify", "cobot_calib.stages")
SHELL = ("cobot_calib.io", "cobot_calib.config", "cobot_calib.catalog", "cobot_calib.dag", "cobot_calib.tasks",
         "cobot_calib.report", "cobot_calib.cli", "cobot_calib.apps", "cobot_calib.simulate", "cobot_calib.api")
SHELL_LIBRARIES = ("pydantic", "yaml", "click", "pandas", "pyarrow", "dask", "distributed", "rerun",
                   "matplotlib", "rosbags", "yourdfpy", "ompl")


def lint_imports() -> str:
    exe = Path(sys.executable).with_name("lint-imports")
    exe = str(exe) if exe.exists() else shutil.which("lint-imports")
    assert exe, "lint-imports not found: install the test extra (pip install -e '.[test]')"
    return exe


def test_import_linter_contracts_are_kept():
    out = subprocess.run([lint_imports(), "--no-cache", "--no-logo"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout and "BROKEN" not in out.stdout


def loaded_by(code: str) -> set[str]:
    """Module names a fresh interpreter has loaded after running ``code``."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def shell_in(modules: set[str]) -> list[str]:
    return sorted(m for m in modules
                  if m.split(".")[0] in SHELL_LIBRARIES or any(m == s or m.startswith(s + ".") for s in SHELL))


def test_importing_least_squares_loads_no_shell():
    """The reviewer's measurement: importing the least-squares identification loaded pydantic,
    yaml and the catalog (through kinematics → model files)."""
    mods = loaded_by("import cobot_calib.identify.least_squares")
    assert "cobot_calib.identify.least_squares" in mods
    for name in ("pydantic", "yaml", "cobot_calib.catalog", "cobot_calib.config"):
        assert name not in mods, f"importing the core loads {name}"
    assert not shell_in(mods), shell_in(mods)


def test_every_core_module_imports_without_the_shell():
    code = (
        "import importlib, pkgutil\n"
        f"for root in {CORE!r}:\n"
        "    pkg = importlib.import_module(root)\n"
        "    for info in pkgutil.walk_packages(pkg.__path__, root + '.'):\n"
        "        importlib.import_module(info.name)\n")
    mods = loaded_by(code)
    assert {"cobot_calib.geometry.rigid", "cobot_calib.kinematics.pose_error", "cobot_calib.stages.filters",
            "cobot_calib.identify.validation"} <= mods
    assert not shell_in(mods), shell_in(mods)


def test_least_squares_and_validation_do_not_import_each_other():
    """validation sits above least_squares (it refits tool points with it); what both need
    (the socket centres) lives below both."""
    import ast

    def imports(path):
        tree = ast.parse(path.read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | \
               {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}

    ident = ROOT / "cobot_calib" / "identify"
    assert "cobot_calib.identify.validation" not in imports(ident / "least_squares.py")
    assert "cobot_calib.identify.least_squares" in imports(ident / "validation.py")
    assert "cobot_calib.identify.sockets" in imports(ident / "least_squares.py")


def test_every_package_has_an_init():
    """import-linter (grimp) only sees regular packages: a folder of modules without
    ``__init__.py`` (a namespace package) drops out of the import graph, and imports of it from
    the core would go unchecked."""
    missing = sorted(str(d.relative_to(ROOT)) for d in (ROOT / "cobot_calib").rglob("*")
                     if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
                     and not (d / "__init__.py").exists())
    assert not missing, f"packages without __init__.py (invisible to the layers contract): {missing}"
