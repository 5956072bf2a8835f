"""`make all` end to end (issue #7 targets): on a fresh project folder — default recordings
simulated, every stage, every report — time ≤ 90 s on 2 cores; a second run with nothing
changed ≤ 5 s; peak memory ≤ 2 GiB (largest process)."""
from _common import ROOT, print_table, write_json

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGETS = {"make_all_s": 90.0, "rerun_s": 5.0, "peak_memory_gib": 2.0}


def run_all(folder: Path) -> tuple[float, int]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "all"], cwd=folder, env=env,
                         capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if out.returncode:
        print(out.stdout[-3000:], out.stderr[-3000:])
    return dt, out.returncode


def main():
    with tempfile.TemporaryDirectory(prefix="pipeline-bench-") as tmp:
        folder = Path(tmp)
        (folder / "configs").symlink_to(ROOT / "configs")      # same configs, fresh raw/processed/reports
        first, code1 = run_all(folder)
        second, code2 = run_all(folder)
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        size = sum(p.stat().st_size for p in (folder / "raw").rglob("*") if p.is_file())
    peak = peak_kib / 1024 ** 2
    res = {"make_all_s": first, "rerun_s": second, "peak_memory_gib": peak}
    rows = [{"measure": k, "value": f"{v:.2f}", "target": TARGETS[k], "ok": "yes" if v <= TARGETS[k] else "NO"}
            for k, v in res.items()]
    rows.append({"measure": "exit codes", "value": f"{code1}, {code2}", "target": "0, 0",
                 "ok": "yes" if code1 == code2 == 0 else "NO"})
    print(f"`pipeline all` (= make all after the install) in a fresh folder; raw set {size / 1e6:.0f} MB")
    print_table(rows, ["measure", "value", "target", "ok"])
    write_json("pipeline", {"results": res, "targets": TARGETS, "exit_codes": [code1, code2],
                            "raw_mb": size / 1e6,
                            "met": code1 == code2 == 0 and all(res[k] <= v for k, v in TARGETS.items())})


if __name__ == "__main__":
    main()
