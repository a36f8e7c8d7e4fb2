"""The reconstruction's OpenSim files load in OpenSim 4.6 (PyPI `opensim`): joint_angles.mot,
joint_velocities.mot, joint_accelerations.mot, joint_torques.sto and joint_powers.sto as TimeSeriesTable,
markers.trc as TimeSeriesTableVec3, with the frame count, the column labels and the values
markerspace wrote.
Usage: python tests/opensim/check_files.py path/to/markerspace"""
import subprocess
import sys
import tempfile
from pathlib import Path

import opensim

exe = sys.argv[1]
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    subprocess.run([exe, "synth", "--motion", "gait", "--out", str(tmp / "gait.c3d"), "--static-out", str(tmp / "static.c3d"), "--noise-mm", "0.5"], check=True, capture_output=True)
    subprocess.run([exe, "reconstruct", str(tmp / "gait.c3d"), "--static", str(tmp / "static.c3d"), "--substeps", "2", "--out", str(tmp / "out")], check=True, capture_output=True)
    out = tmp / "out"
    frames = len((out / "qpos.csv").read_text().splitlines()) - 1
    mot = opensim.TimeSeriesTable(str(out / "joint_angles.mot"))
    assert mot.getNumRows() == frames, (mot.getNumRows(), frames)
    labels = list(mot.getColumnLabels())
    for name in ["pelvis_tilt", "pelvis_tx", "hip_flexion_r", "knee_angle_l", "ankle_angle_r", "lumbar_extension", "arm_flex_r", "elbow_flex_l"]:
        assert name in labels, name
    assert mot.getTableMetaDataAsString("inDegrees") == "yes"
    knee = mot.getDependentColumn("knee_angle_r").to_numpy()
    assert 30 < knee.max() - knee.min() < 120, f"knee range {knee.max() - knee.min():.1f} deg"
    # The angles' time derivatives: same columns, in degrees; their central differences
    # agree with the recorded rates (knee flexion, a hinge; hip flexion, a ball coordinate).
    time = mot.getIndependentColumn()
    for fname, title in [("joint_velocities.mot", "Speeds"), ("joint_accelerations.mot", "Accelerations")]:
        t = opensim.TimeSeriesTable(str(out / fname))
        assert t.getNumRows() == frames and list(t.getColumnLabels()) == labels, fname
        assert t.getTableMetaDataAsString("inDegrees") == "yes", fname
    vel = opensim.TimeSeriesTable(str(out / "joint_velocities.mot"))
    for name in ["knee_angle_r", "hip_flexion_l"]:
        a = mot.getDependentColumn(name).to_numpy()
        v = vel.getDependentColumn(name).to_numpy()
        dt = time[1] - time[0]
        fd = (a[2:] - a[:-2]) / (2 * dt)
        err = abs(fd - v[1:-1]).max()
        assert err < 0.05 * abs(v).max(), f"{name}: rate vs difference {err:.1f} deg/s of {abs(v).max():.1f}"
    sto = opensim.TimeSeriesTable(str(out / "joint_torques.sto"))
    assert sto.getNumRows() == frames
    # Hinges by coordinate; ball joints (the default model's knee: three rotations) by their
    # child frame's axes.
    labels = list(sto.getColumnLabels())
    assert "elbow_flex_l_moment" in labels and "knee_r_z_moment" in labels, labels[:12]
    pw = opensim.TimeSeriesTable(str(out / "joint_powers.sto"))
    assert pw.getNumRows() == frames
    assert "knee_r_power" in list(pw.getColumnLabels())
    trc = opensim.TimeSeriesTableVec3(str(out / "markers.trc"))
    assert trc.getNumRows() == frames
    tl = list(trc.getColumnLabels())
    assert "LASI" in tl and "LASI_model" in tl, tl[:6]
    print(f"OpenSim {opensim.__version__}: joint_angles.mot ({mot.getNumColumns()} coordinates), joint_torques.sto "
          f"({sto.getNumColumns()} columns), markers.trc ({trc.getNumColumns()} markers), {frames} frames each: loaded")
