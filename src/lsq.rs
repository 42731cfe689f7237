//! Damped least squares: the normal equations of whitened residuals, their
//! Levenberg-Marquardt solve and the driver loop, for every nonlinear fit in the
//! crate (the pose's refinement, the bundle adjustment, the tracker's edge and
//! photometric fits) and the small linear ones.
//!
//! With residuals `r(x)` whitened by their σ, `χ² = Σ r²`; with `J = ∂r/∂x` the
//! normal equations are `H = JᵀJ`, `g = Jᵀr`, and the Gauss-Newton step solves
//! `H δ = −g`. Levenberg-Marquardt damps it, `(H + λ diag H) δ = −g` (Marquardt's
//! scaling of the damping by the diagonal): large `λ` a short gradient step scaled
//! per parameter, small `λ` Gauss-Newton. [`minimise`] accepts a step that does not
//! raise `χ²` and lowers `λ` tenfold, else raises it tenfold and tries again.
//!
//! Generic over nalgebra's dimension: the fixed-size fits (six pose parameters, the
//! tracker's eight and ten) keep their matrices on the stack, the bundle adjustment's
//! dynamic size (`Dyn`) on the heap.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// The smallest diagonal term the damping scales: a parameter the residuals do not
/// see still gets a finite damped pivot.
const DIAGONAL_FLOOR: f64 = 1e-12;

/// The damping a fit starts with.
const INITIAL_LAMBDA: f64 = 1e-3;

/// Past this damping a step is too short to change anything: the fit stops.
const MAX_LAMBDA: f64 = 1e12;

/// The normal equations `H = JᵀJ`, `g = Jᵀr` and `χ² = rᵀr` of whitened residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct Normal<D: Dim>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// `JᵀJ`, the information
    pub h: OMatrix<f64, D, D>,
    /// `Jᵀr`, half the gradient of `χ²`
    pub g: OVector<f64, D>,
    /// `rᵀr`
    pub chi2: f64,
}

impl<D: Dim> Normal<D>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// Empty normal equations of `dim` parameters.
    #[must_use]
    pub fn zeros(dim: D) -> Self {
        Self {
            h: OMatrix::zeros_generic(dim, dim),
            g: OVector::zeros_generic(dim, U1),
            chi2: 0.0,
        }
    }

    /// Adds one residual `r` with its Jacobian row `j`.
    pub fn add(&mut self, j: &OVector<f64, D>, r: f64)
    where
        DefaultAllocator: Allocator<U1, D>,
    {
        self.h += j * j.transpose();
        self.g += j * r;
        self.chi2 += r * r;
    }

    /// Adds one residual `r` with its Jacobian row `j` and weight `w` (an IRLS
    /// weight: `w r²` in `χ²`).
    pub fn add_weighted(&mut self, j: &OVector<f64, D>, r: f64, w: f64)
    where
        DefaultAllocator: Allocator<U1, D>,
    {
        self.h += j * j.transpose() * w;
        self.g += j * (w * r);
        self.chi2 += w * r * r;
    }

    /// Adds the residuals `r` of one observation with their Jacobian rows `j`
    /// (a pixel's two, say).
    pub fn add_block<R: Dim>(&mut self, j: &OMatrix<f64, R, D>, r: &OVector<f64, R>)
    where
        DefaultAllocator: Allocator<R, D> + Allocator<D, R> + Allocator<R>,
    {
        self.h += j.transpose() * j;
        self.g += j.transpose() * r;
        self.chi2 += r.norm_squared();
    }

    /// Adds a Gaussian prior on parameter `k`: the residual `d · w` (`d` the
    /// parameter's offset from the prior's mean, `w = 1/σ`), whose Jacobian is `w`
    /// in column `k`.
    pub fn add_prior(&mut self, k: usize, d: f64, w: f64) {
        let r = d * w;
        self.h[(k, k)] += w * w;
        self.g[k] += w * r;
        self.chi2 += r * r;
    }

    /// Holds parameter `k`: its row and column of `H` become those of the identity
    /// and its gradient 0, so every step leaves it where it is.
    pub fn hold(&mut self, k: usize) {
        self.h.row_mut(k).fill(0.0);
        self.h.column_mut(k).fill(0.0);
        self.h[(k, k)] = 1.0;
        self.g[k] = 0.0;
    }

    /// Holds every parameter `free` does not select and every one the residuals do
    /// not see (`H_kk ≤ 0`), as [`Self::hold`].
    pub fn hold_all_but(&mut self, free: impl Fn(usize) -> bool) {
        for k in 0..self.g.len() {
            if !free(k) || self.h[(k, k)] <= 0.0 {
                self.hold(k);
            }
        }
    }

    /// The step `δ` solving `(H + λ diag H) δ = −g` (`diag H` floored at
    /// [`DIAGONAL_FLOOR`]); `None` unless the damped `H` is positive definite and
    /// the step finite. At `λ = 0` the Gauss-Newton step, and for residuals linear
    /// in the parameters the least-squares solution's offset from where they were
    /// taken.
    #[must_use]
    pub fn step(&self, lambda: f64) -> Option<OVector<f64, D>> {
        let mut damped = self.h.clone();
        for k in 0..damped.nrows() {
            damped[(k, k)] += lambda * self.h[(k, k)].max(DIAGONAL_FLOOR);
        }
        let mut rhs = self.g.clone();
        rhs.neg_mut();
        let delta = damped.cholesky()?.solve(&rhs);
        delta.iter().all(|v| v.is_finite()).then_some(delta)
    }
}

/// A fit's solution: where [`minimise`] stopped.
#[derive(Debug, Clone)]
pub struct Minimum<D: Dim, P, E>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// the parameters
    pub x: P,
    /// the normal equations there
    pub normal: Normal<D>,
    /// what the evaluation returned with them there
    pub extra: E,
    /// steps tried
    pub iterations: usize,
}

/// Levenberg-Marquardt from `start`, at most `max_iterations` steps tried;
/// `None` when `evaluate` cannot evaluate the start.
///
/// `evaluate` gives the normal equations at a point (and anything else the caller
/// keeps of it, `E`), `None` outside the model's domain (a rejected step);
/// `apply` moves a point by a step; `converged(δ, χ²_before, χ²_after)` after an
/// accepted step ends the fit.
pub fn minimise<D: Dim, P, E>(
    start: P,
    max_iterations: usize,
    mut evaluate: impl FnMut(&P) -> Option<(Normal<D>, E)>,
    apply: impl Fn(&P, &OVector<f64, D>) -> P,
    converged: impl Fn(&OVector<f64, D>, f64, f64) -> bool,
) -> Option<Minimum<D, P, E>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let (normal, extra) = evaluate(&start)?;
    let mut at = Minimum {
        x: start,
        normal,
        extra,
        iterations: 0,
    };
    let mut lambda = INITIAL_LAMBDA;
    while at.iterations < max_iterations {
        at.iterations += 1;
        let Some(step) = at.normal.step(lambda) else {
            lambda *= 10.0;
            continue;
        };
        let trial = apply(&at.x, &step);
        match evaluate(&trial) {
            Some((normal, extra)) if normal.chi2 <= at.normal.chi2 => {
                let before = at.normal.chi2;
                at.x = trial;
                at.normal = normal;
                at.extra = extra;
                lambda = (lambda * 0.1).max(DIAGONAL_FLOOR);
                if converged(&step, before, at.normal.chi2) {
                    break;
                }
            }
            _ => {
                lambda *= 10.0;
                if lambda > MAX_LAMBDA {
                    break;
                }
            }
        }
    }
    Some(at)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Const, Dyn, Matrix2, Vector2, Vector3};

    use super::*;

    /// The Rosenbrock function as residuals `(10 (y − x²), 1 − x)`.
    fn rosenbrock(p: &Vector2<f64>) -> (Normal<Const<2>>, ()) {
        let mut n = Normal::zeros(Const::<2>);
        n.add(&Vector2::new(-20.0 * p.x, 10.0), 10.0 * (p.y - p.x * p.x));
        n.add(&Vector2::new(-1.0, 0.0), 1.0 - p.x);
        (n, ())
    }

    #[test]
    fn solves_rosenbrock_from_the_classic_start() {
        let m = minimise(
            Vector2::new(-1.2, 1.0),
            200,
            |p| Some(rosenbrock(p)),
            |p, d| p + d,
            |d, _, _| d.amax() < 1e-12,
        )
        .unwrap();
        assert!((m.x - Vector2::new(1.0, 1.0)).amax() < 1e-9, "{}", m.x);
        assert!(m.normal.chi2 < 1e-18);
    }

    #[test]
    fn fits_a_circle_on_the_heap() {
        // points on the circle of centre (2, −1) and radius 3, residual |p − c| − r
        let pts: Vec<Vector2<f64>> = (0..12)
            .map(|k| {
                let a = f64::from(k) * 0.5;
                Vector2::new(2.0 + 3.0 * a.cos(), -1.0 + 3.0 * a.sin())
            })
            .collect();
        let evaluate = |x: &OVector<f64, Dyn>| {
            let mut n = Normal::zeros(Dyn(3));
            for p in &pts {
                let d = p - Vector2::new(x[0], x[1]);
                let len = d.norm();
                let j = OVector::<f64, Dyn>::from_vec(vec![-d.x / len, -d.y / len, -1.0]);
                n.add(&j, len - x[2]);
            }
            Some((n, ()))
        };
        let start = OVector::<f64, Dyn>::from_vec(vec![0.5, 0.5, 1.0]);
        let m = minimise(
            start,
            100,
            evaluate,
            |x, d| x + d,
            |d, _, _| d.amax() < 1e-13,
        )
        .unwrap();
        let want = Vector3::new(2.0, -1.0, 3.0);
        for k in 0..3 {
            assert!((m.x[k] - want[k]).abs() < 1e-10, "{}", m.x);
        }
    }

    #[test]
    #[allow(clippy::float_cmp)] // exact: a rejected step leaves the start as it was
    fn rejects_a_step_that_raises_chi2() {
        // χ² = (x − 1)² seen through normal equations whose gradient has the wrong
        // sign: every step goes uphill, none is accepted and the start stays
        let evaluate = |x: &f64| {
            let mut n = Normal::zeros(Const::<1>);
            n.add(&nalgebra::Vector1::new(1.0), x - 1.0);
            n.g = -n.g;
            Some((n, ()))
        };
        let m = minimise(3.0, 50, evaluate, |x, d| x + d[0], |_, _, _| false).unwrap();
        assert_eq!(m.x, 3.0);
        assert_eq!(m.normal.chi2, 4.0);
    }

    #[test]
    fn undamped_step_is_gauss_newton() {
        let mut n = Normal::zeros(Const::<2>);
        n.add(&Vector2::new(1.0, 2.0), 0.5);
        n.add(&Vector2::new(-1.0, 0.5), -1.0);
        n.add_weighted(&Vector2::new(0.3, -2.0), 0.25, 2.0);
        let gauss_newton = -(n.h.try_inverse().unwrap() * n.g);
        assert!((n.step(0.0).unwrap() - gauss_newton).amax() < 1e-14);
        // damping shortens the step
        assert!(n.step(1.0).unwrap().norm() < gauss_newton.norm());
    }

    #[test]
    fn linear_least_squares_is_one_step() {
        // y = 1 + 2 k sampled without noise: residual xᵀβ − y, Jacobian x
        let mut n = Normal::zeros(Const::<2>);
        for k in 0..5 {
            let k = f64::from(k);
            n.add(&Vector2::new(1.0, k), -(1.0 + 2.0 * k));
        }
        let beta = n.step(0.0).unwrap();
        assert!((beta - Vector2::new(1.0, 2.0)).amax() < 1e-12);
    }

    #[test]
    #[allow(clippy::float_cmp)] // exact: the held row is the identity's
    fn a_held_parameter_does_not_move() {
        let mut n = Normal::zeros(Const::<2>);
        n.h = Matrix2::new(4.0, 1.0, 1.0, 3.0);
        n.g = Vector2::new(1.0, -2.0);
        n.hold(0);
        let d = n.step(0.0).unwrap();
        assert_eq!(d[0], 0.0);
        assert!((d[1] - 2.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn a_singular_system_has_no_step() {
        let mut n = Normal::zeros(Const::<2>);
        n.add(&Vector2::new(1.0, 1.0), 1.0);
        assert!(n.step(0.0).is_none());
        // damping floors the diagonal, so a damped step exists
        assert!(n.step(1e-3).is_some());
    }
}
