"""grf.mot and external_loads.xml against OpenSim 4.6 and ezc3d 1.7.2 (PyPI), on the shared
gait trials with force platforms (../shared/c3d; skipped without it):
- OpenSim reads external_loads.xml, and its ExternalForces, on a model with calcn_l/calcn_r,
  give grf.mot's force, point and torque at the file's times (the identifiers resolve);
- grf.mot's force and centre of pressure per foot match ezc3d's force-platform data (its
  own reading of the plates, unfiltered; summed over the plates under the foot) over the
  frames above half the foot's peak: centre of pressure median <= 3 mm and max <= 15 mm, force
  RMS <= 8 % of the peak (ours is low-passed at the foot markers' cut-off). Plates whose
  FORCE_PLATFORM:ZERO frames are not at zero load are left out: ezc3d does not subtract that
  baseline (fp_type3's type-2 plates read -180 and -213 N unloaded), markerspace does.
Usage: python tests/opensim/check_grf.py path/to/markerspace path/to/shared/c3d"""
import subprocess
import sys
import tempfile
from pathlib import Path

import ezc3d
import numpy as np
import opensim

exe, shared = sys.argv[1], Path(sys.argv[2])
if not (shared / "pig_gait.c3d").exists():
    print(f"no {shared}/pig_gait.c3d: grf.mot not checked against ezc3d")
    sys.exit(0)

TRIALS = [("pig_gait", "pig_static"), ("cp_gait", "cp_static"), ("gait_pig_dec", None), ("walking2", None)]


def storage(path):
    lines = path.read_text().split("\n")
    e = lines.index("endheader")
    names = lines[e + 1].split("\t")
    rows = np.array([[float(x) for x in l.split("\t")] for l in lines[e + 2:] if l.strip()])
    return names, rows


checked = 0
with tempfile.TemporaryDirectory() as tmp:
    for trial, static in TRIALS:
        out = Path(tmp) / trial
        cmd = [exe, "reconstruct", str(shared / f"{trial}.c3d"), "--out", str(out)]
        if static:
            cmd += ["--static", str(shared / f"{static}.c3d")]
        subprocess.run(cmd, check=True, capture_output=True)
        names, rows = storage(out / "grf.mot")
        time = rows[:, 0]
        col = lambda n: rows[:, names.index(n)]

        # OpenSim: the external loads on a stub model with the gait models' foot bodies.
        model = opensim.Model()
        for s in "lr":
            b = opensim.Body(f"calcn_{s}", 1.0, opensim.Vec3(0), opensim.Inertia(0.01))
            model.addBody(b)
            model.addJoint(opensim.FreeJoint(f"free_{s}", model.getGround(), b))
        loads = opensim.ExternalLoads(str(out / "external_loads.xml"), True)
        assert loads.getDataFileName() == "grf.mot", loads.getDataFileName()
        data = opensim.Storage(str(out / "grf.mot"))
        assert loads.getSize() == 2, loads.getSize()
        for i in range(loads.getSize()):
            f = loads.get(i).clone()
            f.setDataSource(data)
            model.addForce(f)
        model.initSystem()
        for i in range(2):
            f = opensim.ExternalForce.safeDownCast(model.getForceSet().get(i))
            s = f.get_applied_to_body()[-1]
            k = int(np.argmax(col(f"ground_force_{s}_vz")))
            t = time[k]
            got = [f.getForceAtTime(t), f.getPointAtTime(t), f.getTorqueAtTime(t)]
            want = [[col(f"ground_force_{s}_v{a}")[k] for a in "xyz"], [col(f"ground_force_{s}_p{a}")[k] for a in "xyz"],
                    [col(f"ground_torque_{s}_{a}")[k] for a in "xyz"]]
            for g, w in zip(got, want):
                assert np.allclose([g.get(j) for j in range(3)], w, atol=1e-6), (trial, s, t, [g.get(j) for j in range(3)], w)

        # ezc3d: its force-platform data at our frames, summed per foot.
        c = ezc3d.c3d(str(shared / f"{trial}.c3d"), extract_forceplat_data=True)
        ar = c["header"]["analogs"]["frame_rate"]
        idx = np.round(time * ar).astype(int)
        zero = c["parameters"]["FORCE_PLATFORM"].get("ZERO", {}).get("value", [1, 10])
        plates = []
        for p in c["data"]["platform"]:
            base = p["force"][2, max(int(zero[0]) - 1, 0):int(zero[1])].mean() if len(zero) == 2 else 0.0
            if abs(base) > 5.0:
                continue
            scale = 1000.0 if p["unit_position"] == "mm" else 1.0
            plates.append((p["force"][:, idx].T, p["center_of_pressure"][:, idx].T / scale))
        for s in "lr":
            force = np.stack([col(f"ground_force_{s}_v{a}") for a in "xyz"], 1)
            cop = np.stack([col(f"ground_force_{s}_p{a}") for a in "xyz"], 1)
            peak = force[:, 2].max()
            if peak <= 0:
                continue
            ref_f, ref_p = np.zeros_like(force), np.zeros_like(cop)
            for f, p in plates:
                mine = (f[:, 2] > 20) & (force[:, 2] > 20) & (np.linalg.norm(p[:, :2] - cop[:, :2], axis=1) < 0.3)
                ref_f[mine] += f[mine]
                ref_p[mine] += p[mine] * f[mine, 2:3]
            on = ref_f[:, 2] > 0
            ref_p[on] /= ref_f[on, 2:3]
            sel = on & (force[:, 2] > 0.5 * peak)
            assert sel.sum() >= 10, (trial, s, sel.sum())
            dp = np.linalg.norm((cop - ref_p)[sel][:, :2], axis=1) * 1000
            df = np.sqrt((np.linalg.norm(force - ref_f, axis=1)[sel] ** 2).mean())
            print(f"{trial} {s}: {sel.sum()} frames over half the peak ({peak:.0f} N): centre of pressure "
                  f"median {np.median(dp):.1f}, max {dp.max():.1f} mm from ezc3d's; force RMS {df:.1f} N ({100 * df / peak:.1f} %)")
            assert np.median(dp) <= 3.0 and dp.max() <= 15.0, (trial, s, np.median(dp), dp.max())
            assert df <= 0.08 * peak, (trial, s, df, peak)
            checked += 1
assert checked >= 8, checked
print(f"grf.mot: {checked} feet against ezc3d {ezc3d.__version__ if hasattr(ezc3d, '__version__') else '1.7.2'}; "
      f"external_loads.xml resolved by OpenSim {opensim.__version__}")
