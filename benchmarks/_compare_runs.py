"""Compare the models and validation tables of two pipeline runs on the same recordings:

    python benchmarks/_compare_runs.py RUN_A RUN_B     (folders holding reports/ and processed/)

Prints the largest parameter difference over every model.yaml, rank/trust changes, and the
largest difference of every validation statistic. Used to check that a refactoring keeps the
models (docs/architecture.md, "Same models")."""
import sys
from pathlib import Path
import numpy as np, yaml, pandas as pd
a, b = Path(sys.argv[1]), Path(sys.argv[2])
worst = {}
def num(x):
    return np.array(x, dtype=float)
models = sorted(p.relative_to(a / "reports") for p in (a / "reports").rglob("model.yaml") if "robots" not in p.parts)
for rel in models:
    A = yaml.safe_load((a / "reports" / rel).read_text()); B = yaml.safe_load((b / "reports" / rel).read_text())
    d = 0.0
    for k in ("a", "alpha", "d", "theta"):
        d = max(d, np.max(np.abs(num([j[k] for j in A["joints"]]) - num([j[k] for j in B["joints"]]))))
    d = max(d, np.max(np.abs(num(A["tool_points"]) - num(B["tool_points"]))), np.max(np.abs(num(A["T_world_base"]) - num(B["T_world_base"]))))
    worst[str(rel)] = d
    sa, sb = A["source"], B["source"]
    for k in ("trusted", "rank"):
        if sa.get(k) != sb.get(k):
            print("DIFF", rel, k, sa.get(k), sb.get(k))
print(f"{len(models)} models; max |Δ parameter| = {max(worst.values()):.3g} (m | rad) at {max(worst, key=worst.get)}")
for f in sorted((a / "processed/results").glob("*_validation.parquet")):
    x = pd.read_parquet(f); y = pd.read_parquet(b / "processed/results" / f.name)
    m = x.merge(y, on=["dataset", "model", "validation"], suffixes=("_a", "_b"))
    assert len(m) == len(x) == len(y), f.name
    dd = max(np.nanmax(np.abs(m[c + "_a"] - m[c + "_b"])) for c in ("mean", "std", "max", "rms"))
    print(f"{f.name:34s} rows {len(x):3d}  max |Δ stat| {dd:.3g} m")
