"""A reconstruction's files obey the model's equations of motion, by MuJoCo 4.0.0 (PyPI).

`markerspace reconstruct` writes, per frame, the state the frame starts with (qpos.csv,
qvel.csv), its first control step's accelerations (qacc.csv) and the generalised forces the
controller applied (qfrc_applied.csv), the scaled model (model.xml) and the ground reactions it
applied to the feet (grf.mot: force, centre of pressure, free moment, lab axes). MuJoCo loads
model.xml and, frame by frame, its inverse dynamics of (qpos, qvel, qacc) must equal
qfrc_applied plus the ground reactions' generalised forces on calcaneus_l / calcaneus_r
(mj_applyFT at the centre of pressure): the torques we report are the ones that make the
reported motion, with the loads we report, in an engine that is not ours. Also: the files'
column names are MuJoCo's qpos and DOF order of model.xml.

Trials: pig_gait with its static trial (two force platforms) and the synthetic throw made by
`markerspace synth` (none), the latter on the default and the paper model. Frames where a foot's load is under the 20 N below which grf.mot
holds the centre of pressure at the contact's nearest defined one (the applied wrench's point
is then not in the file) are left out and counted.
Usage: python tests/mujoco/check_reconstruction.py path/to/markerspace path/to/shared/c3d"""
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np

exe, shared = sys.argv[1], Path(sys.argv[2])
CONTACT_N = 20.0


def read_csv(path):
    with open(path) as f:
        names = f.readline().strip().split(",")
    return names, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def read_mot(path):
    lines = Path(path).read_text().splitlines()
    start = next(i for i, l in enumerate(lines) if l.strip() == "endheader") + 1
    names = lines[start].split("\t")
    return names, np.array([[float(v) for v in l.split("\t")] for l in lines[start + 1:] if l.strip()], ndmin=2)


def mujoco_names(m):
    """qpos and DOF names as markerspace writes them, in MuJoCo's order."""
    qpos, dofs = [], []
    for j in range(m.njnt):
        name = m.joint(j).name
        kind = int(m.jnt_type[j])
        nq, nv = {int(mujoco.mjtJoint.mjJNT_FREE): (7, 6), int(mujoco.mjtJoint.mjJNT_BALL): (4, 3)}.get(kind, (1, 1))
        qpos += [name] if nq == 1 else [f"{name}_{k}" for k in range(nq)]
        dofs += [name] if nv == 1 else [f"{name}_{k}" for k in range(nv)]
    return qpos, dofs


def check(label, out):
    failures = []
    m = mujoco.MjModel.from_xml_path(str(out / "model.xml"))
    # Joint ranges would add limit forces to MuJoCo's inverse dynamics; markerspace's
    # controller keeps its own limits inside Γ.
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d = mujoco.MjData(m)
    qpos_names, dof_names = mujoco_names(m)
    cols = {}
    for name, expect in [("qpos", qpos_names), ("qvel", dof_names), ("qacc", dof_names), ("qfrc_applied", dof_names)]:
        header, values = read_csv(out / f"{name}.csv")
        if header[1:] != expect:
            failures.append(f"{label}: {name}.csv's columns are not model.xml's order")
        cols[name] = values
    frames = cols["qpos"].shape[0]
    times = {n: v[:, 0] for n, v in cols.items()}
    if any(v.shape[0] != frames or not np.array_equal(times[n], times["qpos"]) for n, v in cols.items()):
        failures.append(f"{label}: the files' frames or times differ")
        return failures, 0, 0
    up = -np.array(m.opt.gravity) / np.linalg.norm(m.opt.gravity)
    feet = []
    grf_path = out / "grf.mot"
    if grf_path.exists():
        names, grf = read_mot(grf_path)
        if grf.shape[0] != frames:
            failures.append(f"{label}: grf.mot has {grf.shape[0]} rows for {frames} frames")
            return failures, 0, 0
        for side in ("l", "r"):
            at = lambda what: [names.index(f"{what}_{side}_{a}") for a in ("x", "y", "z")] if what == "ground_torque" else [names.index(f"ground_force_{side}_{what}{a}") for a in ("x", "y", "z")]
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"calcaneus_{side}")
            if f"ground_force_{side}_vx" in names:
                feet.append((body, grf[:, at("v")], grf[:, at("p")], grf[:, at("ground_torque")]))
    peak = np.abs(cols["qfrc_applied"][:, 1:]).max(axis=0)
    worst, worst_at, skipped, checked = 0.0, None, 0, 0
    for f in range(frames):
        loads = [(b, F[f], P[f], T[f]) for b, F, P, T in feet if np.any(F[f] != 0.0)]
        if any(F @ up < CONTACT_N for _, F, _, _ in loads):
            skipped += 1
            continue
        d.qpos[:] = cols["qpos"][f, 1:]
        d.qvel[:] = cols["qvel"][f, 1:]
        d.qacc[:] = cols["qacc"][f, 1:]
        mujoco.mj_inverse(m, d)
        ground = np.zeros(m.nv)
        for body, F, P, T in loads:
            mujoco.mj_applyFT(m, d, F, T, P, body, ground)
        residual = d.qfrc_inverse - (cols["qfrc_applied"][f, 1:] + ground)
        # What the files' decimals allow: 1e-6 of each DOF's peak (at least 1 N·m or N) for
        # the state's 9 decimals, and a micrometre of lever under each load for grf.mot's 6
        # (its centre of pressure rounded by up to 0.87 µm: under 700 N, 6e-4 N·m).
        allowed = 1e-6 * np.maximum(peak, 1.0) + 1e-6 * sum(np.linalg.norm(F) for _, F, _, _ in loads)
        ratio = np.abs(residual) / allowed
        k = int(np.argmax(ratio))
        if ratio[k] > worst:
            worst, worst_at = ratio[k], (f, dof_names[k], residual[k], residual[k] / max(peak[k], 1.0))
        checked += 1
    print(f"{label}: {checked} frames against MuJoCo's inverse dynamics ({skipped} under {CONTACT_N:.0f} N at a foot left out, "
          f"{len(feet)} feet loaded): worst difference {worst:.2f} of what the files' rounding allows"
          + (f" (frame {worst_at[0]}, {worst_at[1]}: {worst_at[2]:+.2e}, {worst_at[3]:.1e} of its peak)" if worst_at else ""))
    if checked < frames // 2:
        failures.append(f"{label}: only {checked} of {frames} frames checked")
    if worst > 1.0:
        failures.append(f"{label}: MuJoCo's inverse dynamics differs from qfrc_applied + ground by {worst_at[2]:+.2e} at frame {worst_at[0]} ({worst_at[1]}), {worst:.1f}× what the files' rounding allows")
    if label.startswith("pig_gait") and len(feet) != 2:
        failures.append(f"{label}: {len(feet)} feet in grf.mot, expected 2")
    return failures, checked, skipped


failures = []
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    subprocess.run([exe, "synth", "--motion", "throw", "--noise-mm", "1", "--gaps", "3", "--out", str(tmp / "throw.c3d"),
                    "--static-out", str(tmp / "throw_static.c3d")], check=True, capture_output=True)
    throw = [str(tmp / "throw.c3d"), "--static", str(tmp / "throw_static.c3d")]
    runs = [("synthetic throw", throw), ("synthetic throw, paper model", [*throw, "--variant", "paper"])]
    if (shared / "pig_gait.c3d").exists():
        runs.append(("pig_gait", [str(shared / "pig_gait.c3d"), "--static", str(shared / "pig_static.c3d")]))
    else:
        print(f"{shared} has no pig_gait.c3d: the trial with ground reactions is skipped")
    for label, args in runs:
        out = tmp / label.replace(" ", "_")
        subprocess.run([exe, "reconstruct", *args, "--out", str(out)], check=True, capture_output=True)
        f, _, _ = check(label, out)
        failures += f
if failures:
    print("\n".join(failures))
    sys.exit(1)
print("the reconstructions' files obey the equations of motion in MuJoCo")
