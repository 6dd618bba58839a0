//! Invariant checkers of the controller's guarantees, reused by unit tests and by the
//! end-to-end tests on logged data: the error stays inside its funnel (eq. 11), the
//! sent thrust stays inside its limits (eq. 3).

/// First sample where |e| ≥ ρ (or either is not finite), as `(index, e, rho)`.
pub fn first_funnel_violation(e: &[f64], rho: &[f64]) -> Option<(usize, f64, f64)> {
    assert_eq!(
        e.len(),
        rho.len(),
        "error and funnel series differ in length"
    );
    e.iter()
        .zip(rho)
        .enumerate()
        .find(|(_, (e, r))| !(e.is_finite() && r.is_finite() && e.abs() < **r))
        .map(|(k, (e, r))| (k, *e, *r))
}

/// Largest |e|/ρ over the series (the report's `max_error_ratio`); 0 for empty input.
pub fn max_error_ratio(e: &[f64], rho: &[f64]) -> f64 {
    e.iter()
        .zip(rho)
        .map(|(e, r)| (e / r).abs())
        .fold(0.0, f64::max)
}

/// Panics, naming the sample, unless |e[k]| < ρ[k] for every k.
#[track_caller]
pub fn assert_inside_funnel(label: &str, e: &[f64], rho: &[f64]) {
    if let Some((k, ek, rk)) = first_funnel_violation(e, rho) {
        panic!(
            "{label}: error left its funnel at sample {k}: |e| = {:.4} >= rho = {:.4} (max ratio {:.3})",
            ek.abs(),
            rk,
            max_error_ratio(e, rho)
        );
    }
}

/// First sample where |τ| > τ_max (or τ is not finite), as `(index, tau)`.
pub fn first_saturation_violation(tau: &[f64], tau_max: f64) -> Option<(usize, f64)> {
    tau.iter()
        .enumerate()
        .find(|(_, t)| !(t.is_finite() && t.abs() <= tau_max))
        .map(|(k, t)| (k, *t))
}

/// Panics, naming the sample, unless |τ[k]| ≤ τ_max for every k.
#[track_caller]
pub fn assert_within_saturation(tau: &[f64], tau_max: f64) {
    if let Some((k, t)) = first_saturation_violation(tau, tau_max) {
        panic!("thrust demand {t} at sample {k} exceeds tau_max = {tau_max}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkers_find_the_first_violation() {
        assert_eq!(
            first_funnel_violation(&[0.1, -0.5, 0.9], &[1.0, 0.4, 0.1]),
            Some((1, -0.5, 0.4))
        );
        assert_eq!(
            first_funnel_violation(&[0.1, f64::NAN], &[1.0, 1.0]).map(|v| v.0),
            Some(1)
        );
        assert_eq!(first_funnel_violation(&[0.1, 0.2], &[1.0, 1.0]), None);
        assert!((max_error_ratio(&[0.1, -0.3], &[1.0, 0.5]) - 0.6).abs() < 1e-12);
        assert_eq!(
            first_saturation_violation(&[0.3, -0.31], 0.3),
            Some((1, -0.31))
        );
        assert_eq!(first_saturation_violation(&[0.3, -0.3], 0.3), None);
    }

    #[test]
    #[should_panic(expected = "left its funnel at sample 0")]
    fn funnel_assertion_panics() {
        assert_inside_funnel("x", &[2.0], &[1.0]);
    }
}
