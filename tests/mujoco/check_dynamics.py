"""Cross-check markerspace's rigid-body dynamics against MuJoCo.

For the default and the paper model, unscaled and scaled, `markerspace dynamics` exports the
model as MJCF and evaluates random states; MuJoCo loads that MJCF and evaluates the same
states. The mass matrix and the bias forces must agree to 1e-8 relative (to the largest entry),
marker sites to 1e-9 m. Usage: python tests/mujoco/check_dynamics.py path/to/markerspace
"""
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np

exe = sys.argv[1]
cases = [
    ("default", ["--variant", "default"]),
    ("paper", ["--variant", "paper"]),
    ("default scaled", ["--variant", "default", "--mass", "52", "--height", "1.58", "--sex", "female"]),
    ("paper scaled", ["--variant", "paper", "--mass", "98", "--height", "1.93"]),
    ("default static", ["--variant", "default", "--static", str(Path(__file__).resolve().parents[2].parent / "shared/c3d/pig_static.c3d")]),
    ("paper static", ["--variant", "paper", "--static", str(Path(__file__).resolve().parents[2].parent / "shared/c3d/cp_static.c3d")]),
]
rng = np.random.default_rng(20261213)
failures = []
checked = 0
with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    for name, args in cases:
        xml = tmp / "model.xml"
        subprocess.run([exe, "model", *args, "--mjcf", str(xml)], check=True, capture_output=True)
        m = mujoco.MjModel.from_xml_path(str(xml))
        d = mujoco.MjData(m)
        states = []
        for _ in range(20):
            qpos = np.zeros(m.nq)
            for j in range(m.njnt):
                a = m.jnt_qposadr[j]
                t = m.jnt_type[j]
                if t == mujoco.mjtJoint.mjJNT_FREE:
                    qpos[a:a + 3] = rng.uniform(-2, 2, 3)
                    q = rng.normal(size=4)
                    qpos[a + 3:a + 7] = q / np.linalg.norm(q)
                elif t == mujoco.mjtJoint.mjJNT_BALL:
                    q = rng.normal(size=4)
                    qpos[a:a + 4] = q / np.linalg.norm(q)
                else:
                    qpos[a] = rng.uniform(-1.5, 1.5)
            qvel = rng.uniform(-3, 3, m.nv)
            states.append({"qpos": qpos.tolist(), "qvel": qvel.tolist()})
        (tmp / "states.json").write_text(json.dumps(states))
        subprocess.run(
            [exe, "dynamics", *args, "--mjcf", str(tmp / "again.xml"), "--states", str(tmp / "states.json"), "--out", str(tmp / "out.json")],
            check=True, capture_output=True,
        )
        results = json.loads((tmp / "out.json").read_text())
        worst = {"M": 0.0, "bias": 0.0, "site": 0.0}
        for s, r in zip(states, results):
            d.qpos[:] = s["qpos"]
            d.qvel[:] = s["qvel"]
            mujoco.mj_forward(m, d)
            full = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, full, d.qM) if hasattr(d, "qM") else mujoco.mj_fullM(m, d, full)
            ours = np.array(r["mass_matrix"])
            worst["M"] = max(worst["M"], np.abs(ours - full).max() / np.abs(full).max())
            bias = np.array(r["bias"])
            worst["bias"] = max(worst["bias"], np.abs(bias - d.qfrc_bias).max() / max(np.abs(d.qfrc_bias).max(), 1e-12))
            for site, pos in r["sites"].items():
                sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
                worst["site"] = max(worst["site"], np.abs(np.array(pos) - d.site_xpos[sid]).max())
            checked += 1
        print(f"{name:15} nq {m.nq} nv {m.nv}: mass matrix {worst['M']:.1e} rel, bias {worst['bias']:.1e} rel, sites {worst['site']:.1e} m")
        if worst["M"] > 1e-8 or worst["bias"] > 1e-8 or worst["site"] > 1e-9:
            failures.append(name)
print(f"{checked} states checked against MuJoCo {mujoco.__version__}")
if failures:
    print("FAILED:", ", ".join(failures))
    sys.exit(1)
