"""Conversion time and peak memory for the whole release (targets: < 60 s, < 4 GB on 2 cores).

    python benchmarks/bench_conversion.py [--raw-dir ../shared/dexskills]

Each phase runs in this process; peak memory is the process's maximum resident set size.
Verification is not part of the conversion: tests re-window the written episodes separately.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from conversions.convert import convert
from conversions.primitive_episodes import rebuild_episodes
from conversions.release import default_release_dir, load_primitive_samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--raw-dir", type=Path, default=default_release_dir())
    args = parser.parse_args()
    rows = []
    t = time.perf_counter()
    samples = load_primitive_samples(args.raw_dir)
    rows.append(("load + validate primitive windows", time.perf_counter() - t))
    t = time.perf_counter()
    rebuild_episodes(samples)
    rows.append(("rebuild 288 demonstrations", time.perf_counter() - t))
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        result = convert(args.raw_dir, Path(tmp) / "out")
        rows.append(("whole conversion (both datasets, cards)", time.perf_counter() - t))
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # KiB on Linux
    print("| phase | seconds |\n|---|---|")
    for name, sec in rows:
        print(f"| {name} | {sec:.1f} |")
    print(f"\npeak memory (max RSS): {peak_gb:.2f} GB; "
          f"{sum(result.primitives.demonstrations.values())} demonstrations, {result.primitive_frames} primitive frames, "
          f"{sum(r['frames'] for r in result.recordings.values())} long-horizon frames")


if __name__ == "__main__":
    main()
