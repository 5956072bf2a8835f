"""Installs anywhere (issue 17 items 1-3): the shipped defaults are package data, the project
folder is found from the working directory (or ``--project``), ``pipeline init`` lays out a new
project, and a NON-editable install works from any folder. The two slow tests (a wheel built
by the real build backend into a fresh venv; pip's resolution for the lowest supported Python)
need the network to PyPI and run in CI / ``make test-all``."""
from __future__ import annotations

import fnmatch
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest
import yaml

from cobot_calib import catalog as C
from cobot_calib.cli import main
from cobot_calib.cli.init import SKELETON, init_project, pipeline_yaml_text
from cobot_calib.config import ModelFile, PipelineFile, load_yaml
from cobot_calib.errors import InputError
from cobot_calib.io.models import load_model
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import default_pipeline_config

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


@pytest.fixture
def nowhere(tmp_path, monkeypatch):
    """A working directory in no project, and no ``$PIPELINE_PROJECT``."""
    monkeypatch.setenv(C.PROJECT_ENV, "")          # restored after the test (main() may set it)
    if C.find_project(tmp_path) is not None:
        pytest.skip(f"{tmp_path} lies inside a project folder")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def cli(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


def write_robot(folder: Path, name: str, d1: float) -> Path:
    """A copy of the packaged Panda under another first-joint offset d1 (m)."""
    data = yaml.safe_load(C.packaged("robots", "panda.yaml").read_text())
    data["robot"] = name
    data["joints"][0]["d"] = d1
    path = folder / "configs" / "robots" / f"{name}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# ------------------------------------------------------------------------ package data
def test_every_file_of_the_package_data_is_declared_and_there_is_one_copy():
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["cobot_calib"]
    data = ROOT / "cobot_calib" / "data"
    files = [p.relative_to(ROOT / "cobot_calib").as_posix() for p in data.rglob("*")
             if p.is_file() and "__pycache__" not in p.parts]
    assert files and {"data/simulation.yaml", "data/robots/panda.yaml", "data/plans/screws.yaml"} <= set(files)
    assert [f for f in files if not any(fnmatch.fnmatch(f, pat) for pat in patterns)] == []
    # the checkout's configs/ keeps only its own project config and the examples
    for moved in ("robots", "simulation.yaml", "plans"):
        assert not (ROOT / "configs" / moved).exists(), moved
    # every file the init skeleton names exists
    for src in [*SKELETON.values(), "pipeline.yaml"]:
        assert C.packaged("project", src).is_file(), src
    for robot in C.packaged("robots").glob("*.yaml"):
        assert load_yaml(ModelFile, robot).urdf is None, f"{robot} names a file the package must ship too"


# ------------------------------------------------------------------------ project folder
def test_the_project_is_found_walking_up_from_the_working_directory(nowhere, monkeypatch):
    proj = nowhere / "lab"
    (proj / "configs").mkdir(parents=True)
    deep = proj / "raw" / "s1"
    deep.mkdir(parents=True)
    monkeypatch.chdir(deep)
    assert C.project_root() == proj.resolve()
    cat = C.Catalog.default()
    assert (cat.root, cat.raw, cat.config) == (proj.resolve(), proj.resolve() / "raw",
                                               proj.resolve() / "configs" / "pipeline.yaml")
    # a top-level pipeline.yaml marks a project too, and is its config when configs/ has none
    top = nowhere / "flat"
    (top / "sub").mkdir(parents=True)
    (top / "pipeline.yaml").write_text("robot: panda\n")
    monkeypatch.chdir(top / "sub")
    assert C.Catalog.default().config == top.resolve() / "pipeline.yaml"
    # no project above: the working directory itself
    monkeypatch.chdir(nowhere)
    assert C.project_root() == nowhere


def test_project_option_and_environment_variable(nowhere, monkeypatch):
    proj = nowhere / "lab"
    write_robot(proj, "panda_lab", 0.5)
    assert cli("--project", str(proj), "robots", "--out", str(nowhere / "out")) == 0
    assert os.environ[C.PROJECT_ENV] == str(proj.resolve())          # worker processes inherit it
    names = sorted(p.name for p in (nowhere / "out").iterdir())
    assert "panda_lab" in names and "panda" in names and "aubo_i5" in names
    assert cli("--project", str(nowhere / "missing"), "robots") == 2
    monkeypatch.setenv(C.PROJECT_ENV, str(nowhere / "missing"))
    with pytest.raises(InputError, match="PIPELINE_PROJECT"):
        C.project_root()


def test_robot_names_resolve_in_the_project_first_then_in_the_package(nowhere):
    packaged = load_model("panda")                                   # no project: the packaged one
    assert C.Catalog.default().robot_config("panda") == C.packaged("robots", "panda.yaml")
    write_robot(nowhere, "panda", float(packaged.d[0]) + 0.01)        # the project's shadows it
    (nowhere / "configs" / "robots" / "notes.txt").write_text("not a robot")
    cat = C.Catalog.default()
    assert cat.robot_config("panda") == nowhere / "configs" / "robots" / "panda.yaml"
    assert load_model("panda").d[0] == pytest.approx(packaged.d[0] + 0.01, abs=1e-15)
    assert load_model("aubo_i5").n_joints == 6                         # still found in the package
    stems = [p.stem for p in cat.robot_configs()]
    assert stems == sorted(set(stems)) and {"panda", "panda_craig", "aubo_i5"} <= set(stems)
    assert cat.robot_configs()[stems.index("panda")].parent == nowhere / "configs" / "robots"
    with pytest.raises(InputError, match=r"unknown robot 'ur5'.*aubo_i5, panda, panda_craig"):
        cat.robot_config("ur5")


def test_simulation_config_and_plan_files_resolve_in_the_project_first(nowhere):
    cat = C.Catalog.default()
    assert cat.simulation_config() == C.packaged("simulation.yaml")
    assert cat.plan_file("screws") == cat.plan_file("screws.yaml") == C.packaged("plans", "screws.yaml")
    own = nowhere / "configs" / "plans" / "screws.yaml"
    own.parent.mkdir(parents=True)
    shutil.copy(C.packaged("plans", "screws.yaml"), own)
    shutil.copy(C.packaged("simulation.yaml"), nowhere / "configs" / "simulation.yaml")
    cat = C.Catalog.default()
    assert cat.plan_file("screws") == own and cat.plan_file(own) == own
    assert cat.simulation_config() == nowhere / "configs" / "simulation.yaml"
    with pytest.raises(InputError, match="plan file not found.*screws"):
        cat.plan_file("bolts")


def test_plan_without_ompl_exits_2_with_the_pip_command(nowhere, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ompl" else real(name, *a))
    assert cli("plan") == 2
    err = capsys.readouterr().err
    assert "OMPL" in err and "pip install 'ompl" in err and "[plan]" in err


# ------------------------------------------------------------------------ pipeline init
def test_init_lays_out_a_project_and_refuses_to_overwrite_one(nowhere, capsys):
    lab = nowhere / "lab"
    assert cli("init", str(lab)) == 0
    for rel in ["configs/pipeline.yaml", "configs/robots/README.md", "raw/README.md", "README.md", ".gitignore"]:
        assert (lab / rel).is_file(), rel
    ignored = (lab / ".gitignore").read_text().split()
    assert {"processed/", "reports/"} <= set(ignored)
    # the template: comments, then the defaults of the simulated recordings
    text = (lab / "configs" / "pipeline.yaml").read_text()
    assert text.startswith("#") and "pipeline simulate --small" in text and "raw/<name>/" in text
    cfg = load_simulation_config(C.packaged("simulation.yaml"))
    assert yaml.safe_load(text) == default_pipeline_config(cfg)
    assert load_yaml(PipelineFile, lab / "configs" / "pipeline.yaml").datasets
    # the new folder is the project of everything run inside it
    os.chdir(lab / "raw")
    assert C.project_root() == lab.resolve()
    os.chdir(nowhere)
    # refused: an existing project (exit 2, nothing changed), or any file it would overwrite
    before = text
    capsys.readouterr()
    assert cli("init", str(lab)) == 2
    assert "already a project" in capsys.readouterr().err
    assert (lab / "configs" / "pipeline.yaml").read_text() == before
    other = nowhere / "other"
    other.mkdir()
    (other / "README.md").write_text("mine")
    with pytest.raises(InputError, match="would overwrite.*README.md"):
        init_project(other)
    assert sorted(p.name for p in other.iterdir()) == ["README.md"]
    assert (other / "README.md").read_text() == "mine"
    (nowhere / "afile").write_text("")
    assert cli("init", str(nowhere / "afile")) == 2


def test_init_template_is_valid_yaml_whose_comments_are_only_comments():
    text = pipeline_yaml_text()
    data = yaml.safe_load(text)
    assert set(data) == {"robot", "datasets", "validation"}
    head = text.split("\nrobot:")[0]
    assert all(line.startswith("#") for line in head.splitlines())


# ------------------------------------------------------------------------ slow: real installs
def _pip(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", *args],
                          capture_output=True, text=True, **kw)


@pytest.mark.slow
def test_a_non_editable_install_works_from_any_folder(tmp_path):
    """``pip install <repo>`` (a wheel from the real build backend, no editable hook), then from a
    folder outside the checkout: fk, robots, ``pipeline init``, ``simulate --small``, ``run``.
    The venv reuses this environment's third-party packages through a plain ``.pth`` line (its
    own .pth files, the editable hook among them, are not processed), so nothing is downloaded
    but the build backend."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "cobot_calib", src / "cobot_calib", ignore=shutil.ignore_patterns("__pycache__"))
    out = _pip("wheel", "--no-deps", "-q", "-w", str(tmp_path / "wheel"), str(src))
    assert out.returncode == 0, out.stderr[-3000:]
    wheel = next((tmp_path / "wheel").glob("*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = next((venv / "lib").glob("python3*/site-packages"))
    deps = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "_deps_of_the_test_env.pth").write_text("\n".join(deps) + "\n")
    out = _pip("--python", str(venv / "bin" / "python"), "install", "--no-deps", "-q", str(wheel))
    assert out.returncode == 0, out.stderr[-3000:]

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", C.PROJECT_ENV)}
    env.update(MPLBACKEND="Agg", OMP_NUM_THREADS="1")
    work = tmp_path / "elsewhere"
    work.mkdir()

    def run(*args, cwd=work, code=0):
        res = subprocess.run([str(venv / "bin" / "pipeline"), *args], cwd=cwd, env=env,
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == code, (args, res.stdout[-3000:], res.stderr[-3000:])
        return res

    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import cobot_calib; print(cobot_calib.__file__)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout
    assert Path(where.strip()).is_relative_to(site), where
    assert "robot panda" in run("fk", "--robot", "panda", "--q", "0,0,0,-1.5,0,1.5,0").stdout
    run("robots", "--out", "x")
    assert {p.name for p in (work / "x").iterdir()} >= {"panda", "panda_craig", "aubo_i5"}
    assert (work / "x" / "panda" / "model.urdf").is_file()
    run("init", str(tmp_path / "lab"))
    assert "already a project" in run("init", str(tmp_path / "lab"), code=2).stderr
    lab = tmp_path / "lab"
    run("simulate", "--small", cwd=lab)
    assert len(list((lab / "raw").glob("*/session.yaml"))) >= 10
    # the small preset's RSA is legitimately untrusted (too few samples): --allow-untrusted keeps 0
    res = run("run", "--allow-untrusted", "--quiet", cwd=lab / "raw")       # found walking up
    assert (lab / "reports" / "summary.md").is_file(), res.stdout[-2000:]
    for ds in load_yaml(PipelineFile, lab / "configs" / "pipeline.yaml").datasets:
        assert (lab / "reports" / ds / "model.yaml").is_file(), ds


def _requirements() -> list[str]:
    proj = PYPROJECT["project"]
    extras = proj["optional-dependencies"]
    return [*proj["dependencies"], *extras.get("plan", []), *extras.get("test", [])]


@pytest.mark.slow
def test_the_lowest_supported_python_resolves_every_dependency(tmp_path):
    """pip's resolver, for the lowest Python of ``requires-python`` and wheels only: every
    dependency of the package and of its plan and test extras has a release for it."""
    low = re.fullmatch(r">=\s*(3\.\d+)", PYPROJECT["project"]["requires-python"].strip())
    assert low, "requires-python must be a plain lower bound"
    out = _pip("install", "--dry-run", "--ignore-installed", "--quiet", "--only-binary=:all:",
               "--python-version", low.group(1), "--target", str(tmp_path / "t"),
               "--report", str(tmp_path / "report.json"), *_requirements(), timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    import json

    got = {i["metadata"]["name"].lower() for i in json.loads((tmp_path / "report.json").read_text())["install"]}
    assert {"rerun-sdk", "numpy", "ompl", "dask"} <= got
