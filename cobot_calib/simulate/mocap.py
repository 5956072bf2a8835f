"""OptiTrack measurement model: what Motive records of the true marker positions.

Given the true world positions of every marker of every rigid body at the mocap frames, add
(all vectorised over frames):
- white marker noise (σ per coordinate, ~0.1 mm [METHOD §2]);
- occlusion gaps (blank cells), exponential lengths, Poisson in time;
- the rigid-body solve: a weighted Kabsch fit of the asset layout to the visible noisy markers
  (pose, Mean Marker Error, expected "Rigid Body Marker" positions, Marker Quality);
- in the labelled marker columns only (Motive's solver rejects them): rare spikes and label
  swaps between two markers of one body;
- Unlabeled markers: a marker whose label was lost during a gap, and stray reflections.

All positions are metres in the mocap world frame; NaN means "not in the export".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobot_calib.geometry import fit_rigid_transforms, matrix_to_quat
from cobot_calib.io.motive_writer import MarkerTrack, RigidBodyTrack
from cobot_calib.simulate.config import Mocap
from cobot_calib.simulate.world import RigidBody

UNLABELED_FIRST = 1000          # Motive numbers unlabeled markers "Unlabeled 1000", …


@dataclass(frozen=True)
class Event:
    """One injected artefact (for the truth): ``kind`` in gap, unlabeled, spike, swap, stray."""

    kind: str
    marker: str
    frame_start: int
    frame_end: int              # exclusive
    other: str = ""             # swap partner / unlabeled column name


def hex_id(rng: np.random.Generator, digits: int = 32) -> str:
    """A Motive-style asset ID (upper-case hex)."""
    return "".join(rng.choice(list("0123456789ABCDEF"), digits))


def gap_spans(n_frames: int, n_markers: int, rate_per_s: float, mean_s: float, fps: float,
              rng: np.random.Generator) -> list[tuple[int, int, int]]:
    """Occlusion gaps ``(marker, start, end)``: Poisson(rate · duration) per marker, start
    uniform, length exponential with mean ``mean_s`` (at least one frame)."""
    counts = rng.poisson(rate_per_s * n_frames / fps, n_markers)
    marker = np.repeat(np.arange(n_markers), counts)
    start = rng.integers(0, n_frames, marker.size)
    length = np.maximum(1, np.round(rng.exponential(mean_s * fps, marker.size))).astype(int)
    end = np.minimum(start + length, n_frames)
    return list(zip(marker.tolist(), start.tolist(), end.tolist()))


def spans_mask(n_frames: int, n_markers: int, spans) -> np.ndarray:
    """``(n_frames, n_markers)`` True inside any span (difference array + cumulative sum)."""
    diff = np.zeros((n_markers, n_frames + 1), int)
    if spans:
        m, s, e = np.array(spans).T
        np.add.at(diff, (m, s), 1)
        np.add.at(diff, (m, e), -1)
    return (np.cumsum(diff[:, :-1], axis=1) > 0).T


def block_spans(n_frames: int, n_markers: int, rate_per_s: float, markers_per_event: int, mean_s: float,
                fps: float, rng: np.random.Generator) -> list[tuple[int, int, int]]:
    """Simultaneous occlusions ``(marker, start, end)``: Poisson(rate · duration) events, each
    hiding ``markers_per_event`` distinct markers (drawn at random) from one uniform start for
    one exponential length of mean ``mean_s`` (at least one frame). Draws nothing when
    ``rate_per_s`` is 0 (the random stream of the other artefacts is then unchanged)."""
    if rate_per_s <= 0:
        return []
    out = []
    for _ in range(rng.poisson(rate_per_s * n_frames / fps)):
        s = int(rng.integers(0, n_frames))
        e = min(n_frames, s + max(1, int(round(rng.exponential(mean_s * fps)))))
        for m in rng.choice(n_markers, min(markers_per_event, n_markers), replace=False):
            out.append((int(m), s, e))
    return out


def _swap_events(body: RigidBody, n_frames: int, cfg: Mocap, fps: float, rng) -> list[Event]:
    k = len(body.marker_names)
    out = []
    for _ in range(rng.poisson(cfg.swap_rate * n_frames / fps) if k >= 2 else 0):
        a, c = rng.choice(k, 2, replace=False)
        s = int(rng.integers(0, n_frames))
        e = min(n_frames, s + max(1, int(round(rng.uniform(*cfg.swap_duration_s) * fps))))
        out.append(Event("swap", body.marker_names[a], s, e, body.marker_names[c]))
    return out


def simulate_take(bodies: list[RigidBody], true_world: list[np.ndarray], occlusion_rates: list[float],
                  cfg: Mocap, rng: np.random.Generator, stray_centre: np.ndarray, blocks=None):
    """Measured take of ``bodies`` whose true marker positions are ``true_world[i]``
    ``(F, k_i, 3)`` (metres, world). ``blocks``: per body, extra occlusion spans
    ``(marker, start, end)`` (:func:`block_spans`; events of kind ``occlusion``). Returns
    ``(rigid_bodies, markers, events)`` ready for
    :func:`cobot_calib.io.motive_writer.write_motive_csv`."""
    fps = cfg.rate
    F = len(true_world[0])
    rb_tracks, labelled, unlabeled, events = [], [], [], []
    next_unlabeled = [UNLABELED_FIRST + int(rng.integers(0, 50))]
    id_suffix = hex_id(rng, 16)

    def new_unlabeled(pos: np.ndarray, s: int, e: int, source: str, kind: str):
        name = f"Unlabeled {next_unlabeled[0]}"
        col = np.full((F, 3), np.nan)
        col[s:e] = pos
        unlabeled.append(MarkerTrack(name, f'"{len(unlabeled) + 1:X}{id_suffix}"', col))
        events.append(Event(kind, source, s, e, name))
        next_unlabeled[0] += 1

    blocks = blocks if blocks is not None else [[] for _ in bodies]
    for body, true, rate, block in zip(bodies, true_world, occlusion_rates, blocks):
        k = len(body.marker_names)
        measured = true + rng.normal(0.0, cfg.noise_sigma, true.shape)
        gaps = gap_spans(F, k, rate, cfg.occlusion.mean_duration_s, fps, rng)
        hidden = spans_mask(F, k, gaps + list(block))
        events += [Event("occlusion", body.marker_names[m], s, e) for m, s, e in block]
        # Motive's solve: batched Kabsch of the layout to the visible markers (measured ≈ R layout + t)
        R, t, valid = fit_rigid_transforms(body.layout, measured, ~hidden)
        expected = np.einsum("fij,kj->fki", R, body.layout) + t[:, None]
        err = np.linalg.norm(measured - expected, axis=2)
        seen = ~hidden & valid[:, None]
        mme = np.where(valid, (err * seen).sum(axis=1) / np.maximum(seen.sum(axis=1), 1), np.nan)
        quality = np.where(seen, np.clip(1.0 - np.abs(rng.normal(0.0, 0.02, (F, k))), 0.0, 1.0), np.nan)
        quat = matrix_to_quat(R)
        quat[~valid] = np.nan
        pos = np.where(valid[:, None], t, np.nan)
        expected[~valid] = np.nan
        rb_id = hex_id(rng)
        rb_tracks.append(RigidBodyTrack(body.name, rb_id, quat, pos, mme, body.marker_names,
                                        expected, quality))
        events += [Event("gap", body.marker_names[m], s, e) for m, s, e in gaps]
        # labelled marker columns: blanks, spikes, swaps, lost labels
        lab = np.where(hidden[..., None], np.nan, measured)
        for m, s, e in gaps:
            if rng.random() < cfg.unlabeled_probability:
                new_unlabeled(measured[s:e, m], s, e, body.marker_names[m], "unlabeled")
        n_spikes = rng.poisson(cfg.spike_rate * F / fps, k)
        for m in range(k):
            for f in rng.integers(0, F, n_spikes[m]):
                d = rng.normal(size=3)
                lab[f, m] += d / np.linalg.norm(d) * rng.uniform(*cfg.spike_magnitude)
                events.append(Event("spike", body.marker_names[m], int(f), int(f) + 1))
        for ev in _swap_events(body, F, cfg, fps, rng):
            a, c = body.marker_names.index(ev.marker), body.marker_names.index(ev.other)
            lab[ev.frame_start:ev.frame_end, [a, c]] = lab[ev.frame_start:ev.frame_end, [c, a]]
            events.append(ev)
        for m, name in enumerate(body.marker_names):
            labelled.append(MarkerTrack(name, f'"{hex_id(rng)}"', lab[:, m]))
    for _ in range(cfg.stray_markers):
        dur = int(round(rng.uniform(*cfg.stray_duration_s) * fps))
        s = int(rng.integers(0, max(1, F - dur)))
        e = min(F, s + max(1, dur))
        p = stray_centre + rng.uniform(-0.8, 0.8, 3)
        new_unlabeled(p + rng.normal(0.0, cfg.noise_sigma, (e - s, 3)), s, e, "", "stray")
    labelled.sort(key=lambda m: m.name)
    return rb_tracks, labelled + unlabeled, events
