"""`make bench`: run every ``benchmarks/<name>.py`` (not the ``_`` helpers) one after the other,
with the progress display of ``pipeline run`` (:mod:`cobot_calib.dag.progress`: on a terminal a
live line with benchmarks done / left, the ETA and the one running; otherwise plain lines).
Each benchmark's own output passes through unchanged, after a ``== benchmarks/<name>.py``
line. Stops at the first benchmark that fails (its exit code). The wall time of each run is
kept in ``reports/benchmarks/_durations.json`` for the next ETA.

    python benchmarks/_run_all.py [-q] [NAME …]      (default: every benchmark)
"""
from _common import ROOT

import json
import subprocess
import sys
import time

from cobot_calib.dag.progress import QUIET, Progress, set_verbosity

DURATIONS = ROOT / "reports" / "benchmarks" / "_durations.json"


def main(argv: list[str]) -> int:
    if "-q" in argv or "--quiet" in argv:
        set_verbosity(QUIET)
    names = [a for a in argv if not a.startswith("-")]
    files = sorted(p for p in (ROOT / "benchmarks").glob("[!_]*.py") if not names or p.stem in names)
    try:
        expected = json.loads(DURATIONS.read_text())
    except (OSError, ValueError):
        expected = {}
    keys = [f"benchmarks/{p.name}" for p in files]
    with Progress(keys, title="make bench", expected=expected) as prog:
        for key, path in zip(keys, files):
            prog.echo(f"== {key}")
            prog.started(key)
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, str(path)], cwd=ROOT, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, text=True, bufsize=1)
            for line in proc.stdout:
                prog.echo(line.rstrip("\n"))
            code = proc.wait()
            seconds = time.perf_counter() - t0
            status = "ran" if code == 0 else "failed"
            prog.finished({"key": key, "status": status, "seconds": seconds},
                          line=f"   {key}: {seconds:.1f} s" + ("" if code == 0 else f", exit code {code}"))
            if code == 0:
                expected[key] = round(seconds, 1)
                DURATIONS.parent.mkdir(parents=True, exist_ok=True)
                DURATIONS.write_text(json.dumps(expected, indent=1, sort_keys=True))
            else:
                return code
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
