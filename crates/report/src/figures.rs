//! The figures: what each shows, built from a run's data, and drawn on any plotters backend
//! (PNG and SVG from the same code).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::data::RunData;
use crate::ReportError;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// A connected line.
    Line,
    /// Small dots.
    Dots,
}

/// One named series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// Colour.
    pub color: RGBColor,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Mark.
    pub mark: Mark,
}

/// The kinds of figure.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    /// Lines or dots on x-y axes.
    Lines {
        x_label: String,
        y_label: String,
        series: Vec<Series>,
    },
    /// Grouped bars: one group of bars per category.
    Bars {
        y_label: String,
        categories: Vec<String>,
        groups: Vec<(String, Vec<f64>, RGBColor)>,
    },
    /// Box plots: (name, [P5, Q1, median, Q3, P95], colour).
    Boxes {
        y_label: String,
        boxes: Vec<(String, [f64; 5], RGBColor)>,
    },
}

/// A figure with its file id, title and one-line caption.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File stem (`fig_...`).
    pub id: String,
    /// Title drawn on the figure.
    pub title: String,
    /// One-line caption for the page: what it shows, under which protocol.
    pub caption: String,
    /// Content.
    pub kind: Kind,
}

const PALETTE: [RGBColor; 12] = [
    RGBColor(228, 26, 28),
    RGBColor(255, 127, 0),
    RGBColor(55, 126, 184),
    RGBColor(152, 78, 163),
    RGBColor(77, 175, 74),
    RGBColor(0, 128, 128),
    RGBColor(166, 86, 40),
    RGBColor(247, 129, 191),
    RGBColor(100, 100, 100),
    RGBColor(31, 31, 140),
    RGBColor(200, 160, 0),
    RGBColor(120, 200, 220),
];

/// The colour of a method, by its place in the one method order (stable across figures and
/// runs; a method with option suffixes, `uwb-robust+z`, keeps its base's colour).
pub fn method_color(method: &str) -> RGBColor {
    let base = method.split('+').next().unwrap_or(method);
    let i = aoifusion_core::METHOD_NAMES
        .iter()
        .position(|m| *m == base)
        .unwrap_or_else(|| method.bytes().map(usize::from).sum::<usize>() % PALETTE.len());
    PALETTE[i]
}

const TRUTH: RGBColor = RGBColor(0, 0, 0);

use aoifusion_core::stats::percentile;

/// Every figure the run's data allows, and the SPEC figures it does not (with why).
pub fn build(run: &RunData) -> (Vec<Figure>, Vec<(String, String)>) {
    let mut figs = Vec::new();
    let mut skipped = Vec::new();
    error_figures(run, &mut figs);
    uwb_z_figure(run, &mut figs, &mut skipped);
    imu_figures(run, &mut figs, &mut skipped);
    trajectory_figures(run, &mut figs);
    spread_figure(run, &mut figs);
    learned_figures(run, &mut figs, &mut skipped);
    skipped.push((
        "residual CDFs real vs generated (diffusion, WGAN-GP, CRMS-GAN) and their deviations"
            .into(),
        "written by `aoifusion residual-models` into its own folder (fig_residual_cdf, fig_residual_absdev, fidelity.md), not part of a run".into(),
    ));
    skipped.push((
        "ablation table (ATT x AoI)".into(),
        "written by `aoifusion ablation` into its own folder (ablation.md), not part of a run"
            .into(),
    ));
    (figs, skipped)
}

/// The error figures: box plot, CDF, RMSE/MAE and percentile bars (absolute protocol).
fn error_figures(run: &RunData, figs: &mut Vec<Figure>) {
    let methods = run.methods();
    let abs_rows: Vec<_> = run
        .rows
        .iter()
        .filter(|r| r.protocol == "absolute")
        .collect();
    // box plot and CDF of the absolute error per method
    let mut boxes = Vec::new();
    let mut cdf = Vec::new();
    for m in &methods {
        let Some(e) = run.abs_errors.get(m) else {
            continue;
        };
        let mut s = e.clone();
        s.sort_by(f64::total_cmp);
        if s.is_empty() {
            continue;
        }
        boxes.push((
            m.clone(),
            [
                percentile(&s, 5.0),
                percentile(&s, 25.0),
                percentile(&s, 50.0),
                percentile(&s, 75.0),
                percentile(&s, 95.0),
            ],
            method_color(m),
        ));
        let n = s.len() as f64;
        cdf.push(Series {
            name: m.clone(),
            color: method_color(m),
            points: s
                .iter()
                .enumerate()
                .map(|(i, &v)| (v, (i + 1) as f64 / n))
                .collect(),
            mark: Mark::Line,
        });
    }
    if !boxes.is_empty() {
        figs.push(Figure { id: "fig_error_box".into(), title: "Absolute 3D error per method".into(), caption: "Box plot of the absolute 3D error on the test segment (protocol absolute): box Q1-Q3, line median, whiskers P5-P95.".into(), kind: Kind::Boxes { y_label: "absolute 3D error (m)".into(), boxes } });
        figs.push(Figure {
            id: "fig_error_cdf".into(),
            title: "CDF of the absolute 3D error".into(),
            caption:
                "Empirical CDF of the absolute 3D error on the test segment (protocol absolute)."
                    .into(),
            kind: Kind::Lines {
                x_label: "absolute 3D error (m)".into(),
                y_label: "share of steps".into(),
                series: cdf,
            },
        });
    }
    if !abs_rows.is_empty() {
        let cats: Vec<String> = abs_rows.iter().map(|r| r.method.clone()).collect();
        figs.push(Figure {
            id: "fig_rmse_mae".into(),
            title: "RMSE and MAE per method".into(),
            caption: "RMSE and MAE of the 3D error on the test segment (protocol absolute).".into(),
            kind: Kind::Bars {
                y_label: "error (m)".into(),
                categories: cats.clone(),
                groups: vec![
                    (
                        "RMSE".into(),
                        abs_rows.iter().map(|r| r.rmse_m).collect(),
                        RGBColor(55, 126, 184),
                    ),
                    (
                        "MAE".into(),
                        abs_rows.iter().map(|r| r.mae_m).collect(),
                        RGBColor(255, 127, 0),
                    ),
                ],
            },
        });
        figs.push(Figure {
            id: "fig_percentiles".into(),
            title: "P50, P95 and P99 per method".into(),
            caption: "Percentiles of the 3D error on the test segment (protocol absolute).".into(),
            kind: Kind::Bars {
                y_label: "error (m)".into(),
                categories: cats,
                groups: vec![
                    (
                        "P50".into(),
                        abs_rows.iter().map(|r| r.p50_m).collect(),
                        RGBColor(77, 175, 74),
                    ),
                    (
                        "P95".into(),
                        abs_rows.iter().map(|r| r.p95_m).collect(),
                        RGBColor(152, 78, 163),
                    ),
                    (
                        "P99".into(),
                        abs_rows.iter().map(|r| r.p99_m).collect(),
                        RGBColor(228, 26, 28),
                    ),
                ],
            },
        });
    }
}

/// UWB-only against the reference along z over time.
fn uwb_z_figure(run: &RunData, figs: &mut Vec<Figure>, skipped: &mut Vec<(String, String)>) {
    if !run.evaluated() {
        skipped.push((
            "error box plot, CDF, RMSE/MAE and percentile bars, UWB-only vs reference along Z"
                .into(),
            "the recording has no reference (truth.csv), so nothing was scored".into(),
        ));
    }
    // UWB-only vertical error over time
    let uwb_only = run.tracks.iter().find(|(m, _)| m == "uwb-only");
    if let Some((_, tr)) = uwb_only.filter(|_| run.evaluated()) {
        let pts: Vec<(f64, f64)> = (0..tr.t_s.len())
            .filter(|&k| tr.covered[k])
            .filter_map(|k| Some((tr.t_s[k] - tr.t_s[0], tr.pos[k]?[2] - tr.reference[k]?[2])))
            .collect();
        figs.push(Figure { id: "fig_uwb_z_error".into(), title: "UWB-only error along Z".into(), caption: "UWB-only multilateration minus reference along the vertical axis, every fresh fix of the whole run.".into(), kind: Kind::Lines { x_label: "time (s)".into(), y_label: "z error (m)".into(), series: vec![Series { name: "uwb-only".into(), color: method_color("uwb-only"), points: pts, mark: Mark::Dots }] } });
    } else if run.evaluated() {
        skipped.push((
            "UWB-only vs reference along Z".into(),
            "the run has no uwb-only method".into(),
        ));
    }
}

/// For each smoother run from several starts: per step, how far the other starts that fit
/// the measurements about as well end, against its own stated 3D sigma.
fn spread_figure(run: &RunData, figs: &mut Vec<Figure>) {
    let mut series = Vec::new();
    for (m, tr) in run
        .tracks
        .iter()
        .filter(|(_, tr)| tr.spread_m.iter().any(Option::is_some))
    {
        let t0 = tr.t_s.first().copied().unwrap_or(0.0);
        let points = |v: &[Option<f64>]| -> Vec<(f64, f64)> {
            tr.t_s
                .iter()
                .zip(v)
                .filter_map(|(t, d)| Some((t - t0, (*d)?)))
                .collect()
        };
        let color = method_color(m);
        series.push(Series {
            name: format!("{m}: distance to the alternatives"),
            color,
            points: points(&tr.spread_m),
            mark: Mark::Line,
        });
        series.push(Series {
            name: format!("{m}: stated sigma (3D)"),
            color,
            points: points(&tr.sigma_m),
            mark: Mark::Dots,
        });
    }
    if series.is_empty() {
        return;
    }
    figs.push(Figure {
        id: "fig_solution_spread".into(),
        title: "How far the other solutions lie".into(),
        caption: "Per step, the largest distance from the estimate to the other smoothed \
                  starts whose misfit is within 3 of the kept one's (line), against the \
                  estimate's own stated 3D sigma (dots): where the line is far above the dots, \
                  the measurements allow another trajectory there."
            .into(),
        kind: Kind::Lines {
            x_label: "time (s)".into(),
            y_label: "distance (m)".into(),
            series,
        },
    });
}

/// The calibrated accelerometer and gyroscope.
fn imu_figures(run: &RunData, figs: &mut Vec<Figure>, skipped: &mut Vec<(String, String)>) {
    // calibrated IMU
    match &run.imu {
        Some(imu) => {
            let t0 = imu.t_s.first().copied().unwrap_or(0.0);
            let axis = |v: &Vec<[f64; 3]>, i: usize| {
                v.iter()
                    .zip(&imu.t_s)
                    .map(|(a, t)| (t - t0, a[i]))
                    .collect::<Vec<_>>()
            };
            let colors = [
                RGBColor(228, 26, 28),
                RGBColor(77, 175, 74),
                RGBColor(55, 126, 184),
            ];
            let mk = |v: &Vec<[f64; 3]>| {
                (0..3)
                    .map(|i| Series {
                        name: ["x", "y", "z"][i].into(),
                        color: colors[i],
                        points: axis(v, i),
                        mark: Mark::Line,
                    })
                    .collect::<Vec<_>>()
            };
            figs.push(Figure { id: "fig_imu_accel".into(), title: "Calibrated accelerometer".into(), caption: "Calibrated specific force in the body frame per grid step (biases from the rest period removed; z reads +g at rest).".into(), kind: Kind::Lines { x_label: "time (s)".into(), y_label: "specific force (m/s^2)".into(), series: mk(&imu.accel_b) } });
            figs.push(Figure {
                id: "fig_imu_gyro".into(),
                title: "Calibrated gyroscope".into(),
                caption: "Calibrated angular rate in the body frame per grid step.".into(),
                kind: Kind::Lines {
                    x_label: "time (s)".into(),
                    y_label: "angular rate (rad/s)".into(),
                    series: mk(&imu.gyro_b),
                },
            });
        }
        None => skipped.push((
            "calibrated accelerometer and gyroscope".into(),
            "the recording has no IMU".into(),
        )),
    }
}

/// Anchors ranged over time, and the trajectories in plan and height.
fn trajectory_figures(run: &RunData, figs: &mut Vec<Figure>) {
    if let Some((_, tr)) = run.tracks.first() {
        let t0 = tr.t_s.first().copied().unwrap_or(0.0);
        figs.push(Figure {
            id: "fig_anchors_visible".into(),
            title: "Anchors ranged over time".into(),
            caption: "Number of anchors ranged in each grid step over the whole run.".into(),
            kind: Kind::Lines {
                x_label: "time (s)".into(),
                y_label: "anchors ranged".into(),
                series: vec![Series {
                    name: "anchors".into(),
                    color: RGBColor(55, 126, 184),
                    points: tr
                        .t_s
                        .iter()
                        .zip(&tr.anchors)
                        .map(|(t, &a)| (t - t0, a as f64))
                        .collect(),
                    mark: Mark::Line,
                }],
            },
        });
        // trajectories: plan and height
        let reference: Vec<(f64, f64, f64, f64)> = (0..tr.t_s.len())
            .filter_map(|k| tr.reference[k].map(|p| (tr.t_s[k] - t0, p[0], p[1], p[2])))
            .collect();
        let mut plan = vec![Series {
            name: "reference".into(),
            color: TRUTH,
            points: reference.iter().map(|r| (r.1, r.2)).collect(),
            mark: Mark::Line,
        }];
        let mut height = vec![Series {
            name: "reference".into(),
            color: TRUTH,
            points: reference.iter().map(|r| (r.0, r.3)).collect(),
            mark: Mark::Line,
        }];
        for (m, tr) in &run.tracks {
            let pts: Vec<(f64, [f64; 3])> = (0..tr.t_s.len())
                .filter(|&k| tr.covered[k])
                .filter_map(|k| tr.pos[k].map(|p| (tr.t_s[k] - t0, p)))
                .collect();
            let mark = if m.starts_with("uwb") {
                Mark::Dots
            } else {
                Mark::Line
            };
            plan.push(Series {
                name: m.clone(),
                color: method_color(m),
                points: pts.iter().map(|(_, p)| (p[0], p[1])).collect(),
                mark,
            });
            height.push(Series {
                name: m.clone(),
                color: method_color(m),
                points: pts.iter().map(|(t, p)| (*t, p[2])).collect(),
                mark,
            });
        }
        figs.push(Figure { id: "fig_trajectory_plan".into(), title: "Trajectories, plan view".into(), caption: "Reference and every method's estimate (scored steps), x against y over the whole run.".into(), kind: Kind::Lines { x_label: "x (m)".into(), y_label: "y (m)".into(), series: plan } });
        figs.push(Figure {
            id: "fig_trajectory_height".into(),
            title: "Trajectories, height".into(),
            caption: "Reference and every method's height (scored steps) over time.".into(),
            kind: Kind::Lines {
                x_label: "time (s)".into(),
                y_label: "z (m)".into(),
                series: height,
            },
        });
    }
}

/// The learned methods' losses and gate weights.
fn learned_figures(run: &RunData, figs: &mut Vec<Figure>, skipped: &mut Vec<(String, String)>) {
    for (m, log) in &run.training {
        let series = vec![
            Series {
                name: "training".into(),
                color: RGBColor(55, 126, 184),
                points: log.iter().map(|l| (l.0, l.1)).collect(),
                mark: Mark::Line,
            },
            Series {
                name: "validation".into(),
                color: RGBColor(228, 26, 28),
                points: log.iter().map(|l| (l.0, l.2)).collect(),
                mark: Mark::Line,
            },
        ];
        figs.push(Figure {
            id: format!("fig_loss_{m}"),
            title: format!("{m}: training and validation loss"),
            caption: format!(
                "Composite Huber loss of {m} per epoch on the training and validation parts."
            ),
            kind: Kind::Lines {
                x_label: "epoch".into(),
                y_label: "loss".into(),
                series,
            },
        });
    }
    for (m, g) in &run.gates {
        let t0 = g.first().map_or(0.0, |x| x.0);
        let series = vec![
            Series {
                name: "w_IMU".into(),
                color: RGBColor(55, 126, 184),
                points: g.iter().map(|x| (x.0 - t0, x.1)).collect(),
                mark: Mark::Line,
            },
            Series {
                name: "w_UWB".into(),
                color: RGBColor(255, 127, 0),
                points: g.iter().map(|x| (x.0 - t0, 1.0 - x.1)).collect(),
                mark: Mark::Line,
            },
            Series {
                name: "anchors ranged / 4".into(),
                color: RGBColor(100, 100, 100),
                points: g.iter().map(|x| (x.0 - t0, x.2 / 4.0)).collect(),
                mark: Mark::Line,
            },
        ];
        figs.push(Figure { id: format!("fig_gate_time_{m}"), title: format!("{m}: gate weights over the test segment"), caption: format!("IMU and UWB weights of the {m} gate and the anchors ranged (divided by 4) over the test segment."), kind: Kind::Lines { x_label: "time since test start (s)".into(), y_label: "weight".into(), series } });
        let mean = |f: &dyn Fn(f64) -> bool| {
            let v: Vec<f64> = g.iter().filter(|x| f(x.2)).map(|x| x.1).collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        figs.push(Figure {
            id: format!("fig_gate_regime_{m}"),
            title: format!("{m}: mean IMU weight by anchor regime"),
            caption: format!("Mean IMU gate weight of {m} on the test segment for steps with fewer than 3 and with at least 3 anchors ranged."),
            kind: Kind::Bars { y_label: "mean w_IMU".into(), categories: vec!["< 3 anchors".into(), ">= 3 anchors".into()], groups: vec![("w_IMU".into(), vec![mean(&|a| a < 3.0), mean(&|a| a >= 3.0)], RGBColor(55, 126, 184))] },
        });
    }
    if run.gates.is_empty() {
        skipped.push((
            "mean IMU gate weight by anchor regime; gate weights over time".into(),
            "need aoi-fusionnet (not in this run)".into(),
        ));
    }
    if run.training.is_empty() {
        skipped.push((
            "training and validation loss per epoch".into(),
            "need a learned method (not in this run)".into(),
        ));
    }
}

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // an embedded font: no system font library is needed to draw text
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = (hi - lo) * 0.04;
    (lo - pad, hi + pad)
}

/// A chart with one category per unit along x (its label under it) and 0..`ymax` along y.
type CategoryChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The axes of the bar and box figures: the title, `labels` under x = 0, 1, ..., and y from 0
/// to `ymax` labelled `y_label`.
fn category_chart<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    title: &str,
    labels: Vec<String>,
    ymax: f64,
    y_label: &str,
) -> Result<CategoryChart<'a, DB>, String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let n = labels.len().max(1);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..ymax)
        .map_err(e)?;
    let fmt = move |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 0.01 && i >= 0.0 && (i as usize) < labels.len() {
            labels[i as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n * 4 + 1)
        .x_label_formatter(&fmt)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(e)?;
    Ok(chart)
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figure) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    match &f.kind {
        Kind::Lines {
            x_label,
            y_label,
            series,
        } => {
            let (x0, x1) = span(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
            let (y0, y1) = span(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
            let mut chart = ChartBuilder::on(root)
                .caption(&f.title, ("sans-serif", 22))
                .margin(14)
                .x_label_area_size(48)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc(x_label.as_str())
                .y_desc(y_label.as_str())
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 16))
                .draw()
                .map_err(e)?;
            for s in series {
                let c = s.color;
                let anno = match s.mark {
                    Mark::Line => chart
                        .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
                        .map_err(e)?,
                    Mark::Dots => chart
                        .draw_series(s.points.iter().map(|&p| Circle::new(p, 2, c.filled())))
                        .map_err(e)?,
                };
                anno.label(s.name.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
            }
            if series.len() > 1 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 14))
                    .position(SeriesLabelPosition::UpperLeft)
                    .draw()
                    .map_err(e)?;
            }
        }
        Kind::Bars {
            y_label,
            categories,
            groups,
        } => {
            let ymax = groups
                .iter()
                .flat_map(|g| g.1.iter().copied())
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max)
                .max(1e-3)
                * 1.15;
            let mut chart = category_chart(root, &f.title, categories.clone(), ymax, y_label)?;
            let w = 0.8 / groups.len().max(1) as f64;
            for (j, (name, values, color)) in groups.iter().enumerate() {
                let c = *color;
                let rects = values
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(move |(i, &v)| {
                        let x = i as f64 - 0.4 + j as f64 * w;
                        Rectangle::new([(x, 0.0), (x + w * 0.92, v)], c.filled())
                    });
                chart
                    .draw_series(rects)
                    .map_err(e)?
                    .label(name.as_str())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled())
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(e)?;
        }
        Kind::Boxes { y_label, boxes } => {
            let ymax = boxes
                .iter()
                .map(|b| b.1[4])
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max)
                .max(1e-3)
                * 1.1;
            let names: Vec<String> = boxes.iter().map(|b| b.0.clone()).collect();
            let mut chart = category_chart(root, &f.title, names, ymax, y_label)?;
            for (i, (_, q, color)) in boxes.iter().enumerate() {
                let x = i as f64;
                let c = *color;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x - 0.3, q[1]), (x + 0.3, q[3])],
                        c.mix(0.35).filled(),
                    )))
                    .map_err(e)?;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x - 0.3, q[1]), (x + 0.3, q[3])],
                        c.stroke_width(2),
                    )))
                    .map_err(e)?;
                let lines = vec![
                    vec![(x - 0.3, q[2]), (x + 0.3, q[2])],
                    vec![(x, q[0]), (x, q[1])],
                    vec![(x, q[3]), (x, q[4])],
                    vec![(x - 0.12, q[0]), (x + 0.12, q[0])],
                    vec![(x - 0.12, q[4]), (x + 0.12, q[4])],
                ];
                chart
                    .draw_series(
                        lines
                            .into_iter()
                            .map(|l| PathElement::new(l, c.stroke_width(2))),
                    )
                    .map_err(e)?;
            }
        }
    }
    root.present().map_err(e)
}

/// A rendered figure: its PNG and SVG files, and the SVG text (for inlining in the page).
pub struct Rendered {
    /// PNG file.
    pub png: PathBuf,
    /// SVG file.
    pub svg: PathBuf,
    /// The SVG document.
    pub svg_text: String,
}

/// Writes `dir/ID.png` and `dir/ID.svg`.
pub fn render(f: &Figure, dir: &Path) -> Result<Rendered, ReportError> {
    register_font();
    let size = (960, 560);
    let png = dir.join(format!("{}.png", f.id));
    let svg = dir.join(format!("{}.svg", f.id));
    let out = |p: &Path, m: String| ReportError::Output {
        path: p.to_path_buf(),
        message: m,
    };
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw(&root, f).map_err(|m| out(&png, m))?;
    }
    let mut svg_text = String::new();
    {
        let root = SVGBackend::with_string(&mut svg_text, size).into_drawing_area();
        draw(&root, f).map_err(|m| out(&svg, m))?;
    }
    std::fs::write(&svg, &svg_text).map_err(|e| out(&svg, e.to_string()))?;
    Ok(Rendered { png, svg, svg_text })
}
