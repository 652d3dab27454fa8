//! The filter-smoother consistency ratio, `(x_s − x_f) / sqrt(σ_f² − σ_s²)` per state, and
//! its root mean square over the outputs. docs/models/estimator.md ("Smoother",
//! "Consistency") has why the ratio is unit normal when the model is right.

/// A consistency ratio is left out (NaN) when `σ_f² − σ_s²` is below this fraction of `σ_f²`:
/// both variances carry rounding of order 1e-14 relative, so a smaller difference is noise
/// (at the last epoch it is exactly zero).
pub const CONSISTENCY_MIN_VARIANCE_FRACTION: f64 = 1e-8;

/// `(x_s − x_f) / sqrt(σ_f² − σ_s²)` for one state: unit normal when the model is right, since
/// the smoothed error is orthogonal to `x_s − x_f` and so `P_f = P_s + Cov(x_s − x_f)`. NaN when
/// the variance difference is not resolved (see [`CONSISTENCY_MIN_VARIANCE_FRACTION`]).
pub fn consistency_ratio(difference: f64, sigma_filter: f64, sigma_smoothed: f64) -> f64 {
    // (σf − σs)(σf + σs) rather than σf² − σs²: one rounding less in the difference.
    let variance = (sigma_filter - sigma_smoothed) * (sigma_filter + sigma_smoothed);
    if variance > CONSISTENCY_MIN_VARIANCE_FRACTION * sigma_filter * sigma_filter {
        difference / variance.sqrt()
    } else {
        f64::NAN
    }
}

/// Per-state root mean square of consistency ratios, NaN ratios left out.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsistencyRms {
    sum_sq: Vec<f64>,
    count: Vec<usize>,
}

impl ConsistencyRms {
    pub fn new(state_len: usize) -> Self {
        Self {
            sum_sq: vec![0.0; state_len],
            count: vec![0; state_len],
        }
    }

    /// Adds one epoch's ratios (one per state).
    pub fn add(&mut self, ratios: &[f64]) {
        for ((sum, count), r) in self.sum_sq.iter_mut().zip(&mut self.count).zip(ratios) {
            if r.is_finite() {
                *sum += r * r;
                *count += 1;
            }
        }
    }

    /// Ratios counted per state.
    pub fn counts(&self) -> &[usize] {
        &self.count
    }

    /// The RMS per state (NaN for a state without any ratio).
    pub fn rms(&self) -> Vec<f64> {
        self.sum_sq
            .iter()
            .zip(&self.count)
            .map(|(s, &c)| {
                if c > 0 {
                    (s / c as f64).sqrt()
                } else {
                    f64::NAN
                }
            })
            .collect()
    }
}
