//! The configuration of a whole run, from TOML or from XML of the same structure.
//!
//! ```
//! use femor_io::config::RunConfig;
//! let c = RunConfig::from_toml_str("model = \"crank.h5\"\n[solver]\nordering = \"amd\"\n", "run.toml").unwrap();
//! assert_eq!(c.model, "crank.h5");
//! assert_eq!(c.eigen.tol, 1e-8);
//! let e = RunConfig::from_toml_str("model = \"m.h5\"\n[solver]\nthreshhold = 0.1\n", "run.toml").unwrap_err();
//! assert!(e.to_string().contains("threshhold") && e.to_string().contains("threshold"));
//! ```
//!
//! Every key and its default is documented in `docs/config.md`. Unknown keys are errors
//! that name the key and list the valid ones (users coming from Morembs++ keep XML
//! configurations: `<femor><model>crank.h5</model><solver><ordering>amd</ordering></solver></femor>`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::IoError;

/// Fill-reducing ordering.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OrderingChoice {
    #[default]
    Metis,
    Amd,
}

/// Options of the sparse direct solver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    pub ordering: OrderingChoice,
    pub threshold: f64,
    pub static_pivoting: bool,
    pub null_pivot_tol: f64,
    /// 0: all cores
    pub threads: usize,
    pub refinement_steps: usize,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            ordering: OrderingChoice::Metis,
            threshold: 0.01,
            static_pivoting: false,
            null_pivot_tol: 1e-11,
            threads: 0,
            refinement_steps: 10,
        }
    }
}

/// Options of the eigensolver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EigenConfig {
    /// shift λ in rad²/s²; `None`: a negative shift below the spectrum
    pub shift: Option<f64>,
    /// `None`: automatic (8 where the factor exceeds 512 MiB a rank, else 1; 1 when
    /// `num_blocks` is given)
    pub block_size: Option<usize>,
    /// 0: automatic (3·nev / block size)
    pub num_blocks: usize,
    pub tol: f64,
    pub max_restarts: usize,
}

impl Default for EigenConfig {
    fn default() -> Self {
        EigenConfig { shift: None, block_size: None, num_blocks: 0, tol: 1e-8, max_restarts: 100 }
    }
}

/// How Craig–Bampton solves for its constraint modes K_ii Ψ_ib = −K_ib.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ConstraintSolverKind {
    /// the multifrontal factorization of K_ii (also serves the fixed-interface modes)
    #[default]
    Direct,
    /// block CG preconditioned by smoothed-aggregation multigrid (far less memory)
    PcgAmg,
}

/// Smoother of the multigrid levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherChoice {
    #[default]
    Chebyshev,
    SymmetricGaussSeidel,
}

/// Craig–Bampton settings shared by every Craig–Bampton method (a method may override
/// `constraint_solver`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CmsConfig {
    pub constraint_solver: ConstraintSolverKind,
    /// pcg-amg: relative residual per column
    pub tol: f64,
    pub max_iterations: usize,
    /// pcg-amg: relative residual of the solves inside shift-invert for the fixed-interface modes
    pub eigen_solve_tol: f64,
    pub smoother: SmootherChoice,
    /// symmetric Gauss–Seidel: sweeps and damping
    pub sweeps: usize,
    pub damping: f64,
    /// Chebyshev: degree and eigenvalue ratio
    pub chebyshev_degree: usize,
    pub chebyshev_ratio: f64,
    /// the coarsest level (factored) has at most this many rows
    pub max_coarse: usize,
    /// strength-of-connection drop tolerance θ (0: every connection)
    pub strength_threshold: f64,
}

impl Default for CmsConfig {
    fn default() -> Self {
        CmsConfig {
            constraint_solver: ConstraintSolverKind::Direct,
            tol: 1e-8,
            max_iterations: 1000,
            eigen_solve_tol: 1e-10,
            smoother: SmootherChoice::Chebyshev,
            sweeps: 1,
            damping: 1.0,
            chebyshev_degree: 2,
            chebyshev_ratio: 20.0,
            max_coarse: 3000,
            strength_threshold: 0.0,
        }
    }
}

/// Reduction methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodKind {
    Modal,
    CraigBampton,
    MomentMatching,
    /// moment matching to a requested transfer-function error over a band
    Adaptive,
}

/// One reduction to compute; keys not used by its kind must be absent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodConfig {
    pub kind: MethodKind,
    /// modal: number of modes; Craig–Bampton: number of fixed-interface modes
    #[serde(default)]
    pub n: Option<usize>,
    /// modal: number of elastic modes (the rigid-body modes of a free body come on top)
    /// instead of `n`
    #[serde(default)]
    pub n_elastic: Option<usize>,
    /// modal: all modes up to this frequency instead of `n`
    #[serde(default)]
    pub f_max_hz: Option<f64>,
    /// modal: add static correction modes K⁻¹B
    #[serde(default)]
    pub static_correction: bool,
    /// Craig–Bampton and moment matching: the named DOF set of the interface
    #[serde(default)]
    pub interface: Option<String>,
    /// Craig–Bampton: M-orthonormalize V
    #[serde(default)]
    pub orthonormalize: bool,
    /// Craig–Bampton: this method's constraint solver (default: `cms.constraint_solver`)
    #[serde(default)]
    pub constraint_solver: Option<ConstraintSolverKind>,
    /// moment matching: expansion frequencies
    #[serde(default)]
    pub frequencies_hz: Vec<f64>,
    /// moment matching: moments per expansion point (one value for all, or one each)
    #[serde(default)]
    pub moments: Vec<usize>,
    /// moment matching and static correction: the model's named input matrix B to match
    /// (default: `interface`'s unit loads, else `tfc.inputs`)
    #[serde(default)]
    pub inputs: Option<String>,
    /// adaptive: the relative TF error ‖G − G̃‖_F / ‖G‖_F to reach over the band, in (0, 1)
    #[serde(default)]
    pub target_error: Option<f64>,
    /// adaptive: the band [f₁, f₂] (Hz)
    #[serde(default)]
    pub band_hz: Vec<f64>,
    /// adaptive: the largest basis it may build (default: 40 columns per input, at most N/2)
    #[serde(default)]
    pub max_size: Option<usize>,
    /// adaptive: check points spread over the band where the true error is computed
    #[serde(default)]
    pub check_points: Option<usize>,
    /// adaptive: candidate points of the error estimate
    #[serde(default)]
    pub candidates: Option<usize>,
    /// adaptive: a target not met within `max_size` is not an error (the best model is
    /// returned either way, with its certificate)
    #[serde(default)]
    pub allow_partial: bool,
}

impl MethodConfig {
    /// Whether a key that only the adaptive method reads is set.
    fn has_adaptive_keys(&self) -> bool {
        self.target_error.is_some()
            || !self.band_hz.is_empty()
            || self.max_size.is_some()
            || self.check_points.is_some()
            || self.candidates.is_some()
            || self.allow_partial
    }

    /// The adaptive method's checks (values that need no model).
    fn validate_adaptive(&self) -> Result<(), String> {
        match self.target_error {
            None => return Err("needs `target_error` (the relative TF error to reach) and `band_hz = [f1, f2]`".into()),
            Some(e) if !(e > 0.0 && e < 1.0) => return Err(format!("target_error = {e} must lie in (0, 1) (a relative error)")),
            _ => {}
        }
        let [f1, f2] = self.band_hz[..] else {
            return Err(format!("band_hz must be [f1, f2] (two frequencies in Hz), got {} value(s)", self.band_hz.len()));
        };
        if !(f1.is_finite() && f2.is_finite() && f1 >= 0.0 && f1 < f2) {
            return Err(format!("band_hz = [{f1}, {f2}] must satisfy 0 ≤ f1 < f2 (finite, in Hz)"));
        }
        if self.check_points == Some(0) || self.candidates.is_some_and(|c| c < 2) {
            return Err("check_points must be at least 1 and candidates at least 2".into());
        }
        if self.n.is_some()
            || self.f_max_hz.is_some()
            || self.static_correction
            || self.orthonormalize
            || self.constraint_solver.is_some()
            || !self.frequencies_hz.is_empty()
            || !self.moments.is_empty()
        {
            return Err("`n`, `f_max_hz`, `static_correction`, `orthonormalize`, `constraint_solver`, `frequencies_hz`, `moments` do not apply (the method picks its points and moments)".into());
        }
        Ok(())
    }
}

/// How the transfer-function points are spaced between `f_min_hz` and `f_max_hz`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Spacing {
    #[default]
    Linear,
    Log,
}

/// Damping of the transfer function.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DampingConfig {
    /// D = α M + β K
    pub rayleigh: [f64; 2],
}

/// Checks a transfer-function band: `f_min < f_max`, both finite, `f_min > 0` for log
/// spacing, and an explicit list of finite, non-negative, distinct frequencies. The error
/// names the key.
pub fn check_band(f_min: Option<f64>, f_max: Option<f64>, spacing: Spacing, list: &[f64]) -> Result<(), String> {
    if let Some(f) = f_min.filter(|f| !(f.is_finite() && *f >= 0.0)) {
        return Err(format!("tfc.f_min_hz = {f} must be a finite frequency ≥ 0"));
    }
    if let (Some(a), Some(b)) = (f_min, f_max) {
        if a >= b {
            return Err(format!("tfc.f_min_hz = {a} must lie below tfc.f_max_hz = {b}"));
        }
    }
    if spacing == Spacing::Log && list.is_empty() && f_min.is_none_or(|f| f <= 0.0) {
        return Err(format!(
            "tfc.spacing = \"log\" needs tfc.f_min_hz > 0 (got {})",
            f_min.map_or("none".to_string(), |f| f.to_string())
        ));
    }
    if let Some(f) = list.iter().find(|f| !(f.is_finite() && **f >= 0.0)) {
        return Err(format!("tfc.frequencies_hz: {f} is not a finite frequency ≥ 0"));
    }
    let mut sorted = list.to_vec();
    sorted.sort_by(f64::total_cmp);
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!("tfc.frequencies_hz: {} Hz is listed twice", w[0]));
    }
    Ok(())
}

/// The transfer-function error computation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TfcConfig {
    pub enabled: bool,
    /// upper end of the band; `None`: 1.2 × the highest retained frequency
    pub f_max_hz: Option<f64>,
    /// lower end of the band; `None`: the grid f_max·i/points, i = 1 … points
    pub f_min_hz: Option<f64>,
    pub spacing: Spacing,
    /// explicit frequencies (then `f_min_hz`, `f_max_hz`, `points` and `spacing` are unused)
    pub frequencies_hz: Vec<f64>,
    pub points: usize,
    /// the DOF set of unit-load inputs and (collocated) outputs, when `inputs` is not given
    pub interface: String,
    /// the model's named input matrix B (default: unit loads at `interface`)
    pub inputs: Option<String>,
    /// the model's named output matrix C (default: Bᵀ, collocated)
    pub outputs: Option<String>,
    /// damping of the transfer function (default: none, G real)
    pub damping: Option<DampingConfig>,
    /// eigenfrequencies of the full model computed to compare with (0: none)
    pub reference_modes: usize,
    /// ranks per full-model factorization; the frequency points are spread over the
    /// groups this makes (0: automatic, the fewest whose factorizations fit in memory)
    pub ranks_per_frequency: usize,
}

impl Default for TfcConfig {
    fn default() -> Self {
        TfcConfig {
            enabled: true,
            f_max_hz: None,
            f_min_hz: None,
            spacing: Spacing::Linear,
            frequencies_hz: vec![],
            points: 200,
            interface: "interface".into(),
            inputs: None,
            outputs: None,
            damping: None,
            reference_modes: 20,
            ranks_per_frequency: 0,
        }
    }
}

/// What to write.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// result file (HDF5)
    pub file: String,
    /// also store the projection V (N × n)
    pub write_v: bool,
    /// directory for CSV tables and plots ("": none)
    pub plots_dir: String,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig { file: "reduced.h5".into(), write_v: false, plots_dir: String::new() }
    }
}

/// A whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// the model file (HDF5 from `femor import` / `femor generate`)
    pub model: String,
    #[serde(default)]
    pub solver: SolverConfig,
    #[serde(default)]
    pub eigen: EigenConfig,
    #[serde(default)]
    pub methods: Vec<MethodConfig>,
    #[serde(default)]
    pub cms: CmsConfig,
    #[serde(default)]
    pub tfc: TfcConfig,
    #[serde(default)]
    pub output: OutputConfig,
}

impl RunConfig {
    /// Parses TOML; `name` is used in error messages.
    pub fn from_toml_str(text: &str, name: &str) -> Result<RunConfig, IoError> {
        let c: RunConfig = toml::from_str(text)
            .map_err(|e| IoError::Format { path: name.into(), msg: e.to_string().trim_end().replace('\n', " ") })?;
        c.validate(name)?;
        Ok(c)
    }

    /// Parses XML with root element `<femor>` and the same structure as the TOML.
    pub fn from_xml_str(text: &str, name: &str) -> Result<RunConfig, IoError> {
        let c: RunConfig =
            quick_xml::de::from_str(text).map_err(|e| IoError::Format { path: name.into(), msg: e.to_string() })?;
        c.validate(name)?;
        Ok(c)
    }

    /// Reads a `.toml` or `.xml` file.
    pub fn from_path(path: &Path) -> Result<RunConfig, IoError> {
        let text = std::fs::read_to_string(path).map_err(|e| IoError::Io { path: path.display().to_string(), cause: e })?;
        let name = path.display().to_string();
        match path.extension().and_then(|e| e.to_str()) {
            Some("xml") => RunConfig::from_xml_str(&text, &name),
            Some("toml") | None => RunConfig::from_toml_str(&text, &name),
            Some(other) => {
                Err(IoError::Format { path: name, msg: format!("unknown configuration format .{other} (use .toml or .xml)") })
            }
        }
    }

    /// Checks values that parse but make no sense.
    fn validate(&self, name: &str) -> Result<(), IoError> {
        let bad = |msg: String| Err(IoError::Format { path: name.into(), msg });
        if self.model.is_empty() {
            return bad("`model` must name a model file".into());
        }
        if !(self.solver.threshold > 0.0 && self.solver.threshold <= 0.5) {
            return bad(format!("solver.threshold = {} must lie in (0, 0.5]", self.solver.threshold));
        }
        if !(self.eigen.tol > 0.0 && self.eigen.tol < 1.0) || self.eigen.block_size == Some(0) {
            return bad("eigen.tol must lie in (0, 1) and eigen.block_size be at least 1".into());
        }
        if let Some(s) = self.eigen.shift.filter(|s| !s.is_finite()) {
            return bad(format!("eigen.shift = {s} must be a finite number (λ = ω², in rad²/s²)"));
        }
        if !(self.solver.null_pivot_tol >= 0.0 && self.solver.null_pivot_tol < 1.0) {
            return bad(format!("solver.null_pivot_tol = {} must lie in [0, 1)", self.solver.null_pivot_tol));
        }
        if !(self.cms.strength_threshold >= 0.0 && self.cms.strength_threshold < 1.0) {
            return bad(format!("cms.strength_threshold = {} must lie in [0, 1)", self.cms.strength_threshold));
        }
        let t = &self.tfc;
        if let Some(f) = t.f_max_hz.filter(|f| !(f.is_finite() && *f > 0.0)) {
            return bad(format!("tfc.f_max_hz = {f} must be a positive finite frequency"));
        }
        if t.enabled && t.points == 0 {
            return bad("tfc.points must be at least 1".into());
        }
        if let Err(e) = check_band(t.f_min_hz, t.f_max_hz, t.spacing, &t.frequencies_hz) {
            return bad(e);
        }
        if let Some(d) = &t.damping {
            if let Some(c) = d.rayleigh.iter().find(|c| !(c.is_finite() && **c >= 0.0)) {
                return bad(format!(
                    "tfc.damping.rayleigh = {:?}: the coefficients α, β must be finite and ≥ 0 (got {c})",
                    d.rayleigh
                ));
            }
            if d.rayleigh == [0.0, 0.0] {
                return bad("tfc.damping.rayleigh = [0, 0] is no damping: leave tfc.damping out".into());
            }
        }
        for (key, name) in [("tfc.inputs", &t.inputs), ("tfc.outputs", &t.outputs)] {
            if name.as_deref() == Some("") {
                return bad(format!("{key} must name a matrix of the model (or be left out)"));
            }
        }
        if t.enabled && t.interface.is_empty() {
            return bad("tfc.interface must name a DOF set (or set tfc.enabled = false)".into());
        }
        if self.output.file.is_empty() {
            return bad("output.file must name the result file".into());
        }
        let c = &self.cms;
        let in_unit = |t: f64| t > 0.0 && t < 1.0;
        if !in_unit(c.tol) || !in_unit(c.eigen_solve_tol) || c.max_iterations == 0 {
            return bad("cms.tol and cms.eigen_solve_tol must lie in (0, 1), cms.max_iterations be at least 1".into());
        }
        if c.sweeps == 0
            || !(c.damping > 0.0 && c.damping < 2.0)
            || c.chebyshev_degree == 0
            || c.chebyshev_ratio.is_nan()
            || c.chebyshev_ratio <= 1.0
        {
            return bad(format!(
                "cms smoother: sweeps ≥ 1, damping in (0, 2), chebyshev_degree ≥ 1, chebyshev_ratio > 1 (got {}, {}, {}, {})",
                c.sweeps, c.damping, c.chebyshev_degree, c.chebyshev_ratio
            ));
        }
        for (k, m) in self.methods.iter().enumerate() {
            let key = |s: &str| format!("methods[{k}] ({:?}): {s}", m.kind);
            if m.kind != MethodKind::Adaptive && m.has_adaptive_keys() {
                return bad(key("`target_error`, `band_hz`, `max_size`, `check_points`, `candidates`, `allow_partial` apply only to kind = \"adaptive\""));
            }
            if m.n_elastic.is_some() && m.kind != MethodKind::Modal {
                return bad(key("`n_elastic` applies to modal methods only"));
            }
            match m.kind {
                MethodKind::Adaptive => {
                    if let Err(e) = m.validate_adaptive() {
                        return bad(key(&e));
                    }
                }
                MethodKind::Modal => {
                    if [m.n.is_some(), m.n_elastic.is_some(), m.f_max_hz.is_some()].iter().filter(|&&x| x).count() != 1 {
                        return bad(key("give exactly one of `n` (all modes), `n_elastic` (elastic modes) and `f_max_hz`"));
                    }
                    if m.n == Some(0) || m.n_elastic == Some(0) {
                        return bad(key("n and n_elastic must be at least 1"));
                    }
                    if let Some(f) = m.f_max_hz.filter(|f| !(f.is_finite() && *f > 0.0)) {
                        return bad(key(&format!("f_max_hz = {f} must be a positive finite frequency")));
                    }
                    if ((m.interface.is_some() || m.inputs.is_some()) && !m.static_correction)
                        || !m.frequencies_hz.is_empty()
                        || !m.moments.is_empty()
                        || m.orthonormalize
                        || m.constraint_solver.is_some()
                    {
                        return bad(key("`frequencies_hz`, `moments`, `orthonormalize`, `constraint_solver` do not apply (`interface` and `inputs` only with `static_correction`)"));
                    }
                }
                MethodKind::CraigBampton => {
                    if m.interface.is_none() || m.n.is_none() {
                        return bad(key("needs `interface` (a DOF set name) and `n` (fixed-interface modes)"));
                    }
                    if !m.frequencies_hz.is_empty()
                        || !m.moments.is_empty()
                        || m.f_max_hz.is_some()
                        || m.static_correction
                        || m.inputs.is_some()
                    {
                        return bad(key("`frequencies_hz`, `moments`, `f_max_hz`, `static_correction`, `inputs` do not apply (Craig–Bampton keeps its interface set and projects tfc's B and C)"));
                    }
                }
                MethodKind::MomentMatching => {
                    if m.frequencies_hz.is_empty()
                        || m.moments.is_empty()
                        || (m.moments.len() != 1 && m.moments.len() != m.frequencies_hz.len())
                    {
                        return bad(key("needs `frequencies_hz` and `moments` (one value, or one per frequency)"));
                    }
                    if let Some(f) = m.frequencies_hz.iter().find(|f| !(f.is_finite() && **f >= 0.0)) {
                        return bad(key(&format!("expansion frequency {f} Hz must be a non-negative finite number")));
                    }
                    if m.moments.contains(&0) {
                        return bad(key("every expansion point needs at least one moment"));
                    }
                    if m.n.is_some()
                        || m.f_max_hz.is_some()
                        || m.static_correction
                        || m.orthonormalize
                        || m.constraint_solver.is_some()
                    {
                        return bad(key(
                            "`n`, `f_max_hz`, `static_correction`, `orthonormalize`, `constraint_solver` do not apply",
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOML: &str = r#"
model = "crank.h5"
[solver]
ordering = "amd"
threshold = 0.1
[eigen]
shift = -1e4
block_size = 4
[[methods]]
kind = "modal"
n = 20
static_correction = true
[[methods]]
kind = "craig-bampton"
interface = "interface"
n = 10
[[methods]]
kind = "moment-matching"
interface = "interface"
frequencies_hz = [100.0, 2000.0]
moments = [2]
[tfc]
points = 150
[output]
file = "out.h5"
write_v = true
"#;

    const XML: &str = r#"<femor>
  <model>crank.h5</model>
  <solver><ordering>amd</ordering><threshold>0.1</threshold></solver>
  <eigen><shift>-1e4</shift><block_size>4</block_size></eigen>
  <methods><kind>modal</kind><n>20</n><static_correction>true</static_correction></methods>
  <methods><kind>craig-bampton</kind><interface>interface</interface><n>10</n></methods>
  <methods><kind>moment-matching</kind><interface>interface</interface>
    <frequencies_hz>100.0</frequencies_hz><frequencies_hz>2000.0</frequencies_hz><moments>2</moments></methods>
  <tfc><points>150</points></tfc>
  <output><file>out.h5</file><write_v>true</write_v></output>
</femor>"#;

    #[test]
    fn toml_and_xml_give_the_same_run() {
        let t = RunConfig::from_toml_str(TOML, "a.toml").unwrap();
        let x = RunConfig::from_xml_str(XML, "a.xml").unwrap();
        assert_eq!(t, x);
        assert_eq!(t.methods.len(), 3);
        assert_eq!(t.solver.ordering, OrderingChoice::Amd);
        assert_eq!(t.solver.null_pivot_tol, 1e-11);
        assert_eq!(t.tfc.points, 150);
        assert!(t.tfc.enabled);
    }

    #[test]
    fn constraint_solver_globally_per_method_and_bad_values() {
        let base = "model = \"m.h5\"\n[[methods]]\nkind = \"craig-bampton\"\ninterface = \"i\"\nn = 2\n";
        let c = RunConfig::from_toml_str(
            &format!("{base}[cms]\nconstraint_solver = \"pcg-amg\"\nsmoother = \"symmetric-gauss-seidel\"\n"),
            "c.toml",
        )
        .unwrap();
        assert_eq!(c.cms.constraint_solver, ConstraintSolverKind::PcgAmg);
        assert_eq!(c.cms.smoother, SmootherChoice::SymmetricGaussSeidel);
        assert_eq!(c.methods[0].constraint_solver, None);
        let c = RunConfig::from_toml_str(&format!("{base}constraint_solver = \"direct\"\n"), "c.toml").unwrap();
        assert_eq!(c.methods[0].constraint_solver, Some(ConstraintSolverKind::Direct));
        let e = RunConfig::from_toml_str(&format!("{base}[cms]\ndamping = 2.5\n"), "c.toml").unwrap_err().to_string();
        assert!(e.contains("damping"), "{e}");
        let e = RunConfig::from_toml_str(
            "model = \"m.h5\"\n[[methods]]\nkind = \"modal\"\nn = 4\nconstraint_solver = \"pcg-amg\"\n",
            "c.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("constraint_solver"), "{e}");
    }

    #[test]
    fn unknown_keys_name_the_key_and_the_valid_ones() {
        let e = RunConfig::from_toml_str("model = \"m\"\n[eigen]\nnev_typo = 3\n", "b.toml").unwrap_err().to_string();
        assert!(e.contains("nev_typo") && e.contains("block_size") && e.contains("b.toml"), "{e}");
        let e = RunConfig::from_toml_str("model = \"m\"\nmodle = 1\n", "b.toml").unwrap_err().to_string();
        assert!(e.contains("modle") && e.contains("solver"), "{e}");
        let e = RunConfig::from_xml_str("<femor><model>m</model><solver><order>amd</order></solver></femor>", "b.xml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("order") && e.contains("ordering"), "{e}");
        for (body, what) in [
            ("[[methods]]\nkind = \"modal\"\nn = 0\n", "n and n_elastic must be at least 1"),
            ("[[methods]]\nkind = \"modal\"\nn = 8\nn_elastic = 2\n", "exactly one of `n` (all modes), `n_elastic`"),
            ("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"i\"\nn = 4\nn_elastic = 2\n", "`n_elastic` applies to modal"),
            ("[[methods]]\nkind = \"modal\"\nf_max_hz = nan\n", "f_max_hz = NaN"),
            ("[eigen]\nshift = nan\n", "eigen.shift = NaN"),
            ("[eigen]\nshift = inf\n", "eigen.shift = inf"),
            ("[tfc]\nf_max_hz = nan\n", "tfc.f_max_hz = NaN"),
            ("[tfc]\nf_max_hz = -1.0\n", "tfc.f_max_hz = -1"),
            ("[tfc]\npoints = 0\n", "tfc.points"),
            ("[tfc]\nf_min_hz = 65.0\nf_max_hz = 55.0\n", "must lie below tfc.f_max_hz"),
            ("[tfc]\nf_min_hz = 0.0\nspacing = \"log\"\n", "needs tfc.f_min_hz > 0"),
            ("[tfc]\nspacing = \"log\"\n", "needs tfc.f_min_hz > 0"),
            ("[tfc]\nfrequencies_hz = [61.0, -1.0]\n", "tfc.frequencies_hz: -1"),
            ("[tfc]\nfrequencies_hz = [61.0, 61.0]\n", "listed twice"),
            ("[tfc]\ndamping = { rayleigh = [-1.0, 0.0] }\n", "tfc.damping.rayleigh"),
            ("[tfc]\ndamping = { rayleigh = [0.0, 0.0] }\n", "no damping"),
            ("[tfc]\ninputs = \"\"\n", "tfc.inputs"),
            ("[[methods]]\nkind = \"craig-bampton\"\ninterface = \"i\"\nn = 2\ninputs = \"b\"\n", "`inputs` do not apply"),
            (
                "[[methods]]\nkind = \"moment-matching\"\ninterface = \"i\"\nfrequencies_hz = [nan]\nmoments = [1]\n",
                "expansion frequency NaN",
            ),
            (
                "[[methods]]\nkind = \"moment-matching\"\ninterface = \"i\"\nfrequencies_hz = [10.0]\nmoments = [0]\n",
                "at least one moment",
            ),
        ] {
            let e = RunConfig::from_toml_str(&format!("model = \"m\"\n{body}"), "v.toml").unwrap_err().to_string();
            assert!(e.contains("v.toml") && e.contains(what), "{body}: {e}");
        }
        let e = RunConfig::from_toml_str("model = \"m\"\n[[methods]]\nkind = \"modal\"\n", "c.toml").unwrap_err().to_string();
        assert!(e.contains("exactly one of `n` (all modes), `n_elastic` (elastic modes) and `f_max_hz`"), "{e}");
        let e = RunConfig::from_toml_str("model = \"m\"\n[[methods]]\nkind = \"guyan\"\n", "c.toml").unwrap_err().to_string();
        assert!(e.contains("guyan") && e.contains("craig-bampton"), "{e}");
    }
}
