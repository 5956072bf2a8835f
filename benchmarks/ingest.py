"""Ingest speed (issue 4 target): read a 10-minute 240 Hz Motive 1.23 take with 2 rigid bodies
and 10 labelled markers in ≤ 3 s. The take is generated here (vectorised, in a temporary folder):
millimetres, Y-up, 6-decimal numbers as Motive writes them, occlusion gaps as blank cells."""
from _common import best_time, print_table, write_json

import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from cobot_calib.io.motive import read_motive

RATE, MINUTES, N_BODIES, N_MARKERS = 240.0, 10, 2, 10
TARGET_S = 3.0


def generate(path: Path, rate: float = RATE, minutes: float = MINUTES, seed: int = 0) -> Path:
    """Write a Motive 1.23 export: per body quaternion X,Y,Z,W, position X,Y,Z, mean marker
    error; per marker X,Y,Z; ~2 % of marker samples occluded (blank)."""
    rng = np.random.default_rng(seed)
    n = int(rate * 60 * minutes)
    t = np.arange(n) / rate
    cols: dict[str, np.ndarray] = {"Frame": np.arange(n), "Time": np.round(t, 6)}
    header = [[], [], [], []]                       # Type, Name, sub-header, axis

    def add(typ, name, sub, axis, values):
        key = f"{name}/{sub}/{axis}"
        cols[key] = np.round(values, 6)
        for row, cell in zip(header, (typ, name, sub, axis)):
            row.append(cell)

    for b in range(N_BODIES):
        half = 0.5 * (0.3 * np.sin(2 * np.pi * (0.05 + 0.01 * b) * t) + 0.1 * b)
        quat = np.column_stack([np.sin(half) * 0.6, np.sin(half) * 0.8, 0 * t, np.cos(half)])
        pos = np.column_stack([300 * np.cos(0.3 * t + b), 1000 + 50 * np.sin(0.2 * t),
                               200 * np.sin(0.3 * t + b)]) + rng.normal(0, 0.05, (n, 3))
        for i, a in enumerate("XYZW"):
            add("Rigid Body", f"Body{b + 1}", "Rotation", a, quat[:, i])
        for i, a in enumerate("XYZ"):
            add("Rigid Body", f"Body{b + 1}", "Position", a, pos[:, i])
        add("Rigid Body", f"Body{b + 1}", "Mean Marker Error", "", np.abs(rng.normal(0.1, 0.02, n)))
    for m in range(N_MARKERS):
        base = rng.uniform(-800, 800, 3)
        pos = base + 20 * np.sin(0.1 * t + m)[:, None] + rng.normal(0, 0.1, (n, 3))
        pos[rng.random(n) < 0.02] = np.nan
        for i, a in enumerate("XYZ"):
            add("Marker", f"Base:Marker{m + 1}", "Position", a, pos[:, i])
    meta = (f"Format Version,1.23,Take Name,bench,Take Notes,,Capture Frame Rate,{rate:.6f},"
            f"Export Frame Rate,{rate:.6f},Capture Start Time,2024-05-06 02.03.04.567 PM,"
            f"Capture Start Frame,0,Total Frames in Take,{n},Total Exported Frames,{n},"
            f"Rotation Type,Quaternion,Length Units,Millimeters,Coordinate Space,Global")
    lines = [meta, "", ",Type," + ",".join(header[0]), ",Name," + ",".join(header[1]),
             ",ID," + ",".join("1" for _ in header[0]), ",," + ",".join(header[2]),
             "Frame,Time (Seconds)," + ",".join(header[3])]
    table = pa.table({k: pa.array(v, from_pandas=True) for k, v in cols.items()})
    with open(path, "wb") as fh:
        fh.write(("\r\n".join(lines) + "\r\n").encode())
        pacsv.write_csv(table, fh, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    return path


def main():
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "take.csv"
        t0 = time.perf_counter()
        generate(path)
        gen_s = time.perf_counter() - t0
        size_mb = path.stat().st_size / 1e6
        take = read_motive(path)
        assert take.n_frames == int(RATE * 60 * MINUTES)
        assert len(take.rigid_bodies) == N_BODIES and len(take.markers) == N_MARKERS
        seconds = best_time(lambda: read_motive(path), repeat=3, warmup=0)
    rows = [{"case": f"{MINUTES} min {RATE:g} Hz, {N_BODIES} bodies + {N_MARKERS} markers",
             "frames": take.n_frames, "MB": f"{size_mb:.1f}", "ingest_s": f"{seconds:.3f}",
             "MB/s": f"{size_mb / seconds:.0f}", "target_s": f"{TARGET_S:g}",
             "ok": "yes" if seconds <= TARGET_S else "NO"}]
    print(f"Motive CSV ingest (read_motive, best of 3; generating the file took {gen_s:.1f} s)")
    print_table(rows, ["case", "frames", "MB", "ingest_s", "MB/s", "target_s", "ok"])
    write_json("ingest", {"seconds": seconds, "target_seconds": TARGET_S,
                          "met": seconds <= TARGET_S, "frames": take.n_frames,
                          "file_megabytes": size_mb, "rigid_bodies": N_BODIES,
                          "markers": N_MARKERS, "rate_hz": RATE, "minutes": MINUTES})


if __name__ == "__main__":
    main()
