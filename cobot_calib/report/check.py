"""``pipeline check <session>`` as a library: a recording report without identification — rate and
duration, mocap visibility per marker, clock sync estimate and quality, joint-range coverage per
joint (with a histogram PNG), warnings; exit code 0 (fine) or 1 (warnings)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cobot_calib.catalog import Catalog
from cobot_calib.identify.validation import RANGE_MARGIN, beyond_range, joint_coverage, training_range
from cobot_calib.io.files import atomic_write_text
from cobot_calib.report.figures import new_figure, save_figure
from cobot_calib.tasks.sessions import load_session, session_model

# Pooled joint coverage (fraction of each joint's range) a closed-chain dataset needs for a
# 0.1 mm model: measured by benchmarks/coverage.py (3 sockets × 5 sessions, Pall-style, on the
# 2-core project machine, 2026-12; `coverage_threshold_for_0_1mm` in its JSON). Rerun the
# benchmark and update this number when the estimator changes.
COVERAGE_THRESHOLD = 0.7
COVERAGE_THRESHOLD_SOURCE = "measured by benchmarks/coverage.py (0.1 mm at 70 % of every joint's range)"
SESSION_MIN_COVERAGE = 0.1         # one session: a joint below this barely moved
MIN_VISIBILITY = 0.9


def coverage_plot(names, hist, frac, path: Path, title: str) -> None:
    n = len(names)
    fig, axes = new_figure(1.9 * n, 2.6, ncols=n, sharey=True)
    axes = axes[0]
    for ax, name, h, f in zip(axes, names, hist, frac):
        ax.bar(np.linspace(0, 100, len(h), endpoint=False), h, width=100 / len(h), align="edge")
        ax.set_title(f"{name}\n{100 * f:.0f}% covered", fontsize=8)
        ax.set_xlabel("% of range", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("% of samples", fontsize=8)
    fig.suptitle(title, fontsize=9)
    save_figure(fig, path, 100, tight=True)


def read_samples(catalog, session: str, spec, model):
    """The session's joint samples: a static table (``.q``, ``.points``) or a joint log
    (``.q``, ``.time``)."""
    from cobot_calib.io.joint_logs import read_joints
    from cobot_calib.io.static_table import read_static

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
    from cobot_calib.io.motive import read_mocap, session_assets, tool_track
    from cobot_calib.io.tables import limit_warnings
    from cobot_calib.io.units import take_unit_doubts

    spec = load_session(catalog, session)
    model = session_model(spec)
    d = catalog.session_dir(session)
    lines = [f"# Recording check: {session}", "", f"- kind: {spec.kind}, robot: {model.name}"
             + (f", point {spec.point}" if spec.point else "") + (f", repetition {spec.repetition}" if spec.repetition else "")]
    warns: list[str] = []
    src = read_samples(catalog, session, spec, model)
    q = src.q
    warns += limit_warnings(q, model.joint_names, model.q_min, model.q_max, model.prismatic)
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
        warns += take_unit_doubts(take, spec.mocap, model)
        lines += ["", "| asset | used as | visible |", "|---|---|---|"]
        used = session_assets(take, spec.mocap)          # labelled or not; then the other assets
        assets = {**used, **{f"body {k}": ("", v.position) for k, v in take.rigid_bodies.items()},
                  **{f"marker {k}": ("", v) for k, v in take.markers.items()}}
        for name, (role, xyz) in assets.items():
            vis = float(np.mean(np.isfinite(xyz).all(axis=1)))
            lines.append(f"| {name} | {role or '—'} | {100 * vis:.1f} % |")
            if vis < MIN_VISIBILITY and (role or not used):
                warns.append(f"{name} visible in only {100 * vis:.1f} % of the frames")
        track = tool_track(take, spec.mocap)
        if track is not None and t is not None:
            from cobot_calib.stages.sync import estimate_clock
            res = estimate_clock(take.time, track, t, q, model, tool_point=model.tool_points.mean(axis=0))
            lines.append(f"- clock sync (t_robot = offset + (1 + drift)·t_mocap): offset {res.offset:.4f} s "
                         f"± {res.offset_std * 1e3:.3f} ms, drift {res.drift * 1e6:.2f} ± {res.drift_std * 1e6:.2f} ppm, "
                         f"correlation {res.correlation:.3f}")
            warns += [f"clock sync: {w}" for w in [*res.warnings, *clock_doubts(res, take.time, t)]]
            if not res.ok and not res.warnings:
                warns.append(f"clock sync quality is low (correlation {res.correlation:.3f})")
    lines += coverage_section(model, q, SESSION_MIN_COVERAGE, "one session; the pooled dataset threshold is "
                              "checked with `pipeline check <dataset>`",
                              warns if spec.kind in ("sphere", "random") else [],
                              out_dir / f"{session}_coverage.png", f"{session}: joint coverage")
    lines += ["## Warnings", ""] + ([f"- {w}" for w in warns] or ["- none"])
    return lines, warns


MAX_DRIFT_PPM = 1000.0        # quartz clocks drift by tens of ppm; beyond this the estimate is wrong
MIN_OVERLAP = 0.5             # of the take, mapped to the robot clock, inside the joint log


def clock_doubts(res, t_mocap: np.ndarray, t_robot: np.ndarray) -> list[str]:
    """Why a clock estimate is implausible although the fit converged: a drift no clock has, or
    an offset that maps the take (mostly) outside the joint log."""
    out = []
    if not np.isfinite(res.offset):
        return out
    if abs(res.drift) * 1e6 > MAX_DRIFT_PPM:
        out.append(f"drift {res.drift * 1e6:,.0f} ppm is implausible (clocks drift by less than "
                   f"{MAX_DRIFT_PPM:g} ppm): the estimate locked onto the wrong motion")
    a, b = np.sort(res.offset + (1.0 + res.drift) * np.array([t_mocap[0], t_mocap[-1]]))
    inside = max(0.0, min(b, t_robot[-1]) - max(a, t_robot[0])) / max(b - a, 1e-9)
    if inside < MIN_OVERLAP:
        out.append(f"offset {res.offset:.3f} s puts {100 * (1 - inside):.0f} % of the take outside "
                   f"the joint log (robot clock {t_robot[0]:.3f}–{t_robot[-1]:.3f} s)")
    return out


#: below this many observations (static postures or windows) a dataset is small: ``pipeline check``
#: suggests ``select: cv``
SMALL_DATASET_SAMPLES = 200


def observations(spec, samples) -> int:
    """What a session contributes to an identification: one posture per row of a static table,
    one static window of the joint log for random / grid motions (as the segment stage finds
    them, :func:`cobot_calib.stages.clean.static_windows`), one sample otherwise (sphere)."""
    if spec.kind in ("random", "grid") and samples.time is not None and len(samples.q) > 1:
        from cobot_calib.stages.clean import static_windows
        return len(static_windows(np.asarray(samples.time, float), np.asarray(samples.q, float)))
    return len(samples.q)


def check_dataset(catalog, cfg, name: str, out_dir: Path) -> tuple[list[str], list[str]]:
    """Pooled joint coverage of a dataset's sessions against the measured threshold."""
    spec = cfg.datasets[name]
    qs, model, points, n_obs = [], None, set(), 0
    for s in spec.sessions:
        ss = load_session(catalog, s)
        model = session_model(ss)
        points.add(getattr(ss, "point", None) or s)
        samples = read_samples(catalog, s, ss, model)
        qs.append(samples.q)
        n_obs += observations(ss, samples)
    q = np.vstack(qs)
    warns: list[str] = []
    thr, why = COVERAGE_THRESHOLD, COVERAGE_THRESHOLD_SOURCE
    lines = [f"# Dataset check: {name}", "", f"- method {spec.method}, {len(spec.sessions)} sessions, {len(q)} samples"]
    lines += coverage_section(model, q, thr, why, warns, out_dir / f"{name}_coverage.png",
                              f"{name}: pooled joint coverage")
    # (select: cv already weighs prior strengths on the training data)
    if warns and spec.method in ("closed_chain", "mocap") and spec.prior is None and spec.select is None:
        warns.append("with this coverage the fit may follow the noise: record more motion, or give the dataset "
                     "a prior around nominal (`prior: evidence` lets these data choose its strength, or "
                     "`prior: {length: <m>, angle: <rad>}`, the robot's tolerances; README, Prior)")
    small = spec.method in ("closed_chain", "mocap") and spec.select is None and n_obs < SMALL_DATASET_SAMPLES
    if small and spec.method == "closed_chain" and len(points) <= 2:
        if spec.prior is None:
            warns.append(f"a small data set ({n_obs} samples) on {len(points)} socket(s): folds grouped by socket "
                         "would each lose the known distance, so cross-validation cannot choose the model — let "
                         "the data's evidence choose a prior's strength instead (`prior: evidence`; README, Prior)")
    elif small:
        warns.append(f"a small data set ({n_obs} postures / static windows / samples, fewer than "
                     f"{SMALL_DATASET_SAMPLES}): how many "
                     "parameters it supports is an empirical question — let cross-validation on these training "
                     "data choose the model (`select: cv`: registration only / joint offsets / full / + joint "
                     "compliance / prior strengths; README, Model selection)")
    lines += validation_range_section(catalog, cfg, name, model, q, warns)
    lines += ["## Warnings", ""] + ([f"- {w}" for w in warns] or ["- none"])
    return lines, warns


def validation_range_section(catalog, cfg, name: str, model, q: np.ndarray, warns: list[str]) -> list[str]:
    """Per validation set of the config (other than the dataset's own sessions): the share of its
    postures beyond the dataset's training range (:func:`joints_outside`, as validation counts
    them after the run); most of them beyond it goes to ``warns`` (its error will measure
    extrapolation)."""
    own = set(cfg.datasets[name].sessions)
    rng = training_range(q)
    rows = []
    for entry in cfg.validation:
        sessions = list(cfg.datasets[entry].sessions) if entry in cfg.datasets else [entry]
        if set(sessions) <= own or not all((catalog.session_dir(s) / "session.yaml").exists() for s in sessions):
            continue
        qv = np.vstack([read_samples(catalog, s, ss, session_model(ss)).q
                        for s, ss in ((s, load_session(catalog, s)) for s in sessions)])
        out = beyond_range(qv, rng, model.prismatic)
        per_joint = [nm for nm, b in zip(model.joint_names, out.any(axis=0)) if b]
        share = float(np.mean(out.any(axis=1)))
        rows.append(f"| {entry} | {len(qv)} | {100 * share:.0f} % | {', '.join(per_joint) or '—'} |")
        if share > 0.5:
            warns.append(f"validation set '{entry}': {100 * share:.0f} % of its postures lie beyond this dataset's "
                         f"training joint ranges ({', '.join(per_joint)}): its error will measure extrapolation; "
                         "training postures that cover those ranges would lower it")
    if not rows:
        return []
    return ["", f"Validation sets against this dataset's training joint ranges (± {RANGE_MARGIN['revolute']:g} rad, "
            f"{RANGE_MARGIN['prismatic'] * 1e3:g} mm prismatic):", "",
            "| validation set | postures | beyond the training range | joints beyond it |", "|---|---|---|---|", *rows, ""]


def check(names: list[str], raw=None, config=None, reports=None) -> tuple[list[tuple[str, list[str], Path]], bool]:
    """Check sessions or datasets (by name); returns ``[(name, report lines, written file)]``
    and whether any produced warnings."""
    from cobot_calib.config import PipelineFile, load_yaml

    cat = Catalog.default(raw=raw, config=config, reports=reports if reports is None else Path(reports).parent)
    out_dir = Path(reports) if reports else cat.reports / "check"
    cfg = load_yaml(PipelineFile, cat.config) if cat.config.exists() else PipelineFile()
    out, any_warn = [], False
    for s in names:
        if s in cfg.datasets:
            lines, warns = check_dataset(cat, cfg, s, out_dir)
        else:
            lines, warns = check_session(cat, s, out_dir)
        atomic_write_text(out_dir / f"{s}.md", "\n".join(lines) + "\n")
        out.append((s, lines, out_dir / f"{s}.md"))
        any_warn |= bool(warns)
    return out, any_warn
