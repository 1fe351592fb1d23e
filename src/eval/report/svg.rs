//! An SVG of success against goal offset, one line per method.
use super::rows::{best, Row};
use std::fmt::Write as _;

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

const COLORS: [&str; 7] = ["#222222", "#1f77b4", "#d62728", "#7fb3e0", "#2ca02c", "#9467bd", "#ff7f0e"];

/// Success % against offset d per method (the best row per offset, with its 95 % interval
/// as a bar: the report's one rule, the same numbers as its table), our
/// numbers solid and filled, the paper's dashed and hollow: like the paper's PushT figure.
pub fn svg(rows: &[Row], title: &str) -> String {
    let (w, h) = (720.0, 420.0);
    let (left, right, top, bottom) = (60.0, 200.0, 40.0, 50.0);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let mut ds: Vec<usize> = rows.iter().map(|r| r.d).collect();
    ds.sort_unstable();
    ds.dedup();
    let (dmin, dmax) = (*ds.first().unwrap_or(&0) as f64, *ds.last().unwrap_or(&1) as f64);
    let span = if dmax > dmin { dmax - dmin } else { 1.0 };
    let x = |d: usize| if ds.len() < 2 { left + pw / 2.0 } else { left + 0.08 * pw + 0.84 * pw * (d as f64 - dmin) / span };
    let y = |v: f64| top + ph * (1.0 - v.clamp(0.0, 100.0) / 100.0);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="22" text-anchor="middle" font-size="14">{}</text>"#, left + pw / 2.0, xml(title));
    for k in 0..=5 {
        let v = 20.0 * k as f64;
        let _ = writeln!(s, r##"<line x1="{left}" x2="{}" y1="{1:.1}" y2="{1:.1}" stroke="#e5e5e5"/>"##, left + pw, y(v));
        let _ = writeln!(s, r#"<text x="{}" y="{:.1}" text-anchor="end">{v:.0}</text>"#, left - 6.0, y(v) + 4.0);
    }
    for &d in &ds {
        let _ = writeln!(s, r#"<text x="{:.1}" y="{}" text-anchor="middle">{d}</text>"#, x(d), top + ph + 18.0);
    }
    let _ = writeln!(s, r##"<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">goal offset d (env steps)</text>"#, left + pw / 2.0, h - 10.0);
    let _ = writeln!(s, r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">success rate (%)</text>"#, top + ph / 2.0);
    let b = best(rows);
    let mut ranks: Vec<(usize, &str)> = rows.iter().map(|r| (r.rank, r.method.as_str())).collect();
    ranks.sort_unstable();
    ranks.dedup();
    for (li, (rank, name)) in ranks.iter().enumerate() {
        let c = COLORS[rank % COLORS.len()];
        let pts: Vec<(usize, &Row, Option<f64>)> = ds.iter().filter_map(|d| b.get(&(*rank, *d)).map(|(r, p)| (*d, *r, *p))).collect();
        let ours: Vec<String> = pts.iter().map(|(d, r, _)| format!("{:.1},{:.1}", x(*d), y(r.est.mean))).collect();
        if ours.len() > 1 {
            let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="2"/>"#, ours.join(" "));
        }
        let paper: Vec<String> = pts.iter().filter_map(|(d, _, p)| p.map(|p| format!("{:.1},{:.1}", x(*d), y(p)))).collect();
        if paper.len() > 1 {
            let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="1.5" stroke-dasharray="5 4"/>"#, paper.join(" "));
        }
        for (d, r, p) in &pts {
            let (cx, cy) = (x(*d), y(r.est.mean));
            let (lo, hi) = (y(r.est.ci.0), y(r.est.ci.1));
            let _ = writeln!(s, r#"<line x1="{cx:.1}" x2="{cx:.1}" y1="{lo:.1}" y2="{hi:.1}" stroke="{c}"/><line x1="{:.1}" x2="{:.1}" y1="{lo:.1}" y2="{lo:.1}" stroke="{c}"/><line x1="{:.1}" x2="{:.1}" y1="{hi:.1}" y2="{hi:.1}" stroke="{c}"/>"#, cx - 4.0, cx + 4.0, cx - 4.0, cx + 4.0);
            let _ = writeln!(s, r#"<circle cx="{cx:.1}" cy="{cy:.1}" r="4" fill="{c}"><title>{} d={d}: {} % ({})</title></circle>"#, xml(name), r.est.with_ci(), xml(&r.config));
            if let Some(p) = p {
                let _ = writeln!(s, r#"<circle cx="{cx:.1}" cy="{:.1}" r="4" fill="white" stroke="{c}" stroke-width="1.5"><title>paper {} d={d}: {p:.1} %</title></circle>"#, y(*p), xml(name));
            }
        }
        let ly = top + 14.0 + 20.0 * li as f64;
        let lx = left + pw + 14.0;
        let _ = writeln!(s, r#"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-width="2"/><circle cx="{}" cy="{ly}" r="4" fill="{c}"/>"#, lx + 24.0, lx + 12.0);
        let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, lx + 30.0, ly + 4.0, xml(name));
    }
    let ly = top + 14.0 + 20.0 * ranks.len() as f64 + 10.0;
    let lx = left + pw + 14.0;
    let _ = writeln!(s, r##"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="#444" stroke-width="1.5" stroke-dasharray="5 4"/><circle cx="{}" cy="{ly}" r="4" fill="white" stroke="#444"/>"##, lx + 24.0, lx + 12.0);
    let _ = writeln!(s, r#"<text x="{}" y="{}">paper</text>"#, lx + 30.0, ly + 4.0);
    let _ = writeln!(s, "</svg>");
    s
}
