"""Per-call cost (µs, through Python) of Pinocchio's RNEA, CRBA, frame Jacobians and ABA on
markerspace's exported MJCF: python scripts/bench-dynamics-pinocchio.py MODEL.xml"""
import sys
import time

import numpy as np
import pinocchio as pin

model = pin.buildModelFromMJCF(sys.argv[1])
data = model.createData()
rng = np.random.default_rng(1)
q = pin.neutral(model)
v = rng.uniform(-0.5, 0.5, model.nv)
a = np.full(model.nv, 0.1)
tau = np.zeros(model.nv)
sites = [f.name for f in model.frames if f.type == pin.FrameType.OP_FRAME]
fids = [model.getFrameId(n) for n in sites][:40]


def best(f, n=2000):
    for _ in range(200):
        f()
    out = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            f()
        out.append((time.perf_counter() - t) / n * 1e6)
    return min(out)


def jacobians():
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for f in fids:
        pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED)


rnea = best(lambda: pin.rnea(model, data, q, v, a))
crba = best(lambda: pin.crba(model, data, q))
jac = best(jacobians)
aba = best(lambda: pin.aba(model, data, q, v, tau))
print(f"pinocchio {pin.__version__} (Python) nv {model.nv}, {len(fids)} frames: RNEA {rnea:.2f} µs | CRBA {crba:.2f} µs | "
      f"{len(fids)} frame Jacobians {jac:.2f} µs | ABA {aba:.2f} µs")
if len(sys.argv) > 2:
    import json
    ours = json.load(open(sys.argv[2]))
    print(f"  Pinocchio (Python) / markerspace (native): RNEA {rnea / ours['rnea']:.1f}× | CRBA {crba / ours['crba']:.1f}× | "
          f"Jacobians {jac / ours['jacobians']:.1f}× | ABA / forward dynamics {aba / ours['forward']:.1f}×")

