"""How a zero-lag low-pass bends rigid distances at fast motion (docs/decisions.md, session
16, pitch_obp's wrist at release), re-computed with SciPy: for pairs of markers, their
distance over a window of frames raw and after SciPy's filtfilt (a 2nd-order Butterworth
run forward and backward: 4th order zero-lag, no Winter correction), with the second
derivative of the filtered distance, which a rigid segment keeps at zero.

With --write-rigid OUT.c3d it also writes the trial with every marker filtered the same way,
except that the markers of each cluster (comma-separated) are filtered as one rigid body:
per frame their best-fit rotation and centroid to the cluster's mean shape (Kabsch, three
Procrustes rounds), the centroid and the sign-continuous quaternion filtered, the mean shape
placed back on them. Reconstruct it with `--cutoff 60 --fixed-cutoff` to compare with the
same file filtered marker by marker (`--write-independent OUT.c3d`).

Usage (numpy, scipy and ezc3d in the Python):
  python scripts/filtered-rigidity.py ../shared/c3d/pitch_obp.c3d --frames 470:540 \\
      --pairs RWRA-RWRB,RFIN-RWRA,RFIN-RWRB,RFRM-RWRA,RFRM-RWRB
  python scripts/filtered-rigidity.py ../shared/c3d/pitch_obp.c3d --cutoff 15 \\
      --write-rigid /tmp/rigid.c3d --clusters RFRM,RWRA,RWRB:LFRM,LWRA,LWRB
"""
import argparse
import ezc3d
import numpy as np
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import Rotation


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('trial')
    ap.add_argument('--cutoff', type=float, default=15.0)
    ap.add_argument('--frames', default='')
    ap.add_argument('--pairs', default='')
    ap.add_argument('--write-rigid', default='')
    ap.add_argument('--write-independent', default='')
    ap.add_argument('--clusters', default='')
    a = ap.parse_args()
    c = ezc3d.c3d(a.trial)
    labels = [l.strip() for l in c['parameters']['POINT']['LABELS']['value']]
    rate = float(c['parameters']['POINT']['RATE']['value'][0])
    units = c['parameters']['POINT']['UNITS']['value'][0].strip().strip('\0')
    to_mm = 1000.0 if units == 'm' else 1.0
    pts = c['data']['points'].copy()
    b, a_ = butter(2, a.cutoff / (rate / 2))

    def filt(x):
        return filtfilt(b, a_, x, axis=0)

    x = pts[:3].transpose(2, 1, 0) * to_mm  # frames × markers × 3, mm
    first = c['header']['points']['first_frame']
    if a.pairs:
        lo, hi = (int(v) for v in a.frames.split(':')) if a.frames else (first, first + x.shape[0])
        sl = slice(lo - first, hi - first)
        for pair in a.pairs.split(','):
            p, q = (labels.index(n) for n in pair.split('-'))
            raw = np.linalg.norm(x[:, p] - x[:, q], axis=1)
            f = np.linalg.norm(filt(x[:, p]) - filt(x[:, q]), axis=1)
            d2 = np.gradient(np.gradient(f)) * rate * rate / 1000.0
            print(f'{pair}: raw {raw[sl].min():.1f}–{raw[sl].max():.1f} mm, filtered '
                  f'{f[sl].min():.1f}–{f[sl].max():.1f} mm, |d²/dt²| of the filtered up to '
                  f'{np.abs(d2[sl]).max():.0f} m/s² (frames {lo}–{hi - 1})')
    if a.write_rigid or a.write_independent:
        y = filt(x.reshape(x.shape[0], -1)).reshape(x.shape)
        if a.write_independent:
            out = pts.copy()
            out[:3] = y.transpose(2, 1, 0) / to_mm
            c['data']['points'] = out
            c.write(a.write_independent)
        if a.write_rigid:
            for cluster in filter(None, a.clusters.split(':')):
                idx = [labels.index(n) for n in cluster.split(',')]
                m = x[:, idx]
                cen = m.mean(axis=1)
                shape = (m - cen[:, None]).mean(axis=0)
                for _ in range(3):
                    rots = []
                    for k in range(len(m)):
                        u, _, vt = np.linalg.svd(shape.T @ (m[k] - cen[k]))
                        s = np.sign(np.linalg.det(vt.T @ u.T))
                        rots.append(vt.T @ np.diag([1.0, 1.0, s]) @ u.T)
                    shape = np.mean([r.T @ (m[k] - cen[k]).T for k, r in enumerate(rots)], axis=0).T
                quat = Rotation.from_matrix(np.array(rots)).as_quat()
                for k in range(1, len(quat)):
                    if quat[k] @ quat[k - 1] < 0:
                        quat[k] = -quat[k]
                qf = filt(quat)
                qf /= np.linalg.norm(qf, axis=1, keepdims=True)
                rf = Rotation.from_quat(qf).as_matrix()
                cf = filt(cen)
                for j, i in enumerate(idx):
                    y[:, i] = cf + np.einsum('fij,j->fi', rf, shape[j])
            out = pts.copy()
            out[:3] = y.transpose(2, 1, 0) / to_mm
            c['data']['points'] = out
            c.write(a.write_rigid)


if __name__ == '__main__':
    main()
