//! The self-contained HTML page: provenance, tables, hyperparameters, figures (inline SVG,
//! with the PNG beside it), and the SPEC figures that this run cannot show.

use std::fmt::Write;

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

/// The page; `svgs` holds each figure's SVG document, in the order of `figs`.
pub fn page(
    run: &RunData,
    figs: &[Figure],
    svgs: &[String],
    skipped: &[(String, String)],
) -> String {
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>aoifusion report</title>\n<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}td:first-child,th:first-child{text-align:left}figure{margin:2em 0}figcaption{font-size:0.95em;color:#444}pre{background:#f5f5f5;padding:1em;overflow-x:auto;font-size:0.85em}svg{max-width:100%;height:auto}</style></head><body>\n");
    h.push_str("<h1>aoifusion report</h1>\n");
    let prov = &run.provenance;
    let get = |k: &str| {
        prov.get(k)
            .map(|v| {
                if let Some(s) = v.as_str() {
                    s.to_string()
                } else {
                    v.to_string()
                }
            })
            .unwrap_or_else(|| "-".into())
    };
    let _ = writeln!(h, "<h2>What produced this run</h2>\n<table><tr><th>command</th><td>{}</td></tr><tr><th>version</th><td>{}</td></tr><tr><th>source</th><td>{}</td></tr><tr><th>seed</th><td>{}</td></tr><tr><th>methods</th><td>{}</td></tr><tr><th>grid</th><td>{} Hz, {} steps, split {} (train/val/test)</td></tr><tr><th>steps with fewer than 4 anchors</th><td>{}</td></tr><tr><th>wall time</th><td>{} s</td></tr></table>",
        escape(&get("command")), escape(&get("version")), escape(&get("source")), escape(&get("seed")), escape(&get("methods")), escape(&get("grid_hz")), escape(&get("grid_steps")), escape(&get("split_steps")), escape(&get("share_steps_below_4_anchors")), escape(&get("wall_time_s")));
    h.push_str("<h2>Localization error statistics (m)</h2>\n");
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
    h.push_str("<h2>Hyperparameters and settings</h2>\n");
    let cfg = prov
        .get("config")
        .map(|c| {
            c.as_str()
                .map(str::to_string)
                .unwrap_or_else(|| serde_json::to_string_pretty(c).unwrap_or_default())
        })
        .unwrap_or_else(|| "(not recorded)".into());
    let _ = writeln!(h, "<pre>{}</pre>", escape(&cfg));
    if let Some(info) = prov
        .get("method_info")
        .and_then(|v| v.as_object())
        .filter(|o| !o.is_empty())
    {
        h.push_str("<h3>What the methods report</h3><table><tr><th>method</th><th>item</th><th>value</th></tr>\n");
        for (m, items) in info {
            for (k, v) in items.as_object().into_iter().flatten() {
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{}</td></tr>",
                    escape(m),
                    escape(k),
                    escape(v.as_str().unwrap_or(&v.to_string()))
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
