//! Figures of the residual generators' fidelity: CDFs of real and generated residuals, and
//! the absolute deviation of their mean, median, P95 and P99 from the real values.

use plotters::prelude::RGBColor;

use crate::figures::{Figure, Kind, Mark, Series};

/// Colour of the real residuals and of each generator (by name).
pub fn generator_color(name: &str) -> RGBColor {
    match name {
        "real" => RGBColor(20, 20, 20),
        "diffusion" => RGBColor(0, 128, 128),
        "wgan-gp" => RGBColor(228, 26, 28),
        "crms-gan" => RGBColor(55, 126, 184),
        _ => RGBColor(120, 120, 120),
    }
}

/// The CDF figure: `curves` are (name, points of the empirical CDF), the real one first.
pub fn cdf_figure(source: &str, curves: Vec<(String, Vec<(f64, f64)>)>) -> Figure {
    Figure {
        id: "fig_residual_cdf".into(),
        title: format!("Range residual CDF, real vs generated ({source})"),
        caption: format!("Empirical CDF of held-out real range residuals (d - r_geom) and of each generator's samples conditioned on the same contexts ({source})."),
        kind: Kind::Lines {
            x_label: "residual (m)".into(),
            y_label: "CDF".into(),
            series: curves
                .into_iter()
                .map(|(name, points)| Series {
                    color: generator_color(&name),
                    name,
                    points,
                    mark: Mark::Line,
                })
                .collect(),
        },
    }
}

/// The deviation figure: (generator, |fake - real| of mean, median, P95, P99).
pub fn deviation_figure(source: &str, devs: Vec<(String, [f64; 4])>) -> Figure {
    Figure {
        id: "fig_residual_absdev".into(),
        title: format!("Deviation of residual statistics from real ({source})"),
        caption: format!("Absolute deviation of the generated residuals' mean, median, P95 and P99 from the held-out real values; smaller is closer ({source})."),
        kind: Kind::Bars {
            y_label: "absolute deviation (m)".into(),
            categories: ["mean", "median", "P95", "P99"].map(String::from).to_vec(),
            groups: devs
                .into_iter()
                .map(|(name, d)| {
                    let c = generator_color(&name);
                    (name, d.to_vec(), c)
                })
                .collect(),
        },
    }
}
