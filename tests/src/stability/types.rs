//! The cases, options and results of the stability suite.

use femor_io::model::FeModel;

/// How big the generated cases are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaseSize {
    /// ≈ 600–1 000 DOF: every dense reference in well under a second (`make test`)
    Small,
    /// ≈ 1 500–3 000 DOF (`femor bench stability`)
    Full,
}

/// Where a case factors K − σM for the solve and inertia checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShiftChoice {
    /// midway between reference eigenvalues k and k + 1 (0-based)
    Between(usize),
    /// σ = λ_k (1 + rel) for reference eigenvalue k
    Near(usize, f64),
    /// σ exactly at reference eigenvalue k
    At(usize),
    /// σ exactly at eigenvalue k as femor's own eigensolver computed it (default settings)
    AtComputed(usize),
    /// this σ
    Value(f64),
}

/// What a case must do.
#[derive(Clone, Debug, PartialEq)]
pub enum Expect {
    /// meet the tolerances
    Meets,
    /// stop with an error containing every one of these words (lower case)
    Diagnostic(Vec<&'static str>),
    /// either of the two (a shift exactly at an eigenvalue may or may not leave a pivot at round-off)
    MeetsOrDiagnostic(Vec<&'static str>),
}

/// One hard case.
#[derive(Clone, Debug)]
pub struct HardCase {
    pub name: String,
    pub category: &'static str,
    /// one line saying what is hard about it
    pub what: String,
    pub model: FeModel,
    /// clamped DOF set, if any
    pub fixed: Option<String>,
    pub shift: ShiftChoice,
    pub expect: Expect,
    /// expectation of the eigensolver and the reductions (None: not run)
    pub eigen: Option<Expect>,
    /// interface set for Craig–Bampton and moment matching (None: modal only)
    pub interface: Option<String>,
    pub nev: usize,
    /// rows of a dense constraint matrix C (Lagrange multipliers are the last `multipliers` DOF):
    /// the reference eigenvalues are those of the constrained problem on null(C)
    pub multipliers: usize,
    /// where the reference values come from
    pub reference: CaseReference,
    /// M is singular: compare femor's null-space dimension with the reference's and measure
    /// the returned eigenvectors' components along null(M) (the infinite eigenvalues)
    pub singular_mass: bool,
}

/// Where a case's reference values come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CaseReference {
    /// dense shift-invert eigenvalues of the pencil, a dense LU solve, a dense eigen-
    /// decomposition of M for its null space (cases of a few thousand DOF)
    Dense,
    /// the lowest eigenvalues as an independent FE code computed them (ascending; the
    /// inertia check needs σ below the last), faer's sparse LU for the solve and block
    /// inverse iteration with faer's sparse Cholesky for null(M) (cases too large for dense)
    Given { eigenvalues: Vec<f64>, source: String },
}

/// Options of a suite run.
#[derive(Clone, Debug)]
pub struct SuiteOptions {
    /// static pivoting (tiny pivots replaced by ±√ε‖A‖) with refinement, instead of delayed pivots
    pub static_pivoting: bool,
    /// run the eigensolver and the reductions (not only factor and solve)
    pub eigen: bool,
    /// eigen tolerance τ
    pub tol: f64,
    /// symmetric equilibration in the factorization (the default; off to measure what it buys)
    pub scaling: bool,
    /// the factorization's null-pivot test, relative to max|aᵢⱼ| of the (equilibrated) matrix
    pub null_pivot_tol: f64,
}

impl Default for SuiteOptions {
    fn default() -> Self {
        SuiteOptions {
            static_pivoting: false,
            eigen: true,
            tol: 1e-8,
            scaling: true,
            null_pivot_tol: femor_multifrontal::FactorOptions::default().null_pivot_tol,
        }
    }
}

/// The bar on max |ΦᵀMΦ − I| of returned eigenvectors: the Gram–Schmidt/SVQB basis is
/// M-orthonormal to a few hundred ε even where M is singular.
pub const M_ORTHONORMALITY_TOL: f64 = 1e-12;

/// What one case gave.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct CaseResult {
    pub name: String,
    pub category: String,
    pub n: usize,
    pub sigma: f64,
    pub backward_error_before: f64,
    pub backward_error_after: f64,
    pub refinement_steps: usize,
    pub forward_error: f64,
    pub inertia_negative: Option<usize>,
    pub inertia_expected: Option<usize>,
    pub delayed_pivots: usize,
    pub two_by_two_pivots: usize,
    pub static_pivots: usize,
    pub factor_solve_s: f64,
    pub eigen_pairs: usize,
    pub eigen_max_residual: f64,
    pub eigen_max_frequency_error: f64,
    /// max |ΦᵀMΦ − I| of the returned eigenvectors (the M-orthogonalization did not break down)
    pub m_orthonormality_error: f64,
    /// singular M: null(M)'s dimension by femor's mass check and by the reference
    pub mass_null_femor: Option<usize>,
    pub mass_null_reference: Option<usize>,
    /// singular M: max over the returned eigenvectors φ of ‖c‖/‖φ‖, φ = φ_finite + Z c the
    /// split along null(M) = span Z (the infinite-eigenvalue directions): 0 for a purified vector
    pub infinite_component: Option<f64>,
    /// (method, median TF error, max TF error)
    pub reductions: Vec<(String, f64, f64)>,
    /// what femor said (errors, in order)
    pub diagnostics: Vec<String>,
    /// what femor reported without stopping (a singular M, replaced pivots)
    pub notes: Vec<String>,
    /// where the references came from
    pub reference: String,
    /// failed, but not silently: femor stopped with an error or warned (static pivoting's
    /// replaced pivots)
    pub warned: bool,
    pub verdict: String,
    pub ok: bool,
}

impl CaseResult {
    pub fn passed(&self) -> bool {
        self.ok
    }
}

// ---------------------------------------------------------------------------------------
// case construction
