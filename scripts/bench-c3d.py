"""Parse throughput of ezc3d on a C3D file (MB/s): python scripts/bench-c3d.py FILE."""
import os
import statistics
import sys
import time

import ezc3d

path = sys.argv[1]
mb = os.path.getsize(path) / 1e6
ezc3d.c3d(path)  # warm up (and the page cache)
t = time.perf_counter()
ezc3d.c3d(path)
once = max(time.perf_counter() - t, 1e-6)
repeats = min(200, max(5, int(5 / once)))
times = []
for _ in range(repeats):
    t = time.perf_counter()
    ezc3d.c3d(path)
    times.append(time.perf_counter() - t)
times.sort()
print(f"ezc3d {ezc3d.__version__ if hasattr(ezc3d, '__version__') else ''} (Python): {os.path.basename(path)}: "
      f"best {mb / times[0]:.0f} MB/s, median {mb / statistics.median(times):.0f} MB/s over {repeats} reads")
