"""The UDMP learning pipeline in the Python stack a user would otherwise pick, timed on one
demonstration file: scikit-learn GaussianMixture BIC sweeps (K = 1..kmax, full covariances) over
[t, position] and [t, rotation vector], each pooled with em_runs - 1 more EM runs at the chosen K
(as the Rust pipeline's `em_runs`, default 8), gmr's GMR for the typical trajectory, and
movement_primitives' CartesianDMP (50 weights per dimension) fitted to it and rolled out once.

Same data sizes as the Rust pipeline's defaults: the GMMs see 100 resampled points per
demonstration, the typical trajectory and the DMP run at 100 Hz.

Prints one line: `python_ms <milliseconds>` (best of --repeat runs, imports and file reading excluded).
"""
import argparse
import json
import time

import numpy as np
from gmr import GMM
from movement_primitives.dmp import CartesianDMP
from scipy.spatial.transform import Rotation
from sklearn.mixture import GaussianMixture


def resample(demo, n):
    t = np.asarray(demo["t"], dtype=float)
    p = np.asarray(demo["position"], dtype=float)
    q = np.asarray(demo["orientation"], dtype=float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for i in range(1, len(q)):  # sign consistency
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    u = (t - t[0]) / (t[-1] - t[0])
    grid = np.linspace(0.0, 1.0, n)
    pos = np.stack([np.interp(grid, u, p[:, a]) for a in range(3)], axis=1)
    quat = np.stack([np.interp(grid, u, q[:, a]) for a in range(4)], axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return pos, quat, t[-1] - t[0]


def bic_sweep(X, kmax, em_runs):
    best = None
    for k in range(1, kmax + 1):
        g = GaussianMixture(n_components=k, covariance_type="full", reg_covar=1e-6, max_iter=200, random_state=0).fit(X)
        b = g.bic(X)
        if best is None or b < best[0]:
            best = (b, g)
    # Pool the sweep's model with em_runs - 1 more runs at its K (equal weights).
    runs = [best[1]] + [
        GaussianMixture(n_components=best[1].n_components, covariance_type="full", reg_covar=1e-6, max_iter=200, random_state=r).fit(X)
        for r in range(1, em_runs)
    ]
    return GMM(
        n_components=sum(g.n_components for g in runs),
        priors=np.concatenate([g.weights_ / em_runs for g in runs]),
        means=np.vstack([g.means_ for g in runs]),
        covariances=np.concatenate([g.covariances_ for g in runs]),
    )


def pipeline(demos, kmax, em_runs, gmm_points, rate_hz):
    durations = [d["t"][-1] - d["t"][0] for d in demos]
    T = float(np.mean(durations))
    coarse = [resample(d, gmm_points) for d in demos]
    t_coarse = np.linspace(0.0, T, gmm_points)
    goal = np.mean([c[1][-1] * np.sign(np.dot(c[1][-1], coarse[0][1][-1])) for c in coarse], axis=0)
    goal /= np.linalg.norm(goal)
    g_rot = Rotation.from_quat([goal[1], goal[2], goal[3], goal[0]])
    xp, xo = [], []
    for pos, quat, _ in coarse:
        if np.dot(quat[-1], goal) < 0:
            quat = -quat
        rv = (Rotation.from_quat(quat[:, [1, 2, 3, 0]]) * g_rot.inv()).as_rotvec()
        xp.append(np.column_stack([t_coarse, pos]))
        xo.append(np.column_stack([t_coarse, rv]))
    gmr_p = bic_sweep(np.vstack(xp), kmax, em_runs)
    gmr_o = bic_sweep(np.vstack(xo), kmax, em_runs)
    n_fine = int(round(T * rate_hz)) + 1
    t_fine = np.linspace(0.0, T, n_fine)
    pos = gmr_p.predict(np.array([0]), t_fine[:, None])
    rv = gmr_o.predict(np.array([0]), t_fine[:, None])
    q = (Rotation.from_rotvec(rv) * g_rot).as_quat()[:, [3, 0, 1, 2]]
    Y = np.hstack([pos, q])
    dmp = CartesianDMP(execution_time=T, dt=1.0 / rate_hz, n_weights_per_dim=50)
    dmp.imitate(t_fine, Y)
    dmp.configure(start_y=Y[0], goal_y=Y[-1])
    _, Y_out = dmp.open_loop()
    return float(np.sqrt(np.mean((Y_out[: len(Y), :3] - Y[: len(Y_out), :3]) ** 2)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("demos")
    ap.add_argument("--kmax", type=int, default=20)
    ap.add_argument("--em-runs", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    with open(args.demos) as f:
        demos = json.load(f)["demonstrations"]
    best = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        rmse = pipeline(demos, args.kmax, args.em_runs, 100, 100.0)
        ms = (time.perf_counter() - t0) * 1e3
        best = ms if best is None else min(best, ms)
    print(f"python_ms {best:.1f} (reproduction rmse {rmse * 1e3:.2f} mm)")


if __name__ == "__main__":
    main()
