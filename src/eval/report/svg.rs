//! An SVG of success against goal offset, one line per method, and what the report's SVGs
//! share: one colour and marker per series, interval bars with caps, a caption.
use super::rows::{best, Row};
use std::fmt::Write as _;

pub(super) fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Series colours (a colour-blind-safe set first): series i gets colour i % 10.
const COLORS: [&str; 10] = ["#222222", "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f"];

/// Marker shapes: series i gets shape (i + i / 10) % 5, so no two of the first 50 series share
/// both colour and marker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Marker {
    Circle,
    Square,
    Triangle,
    Diamond,
    Down,
}

/// The colour and marker of series `i`.
pub(super) fn style(i: usize) -> (&'static str, Marker) {
    const M: [Marker; 5] = [Marker::Circle, Marker::Square, Marker::Triangle, Marker::Diamond, Marker::Down];
    (COLORS[i % COLORS.len()], M[(i + i / COLORS.len()) % M.len()])
}

/// A marker of radius ~4 at (x, y), filled with `fill`, outlined in `color`, with a tooltip.
pub(super) fn marker(s: &mut String, m: Marker, x: f64, y: f64, color: &str, fill: &str, title: &str) {
    let r = 4.5;
    let shape = match m {
        Marker::Circle => format!(r#"<circle cx="{x:.1}" cy="{y:.1}" r="{r}""#),
        Marker::Square => format!(r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}""#, x - r * 0.85, y - r * 0.85, 1.7 * r, 1.7 * r),
        Marker::Triangle => format!(r#"<polygon points="{x:.1},{:.1} {:.1},{:.1} {:.1},{:.1}""#, y - r, x + r, y + 0.8 * r, x - r, y + 0.8 * r),
        Marker::Diamond => format!(r#"<polygon points="{x:.1},{:.1} {:.1},{y:.1} {x:.1},{:.1} {:.1},{y:.1}""#, y - r * 1.2, x + r, y + r * 1.2, x - r),
        Marker::Down => format!(r#"<polygon points="{x:.1},{:.1} {:.1},{:.1} {:.1},{:.1}""#, y + r, x + r, y - 0.8 * r, x - r, y - 0.8 * r),
    };
    let tip = if title.is_empty() { String::new() } else { format!("<title>{}</title>", xml(title)) };
    let _ = writeln!(s, r#"{shape} fill="{fill}" stroke="{color}" stroke-width="1.5">{tip}</{}>"#, match m {
        Marker::Circle => "circle",
        Marker::Square => "rect",
        _ => "polygon",
    });
}

/// A vertical interval bar from y0 to y1 at x, with caps.
pub(super) fn interval_bar(s: &mut String, x: f64, y0: f64, y1: f64, color: &str, opacity: f64) {
    let _ = writeln!(
        s,
        r#"<path d="M{x:.1},{y0:.1}V{y1:.1}M{:.1},{y0:.1}H{:.1}M{:.1},{y1:.1}H{:.1}" stroke="{color}" stroke-opacity="{opacity}" stroke-width="1.2" fill="none"/>"#,
        x - 3.5,
        x + 3.5,
        x - 3.5,
        x + 3.5
    );
}

/// Caption lines (already wrapped) below a plot, starting at y.
pub(super) fn caption(s: &mut String, x: f64, y: f64, lines: &[&str]) {
    for (i, l) in lines.iter().enumerate() {
        let _ = writeln!(s, r##"<text x="{x}" y="{:.1}" font-size="11" fill="#333">{}</text>"##, y + 14.0 * i as f64, xml(l));
    }
}

/// Success % against offset d per method (the best row per offset, with its 95 % interval
/// as a bar: the report's one rule, the same numbers as its table), our
/// numbers solid and filled, the paper's dashed and hollow: like the paper's PushT figure.
pub fn svg(rows: &[Row], title: &str) -> String {
    let cap = [
        "Each point: the best configuration of a method at that offset (the report's \"Best configuration\" table), filled; the paper's",
        "number for it hollow, dashed. Bars: the 95 % interval (Wilson's on the pooled episodes below 3 seeds, Student's t over seeds from 3).",
    ];
    let (w, h) = (860.0, 420.0 + 14.0 * cap.len() as f64 + 8.0);
    let (left, right, top, bottom) = (60.0, 240.0, 40.0, 50.0 + 14.0 * cap.len() as f64 + 8.0);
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
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">goal offset d (env steps)</text>"#, left + pw / 2.0, top + ph + 36.0);
    caption(&mut s, 10.0, top + ph + 58.0, &cap);
    let _ = writeln!(s, r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">success rate (%)</text>"#, top + ph / 2.0);
    let b = best(rows);
    let mut ranks: Vec<(usize, &str)> = rows.iter().map(|r| (r.rank, r.method.as_str())).collect();
    ranks.sort_unstable();
    ranks.dedup();
    for (li, (rank, name)) in ranks.iter().enumerate() {
        let (c, mk) = style(*rank);
        let pts: Vec<(usize, &Row, Option<f64>)> = ds.iter().filter_map(|d| b.get(&(*rank, *d)).map(|(r, p)| (*d, *r, *p))).collect();
        // Each method a few pixels aside from the next, so that bars at one offset do not overlap.
        let dodge = 6.0 * (li as f64 - (ranks.len() as f64 - 1.0) / 2.0);
        let x = |d: usize| x(d) + dodge;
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
            interval_bar(&mut s, cx, y(r.est.ci.0), y(r.est.ci.1), c, 1.0);
            marker(&mut s, mk, cx, cy, c, c, &format!("{name} d={d}: {} % ({})", r.est.with_ci(), r.config));
            if let Some(p) = p {
                marker(&mut s, mk, cx, y(*p), c, "white", &format!("paper {name} d={d}: {p:.1} %"));
            }
        }
        let ly = top + 14.0 + 20.0 * li as f64;
        let lx = left + pw + 14.0;
        let _ = writeln!(s, r#"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-width="2"/>"#, lx + 24.0);
        marker(&mut s, mk, lx + 12.0, ly, c, c, "");
        let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, lx + 30.0, ly + 4.0, xml(name));
    }
    let ly = top + 14.0 + 20.0 * ranks.len() as f64 + 10.0;
    let lx = left + pw + 14.0;
    let _ = writeln!(s, r##"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="#444" stroke-width="1.5" stroke-dasharray="5 4"/><circle cx="{}" cy="{ly}" r="4" fill="white" stroke="#444"/>"##, lx + 24.0, lx + 12.0);
    let _ = writeln!(s, r#"<text x="{}" y="{}">paper</text>"#, lx + 30.0, ly + 4.0);
    let _ = writeln!(s, "</svg>");
    s
}
