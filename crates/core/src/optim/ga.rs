//! A real-coded genetic algorithm after thesis Appendix C, with the settings of §6.2.4 as
//! defaults: population 20, 100 generations, ranking selection, 2 elite, 14 of 20 children by
//! scattered crossover, the other 4 by Gaussian mutation.
//!
//! Each generation: score every individual (lower is better), rank them, give individual of
//! rank n the expectation 1/√n (rank scaling), draw parents by stochastic uniform sampling over
//! those expectations, keep the elite unchanged, make the crossover children by taking each
//! gene from one of two parents at random (scattered crossover, Appendix C.3) and the mutation
//! children by adding a zero-mean Gaussian to every gene of one parent. The Gaussian's spread
//! shrinks linearly to zero over the run, so the late generations refine rather than explore.
//!
//! The random stream is ChaCha8 from `seed`: the same settings, seed and objective give a
//! bit-identical result.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Tuning of the genetic algorithm (thesis §6.2.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaSettings {
    pub population: usize,
    pub generations: usize,
    /// Individuals copied unchanged into the next generation.
    pub elite: usize,
    /// Fraction of the population made by crossover (the rest, after the elite, by mutation).
    pub crossover_fraction: f64,
    /// Initial population drawn uniformly from [-range, range] in every gene.
    pub initial_range: f64,
    /// Standard deviation of the mutation at the first generation, as a fraction of the
    /// initial range's width; it falls linearly to zero at the last generation.
    pub mutation_scale: f64,
    /// Stop once the best score is at or below this (Eq. 6.30 uses 1); `None` runs every
    /// generation.
    pub target_score: Option<f64>,
    pub seed: u64,
}

impl Default for GaSettings {
    fn default() -> Self {
        Self {
            population: 20,
            generations: 100,
            elite: 2,
            crossover_fraction: 0.7,
            initial_range: 1.0,
            mutation_scale: 0.5,
            target_score: None,
            seed: 1,
        }
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum GaError {
    #[error("ga.population: must be at least 2 and more than ga.elite ({elite}), got {got}")]
    Population { got: usize, elite: usize },
    #[error("ga.crossover_fraction: must be in 0..=1, got {0}")]
    CrossoverFraction(f64),
    #[error("ga.{key}: must be a positive finite number, got {got}")]
    Scale { key: &'static str, got: f64 },
    #[error("ga: the search space must have at least one dimension")]
    NoDimensions,
}

/// The best individual found and how the search went.
#[derive(Debug, Clone, PartialEq)]
pub struct GaOutcome {
    pub best: Vec<f64>,
    pub score: f64,
    /// Generations evaluated (fewer than the setting when the target was reached).
    pub generations: usize,
    /// Best score after each generation (non-increasing: the elite survive).
    pub history: Vec<f64>,
}

impl GaSettings {
    fn validate(&self) -> Result<(), GaError> {
        if self.population < 2 || self.elite >= self.population {
            return Err(GaError::Population {
                got: self.population,
                elite: self.elite,
            });
        }
        if !(0.0..=1.0).contains(&self.crossover_fraction) {
            return Err(GaError::CrossoverFraction(self.crossover_fraction));
        }
        for (key, got) in [
            ("initial_range", self.initial_range),
            ("mutation_scale", self.mutation_scale),
        ] {
            if !(got.is_finite() && got > 0.0) {
                return Err(GaError::Scale { key, got });
            }
        }
        Ok(())
    }

    /// Children made by crossover: the fraction of the whole population (14 of 20 in the
    /// thesis), never more than the places the elite leave.
    fn crossover_count(&self) -> usize {
        let n = (self.crossover_fraction * self.population as f64).round() as usize;
        n.min(self.population - self.elite)
    }
}

/// Minimises `objective` over R^`dim`. A non-finite score ranks last.
pub fn minimise<F>(dim: usize, settings: &GaSettings, objective: F) -> Result<GaOutcome, GaError>
where
    F: FnMut(&[f64]) -> f64,
{
    minimise_from(dim, settings, &[], objective)
}

/// As [`minimise`], with known candidates (each of length `dim`, at most the population) in
/// place of the first random individuals of the initial population: the result is never worse
/// than the best of them (the elite survive). The random stream is that of [`minimise`].
pub fn minimise_from<F>(
    dim: usize,
    settings: &GaSettings,
    seeds: &[Vec<f64>],
    mut objective: F,
) -> Result<GaOutcome, GaError>
where
    F: FnMut(&[f64]) -> f64,
{
    settings.validate()?;
    if dim == 0 {
        return Err(GaError::NoDimensions);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let n = settings.population;
    let range = settings.initial_range;
    let mut pop: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..dim).map(|_| rng.random_range(-range..=range)).collect())
        .collect();
    for (ind, seed) in pop.iter_mut().zip(seeds.iter().filter(|s| s.len() == dim)) {
        ind.clone_from(seed);
    }
    let mut scores = vec![0.0; n];
    let mut order: Vec<usize> = (0..n).collect();
    let mut history = Vec::with_capacity(settings.generations);
    let mut best = (f64::INFINITY, pop[0].clone());
    let n_cross = settings.crossover_count();
    let n_mut = n - settings.elite - n_cross;
    for g in 0..settings.generations {
        for (s, ind) in scores.iter_mut().zip(&pop) {
            let v = objective(ind);
            *s = if v.is_finite() { v } else { f64::INFINITY };
        }
        order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
        if scores[order[0]] < best.0 {
            best = (scores[order[0]], pop[order[0]].clone());
        }
        history.push(best.0);
        let done = settings.target_score.is_some_and(|t| best.0 <= t);
        if done || g + 1 == settings.generations {
            break;
        }
        let parents = stochastic_uniform(&order, 2 * n_cross + n_mut, &mut rng);
        let sigma =
            settings.mutation_scale * 2.0 * range * (1.0 - g as f64 / settings.generations as f64);
        let mut next = Vec::with_capacity(n);
        next.extend(order[..settings.elite].iter().map(|&i| pop[i].clone()));
        for c in 0..n_cross {
            let (a, b) = (&pop[parents[2 * c]], &pop[parents[2 * c + 1]]);
            next.push(
                (0..dim)
                    .map(|j| if rng.random::<bool>() { a[j] } else { b[j] })
                    .collect(),
            );
        }
        for &p in &parents[2 * n_cross..] {
            next.push(
                pop[p]
                    .iter()
                    .map(|&x| x + sigma * gaussian(&mut rng))
                    .collect(),
            );
        }
        pop = next;
    }
    Ok(GaOutcome {
        best: best.1,
        score: best.0,
        generations: history.len(),
        history,
    })
}

/// `count` parents by stochastic uniform sampling over rank-scaled expectations: the
/// individual at rank r (1 = best) gets weight 1/√r, the weights are laid end to end on a line,
/// and `count` equally spaced pointers from one random start pick the parents.
fn stochastic_uniform(order: &[usize], count: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let weights: Vec<f64> = (1..=order.len()).map(|r| 1.0 / (r as f64).sqrt()).collect();
    let total: f64 = weights.iter().sum();
    let step = total / count.max(1) as f64;
    let mut pointer = rng.random::<f64>() * step;
    let mut picked = Vec::with_capacity(count);
    let mut cumulative = 0.0;
    let mut rank = 0;
    for _ in 0..count {
        while rank + 1 < order.len() && cumulative + weights[rank] <= pointer {
            cumulative += weights[rank];
            rank += 1;
        }
        picked.push(order[rank]);
        pointer += step;
    }
    // Pair parents at random rather than in rank order, so crossover mixes ranks.
    for i in (1..picked.len()).rev() {
        let j = rng.random_range(0..=i);
        picked.swap(i, j);
    }
    picked
}

/// Standard normal by Box–Muller (rand 0.9 has no normal distribution without rand_distr).
pub(crate) fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| (v - 0.3) * (v - 0.3)).sum()
    }

    #[test]
    fn thesis_settings_make_14_crossover_and_4_mutation_children() {
        let s = GaSettings::default();
        assert_eq!(s.crossover_count(), 14);
        assert_eq!(s.population - s.elite - s.crossover_count(), 4);
    }

    #[test]
    fn finds_the_minimum_of_a_bowl_and_never_loses_the_best() {
        let out = minimise(4, &GaSettings::default(), sphere).unwrap();
        assert!(out.score < 1e-3, "score {}", out.score);
        assert!(out.history.windows(2).all(|w| w[1] <= w[0]));
        assert_eq!(out.generations, 100);
    }

    #[test]
    fn same_seed_same_result_other_seed_other_path() {
        let s = GaSettings::default();
        let a = minimise(5, &s, sphere).unwrap();
        let b = minimise(5, &s, sphere).unwrap();
        assert_eq!(a, b);
        let c = minimise(5, &GaSettings { seed: 2, ..s }, sphere).unwrap();
        assert_ne!(a.best, c.best);
    }

    #[test]
    fn stops_at_the_target_and_refuses_bad_settings() {
        let s = GaSettings {
            target_score: Some(0.5),
            ..GaSettings::default()
        };
        let out = minimise(2, &s, sphere).unwrap();
        assert!(out.score <= 0.5 && out.generations < 100);
        let bad = GaSettings {
            elite: 20,
            ..GaSettings::default()
        };
        assert!(matches!(
            minimise(2, &bad, sphere),
            Err(GaError::Population { .. })
        ));
        assert_eq!(minimise(0, &s, sphere), Err(GaError::NoDimensions));
    }
}
