"""Our hip, knee and ankle flexion next to Vicon Plug-in Gait's own angles in the same file.
Usage: python scripts/compare-pig.py markerspace TRIAL.c3d STATIC.c3d
Runs `markerspace reconstruct`, reads joint_angles.mot, and the trial's PiG angle points
(LHipAngles… or LViconHipAngles…) via `markerspace markers --csv` (their X = flexion, in deg),
and prints per side the correlation r and the RMS difference."""
import csv
import math
import subprocess
import sys
import tempfile
from pathlib import Path

exe, trial, static = sys.argv[1:4]
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    subprocess.run([exe, "reconstruct", trial, "--static", static, "--out", str(tmp / "r")], check=True, capture_output=True)
    lines = (tmp / "r" / "joint_angles.mot").read_text().splitlines()
    head = lines.index("endheader")
    names = lines[head + 1].split("\t")
    ours = {n: [] for n in names}
    for row in lines[head + 2:]:
        for n, v in zip(names, row.split("\t")):
            ours[n].append(float(v))
    subprocess.run([exe, "markers", trial, "--csv", str(tmp / "m.csv")], check=True, capture_output=True)
    rows = list(csv.reader(open(tmp / "m.csv")))
    header = rows[0]

    def pig(label):
        for cand in (label, label.replace("L", "LVicon", 1) if label.startswith("L") else label.replace("R", "RVicon", 1)):
            col = f"{cand}_x"
            if col in header:
                i = header.index(col)
                return [float(r[i]) if r[i] else math.nan for r in rows[1:]]
        return None

    def stats(a, b):
        pairs = [(x, y) for x, y in zip(a, b) if math.isfinite(x) and math.isfinite(y)]
        n = len(pairs)
        ma, mb = sum(p[0] for p in pairs) / n, sum(p[1] for p in pairs) / n
        cov = sum((x - ma) * (y - mb) for x, y in pairs)
        va = math.sqrt(sum((x - ma) ** 2 for x, _ in pairs))
        vb = math.sqrt(sum((y - mb) ** 2 for _, y in pairs))
        rms = math.sqrt(sum((x - y) ** 2 for x, y in pairs) / n)
        return cov / (va * vb), rms, ma - mb

    print(f"{Path(trial).name}: ours vs Plug-in Gait (deg)")
    for ours_name, pig_name in [("hip_flexion", "HipAngles"), ("knee_angle", "KneeAngles"), ("ankle_angle", "AnkleAngles")]:
        for side in ("l", "r"):
            p = pig(f"{side.upper()}{pig_name}")
            o = ours.get(f"{ours_name}_{side}")
            if p is None or o is None:
                print(f"  {ours_name}_{side}: no Plug-in Gait angle in the file")
                continue
            r, rms, offset = stats(o, p)
            print(f"  {ours_name}_{side:1}: r = {r:+.3f}, RMS difference {rms:5.1f}°, mean offset {offset:+5.1f}°")
