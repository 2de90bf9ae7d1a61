//! One sample-consensus driver for every model of the crate (plane, circle, cone, orthogonal line
//! pair, level): an [`Estimator`] says how to fit a model from a minimal sample, how far a datum
//! is from a model and how to refine a model on its inliers by least squares; [`ransac`] draws
//! the samples (seeded: the same input and config give the same output), scores each candidate
//! with the MSAC cost `sum_i min(r_i^2, t^2)` (Torr & Zisserman 2000), stops when the
//! probability of having drawn one all-inlier sample reaches the confidence, and refines the best
//! candidate on its inliers until the inlier set stops changing.

use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A model that the sample-consensus driver can fit.
pub trait Estimator {
    /// One observation (a point, with its covariance where the refinement weights by it).
    type Datum: Clone;
    type Model: Clone;

    /// Number of data in a minimal sample.
    fn sample_size(&self) -> usize;

    /// Candidate models through a sample of at least [`Self::sample_size`] data (several when
    /// the sample does not decide between them); empty when the sample is degenerate.
    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model>;

    /// Distance of a datum from a model, in the unit of [`RansacConfig::inlier_threshold`]
    /// (metres for the geometric models).
    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64;

    /// Least-squares refinement of `model` on `inliers` (geometric residuals); `None` when the
    /// inliers do not determine the model.
    fn refine(&self, model: &Self::Model, inliers: &[Self::Datum]) -> Option<Self::Model>;
}

/// `estimator` whose models must also pass `admits`: a candidate that fails the test is no
/// candidate, and a refinement that fails it is refused. For a model that must agree with data
/// the consensus does not count (a cube's faces must not cut its top face, a cylinder's rim must
/// hold it).
pub struct Admissible<E, F> {
    pub estimator: E,
    pub admits: F,
}

impl<E: Estimator, F: Fn(&E::Model) -> bool> Estimator for Admissible<E, F> {
    type Datum = E::Datum;
    type Model = E::Model;

    fn sample_size(&self) -> usize {
        self.estimator.sample_size()
    }

    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model> {
        let mut models = self.estimator.fit(sample);
        models.retain(|m| (self.admits)(m));
        models
    }

    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64 {
        self.estimator.residual(model, datum)
    }

    fn refine(&self, model: &Self::Model, inliers: &[Self::Datum]) -> Option<Self::Model> {
        self.estimator
            .refine(model, inliers)
            .filter(|m| (self.admits)(m))
    }
}

/// Settings of [`ransac`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RansacConfig {
    /// A datum is an inlier when its residual is below this, in the estimator's residual unit
    /// (metres for planes, circles, cones and lines).
    pub inlier_threshold: f64,
    /// Stop once an all-inlier sample has been drawn with this probability (given the best
    /// inlier share so far).
    pub confidence: f64,
    pub max_iterations: usize,
    pub min_iterations: usize,
    /// Refinement rounds (refit on inliers, recompute inliers) after the search.
    pub refine_rounds: usize,
    /// Seed of the sample generator.
    pub seed: u64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            inlier_threshold: 1e-3,
            confidence: 0.999,
            max_iterations: 2000,
            min_iterations: 20,
            refine_rounds: 5,
            seed: 0,
        }
    }
}

/// The model a consensus found, with its support.
#[derive(Debug, Clone, PartialEq)]
pub struct Consensus<M> {
    pub model: M,
    /// Indices of the inliers in the input, ascending.
    pub inliers: Vec<usize>,
    /// Root mean square residual of the inliers.
    pub rms: f64,
    /// Samples drawn.
    pub iterations: usize,
}

/// Number of samples that give one all-inlier sample with probability `confidence` when a
/// share `inlier_share` of the data are inliers: `log(1 - p) / log(1 - w^s)`.
pub fn required_iterations(confidence: f64, inlier_share: f64, sample_size: usize) -> usize {
    let all_inliers = inlier_share.clamp(0.0, 1.0).powi(sample_size as i32);
    if all_inliers >= 1.0 {
        return 1;
    }
    if all_inliers <= f64::MIN_POSITIVE {
        return usize::MAX;
    }
    let n = (1.0 - confidence.clamp(0.0, 1.0 - 1e-12)).ln() / (1.0 - all_inliers).ln();
    if n.is_finite() {
        n.ceil().max(1.0) as usize
    } else {
        usize::MAX
    }
}

fn score<E: Estimator>(
    estimator: &E,
    model: &E::Model,
    data: &[E::Datum],
    threshold: f64,
) -> (f64, usize) {
    let t2 = threshold * threshold;
    data.iter().fold((0.0, 0), |(cost, count), d| {
        let r = estimator.residual(model, d);
        let r2 = if r.is_finite() { r * r } else { f64::INFINITY };
        if r2 < t2 {
            (cost + r2, count + 1)
        } else {
            (cost + t2, count)
        }
    })
}

fn inliers_of<E: Estimator>(
    estimator: &E,
    model: &E::Model,
    data: &[E::Datum],
    threshold: f64,
) -> Vec<usize> {
    (0..data.len())
        .filter(|&i| estimator.residual(model, &data[i]) < threshold)
        .collect()
}

fn rms_of<E: Estimator>(
    estimator: &E,
    model: &E::Model,
    data: &[E::Datum],
    indices: &[usize],
) -> f64 {
    if indices.is_empty() {
        return f64::NAN;
    }
    let sum: f64 = indices
        .iter()
        .map(|&i| estimator.residual(model, &data[i]).powi(2))
        .sum();
    (sum / indices.len() as f64).sqrt()
}

/// Refines `model` on its inliers until the inlier set is stable (at most `rounds` times);
/// keeps a refinement only when it does not lose support.
fn polish<E: Estimator>(
    estimator: &E,
    mut model: E::Model,
    data: &[E::Datum],
    threshold: f64,
    rounds: usize,
) -> (E::Model, Vec<usize>) {
    let mut inliers = inliers_of(estimator, &model, data, threshold);
    for _ in 0..rounds {
        if inliers.len() < estimator.sample_size() {
            break;
        }
        let chosen: Vec<E::Datum> = inliers.iter().map(|&i| data[i].clone()).collect();
        let Some(refined) = estimator.refine(&model, &chosen) else {
            break;
        };
        let next = inliers_of(estimator, &refined, data, threshold);
        if next.len() < inliers.len() {
            break;
        }
        let stable = next == inliers;
        model = refined;
        inliers = next;
        if stable {
            break;
        }
    }
    (model, inliers)
}

/// Robust fit: random minimal samples scored by MSAC, then least-squares refinement on the
/// inliers. `None` when no sample gave a model with at least `sample_size` inliers.
pub fn ransac<E: Estimator>(
    estimator: &E,
    data: &[E::Datum],
    config: &RansacConfig,
) -> Option<Consensus<E::Model>> {
    let s = estimator.sample_size();
    if s == 0 || data.len() < s || !(config.inlier_threshold > 0.0) {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut best: Option<(f64, usize, E::Model)> = None;
    let mut needed = config.max_iterations;
    let mut iterations = 0;
    let mut sample_buf: Vec<E::Datum> = Vec::with_capacity(s);
    while iterations < config.max_iterations.max(1)
        && (iterations < config.min_iterations || iterations < needed)
    {
        iterations += 1;
        sample_buf.clear();
        sample_buf.extend(
            sample(&mut rng, data.len(), s)
                .into_iter()
                .map(|i| data[i].clone()),
        );
        for model in estimator.fit(&sample_buf) {
            let (cost, count) = score(estimator, &model, data, config.inlier_threshold);
            if best.as_ref().map_or(true, |(c, _, _)| cost < *c) {
                needed =
                    required_iterations(config.confidence, count as f64 / data.len() as f64, s)
                        .min(config.max_iterations);
                best = Some((cost, count, model));
            }
        }
    }
    let (_, count, model) = best?;
    if count < s {
        return None;
    }
    let (model, inliers) = polish(
        estimator,
        model,
        data,
        config.inlier_threshold,
        config.refine_rounds,
    );
    if inliers.len() < s {
        return None;
    }
    let rms = rms_of(estimator, &model, data, &inliers);
    Some(Consensus {
        model,
        inliers,
        rms,
        iterations,
    })
}

/// Plain least squares, the baseline RANSAC is compared with: a fit on all data, refined on all
/// data, with nothing rejected. The returned "inliers" are all the data.
pub fn least_squares<E: Estimator>(
    estimator: &E,
    data: &[E::Datum],
) -> Option<Consensus<E::Model>> {
    if data.len() < estimator.sample_size() {
        return None;
    }
    let all: Vec<usize> = (0..data.len()).collect();
    let best = estimator
        .fit(data)
        .into_iter()
        .filter_map(|m| estimator.refine(&m, data))
        .map(|m| (rms_of(estimator, &m, data, &all), m))
        .filter(|(rms, _)| rms.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    Some(Consensus {
        model: best.1,
        inliers: all,
        rms: best.0,
        iterations: 1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fits `y = a` to scalars: the smallest estimator there is.
    struct Level;

    impl Estimator for Level {
        type Datum = f64;
        type Model = f64;
        fn sample_size(&self) -> usize {
            1
        }
        fn fit(&self, sample: &[f64]) -> Vec<f64> {
            vec![sample.iter().sum::<f64>() / sample.len() as f64]
        }
        fn residual(&self, model: &f64, datum: &f64) -> f64 {
            (datum - model).abs()
        }
        fn refine(&self, _: &f64, inliers: &[f64]) -> Option<f64> {
            (!inliers.is_empty()).then(|| inliers.iter().sum::<f64>() / inliers.len() as f64)
        }
    }

    #[test]
    fn iterations_follow_the_formula() {
        // 50 % inliers, 3-point samples, 99 %: log(0.01) / log(0.875) = 34.5.
        assert_eq!(required_iterations(0.99, 0.5, 3), 35);
        assert_eq!(required_iterations(0.99, 1.0, 3), 1);
        assert_eq!(required_iterations(0.99, 0.0, 3), usize::MAX);
    }

    #[test]
    fn same_seed_same_result_and_outliers_rejected() {
        let mut data: Vec<f64> = (0..70)
            .map(|i| 5.0 + 1e-3 * ((i % 7) as f64 - 3.0))
            .collect();
        data.extend((0..30).map(|i| 20.0 + 3.7 * i as f64));
        let config = RansacConfig {
            inlier_threshold: 0.01,
            seed: 3,
            ..RansacConfig::default()
        };
        let a = ransac(&Level, &data, &config).unwrap();
        let b = ransac(&Level, &data, &config).unwrap();
        assert_eq!(a, b);
        assert!((a.model - 5.0).abs() < 1e-9, "{}", a.model);
        assert_eq!(
            a.inliers.len(),
            70 + data[70..]
                .iter()
                .filter(|x| (*x - 5.0).abs() < 0.01)
                .count()
        );
        // Plain least squares is pulled by the outliers.
        let ls = least_squares(&Level, &data).unwrap();
        assert!((ls.model - 5.0).abs() > 1.0, "{}", ls.model);
    }

    #[test]
    fn too_few_data_give_none() {
        assert!(ransac(&Level, &[], &RansacConfig::default()).is_none());
        let bad = RansacConfig {
            inlier_threshold: f64::NAN,
            ..RansacConfig::default()
        };
        assert!(ransac(&Level, &[1.0, 2.0], &bad).is_none());
    }
}
