//! The self-contained HTML page: provenance, tables, hyperparameters, figures (inline SVG,
//! with the PNG beside it), and the SPEC figures that this run cannot show.

use std::fmt::Write;

use aoifusion_core::MethodInfo;

use crate::data::RunData;
use crate::figures::Figure;

/// HTML-escapes text.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn table(run: &RunData, protocol: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "<table class=\"metrics\" data-protocol=\"{}\">\n<tr><th>Method</th><th>RMSE</th><th>MAE</th><th>P50</th><th>P95</th><th>P99</th><th>RMSE x</th><th>RMSE y</th><th>RMSE z</th><th>coverage</th></tr>", escape(protocol));
    for r in run.rows.iter().filter(|r| r.protocol == protocol) {
        let _ = write!(
            s,
            "<tr data-method=\"{}\" data-protocol=\"{}\"><td>{}</td>",
            escape(&r.method),
            escape(protocol),
            escape(&r.method)
        );
        for v in [
            r.rmse_m, r.mae_m, r.p50_m, r.p95_m, r.p99_m, r.rmse_x_m, r.rmse_y_m, r.rmse_z_m,
            r.coverage,
        ] {
            let _ = write!(s, "<td>{v:.3}</td>");
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</table>\n");
    s
}

fn protocol_note(p: &str) -> &'static str {
    match p {
        "absolute" => "absolute trajectory error on the test segment (last 15 % of the run)",
        "window-relative" => {
            "the paper's protocol: each window of the test segment re-anchored at its true start"
        }
        "hanyang" => "the Hanyang dataset authors' segment rule and scoring",
        "hanyang-lag" => {
            "the authors' scoring with estimate times shifted by -0.18 s (labelled variant)"
        }
        "absolute-run" => "absolute error over the whole run",
        _ => "",
    }
}

/// A method's report as rows of (item, HTML value): units in the item, numbers rounded, long
/// lists folded.
fn info_rows(info: &MethodInfo) -> Vec<(String, String)> {
    let mut rows = Vec::new();
    let v3 = |v: [f64; 3], d: usize| format!("{:.d$}, {:.d$}, {:.d$}", v[0], v[1], v[2]);
    if let Some(r) = &info.ranges {
        rows.push(("ranges used".into(), r.ranges_used.to_string()));
        rows.push((
            "of those down-weighted (Huber)".into(),
            r.ranges_downweighted_huber.to_string(),
        ));
        rows.push((
            "ranges rejected by the gate".into(),
            r.ranges_rejected_gate.to_string(),
        ));
    }
    for b in &info.range_biases {
        rows.push((
            format!("range bias {} (m)", b.label),
            format!("{:.3} ± {:.3}", b.value_m, b.sigma_m),
        ));
    }
    if let Some(q) = &info.q_accel {
        let how = if q.fixed {
            "given"
        } else {
            "maximum likelihood of the range innovations"
        };
        rows.push((
            "process noise q_accel (m²/s³)".into(),
            format!("{} ({how})", q.value_m2_per_s3),
        ));
        if !q.candidates.is_empty() {
            let list: Vec<String> = q
                .candidates
                .iter()
                .map(|(c, nll)| format!("{c}: {nll:.1}"))
                .collect();
            rows.push((
                "candidates: negative log-likelihood".into(),
                format!(
                    "<details><summary>{} candidates</summary>{}</details>",
                    q.candidates.len(),
                    escape(&list.join(", "))
                ),
            ));
        }
    }
    if let Some(b) = info.final_accel_bias_b_mps2 {
        rows.push(("accelerometer bias, body (m/s²)".into(), v3(b, 4)));
    }
    if let Some(b) = info.final_gyro_bias_b_radps {
        rows.push(("gyro bias, body (rad/s)".into(), v3(b, 5)));
    }
    if let Some(s) = &info.solution_spread {
        rows.push((
            "other smoothed starts fitting about as well".into(),
            format!(
                "{} of {} (misfit within {})",
                s.runs_within_margin,
                s.runs - 1,
                s.misfit_margin
            ),
        ));
        rows.push((
            "their distance from the estimate, RMS / largest (m)".into(),
            format!(
                "{:.2} / {:.2} against a stated {:.2}{}",
                s.rms_distance_m,
                s.max_distance_m,
                s.stated_sigma_m,
                if s.undetermined() {
                    ": <strong>undetermined</strong>"
                } else {
                    ""
                }
            ),
        ));
    }
    if let Some(t) = &info.training {
        rows.push((
            "epochs run, best epoch".into(),
            format!("{}, {}", t.epochs_run, t.best_epoch),
        ));
        rows.push((
            "best validation endpoint error (m)".into(),
            format!("{:.3}", t.best_val_endpoint_m),
        ));
        rows.push((
            "training wall time (s)".into(),
            format!("{:.1}", t.training_wall_s),
        ));
        rows.push((
            "extra training rides, validation steps from extra rides".into(),
            format!(
                "{}, {}",
                t.extra_training_rides, t.extra_ride_validation_steps
            ),
        ));
        rows.push(("increment scale per axis (m)".into(), v3(t.step_scale_m, 3)));
        rows.push(("gate prior q".into(), format!("{:.3}", t.q_prior)));
        rows.push((
            "model".into(),
            format!(
                "<details><summary>configuration</summary><code>{}</code></details>",
                escape(&t.model)
            ),
        ));
    }
    if let Some(a) = &info.augment {
        rows.push((
            "augmentation".into(),
            format!(
                "{} (alpha_gan {}, share {})",
                escape(&a.generator),
                a.alpha_gan,
                a.share
            ),
        ));
        rows.push((
            "window probability".into(),
            format!(
                "{} to {} over {} epochs",
                a.window_probability.0, a.window_probability.1, a.window_probability.2
            ),
        ));
        rows.push((
            "generator: iterations, fit (s), draw (s)".into(),
            format!(
                "{}, {:.1}, {:.1}",
                a.generator_iterations, a.generator_fit_s, a.fake_residuals_draw_s
            ),
        ));
    }
    rows
}

/// The page; `svgs` holds each figure's SVG document, in the order of `figs`.
pub fn page(
    run: &RunData,
    figs: &[Figure],
    svgs: &[String],
    skipped: &[(String, String)],
) -> String {
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>aoifusion report</title>\n<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right;vertical-align:top}table.about td,table.info td,table.info th{text-align:left;overflow-wrap:anywhere}details{max-width:40em}td:first-child,th:first-child{text-align:left}figure{margin:2em 0}figcaption{font-size:0.95em;color:#444}pre{background:#f5f5f5;padding:1em;overflow-x:auto;font-size:0.85em}svg{max-width:100%;height:auto}</style></head><body>\n");
    h.push_str("<h1>aoifusion report</h1>\n");
    let prov = &run.provenance;
    let get = |k: &str| match prov.get(k) {
        None | Some(serde_json::Value::Null) => "-".to_string(),
        Some(v) => v.as_str().map_or(v.to_string(), str::to_string),
    };
    let num = |k: &str| prov.get(k).and_then(|v| v.as_f64());
    let list = |k: &str| {
        prov.get(k)
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .map(|x| x.as_str().map_or(x.to_string(), str::to_string))
                    .collect::<Vec<_>>()
            })
            .unwrap_or_default()
    };
    let grid = format!(
        "{} Hz, {} steps, split {} (train / validation / test)",
        num("grid_hz").map_or("-".into(), |v| format!("{v:.1}")),
        get("grid_steps"),
        list("split_steps").join(" / ")
    );
    let below =
        num("share_steps_below_4_anchors").map_or("-".into(), |v| format!("{:.1} %", 100.0 * v));
    let wall = num("wall_time_s").map_or("-".into(), |v| format!("{v:.1} s"));
    let _ = writeln!(h, "<h2>What produced this run</h2>\n<table class=\"about\"><tr><th>command</th><td>{}</td></tr><tr><th>version</th><td>{}</td></tr><tr><th>source</th><td>{}</td></tr><tr><th>seed</th><td>{}</td></tr><tr><th>methods</th><td>{}</td></tr><tr><th>grid</th><td>{}</td></tr><tr><th>steps with fewer than 4 anchors</th><td>{}</td></tr><tr><th>wall time</th><td>{}</td></tr></table>",
        escape(&get("command")), escape(&get("version")), escape(&get("source")), escape(&get("seed")), escape(&list("methods").join(", ")), escape(&grid), escape(&below), escape(&wall));
    if let Some(skipped) = prov
        .get("skipped_methods")
        .and_then(|v| v.as_object())
        .filter(|o| !o.is_empty())
    {
        h.push_str("<h3>Methods that could not run</h3><ul>\n");
        for (m, why) in skipped {
            let _ = writeln!(
                h,
                "<li><code>{}</code>: {}</li>",
                escape(m),
                escape(why.as_str().unwrap_or(""))
            );
        }
        h.push_str("</ul>\n");
    }
    h.push_str("<h2>Localization error statistics (m)</h2>\n");
    if !run.evaluated() {
        h.push_str("<p>None: the recording has no reference trajectory (<code>truth.csv</code>), so nothing was scored. The trajectories, the anchors ranged and the IMU are shown below.</p>\n");
    }
    let mut protocols: Vec<String> = Vec::new();
    for r in &run.rows {
        if !protocols.contains(&r.protocol) {
            protocols.push(r.protocol.clone());
        }
    }
    for p in &protocols {
        let _ = writeln!(
            h,
            "<h3>Protocol <code>{}</code></h3><p>{}</p>",
            escape(p),
            protocol_note(p)
        );
        h.push_str(&table(run, p));
    }
    h.push_str("<h2>Settings</h2>\n<p>The run configuration (<code>aoifusion run --config FILE</code> reads this text).</p>\n");
    let cfg = prov
        .get("config")
        .map(|c| {
            c.as_str()
                .map(str::to_string)
                .unwrap_or_else(|| serde_json::to_string_pretty(c).unwrap_or_default())
        })
        .unwrap_or_else(|| "(not recorded)".into());
    let _ = writeln!(h, "<pre>{}</pre>", escape(&cfg));
    let infos: std::collections::BTreeMap<String, MethodInfo> = prov
        .get("method_info")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default();
    if !infos.is_empty() {
        h.push_str("<h3>What the methods report</h3><table class=\"info\"><tr><th>method</th><th>item</th><th>value</th></tr>\n");
        for (m, info) in &infos {
            for (item, value) in info_rows(info) {
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{}</td></tr>",
                    escape(m),
                    escape(&item),
                    value
                );
            }
        }
        h.push_str("</table>\n");
    }
    h.push_str("<h2>Figures</h2>\n");
    for (f, svg) in figs.iter().zip(svgs) {
        let svg = svg.trim_start_matches(|c| c != '<');
        let _ = writeln!(h, "<figure id=\"{id}\">\n{svg}\n<figcaption>{cap} <a href=\"{id}.png\">PNG</a> · <a href=\"{id}.svg\">SVG</a></figcaption></figure>", id = f.id, cap = escape(&f.caption));
    }
    if !skipped.is_empty() {
        h.push_str("<h2>Not in this run</h2><ul>\n");
        for (what, why) in skipped {
            let _ = writeln!(h, "<li>{}: {}</li>", escape(what), escape(why));
        }
        h.push_str("</ul>\n");
    }
    h.push_str("</body></html>\n");
    h
}
