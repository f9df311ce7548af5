"""Serial vs 2 workers on a default-size sweep (benchmark, not a test)."""
import dataclasses, shutil, sys, time
from pathlib import Path

def main():
    import pandas as pd
    from rotenv.agents.sweep import SweepConfig, run_sweep, records_equal
    eps = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    cfg = SweepConfig(step_deg=5.0, episodes=eps, env_kwargs=dict(width=640, height=480, reconstructor="geometric", gar=True))
    n = len(cfg.plan())
    root = Path("/tmp/bench/runs"); shutil.rmtree(root, ignore_errors=True)
    res = {}
    for name, c in (("serial", cfg), ("workers2", dataclasses.replace(cfg, workers=2)), ("serial_b", cfg),
                    ("workers2_b", dataclasses.replace(cfg, workers=2))):
        t = time.perf_counter(); run_sweep(c, root / name, progress=False); dt = time.perf_counter() - t
        res[name] = dt
        print(f"{name:12s} {dt:7.1f} s  {n / dt:5.2f} views/s", flush=True)
    a = pd.read_parquet(root / "serial" / "records.parquet"); b = pd.read_parquet(root / "workers2" / "records.parquet")
    print("views", n, "rows", len(a), "identical (timing aside):", records_equal(a, b))
    s = (res["serial"] + res["serial_b"]) / 2; w = (res["workers2"] + res["workers2_b"]) / 2
    print(f"speed-up 2 workers vs serial: {s / w:.2f}x (mean of 2 runs each)")

if __name__ == "__main__":
    main()
