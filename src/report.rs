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

#[cfg(test)]
mod tests {
    #[test]
    fn pads_columns() {
        let t = super::table(&["name", "v"], &[vec!["a".into(), "10".into()], vec!["bbb".into(), "2".into()]]);
        assert_eq!(t, "name   v\n----  --\na     10\nbbb    2\n");
    }
}
