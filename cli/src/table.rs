//! Plain-text tables for terminal output.

/// Renders rows under a header with columns padded to their widest cell; the first column is
/// left-aligned, the others right-aligned.
pub fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let cols = header.len();
    let mut w: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (c, cell) in r.iter().enumerate().take(cols) {
            w[c] = w[c].max(cell.chars().count());
        }
    }
    let line =
        |cells: Vec<&str>| -> String {
            cells
                .iter()
                .enumerate()
                .map(|(c, s)| {
                    if c == 0 {
                        format!("{:<width$}", s, width = w[c])
                    } else {
                        format!("{:>width$}", s, width = w[c])
                    }
                })
                .collect::<Vec<_>>()
                .join("  ")
                .trim_end()
                .to_string()
        };
    let mut out = line(header.to_vec());
    out.push('\n');
    out.push_str(&w.iter().map(|&n| "-".repeat(n)).collect::<Vec<_>>().join("  "));
    out.push('\n');
    for r in rows {
        out.push_str(&line(r.iter().map(String::as_str).collect()));
        out.push('\n');
    }
    out
}

/// `1.234` style with a unit, or `-` for NaN.
pub fn fmt_m(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

/// Two series as horizontal bars on a log scale (0.01 m … 100 m), one row per label:
/// `L` bars for the first value, `R` for the second.
pub fn log_bars(rows: &[(String, f64, f64)], legend: (&str, &str)) -> String {
    let (lo, hi, width) = (0.01f64.log10(), 100f64.log10(), 48.0);
    let bar = |v: f64| -> usize {
        if !v.is_finite() || v <= 0.0 {
            return 0;
        }
        (((v.log10() - lo) / (hi - lo)).clamp(0.0, 1.0) * width).round() as usize
    };
    let mut out = format!("median 3D error, log scale: 1 cm … 100 m   ({}, {})\n", legend.0, legend.1);
    for (label, a, b) in rows {
        out.push_str(&format!("{label}  L {:<48} {}\n", "#".repeat(bar(*a)), fmt_m(*a)));
        out.push_str(&format!("{}  R {:<48} {}\n", " ".repeat(label.chars().count()), "=".repeat(bar(*b)), fmt_m(*b)));
    }
    let axis = format!(
        "{}    |{:-<11}|{:-<11}|{:-<11}|{:-<11}|",
        " ".repeat(rows.first().map_or(0, |r| r.0.chars().count())),
        "",
        "",
        "",
        ""
    );
    out.push_str(&axis);
    out.push('\n');
    // tick labels at the decade marks (every 12 columns)
    let mut ticks = vec![' '; 56];
    for (k, t) in ["0.01", "0.1", "1", "10", "100 m"].iter().enumerate() {
        for (c, ch) in t.chars().enumerate() {
            ticks[12 * k + c] = ch;
        }
    }
    let ticks: String = ticks.into_iter().collect();
    out.push_str(&format!("{}    {}\n", " ".repeat(rows.first().map_or(0, |r| r.0.chars().count())), ticks.trim_end()));
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn log_bars_scale() {
        let s = super::log_bars(&[("a".into(), 0.01, 100.0)], ("L", "R"));
        let lines: Vec<&str> = s.lines().collect();
        assert!(!lines[1].contains('#'), "0.01 m is the left edge: {s}");
        assert_eq!(lines[2].matches('=').count(), 48, "100 m is the right edge: {s}");
    }

    #[test]
    fn pads_columns() {
        let t = super::table(&["name", "v"], &[vec!["a".into(), "10".into()], vec!["bbb".into(), "2".into()]]);
        assert_eq!(t, "name   v\n----  --\na     10\nbbb    2\n");
    }
}
