//! The chart of an adaptive reduction's certificate: the error estimate on the candidate
//! grid, the true error at the check points, the target, the expansion points, and (from
//! `femor tfc`) the true error on the grid it computed.

use femor_cli::plot::{Chart, Series};
use femor_io::certificate::Certificate;

/// The certificate of result `label`; `truth`: (f, true relative error) on another grid.
pub fn certificate_chart(label: &str, c: &Certificate, truth: Option<&[(f64, f64)]>) -> Chart {
    let floor = |e: f64| e.max(1e-17);
    let mut series = vec![Series {
        name: "estimate".into(),
        points: c.candidate_hz.iter().zip(&c.estimate).map(|(&f, &e)| (f, floor(e))).collect(),
        markers: false,
    }];
    if let Some(t) = truth {
        series.push(Series {
            name: "true error".into(),
            points: t.iter().map(|&(f, e)| (f, floor(e))).collect(),
            markers: false,
        });
    }
    series.push(Series {
        name: "check points (true)".into(),
        points: c.check_hz.iter().zip(&c.check_error).map(|(&f, &e)| (f, floor(e))).collect(),
        markers: true,
    });
    series.push(Series {
        name: "target".into(),
        points: vec![(c.band_hz[0], c.target_error), (c.band_hz[1], c.target_error)],
        markers: false,
    });
    series.push(Series {
        name: "expansion points".into(),
        points: c.expansion_hz.iter().map(|&f| (f, c.target_error)).collect(),
        markers: true,
    });
    Chart {
        title: format!("{label}: {} (target {:.0e})", c.status, c.target_error),
        x_label: "f [Hz]".into(),
        y_label: "relative error ‖G − G̃‖_F / ‖G‖_F".into(),
        log_x: false,
        log_y: true,
        series,
    }
}
