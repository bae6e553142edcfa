//! The Clarabel interior-point backend: a robust reference for the native solver.
//!
//! It builds a fresh Clarabel problem per solve (so it allocates; it is not for the real-time
//! loop) and accepts Clarabel's answer only after checking every KKT condition itself: primal
//! feasibility, dual feasibility (multipliers of inequality rows ≥ 0), complementarity and
//! stationarity. A point that fails them is reported as [`QpError::Numerical`], never returned
//! as a success. Because the check is complete, an `AlmostSolved` status (Clarabel stopped at
//! reduced accuracy) is accepted when its point passes: for a convex QP the KKT conditions are
//! sufficient for optimality.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::{QpBackend, QpError, QpInfo, QpProblem};

/// Solves each QP with Clarabel and verifies the result.
///
/// ```
/// use sot_core::qp::{ClarabelBackend, QpBackend, QpProblem};
/// let qp = QpProblem { n: 1, h: &[1.0], g: &[-2.0], c: &[1.0],
///     l: &[f64::NEG_INFINITY], u: &[1.0] };
/// let mut x = [0.0];
/// ClarabelBackend::default().solve(&qp, &mut x).unwrap();
/// assert!((x[0] - 1.0).abs() < 1e-6);
/// ```
#[derive(Debug, Clone)]
pub struct ClarabelBackend {
    /// Accepted violation of a bound, relative to `1 + |bound|`.
    pub feasibility_tol: f64,
    /// Accepted stationarity residual `‖Hx + g + Cᵀλ‖∞`, relative to `1 + ‖g‖∞`.
    pub stationarity_tol: f64,
    /// Accepted complementarity `λ_k·slack_k` and negative multiplier `−λ_k` of an inequality
    /// row, relative to `1 + ‖λ‖∞` (and `1 + |bound|` for complementarity).
    pub complementarity_tol: f64,
    /// Clarabel's iteration limit.
    pub max_iter: u32,
    /// Clarabel's gap and feasibility tolerances. The cascade's frozen sets are thin (the
    /// freeze tolerance is 1e-9), so Clarabel's defaults (1e-8) are too loose to resolve them.
    pub tolerance: f64,
    /// Tolerance of a second attempt, with twice the iterations, when the first stalls or runs
    /// out of iterations (`None`: no second attempt). Its point passes the same checks before
    /// it is accepted.
    pub retry_tolerance: Option<f64>,
}

impl Default for ClarabelBackend {
    fn default() -> Self {
        Self {
            feasibility_tol: 1e-7,
            stationarity_tol: 1e-6,
            complementarity_tol: 1e-7,
            max_iter: 200,
            tolerance: 1e-10,
            retry_tolerance: Some(1e-8),
        }
    }
}

impl QpBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, qp: &QpProblem<'_>, x: &mut [f64]) -> Result<QpInfo, QpError> {
        qp.validate()?;
        let (n, m) = (qp.n, qp.m());
        if x.len() != n {
            return Err(QpError::InvalidInput("x has the wrong size"));
        }
        // Rows of Clarabel's `A·x + s = b`: equalities (zero cone) first, then `±c·x ≤ ±bound`.
        let mut rows: Vec<(usize, f64, f64)> = Vec::new(); // (qp row, sign, b)
        for i in 0..m {
            if qp.l[i] == qp.u[i] {
                rows.push((i, 1.0, qp.l[i]));
            }
        }
        let n_eq = rows.len();
        for i in 0..m {
            if qp.l[i] == qp.u[i] {
                continue;
            }
            if qp.u[i].is_finite() {
                rows.push((i, 1.0, qp.u[i]));
            }
            if qp.l[i].is_finite() {
                rows.push((i, -1.0, -qp.l[i]));
            }
        }
        let mut p_dense = vec![vec![0.0; n]; n];
        for (r, row) in p_dense.iter_mut().enumerate() {
            row[r..].copy_from_slice(&qp.h[r * n + r..(r + 1) * n]);
        }
        let p = CscMatrix::from(&p_dense);
        let a_dense: Vec<Vec<f64>> = rows
            .iter()
            .map(|&(i, sign, _)| qp.row(i).iter().map(|v| sign * v).collect())
            .collect();
        let a = if a_dense.is_empty() {
            CscMatrix::zeros((0, n))
        } else {
            CscMatrix::from(&a_dense)
        };
        let b: Vec<f64> = rows.iter().map(|r| r.2).collect();
        let mut cones = Vec::new();
        if n_eq > 0 {
            cones.push(SupportedConeT::ZeroConeT(n_eq));
        }
        if rows.len() > n_eq {
            cones.push(SupportedConeT::NonnegativeConeT(rows.len() - n_eq));
        }
        let first = self.attempt(
            qp,
            &p,
            &a,
            &b,
            &cones,
            &rows,
            n_eq,
            self.tolerance,
            self.max_iter,
            x,
        );
        match (first, self.retry_tolerance) {
            // Clarabel sometimes stalls (InsufficientProgress) or runs out of iterations at
            // the tight tolerance; a looser attempt is safe because its point passes the same
            // KKT check before it is accepted.
            (Err(QpError::MaxIterations(_) | QpError::Numerical(_)), Some(loose)) => {
                let iters = self.max_iter.saturating_mul(2);
                self.attempt(qp, &p, &a, &b, &cones, &rows, n_eq, loose, iters, x)
            }
            (r, _) => r,
        }
    }
}

impl ClarabelBackend {
    /// One Clarabel solve at `tol`, verified against the KKT conditions.
    #[allow(clippy::too_many_arguments)]
    fn attempt(
        &self,
        qp: &QpProblem<'_>,
        p: &CscMatrix<f64>,
        a: &CscMatrix<f64>,
        b: &[f64],
        cones: &[SupportedConeT<f64>],
        rows: &[(usize, f64, f64)],
        n_eq: usize,
        tol: f64,
        max_iter: u32,
        x: &mut [f64],
    ) -> Result<QpInfo, QpError> {
        let (n, m) = (qp.n, qp.m());
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            .tol_ktratio(tol.sqrt())
            .build()
            .map_err(|e| QpError::Numerical(format!("clarabel settings: {e:?}")))?;
        let mut solver = DefaultSolver::new(p, qp.g, a, b, cones, settings)
            .map_err(|e| QpError::Numerical(format!("clarabel setup: {e:?}")))?;
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(QpError::Infeasible);
            }
            SolverStatus::MaxIterations => {
                return Err(QpError::MaxIterations(sol.iterations as usize));
            }
            other => return Err(QpError::Numerical(format!("clarabel status {other:?}"))),
        }
        if sol.x.len() != n || sol.x.iter().any(|v| !v.is_finite()) {
            return Err(QpError::Numerical(
                "clarabel returned a non-finite point".into(),
            ));
        }
        // Verify feasibility.
        for i in 0..m {
            let v: f64 = qp.row(i).iter().zip(&sol.x).map(|(a, b)| a * b).sum();
            let (l, u) = (qp.l[i], qp.u[i]);
            if v < l - self.feasibility_tol * (1.0 + l.abs())
                || v > u + self.feasibility_tol * (1.0 + u.abs())
            {
                return Err(QpError::Numerical(format!(
                    "clarabel's point violates row {i}: {v} not in [{l}, {u}]"
                )));
            }
        }
        // Verify stationarity: H·x + g + Aᵀ·z = 0.
        let mut grad: Vec<f64> = (0..n)
            .map(|r| qp.g[r] + (0..n).map(|c| qp.h[r * n + c] * sol.x[c]).sum::<f64>())
            .collect();
        for (k, &(i, sign, _)) in rows.iter().enumerate() {
            let zk = sol.z[k];
            for (gc, cv) in grad.iter_mut().zip(qp.row(i)) {
                *gc += zk * sign * cv;
            }
        }
        // Dual feasibility and complementarity of the inequality rows `sign·c·x ≤ b`.
        let zmax = sol.z.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (k, &(i, sign, b)) in rows.iter().enumerate().skip(n_eq) {
            let cx: f64 = qp.row(i).iter().zip(&sol.x).map(|(a, v)| a * v).sum();
            let slack = (b - sign * cx).max(0.0);
            let z = sol.z[k];
            let tol = self.complementarity_tol * (1.0 + zmax);
            if z.is_nan() || z < -tol || z * slack > tol * (1.0 + b.abs()) {
                return Err(QpError::Numerical(format!(
                    "clarabel's multipliers fail the KKT conditions at row {i} \
                     (multiplier {z:.3e}, slack {slack:.3e})"
                )));
            }
        }
        let gmax = qp.g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let res = grad.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if res.is_nan() || res > self.stationarity_tol * (1.0 + gmax) {
            return Err(QpError::Numerical(format!(
                "clarabel's point is not stationary (residual {res:.3e})"
            )));
        }
        x.copy_from_slice(&sol.x);
        Ok(QpInfo {
            iterations: sol.iterations as usize,
            active: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a failed unwrap is a failed test
    use super::*;

    /// (H, g, C, l, u) of a QP.
    type Data = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

    /// min ½‖x‖² − x₀ − x₁ s.t. x₀ + x₁ ≤ 1: x = (½, ½).
    fn qp() -> Data {
        (
            vec![1.0, 0.0, 0.0, 1.0],
            vec![-1.0, -1.0],
            vec![1.0, 1.0],
            vec![f64::NEG_INFINITY],
            vec![1.0],
        )
    }

    fn problem(d: &Data) -> QpProblem<'_> {
        QpProblem {
            n: 2,
            h: &d.0,
            g: &d.1,
            c: &d.2,
            l: &d.3,
            u: &d.4,
        }
    }

    /// An attempt cut short by the iteration limit is retried at the looser tolerance with
    /// twice the iterations, and the retried point is the optimum; without a retry it is an
    /// error.
    #[test]
    fn a_solve_cut_short_is_retried() {
        let d = qp();
        let qp = problem(&d);
        let short = ClarabelBackend {
            max_iter: 3,
            retry_tolerance: None,
            ..ClarabelBackend::default()
        };
        let mut x = [0.0; 2];
        assert!(matches!(
            short.clone().solve(&qp, &mut x),
            Err(QpError::MaxIterations(_))
        ));
        let retried = ClarabelBackend {
            retry_tolerance: Some(1e-8),
            ..short
        };
        retried.clone().solve(&qp, &mut x).unwrap();
        assert!(
            (x[0] - 0.5).abs() < 1e-6 && (x[1] - 0.5).abs() < 1e-6,
            "{x:?}"
        );
    }

    /// A point Clarabel calls solved at a loose tolerance fails the complementarity check and
    /// is refused rather than returned.
    #[test]
    fn a_loose_point_is_refused() {
        let d = qp();
        let loose = ClarabelBackend {
            tolerance: 1e-4,
            retry_tolerance: None,
            ..ClarabelBackend::default()
        };
        let mut x = [0.0; 2];
        let e = loose.clone().solve(&problem(&d), &mut x).unwrap_err();
        assert!(e.to_string().contains("KKT"), "{e}");
    }
}
