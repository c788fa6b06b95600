//! The certificate of an adaptive reduction, stored in its result file as the group
//! `certificate`: the true error at the check points, the error estimate on the candidate
//! grid, the expansion points chosen and how the run ended.
//!
//! Layout: attributes `target_error`, `band_hz` (2 values), `status` (`certified`,
//! `size-cap` or `exhausted`), `message`, `basis_parts`, `factorizations`, `time_s`,
//! `worst_check` ([f, error] of the worst check point);
//! datasets `check_hz`, `check_error`, `check_near_resonance` (u8), `candidate_hz`,
//! `estimate`, `expansion_hz`, `moments`, `columns` (per expansion point, u64),
//! `history_size` (u64), `history_estimate`, `history_check_error` (per iteration).

use std::str::FromStr;

use hdf5::types::VarLenUnicode;

/// How an adaptive reduction ended, with the figures that show it.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Certificate {
    pub target_error: f64,
    pub band_hz: [f64; 2],
    /// `certified`, `size-cap` or `exhausted`
    pub status: String,
    /// one sentence for the user
    pub message: String,
    /// what the basis holds, e.g. "K⁻¹B at 0 Hz, then moments at 3 points"
    pub basis_parts: String,
    pub factorizations: u64,
    pub time_s: f64,
    /// check points spread over the band and the final model's true relative error there
    pub check_hz: Vec<f64>,
    pub check_error: Vec<f64>,
    /// check points within 0.5 % of a resonance (kept in the lists, not in the pass test)
    pub check_near_resonance: Vec<bool>,
    /// the candidate grid and the final estimate on it
    pub candidate_hz: Vec<f64>,
    pub estimate: Vec<f64>,
    /// expansion points (0 Hz: the static part), their block moments and kept columns
    pub expansion_hz: Vec<f64>,
    pub moments: Vec<u64>,
    pub columns: Vec<u64>,
    /// per iteration: basis size, largest estimate, largest check-point error (off resonance)
    pub history_size: Vec<u64>,
    pub history_estimate: Vec<f64>,
    pub history_check_error: Vec<f64>,
}

impl Certificate {
    /// Whether the target was met.
    pub fn certified(&self) -> bool {
        self.status == "certified"
    }

    /// The worst check point: (frequency, true error), resonances included.
    pub fn worst(&self) -> Option<(f64, f64)> {
        self.check_hz.iter().zip(&self.check_error).map(|(&f, &e)| (f, e)).max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Writes the group `certificate` into `f`.
    pub fn write(&self, f: &hdf5::Group) -> hdf5::Result<()> {
        let g = f.create_group("certificate")?;
        g.new_attr::<f64>().create("target_error")?.write_scalar(&self.target_error)?;
        g.new_attr::<f64>().shape(2).create("band_hz")?.write_raw(&self.band_hz[..])?;
        for (name, v) in [("status", &self.status), ("message", &self.message), ("basis_parts", &self.basis_parts)] {
            let s = VarLenUnicode::from_str(v).map_err(|e| hdf5::Error::from(e.to_string().as_str()))?;
            g.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&s)?;
        }
        g.new_attr::<u64>().create("factorizations")?.write_scalar(&self.factorizations)?;
        g.new_attr::<f64>().create("time_s")?.write_scalar(&self.time_s)?;
        if let Some((f, e)) = self.worst() {
            g.new_attr::<f64>().shape(2).create("worst_check")?.write_raw(&[f, e][..])?;
        }
        let f64s: [(&str, &Vec<f64>); 7] = [
            ("check_hz", &self.check_hz),
            ("check_error", &self.check_error),
            ("candidate_hz", &self.candidate_hz),
            ("estimate", &self.estimate),
            ("expansion_hz", &self.expansion_hz),
            ("history_estimate", &self.history_estimate),
            ("history_check_error", &self.history_check_error),
        ];
        for (name, v) in f64s {
            g.new_dataset_builder().with_data(&v[..]).create(name)?;
        }
        let near: Vec<u8> = self.check_near_resonance.iter().map(|&b| b as u8).collect();
        g.new_dataset_builder().with_data(&near[..]).create("check_near_resonance")?;
        for (name, v) in [("moments", &self.moments), ("columns", &self.columns), ("history_size", &self.history_size)] {
            g.new_dataset_builder().with_data(&v[..]).create(name)?;
        }
        Ok(())
    }

    /// Reads the group `certificate` of `f`, if there is one.
    pub fn read(f: &hdf5::Group) -> hdf5::Result<Option<Certificate>> {
        let Ok(g) = f.group("certificate") else { return Ok(None) };
        let s = |n: &str| -> hdf5::Result<String> { Ok(g.attr(n)?.read_scalar::<VarLenUnicode>()?.as_str().to_string()) };
        let d = |n: &str| -> hdf5::Result<Vec<f64>> { g.dataset(n)?.read_raw::<f64>() };
        let u = |n: &str| -> hdf5::Result<Vec<u64>> { g.dataset(n)?.read_raw::<u64>() };
        let band: Vec<f64> = g.attr("band_hz")?.read_raw()?;
        Ok(Some(Certificate {
            target_error: g.attr("target_error")?.read_scalar()?,
            band_hz: [band.first().copied().unwrap_or(0.0), band.get(1).copied().unwrap_or(0.0)],
            status: s("status")?,
            message: s("message")?,
            basis_parts: s("basis_parts")?,
            factorizations: g.attr("factorizations")?.read_scalar()?,
            time_s: g.attr("time_s")?.read_scalar()?,
            check_hz: d("check_hz")?,
            check_error: d("check_error")?,
            check_near_resonance: g.dataset("check_near_resonance")?.read_raw::<u8>()?.into_iter().map(|b| b != 0).collect(),
            candidate_hz: d("candidate_hz")?,
            estimate: d("estimate")?,
            expansion_hz: d("expansion_hz")?,
            moments: u("moments")?,
            columns: u("columns")?,
            history_size: u("history_size")?,
            history_estimate: d("history_estimate")?,
            history_check_error: d("history_check_error")?,
        }))
    }
}
