//! The GMM encoding both methods use: a BIC sweep over K, EM runs pooled at the chosen K, and the
//! samples per demonstration the GMMs are fitted on.

use super::{LearnError, LearnParams};
use crate::learning::gmm::{bic_sweep_scaled, pooled_runs_over, refine, BicSweep, Gmm, GmmError};
use nalgebra::SVector;

/// A part's BIC sweep and the model its GMR uses: `runs` EM runs at the sweep's K, pooled
/// ([`pooled_runs`]; with one run, the sweep's own model).
pub(super) struct Encoded<const D: usize> {
    pub(super) sweep: BicSweep<D>,
    pub(super) model: Gmm<D>,
}

fn encode<const D: usize>(
    data: &[Vec<SVector<f64, D>>],
    full: Option<&[SVector<f64, D>]>,
    scale: f64,
    params: &LearnParams,
    runs: usize,
) -> Result<Encoded<D>, LearnError> {
    let first = data.first().map(Vec::as_slice).unwrap_or(&[]);
    let sweep = bic_sweep_scaled(first, scale, params.kmax, &params.em, 1)?;
    let mut model = pooled_runs_over(data, sweep.best_k, &params.em, &sweep.best.gmm, runs)?;
    if let Some(full) = full {
        // Every run refined on its own (pooled, the runs' components would compete); a run that
        // the refinement left degenerate (seed 4 with 20 demonstrations: a 0.6 mm spike) stays
        // as the sample gave it.
        let k = sweep.best_k;
        let n_runs = model.components() / k.max(1);
        let mut refined = Gmm {
            weights: Vec::with_capacity(model.components()),
            means: Vec::with_capacity(model.components()),
            covariances: Vec::with_capacity(model.components()),
        };
        for r in 0..n_runs {
            let run = Gmm {
                weights: model.weights[r * k..(r + 1) * k]
                    .iter()
                    .map(|w| w * n_runs as f64)
                    .collect(),
                means: model.means[r * k..(r + 1) * k].to_vec(),
                covariances: model.covariances[r * k..(r + 1) * k].to_vec(),
            };
            let refined_run = refine(full, &run, &params.em, REFINE_ITERATIONS)?;
            let g = if refined_run.degenerate(full.len()) {
                run
            } else {
                refined_run
            };
            refined
                .weights
                .extend(g.weights.iter().map(|w| w / n_runs as f64));
            refined.means.extend_from_slice(&g.means);
            refined.covariances.extend_from_slice(&g.covariances);
        }
        model = refined;
    }
    Ok(Encoded { sweep, model })
}

/// All the points of the position and of the orientation part, when a bound sampled them.
pub(super) type Pair<'a, const D: usize> = (&'a [SVector<f64, D>], &'a [SVector<f64, D>]);

/// EM iterations on all the points for each run found on a bounded sample ([`refine`]).
const REFINE_ITERATIONS: usize = 3;

/// Encodes the position and the orientation data, on two threads when `params.threads` allows:
/// `a[r]`, `b[r]` are run `r`'s samples (the BIC sweep fits run 0's); `full`, when the points were
/// bounded, all of them, on which every run is then refined ([`refine`], three iterations).
/// `scale`: how many samples each point stands for, for BIC ([`bic_sweep_scaled`]): the
/// `gmm_points` per demonstration over the [`LearnParams::points_per_demo`] the bound left it.
pub(super) fn encode_both<const D: usize>(
    a: &[Vec<SVector<f64, D>>],
    b: &[Vec<SVector<f64, D>>],
    full: Option<Pair<'_, D>>,
    scale: f64,
    params: &LearnParams,
    runs: usize,
) -> Result<(Encoded<D>, Encoded<D>), LearnError> {
    if params.threads >= 2 {
        let (ra, rb) = std::thread::scope(|scope| {
            let hb = scope.spawn(|| encode(b, full.map(|f| f.1), scale, params, runs));
            let ra = encode(a, full.map(|f| f.0), scale, params, runs);
            let rb = hb.join().unwrap_or(Err(LearnError::Gmm(GmmError::NoData)));
            (ra, rb)
        });
        Ok((ra?, rb?))
    } else {
        Ok((
            encode(a, full.map(|f| f.0), scale, params, runs)?,
            encode(b, full.map(|f| f.1), scale, params, runs)?,
        ))
    }
}

/// Evenly picks `m` of `n` indices (first and last included).
pub(super) fn pick(n: usize, m: usize) -> impl Iterator<Item = usize> {
    let m = m.clamp(2, n.max(2));
    (0..m).map(move |j| {
        if n <= 1 {
            0
        } else {
            (j * (n - 1) + (m - 1) / 2) / (m - 1)
        }
        .min(n.saturating_sub(1))
    })
}
