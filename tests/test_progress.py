"""Progress display (issue 17 item 5): plain lines off a terminal, the live display's state and
colours, -q / -v, and ``pipeline run --dry-run`` (``runner.explain``: why a task is not cached)."""
from __future__ import annotations

import io
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cobot_calib.catalog import Catalog
from cobot_calib.dag import progress as P
from cobot_calib.dag import runner
from cobot_calib.dag.runner import Context, Task, explain, run_graph, task_line

COLOUR = re.compile(r"\x1b\[[0-9;]*m")


@pytest.fixture(autouse=True)
def _normal_verbosity():
    P.set_verbosity(P.NORMAL)
    yield
    P.set_verbosity(P.NORMAL)


def rec(key, status="ran", seconds=0.03, **kw):
    return {"key": key, "status": status, "seconds": seconds, **kw}


# --------------------------------------------------------------------------- plain lines
def test_the_task_line_format_is_the_one_scripts_parse():
    assert task_line(rec("session/grid/base")) == "  [    ran]   0.03 s  session/grid/base"
    assert task_line(rec("dataset/P1/identify", "failed", 1.5, error="boom")) == \
        "  [ failed]   1.50 s  dataset/P1/identify - boom"
    assert task_line(rec("a", "cached", 0.0)) == "  [ cached]   0.00 s  a"


def test_off_a_terminal_every_finished_task_prints_exactly_its_line():
    out = io.StringIO()
    records = [rec("a"), rec("b", "cached", 0.0), rec("c", "failed", 0.2, error="x", traceback="Traceback\n  oops")]
    with P.Progress(["a", "b", "c"], stream=out) as prog:       # a StringIO is no TTY
        assert not prog.live
        for r in records:
            prog.finished(r)
    assert out.getvalue().splitlines() == [task_line(r) for r in records]
    assert not COLOUR.search(out.getvalue())


def test_quiet_prints_nothing_and_verbose_adds_why_and_tracebacks():
    out = io.StringIO()
    with P.Progress(["a"], stream=out, level=P.QUIET) as prog:
        prog.finished(rec("a"))
        prog.echo("hello")
    assert out.getvalue() == ""
    out = io.StringIO()
    with P.Progress(["a", "c"], stream=out, level=P.VERBOSE, reasons={"a": ["input file x changed"]}) as prog:
        prog.finished(rec("a"))
        prog.finished(rec("c", "failed", error="x", traceback="Traceback\n  oops"))
    lines = out.getvalue().splitlines()
    assert lines[0] == task_line(rec("a")) and "why: input file x changed" in lines[1]
    assert lines[2].startswith("  [ failed]") and any("oops" in ln for ln in lines[3:])


def test_not_a_terminal_when_piped_or_dumb(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setenv("TERM", "xterm")
    assert P.is_terminal(Tty()) and not P.is_terminal(io.StringIO())
    monkeypatch.setenv("TERM", "dumb")
    assert not P.is_terminal(Tty())


# --------------------------------------------------------------------------- state and ETA
def test_snapshot_counts_eta_and_the_longest_running_task():
    prog = P.Progress(["a", "b", "c", "d"], workers=2, expected={"a": 2.0, "b": 4.0, "c": 6.0, "d": 1.0},
                      live=False, level=P.QUIET)
    prog.finished(rec("a", seconds=2.0))
    now = time.perf_counter()
    prog.running = {"b": now - 1.0, "d": now - 3.0}      # d overran its expectation: 0 s left
    s = prog.snapshot()
    assert (s["done"], s["running"], s["left"], s["total"]) == (1, 2, 1, 4)
    # left work: b 4 − 1 = 3 s, d 0 s, c 6 s, over min(2 workers, 3 items)
    assert s["eta"] == pytest.approx((3.0 + 6.0) / 2, abs=0.05)
    assert s["longest"][0] == "d" and s["longest"][1] == pytest.approx(3.0, abs=0.05)
    line = prog.status_line()
    assert line.startswith("1/4 done · 2 running · 1 left") and "longest: d" in line
    prog.finished(rec("b")), prog.finished(rec("c")), prog.finished(rec("d"))
    assert prog.snapshot()["eta"] == 0.0 and prog.snapshot()["longest"] is None


def test_unknown_durations_take_the_mean_of_what_ran():
    prog = P.Progress(["a", "b", "c"], live=False, level=P.QUIET)
    assert prog.snapshot()["eta"] == pytest.approx(3 * P.DEFAULT_SECONDS)
    prog.finished(rec("a", seconds=4.0))
    assert prog.snapshot()["eta"] == pytest.approx(8.0)


@pytest.mark.parametrize("no_color", [False, True])
def test_the_live_display_draws_and_honours_no_color(monkeypatch, no_color):
    if no_color:
        monkeypatch.setenv("NO_COLOR", "1")
    else:
        monkeypatch.delenv("NO_COLOR", raising=False)
    out = io.StringIO()
    with P.Progress(["a", "b"], title="pipeline run", stream=out, live=True) as prog:
        assert prog.live
        prog.started("a")
        prog.finished(rec("a"))
        prog.finished(rec("b", "cached", 0.0))       # folded into the bar without -v
        prog._live.refresh()
    text = out.getvalue()
    assert "[    ran]   0.03 s  a" in text and "[ cached]" not in text
    assert "pipeline run" in text and "2/2" in text
    assert bool(COLOUR.search(text.replace("\x1b[2m", "").replace("\x1b[1m", "").replace("\x1b[0m", ""))) \
        is (not no_color)


# --------------------------------------------------------------------------- runner + explain
def _writer(ctx, task, *up):
    out = Path(task.outputs[0])
    out.write_text(json.dumps({"params": task.params, "up": len(up)}))
    return {"n": 1}


def _graph(tmp_path: Path, b_param: int = 1) -> dict[str, Task]:
    src = tmp_path / "in.txt"
    return {"a": Task("a", _writer, [], [src], {"x": 1}, [tmp_path / "a.json"]),
            "b": Task("b", _writer, ["a"], [], {"y": b_param}, [tmp_path / "b.json"])}


@pytest.fixture
def small(tmp_path):
    (tmp_path / "in.txt").write_text("one")
    cat = Catalog(tmp_path / "raw", tmp_path / "processed", tmp_path / "reports", tmp_path / "c.yaml")
    return tmp_path, Context(cat, verbose=False)


def test_explain_says_why_each_task_is_not_cached(small, monkeypatch):
    tmp, ctx = small
    tasks = _graph(tmp)
    plan = explain(ctx, tasks)
    assert [p["status"] for p in plan.values()] == ["run", "run"]
    assert all("no record" in p["reasons"][0] for p in plan.values())
    res = run_graph(ctx, tasks, scheduler="sync")
    plan = explain(ctx, tasks)
    assert {k: p["status"] for k, p in plan.items()} == {"a": "cached", "b": "cached"}
    for k in tasks:     # the prediction is the fingerprint the run recorded
        assert plan[k]["fingerprint"] == res[k]["fingerprint"] and plan[k]["seconds"] is not None
    # an input file
    (tmp / "in.txt").write_text("two")
    plan = explain(ctx, tasks)
    assert plan["a"]["reasons"] == [f"input file {tmp / 'in.txt'} changed"]
    assert plan["b"]["reasons"] == ["upstream task a reruns"]
    (tmp / "in.txt").write_text("one")
    # the config slice
    plan = explain(ctx, _graph(tmp, b_param=2))
    assert plan["a"]["status"] == "cached" and plan["b"]["reasons"] == ["its config slice changed"]
    # a missing / altered output
    (tmp / "b.json").unlink()
    assert explain(ctx, tasks)["b"]["reasons"] == [f"output {tmp / 'b.json'} is missing"]
    run_graph(ctx, tasks, scheduler="sync")
    (tmp / "a.json").write_text("edited by hand, longer than before")
    plan = explain(ctx, tasks)
    assert "was altered" in plan["a"]["reasons"][0] and plan["b"]["status"] == "cached"
    run_graph(ctx, tasks, scheduler="sync")
    # the code version, and --force
    monkeypatch.setattr(runner, "code_version", lambda: "0123456789abcdef")
    plan = explain(ctx, tasks)
    assert all(p["reasons"][0].startswith("code version changed") for p in plan.values())
    monkeypatch.undo()
    assert explain(Context(ctx.catalog, force=True), tasks)["a"]["reasons"] == ["--force"]
    assert not any(p["reasons"] for p in explain(ctx, tasks).values())


@pytest.mark.parametrize("scheduler", ["sync", "threads"])
def test_run_graph_reports_every_start_and_end_to_the_progress(small, scheduler, capsys):
    tmp, ctx = small
    events = []

    class Spy(P.Progress):
        def started(self, key):
            events.append(("start", key))
            super().started(key)

        def finished(self, record, line=None):
            events.append(("end", record["key"]))
            super().finished(record, line)

    tasks = _graph(tmp)
    with Spy(tasks, live=False) as prog:
        res = run_graph(ctx, tasks, scheduler=scheduler, progress=prog)
    assert events.index(("start", "a")) < events.index(("end", "a")) < events.index(("start", "b"))
    assert prog.snapshot()["done"] == 2 and prog.snapshot()["running"] == 0
    assert capsys.readouterr().out.splitlines() == [task_line(res["a"]), task_line(res["b"])]


# --------------------------------------------------------------------------- pipeline run --dry-run
def _static_project(root: Path) -> Path:
    from cobot_calib.io.models import load_model
    from cobot_calib.kinematics import tool_points

    model = load_model("panda").with_tool_points([[0.0, 0.0, 0.1]])
    q = model.random_configurations(30, rng=0, margin=0.1)
    p = tool_points(model, q).reshape(len(q), -1)
    d = root / "raw" / "cal"
    d.mkdir(parents=True)
    header = [f"joint{i}" for i in range(1, 8)] + ["x1", "y1", "z1"]
    np.savetxt(d / "poses.csv", np.hstack([q, p]), delimiter=",", header=",".join(header), comments="", fmt="%.9f")
    (d / "session.yaml").write_text(yaml.safe_dump({"robot": "panda", "kind": "static", "tool": [[0.0, 0.0, 0.1]],
                                                    "table": {"file": "poses.csv", "frame": "base"}}))
    cfg = root / "pipeline.yaml"
    cfg.write_text(yaml.safe_dump({"robot": "panda", "datasets": {"S": {"method": "mocap", "sessions": ["cal"]}},
                                   "validation": ["cal"]}))
    return cfg


def test_dry_run_lists_what_would_run_and_writes_nothing(tmp_path):
    from cobot_calib.cli import cli

    cfg = _static_project(tmp_path)
    args = ["run", "--dry-run", "--config", str(cfg), "--raw", str(tmp_path / "raw"),
            "--processed", str(tmp_path / "processed"), "--reports", str(tmp_path / "reports")]
    out = CliRunner().invoke(cli, args, standalone_mode=False)
    assert out.exception is None or isinstance(out.exception, SystemExit) and out.exception.code == 0, out.output
    lines = out.output.splitlines()
    assert lines[0].startswith("pipeline run --dry-run: 6 tasks, 6 would run, 0 cached")
    would = [ln for ln in lines if ln.startswith("  [would run] ")]
    assert {ln.split()[2].rstrip(":") for ln in would} >= {"session/cal/ingest", "dataset/S/identify",
                                                           "dataset/S/validate", "report/summary"}
    assert all("no record of a successful run" in ln for ln in would)
    assert not (tmp_path / "processed" / "_manifest").exists() and not (tmp_path / "reports").exists()
    # -q / -v on the group set the process-wide verbosity
    CliRunner().invoke(cli, ["-q"] + args, standalone_mode=False)
    assert P.verbosity() == P.QUIET
    CliRunner().invoke(cli, ["-v"] + args, standalone_mode=False)
    assert P.verbosity() == P.VERBOSE


# --------------------------------------------------------------------------- figures only for what changed
def test_a_figure_is_drawn_again_only_when_its_data_or_file_changed(tmp_path):
    from cobot_calib.report import plots as R

    state = tmp_path / "state" / "figures.json"
    sets = {"A": {"nominal": np.linspace(1e-4, 2e-3, 50), "X pooled": np.linspace(1e-5, 2e-4, 50)}}
    png = tmp_path / "errors.png"

    def draw(data, reuse=True):
        with R.Renderer(0, state=state, reuse=reuse) as r:
            r.submit("errors", R.error_distributions, data, "title", png)
            out = r.results()
        assert out["errors"][0] is None
        return r.unchanged

    assert draw(sets) == [] and png.is_file() and state.is_file()
    first = png.read_bytes()
    mtime = png.stat().st_mtime_ns
    assert draw(sets) == ["errors"] and png.stat().st_mtime_ns == mtime       # kept, not redrawn
    assert draw(sets, reuse=False) == [] and png.read_bytes() == first       # --force: redrawn, same bytes
    other = {"A": {**sets["A"], "X pooled": sets["A"]["X pooled"] * 2}}
    assert draw(other) == [] and png.read_bytes() != first                    # new data: redrawn
    assert draw(sets) == [] and png.read_bytes() == first
    png.write_bytes(b"damaged")
    assert draw(sets) == [] and png.read_bytes() == first                     # altered file: redrawn
    png.unlink()
    assert draw(sets) == [] and png.read_bytes() == first                     # deleted: redrawn


def test_shell_completion_offers_commands_and_options(monkeypatch, capsys):
    from cobot_calib.cli import cli

    for words, cword, expected in (("pipeline ru", "1", "run"), ("pipeline run --dr", "2", "--dry-run")):
        monkeypatch.setenv("_PIPELINE_COMPLETE", "bash_complete")
        monkeypatch.setenv("COMP_WORDS", words)
        monkeypatch.setenv("COMP_CWORD", cword)
        with pytest.raises(SystemExit):
            cli.main(args=[], prog_name="pipeline", complete_var="_PIPELINE_COMPLETE")
        assert f"plain,{expected}" in capsys.readouterr().out.splitlines()
