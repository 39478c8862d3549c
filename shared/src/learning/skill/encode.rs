//! The GMM encoding both methods use: a BIC sweep over K, EM runs pooled at the chosen K, and the
//! samples per demonstration the GMMs are fitted on.

use super::{LearnError, LearnParams};
use crate::learning::gmm::{bic_sweep_scaled, pooled_runs_over, BicSweep, Gmm, GmmError};
use nalgebra::SVector;

/// A part's BIC sweep and the model its GMR uses: `runs` EM runs at the sweep's K, pooled
/// ([`pooled_runs`]; with one run, the sweep's own model).
pub(super) struct Encoded<const D: usize> {
    pub(super) sweep: BicSweep<D>,
    pub(super) model: Gmm<D>,
}

fn encode<const D: usize>(
    data: &[Vec<SVector<f64, D>>],
    scale: f64,
    params: &LearnParams,
    runs: usize,
) -> Result<Encoded<D>, LearnError> {
    let first = data.first().map(Vec::as_slice).unwrap_or(&[]);
    let sweep = bic_sweep_scaled(first, scale, params.kmax, &params.em, 1)?;
    let model = pooled_runs_over(data, sweep.best_k, &params.em, &sweep.best.gmm, runs)?;
    Ok(Encoded { sweep, model })
}

/// Encodes the position and the orientation data, on two threads when `params.threads` allows.
/// `scale`: how many samples each point stands for, for BIC ([`bic_sweep_scaled`]): the
/// `gmm_points` per demonstration over the [`LearnParams::points_per_demo`] the bound left it.
pub(super) fn encode_both<const D: usize>(
    a: &[Vec<SVector<f64, D>>],
    b: &[Vec<SVector<f64, D>>],
    scale: f64,
    params: &LearnParams,
    runs: usize,
) -> Result<(Encoded<D>, Encoded<D>), LearnError> {
    if params.threads >= 2 {
        let (ra, rb) = std::thread::scope(|scope| {
            let hb = scope.spawn(|| encode(b, scale, params, runs));
            let ra = encode(a, scale, params, runs);
            let rb = hb.join().unwrap_or(Err(LearnError::Gmm(GmmError::NoData)));
            (ra, rb)
        });
        Ok((ra?, rb?))
    } else {
        Ok((
            encode(a, scale, params, runs)?,
            encode(b, scale, params, runs)?,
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
