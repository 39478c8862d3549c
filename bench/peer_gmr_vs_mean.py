"""The Python peer's GMR typical trajectory against the plain mean, per set: the position part of
bench/compare_python.py's pipeline (scikit-learn GaussianMixture BIC sweep K = 1..kmax over
[t, x, y, z] at 100 resampled points per demonstration, pooled with em_runs - 1 more runs at the
chosen K, gmr's GMR on the 100 Hz time base), and its RMSE per axis (mm) from the plain
sample-by-sample mean of the demonstrations resampled at 100 Hz: the reference
`reproduction_vs_mean` of the Rust learner is measured against (docs/learning.md, "Set size").

Usage: python bench/peer_gmr_vs_mean.py DEMOS.json [...]   (one line per file)
"""
import json
import sys

import numpy as np
from gmr import GMM
from sklearn.mixture import GaussianMixture


def resample(demo, n):
    t = np.asarray(demo["t"], dtype=float)
    p = np.asarray(demo["position"], dtype=float)
    u = (t - t[0]) / (t[-1] - t[0])
    grid = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(grid, u, p[:, a]) for a in range(3)], axis=1)


def gmr_vs_mean(demos, kmax=20, em_runs=8, gmm_points=100, rate_hz=100.0):
    T = float(np.mean([d["t"][-1] - d["t"][0] for d in demos]))
    t_coarse = np.linspace(0.0, T, gmm_points)
    X = np.vstack([np.column_stack([t_coarse, resample(d, gmm_points)]) for d in demos])
    best = None
    for k in range(1, kmax + 1):
        g = GaussianMixture(n_components=k, covariance_type="full", reg_covar=1e-6, max_iter=200, random_state=0).fit(X)
        b = g.bic(X)
        if best is None or b < best[0]:
            best = (b, g)
    runs = [best[1]] + [
        GaussianMixture(n_components=best[1].n_components, covariance_type="full", reg_covar=1e-6, max_iter=200, random_state=r).fit(X)
        for r in range(1, em_runs)
    ]
    gmm = GMM(
        n_components=sum(g.n_components for g in runs),
        priors=np.concatenate([g.weights_ / em_runs for g in runs]),
        means=np.vstack([g.means_ for g in runs]),
        covariances=np.concatenate([g.covariances_ for g in runs]),
    )
    n_fine = int(round(T * rate_hz)) + 1
    t_fine = np.linspace(0.0, T, n_fine)
    typical = gmm.predict(np.array([0]), t_fine[:, None])
    mean = np.mean([resample(d, n_fine) for d in demos], axis=0)
    return best[1].n_components, np.sqrt(np.mean((typical - mean) ** 2, axis=0)) * 1e3


def main():
    for path in sys.argv[1:]:
        with open(path) as f:
            demos = json.load(f)["demonstrations"]
        k, e = gmr_vs_mean(demos)
        print(f"{path} demos {len(demos)} K {k} gmr_vs_mean_mm {e[0]:.2f} {e[1]:.2f} {e[2]:.2f}", flush=True)


if __name__ == "__main__":
    main()
