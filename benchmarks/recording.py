"""Overhead of recording (issue 6): the same trials with and without a rerun recording.

Run: ``python benchmarks/recording.py``.  Prints seconds per trial both ways
and the ratio, measured in this one run, plus the file sizes.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from topobench.harness.trial import run_trial
from topobench.protocols import TrialSpec
from topobench.recording import TrialRecorder, recording_id


def main() -> None:
    specs = [TrialSpec(world=f"paper-10-1.6:{i}", strategy="lbe", seed=i) for i in range(5)]
    run_trial(specs[0])  # warm the kernels
    plain = rec = 0.0
    size = 0
    steps = 0
    with tempfile.TemporaryDirectory() as d:
        for k, spec in enumerate(specs):
            t0 = time.perf_counter()
            r = run_trial(spec).result
            plain += time.perf_counter() - t0
            path = Path(d) / f"{k}.rrd"
            t0 = time.perf_counter()
            r2 = run_trial(spec, observer=TrialRecorder(path, recording_id(spec.model_dump_json()))).result
            rec += time.perf_counter() - t0
            assert r.steps == r2.steps and r.rank == r2.rank
            size += path.stat().st_size
            steps += r.steps
    print(f"{len(specs)} trials of LBE on paper-10-1.6, {steps} steps in all")
    print(f"without recording: {plain / len(specs):.3f} s per trial; with: {rec / len(specs):.3f} s per trial; "
          f"ratio {rec / plain:.1f}x; {size / steps:.0f} bytes of .rrd per step")


if __name__ == "__main__":
    main()
