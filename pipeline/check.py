"""``pipeline check <session>``: a recording report without identification — rate and
duration, mocap visibility per marker, clock sync estimate and quality, joint-range coverage per
joint (with a histogram PNG), warnings; exit code 0 (fine) or 1 (warnings)."""
from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from pipeline import catalog as C
from pipeline.identify.validation import joint_coverage
from pipeline.io.files import atomic_path, atomic_write_text
from pipeline.stages.session import load_session, session_model

DEFAULT_COVERAGE_THRESHOLD = 0.7   # pooled dataset, fraction of each joint's range (benchmarks/coverage.py)
SESSION_MIN_COVERAGE = 0.1         # one session: a joint below this barely moved
MIN_VISIBILITY = 0.9


def coverage_threshold(catalog) -> tuple[float, str]:
    """The warning threshold measured by ``benchmarks/coverage.py`` when it has run, else the default."""
    f = C.benchmarks_dir() / "coverage.json"
    try:
        value = float(json.loads(f.read_text())["coverage_threshold_for_0_1mm"])
        return value, f"measured by benchmarks/coverage.py ({f})"
    except (OSError, KeyError, ValueError, TypeError):
        return DEFAULT_COVERAGE_THRESHOLD, "default (run `make bench` to measure it)"


def coverage_plot(names, hist, frac, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(names)
    fig, axes = plt.subplots(1, n, figsize=(1.9 * n, 2.6), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, name, h, f in zip(axes, names, hist, frac):
        ax.bar(np.linspace(0, 100, len(h), endpoint=False), h, width=100 / len(h), align="edge")
        ax.set_title(f"{name}\n{100 * f:.0f}% covered", fontsize=8)
        ax.set_xlabel("% of range", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("% of samples", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def read_samples(catalog, session: str, spec, model):
    """The session's joint samples: a static table (``.q``, ``.points``) or a joint log
    (``.q``, ``.time``)."""
    from pipeline.io.joint_logs import read_joints
    from pipeline.io.static_table import read_static

    d = catalog.session_dir(session)
    if spec.kind == "static":
        return read_static(spec.table, d, model.joint_names)
    return read_joints(spec.joints, d, model.joint_names)


def coverage_section(model, q, threshold: float, why: str, warns: list[str], png: Path, title: str) -> list[str]:
    """Coverage table + histogram PNG (thesis Fig. 4.7); joints below ``threshold`` go to ``warns``."""
    frac, hist = joint_coverage(q, model.q_min, model.q_max)
    lines = ["", f"Joint-range coverage (warning below {100 * threshold:.0f} %: {why}):", "",
             "| joint | min | max | covered |", "|---|---|---|---|"]
    for j, name in enumerate(model.joint_names):
        lines.append(f"| {name} | {np.degrees(q[:, j].min()):.1f}° | {np.degrees(q[:, j].max()):.1f}° | {100 * frac[j]:.0f} % |")
    poor = [model.joint_names[j] for j in range(model.n_joints) if frac[j] < threshold]
    if poor:
        warns.append(f"poor joint coverage (< {100 * threshold:.0f} % of the range): {', '.join(poor)}")
    coverage_plot(model.joint_names, hist, frac, png, title)
    return lines + ["", f"![coverage]({png.name})", ""]


def check_session(catalog, session: str, out_dir: Path) -> tuple[list[str], list[str]]:
    """(report lines, warnings) for one raw session; writes the coverage PNG to ``out_dir``."""
    from pipeline.io.motive import read_mocap

    spec = load_session(catalog, session)
    model = session_model(spec)
    d = catalog.session_dir(session)
    lines = [f"# Recording check: {session}", "", f"- kind: {spec.kind}, robot: {model.name}"
             + (f", point {spec.point}" if spec.point else "") + (f", repetition {spec.repetition}" if spec.repetition else "")]
    warns: list[str] = []
    src = read_samples(catalog, session, spec, model)
    q = src.q
    if spec.kind == "static":
        t = None
        lines.append(f"- static table: {len(q)} poses, {src.points.shape[1]} points, frame {spec.table.frame}")
    else:
        t = src.time
        if t is not None and len(t) > 1:
            dt = np.diff(t)
            lines.append(f"- joint log: {len(t)} samples, {t[-1] - t[0]:.2f} s, {1 / np.median(dt):.1f} Hz "
                         f"(gaps > 2× the period: {int(np.sum(dt > 2 * np.median(dt)))})")
        else:
            lines.append(f"- joint log: {len(q)} configurations")
    if spec.mocap is not None:
        take = read_mocap(spec.mocap, d)
        rate = take.metadata.get("export_frame_rate")
        lines.append(f"- mocap: {take.n_frames} frames, {take.time[-1] - take.time[0]:.2f} s, {rate} Hz, "
                     f"units {take.metadata.get('length_units')}")
        lines += ["", "| asset | visible |", "|---|---|"]
        assets = {**{f"body {k}": v.position for k, v in take.rigid_bodies.items()},
                  **{f"marker {k}": v for k, v in take.markers.items()}}
        for name, xyz in assets.items():
            vis = float(np.mean(np.isfinite(xyz).all(axis=1)))
            lines.append(f"| {name} | {100 * vis:.1f} % |")
            if vis < MIN_VISIBILITY:
                warns.append(f"{name} visible in only {100 * vis:.1f} % of the frames")
        if spec.mocap.tool_body and t is not None:
            from pipeline.stages.sync import estimate_clock
            res = estimate_clock(take.time, take.rigid_bodies[spec.mocap.tool_body].position, t, q, model,
                                 tool_point=model.tool_points.mean(axis=0))
            lines.append(f"- clock sync (t_robot = offset + (1 + drift)·t_mocap): offset {res.offset:.4f} s "
                         f"± {res.offset_std * 1e3:.3f} ms, drift {res.drift * 1e6:.2f} ± {res.drift_std * 1e6:.2f} ppm, "
                         f"correlation {res.correlation:.3f}")
            warns += [f"clock sync: {w}" for w in res.warnings]
            if not res.ok and not res.warnings:
                warns.append(f"clock sync quality is low (correlation {res.correlation:.3f})")
    lines += coverage_section(model, q, SESSION_MIN_COVERAGE, "one session; the pooled dataset threshold is "
                              "checked with `pipeline check <dataset>`",
                              warns if spec.kind in ("sphere", "random") else [],
                              out_dir / f"{session}_coverage.png", f"{session}: joint coverage")
    lines += ["## Warnings", ""] + ([f"- {w}" for w in warns] or ["- none"])
    return lines, warns


def check_dataset(catalog, cfg, name: str, out_dir: Path) -> tuple[list[str], list[str]]:
    """Pooled joint coverage of a dataset's sessions against the measured threshold."""
    spec = cfg.datasets[name]
    qs, model = [], None
    for s in spec.sessions:
        ss = load_session(catalog, s)
        model = session_model(ss)
        qs.append(read_samples(catalog, s, ss, model).q)
    q = np.vstack(qs)
    warns: list[str] = []
    thr, why = coverage_threshold(catalog)
    lines = [f"# Dataset check: {name}", "", f"- method {spec.method}, {len(spec.sessions)} sessions, {len(q)} samples"]
    lines += coverage_section(model, q, thr, why, warns, out_dir / f"{name}_coverage.png",
                              f"{name}: pooled joint coverage")
    if warns and spec.method in ("closed_chain", "mocap") and spec.prior is None:
        warns.append("with this coverage the fit may follow the noise: record more motion, or give the dataset "
                     "a prior around nominal (`prior: {length: <m>, angle: <rad>}`, the robot's tolerances; "
                     "README, Prior)")
    lines += ["## Warnings", ""] + ([f"- {w}" for w in warns] or ["- none"])
    return lines, warns


@click.command(name="check")
@click.argument("sessions", nargs=-1, required=True)
@click.option("--raw", type=click.Path(path_type=Path), default=None, help="Raw sessions folder (default raw/).")
@click.option("--config", type=click.Path(path_type=Path), default=None,
              help="Pipeline config, for dataset names (default configs/pipeline.yaml).")
@click.option("--reports", type=click.Path(path_type=Path), default=None, help="Where the check reports go (default reports/check/).")
def check_command(sessions, raw, config, reports):
    """Check recordings (session names) or a dataset's pooled joint coverage (dataset names)
    without identifying anything; exit 1 when there are warnings."""
    from pipeline.config import PipelineFile, load_yaml

    cat = C.Catalog.default(raw=raw, config=config, reports=reports if reports is None else Path(reports).parent)
    out_dir = Path(reports) if reports else cat.reports / "check"
    cfg = load_yaml(PipelineFile, cat.config) if cat.config.exists() else PipelineFile()
    any_warn = False
    for s in sessions:
        if s in cfg.datasets:
            lines, warns = check_dataset(cat, cfg, s, out_dir)
        else:
            lines, warns = check_session(cat, s, out_dir)
        atomic_write_text(out_dir / f"{s}.md", "\n".join(lines) + "\n")
        click.echo("\n".join(lines))
        click.echo(f"(written to {out_dir / (s + '.md')})\n")
        any_warn |= bool(warns)
    raise SystemExit(1 if any_warn else 0)
