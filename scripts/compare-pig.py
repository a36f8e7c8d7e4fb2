"""Our hip, knee and ankle flexion next to Vicon Plug-in Gait's own angles in the same file,
and our sagittal joint moments next to its moments.
Usage: python scripts/compare-pig.py markerspace TRIAL.c3d STATIC.c3d|- [extra reconstruct args]
("-": no static trial, as for gait_pig_dec)
Runs `markerspace reconstruct`, reads joint_angles.mot and joint_torques.sto, and the trial's
PiG points (LHipAngles… / LHipMoment…, or LViconHipAngles…) via `markerspace markers --csv`
(their X = flexion, deg; moments N·mm/kg), and prints per side the correlation r and, for
angles, the RMS difference. Moments are compared where Plug-in Gait has them (it computes
them with the force platforms' loads); their sign conventions differ, so r may be negative."""
import csv
import math
import subprocess
import sys
import tempfile
from pathlib import Path

exe, trial, static = sys.argv[1:4]
extra = sys.argv[4:]
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    with_static = [] if static == "-" else ["--static", static]
    subprocess.run([exe, "reconstruct", trial, *with_static, "--out", str(tmp / "r"), *extra], check=True, capture_output=True)
    def table(name):
        lines = (tmp / "r" / name).read_text().splitlines()
        head = lines.index("endheader")
        names = lines[head + 1].split("\t")
        out = {n: [] for n in names}
        for row in lines[head + 2:]:
            for n, v in zip(names, row.split("\t")):
                out[n].append(float(v))
        return out

    ours = table("joint_angles.mot")
    torques = table("joint_torques.sto")
    powers = table("joint_powers.sto")
    subprocess.run([exe, "markers", trial, "--csv", str(tmp / "m.csv")], check=True, capture_output=True)
    rows = list(csv.reader(open(tmp / "m.csv")))
    header = rows[0]

    def column(name):
        """The header's index of `name`, or of `PREFIX:name` (gait_pig_dec's `A22:`)."""
        for i, h in enumerate(header):
            if h == name or h.endswith(":" + name):
                return i
        return None

    def pig(label):
        for cand in (label, label.replace("L", "LVicon", 1) if label.startswith("L") else label.replace("R", "RVicon", 1)):
            i = column(f"{cand}_x")
            if i is not None:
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

    def against_pig(what, table, columns, component):
        """Each (our column pattern, sign, Plug-in Gait name) per side against the file's
        points of that name (and their LVicon… twins: cp_gait has both sets), component
        `component` (0 = X, 2 = Z)."""
        print(f"{Path(trial).name}: our joint {what} vs Plug-in Gait's (where it has them)")
        for ours_name, sign, pig_name in columns:
            for side in ("l", "r"):
                name = ours_name.format(side)
                o = table.get(name)
                label = f"{side.upper()}{pig_name}"
                found = False
                for cand in (label, label.replace(side.upper(), side.upper() + "Vicon", 1)):
                    i = column(f"{cand}_{'xyz'[component]}")
                    if o is None or i is None:
                        continue
                    p = [float(r[i]) if r[i] else math.nan for r in rows[1:]]
                    r, _, _ = stats([sign * x for x in o], p)
                    n = sum(1 for x in p if math.isfinite(x))
                    print(f"  {name} vs {cand}: r = {r:+.3f} over {n} frames")
                    found = True
                if not found:
                    print(f"  {name}: no Plug-in Gait {what} in the file")

    # Sagittal moments: the hip's and the knee's about their flexion axis (the child frame's
    # Z; the knee flexes about -Z), the ankle's hinge (Plug-in Gait's X, N·mm/kg).
    against_pig("moments", torques, [("hip_{}_z_moment", 1.0, "HipMoment"), ("knee_{}_z_moment", -1.0, "KneeMoment"), ("ankle_angle_{}_moment", 1.0, "AnkleMoment")], 0)
    # Joint powers (convention-free: torque times angular velocity): Plug-in Gait keeps the
    # total in its power points' Z (W/kg).
    against_pig("powers", powers, [("hip_{}_power", 1.0, "HipPower"), ("knee_{}_power", 1.0, "KneePower"), ("ankle_angle_{}_power", 1.0, "AnklePower")], 2)
