//! Pictures of results: the map of the estimates against the truth, as SVG text (the caller
//! writes it where it wants). A top view (x–y) with every node's error drawn from its true
//! position to its estimate, coloured by how it ranks (within the median, up to p90, the worst
//! tenth), anchors as triangles and nodes left unlocalized as crosses; below it a side view
//! (x–z) when the scene has height (floors, buildings), where a node on the wrong floor shows.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use swarmloc::analysis::eval::{EvalSummary, NodeError};
use swarmloc::io::write_atomic;
use swarmloc::model::format::TruthRecord;
use swarmloc::model::geometry::Vec3;

/// Nodes drawn at most; a larger network draws every k-th (the caption says so).
pub const MAX_DRAWN: usize = 20_000;

/// Width of the picture (px).
const WIDTH: u32 = 1000;

const WITHIN_MEDIAN: RGBColor = RGBColor(42, 157, 58);
const UP_TO_P90: RGBColor = RGBColor(240, 140, 0);
const WORST: RGBColor = RGBColor(214, 40, 40);
const UNLOCALIZED: RGBColor = RGBColor(123, 44, 191);
const TRUTH: RGBColor = RGBColor(150, 150, 150);

/// A map that could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("drawing the map: there is no truth to draw it against")]
    NoTruth,
    #[error("drawing the map: {0}")]
    Draw(String),
}

/// The error map of `errors` (from [`swarmloc::analysis::eval::evaluate`] of `truth`) as an SVG document;
/// `title` heads it, followed by the summary's median, p90 and max.
pub fn error_map(
    title: &str,
    truth: &[TruthRecord],
    errors: &[NodeError],
    summary: &EvalSummary,
) -> Result<String, PlotError> {
    if truth.is_empty() {
        return Err(PlotError::NoTruth);
    }
    let t = |r: &TruthRecord| Vec3::new(r.x, r.y, r.z);
    let (mut lo, mut hi) = (t(&truth[0]), t(&truth[0]));
    for r in truth {
        lo = lo.inf(&t(r));
        hi = hi.sup(&t(r));
    }
    // the truth's extent and the estimates not grossly off it, padded: an estimate beyond is
    // drawn on the border
    let span = (hi - lo).xy().norm().max(1.0);
    for e in errors.iter().filter(|e| e.error_3d_m < 0.25 * span) {
        lo = lo.inf(&e.estimate);
        hi = hi.sup(&e.estimate);
    }
    let pad = Vec3::new(0.05 * span, 0.05 * span, 0.05 * (hi.z - lo.z) + 0.5);
    let (lo, hi) = (lo - pad, hi + pad);
    let every = truth.len().div_ceil(MAX_DRAWN).max(1);
    // the smallest errors first, so the worst are drawn last, on top
    let mut drawn: Vec<&NodeError> = errors.iter().step_by(every).collect();
    drawn.sort_by(|a, b| a.error_3d_m.total_cmp(&b.error_3d_m));
    let scored: HashSet<&str> = errors.iter().map(|e| e.id.as_str()).collect();
    let missing = truth.iter().filter(|r| !r.anchor && !scored.contains(r.id.as_str()));
    let unlocalized: Vec<Vec3> = missing.step_by(every).map(t).collect();
    let anchors: Vec<Vec3> = truth.iter().filter(|r| r.anchor).map(t).collect();
    let off_map = errors
        .iter()
        .filter(|e| e.estimate.x < lo.x || e.estimate.x > hi.x || e.estimate.y < lo.y || e.estimate.y > hi.y)
        .count();

    // the plot areas keep the scene's proportions (clamped to a readable height)
    let (dx, dy, dz) = (hi.x - lo.x, hi.y - lo.y, hi.z - lo.z);
    let plot_w = f64::from(WIDTH - 90);
    let top_h = (plot_w * dy / dx).clamp(300.0, 900.0) as u32 + 90;
    // height worth a view of its own: more than a metre (floors, buildings, terrain)
    let side = dz - 2.0 * pad.z > 1.0;
    let side_h = if side { (plot_w * dz / dx).clamp(120.0, 300.0) as u32 + 70 } else { 0 };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, top_h + side_h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| PlotError::Draw(e.to_string()))?;
        let (top, bottom) = root.split_vertically(top_h);
        let mut caption = format!(
            "{title}: {} nodes, median {:.2} m, p90 {:.2} m, max {:.2} m",
            summary.nodes, summary.median_3d_m, summary.p90_3d_m, summary.max_3d_m
        );
        if summary.missing > 0 {
            caption.push_str(&format!(", {} not localized", summary.missing));
        }
        if every > 1 {
            caption.push_str(&format!(" (1 node in {every} drawn)"));
        }
        if off_map > 0 {
            caption.push_str(&format!(", {off_map} off the map (on its border)"));
        }
        let view = View { summary, drawn: &drawn, anchors: &anchors, unlocalized: &unlocalized };
        view.draw(&top, &caption, "y (m)", (lo.x..hi.x, lo.y..hi.y), |p| (p.x, p.y), true)?;
        if side {
            view.draw(&bottom, "side view", "z (m)", (lo.x..hi.x, lo.z..hi.z), |p| (p.x, p.z), false)?;
        }
        root.present().map_err(|e| PlotError::Draw(e.to_string()))?;
    }
    Ok(svg)
}

/// What one panel draws.
struct View<'a> {
    summary: &'a EvalSummary,
    /// by error, smallest first
    drawn: &'a [&'a NodeError],
    anchors: &'a [Vec3],
    unlocalized: &'a [Vec3],
}

impl View<'_> {
    /// One panel over x and the coordinate `project` pairs with it (`y_desc`).
    fn draw(
        &self,
        area: &DrawingArea<SVGBackend<'_>, Shift>,
        caption: &str,
        y_desc: &str,
        (xr, yr): (std::ops::Range<f64>, std::ops::Range<f64>),
        project: impl Fn(&Vec3) -> (f64, f64),
        legend: bool,
    ) -> Result<(), PlotError> {
        let err = |e: DrawingAreaErrorKind<std::io::Error>| PlotError::Draw(e.to_string());
        let (x0, x1, y0, y1) = (xr.start, xr.end, yr.start, yr.end);
        // an estimate beyond the panel is drawn on its border
        let clip = |p: &Vec3| {
            let (x, y) = project(p);
            (x.clamp(x0, x1), y.clamp(y0, y1))
        };
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(xr, yr)
            .map_err(err)?;
        chart.configure_mesh().x_desc("x (m)").y_desc(y_desc).light_line_style(WHITE).draw().map_err(err)?;
        let (median, p90) = (self.summary.median_3d_m, self.summary.p90_3d_m);
        let class = |e: f64| {
            if e <= median {
                WITHIN_MEDIAN
            } else if e <= p90 {
                UP_TO_P90
            } else {
                WORST
            }
        };
        // the truth first, the errors over it
        let by_error = self.drawn;
        let series = chart
            .draw_series(by_error.iter().map(|e| Circle::new(clip(&e.truth), 2, TRUTH.stroke_width(1))))
            .map_err(err)?;
        if legend {
            series
                .label("true position, a line to its estimate")
                .legend(|(x, y)| Circle::new((x, y), 3, TRUTH.stroke_width(1)));
        }
        chart
            .draw_series(by_error.iter().map(|e| {
                PathElement::new(vec![clip(&e.truth), clip(&e.estimate)], class(e.error_3d_m).stroke_width(1))
            }))
            .map_err(err)?;
        let classes = [
            (WITHIN_MEDIAN, format!("error ≤ median ({median:.2} m)")),
            (UP_TO_P90, format!("≤ p90 ({p90:.2} m)")),
            (WORST, "> p90 (the worst tenth)".to_string()),
        ];
        for (colour, label) in classes {
            let series = chart
                .draw_series(
                    by_error
                        .iter()
                        .filter(|e| class(e.error_3d_m) == colour)
                        .map(|e| Circle::new(clip(&e.estimate), 2, colour.filled())),
                )
                .map_err(err)?;
            if legend {
                series.label(label).legend(move |(x, y)| Circle::new((x, y), 3, colour.filled()));
            }
        }
        let series = chart
            .draw_series(self.anchors.iter().map(|a| TriangleMarker::new(clip(a), 6, BLACK.filled())))
            .map_err(err)?;
        if legend && !self.anchors.is_empty() {
            series.label("anchor").legend(|(x, y)| TriangleMarker::new((x, y), 5, BLACK.filled()));
        }
        let series = chart
            .draw_series(self.unlocalized.iter().map(|u| Cross::new(clip(u), 4, UNLOCALIZED.stroke_width(2))))
            .map_err(err)?;
        if legend {
            if !self.unlocalized.is_empty() {
                series.label("not localized").legend(|(x, y)| Cross::new((x, y), 4, UNLOCALIZED.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK.mix(0.4))
                .draw()
                .map_err(err)?;
        }
        Ok(())
    }
}

/// `dir/name.ext` → `dir/name-suffix.ext`.
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}-{suffix}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{suffix}"),
    };
    path.with_file_name(name)
}

/// Writes [`crate::plot::error_map`] to `path` and says where on stderr.
pub fn write_plot(
    path: &Path,
    title: &str,
    truth: &[swarmloc::model::format::TruthRecord],
    errors: &[swarmloc::analysis::eval::NodeError],
    summary: &EvalSummary,
) -> Result<()> {
    let svg = crate::plot::error_map(title, truth, errors, summary)?;
    write_atomic(path, &svg)?;
    eprintln!("map of the errors -> {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmloc::analysis::eval::evaluate;
    use swarmloc::model::format::PoseRecord;

    fn truth(id: &str, x: f64, y: f64, z: f64, anchor: bool) -> TruthRecord {
        TruthRecord { id: id.into(), x, y, z, roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: 0.0, anchor }
    }

    #[test]
    fn the_map_draws_every_node_its_class_and_what_is_missing() {
        let t = vec![
            truth("a0", 0.0, 0.0, 0.0, true),
            truth("a1", 10.0, 0.0, 0.0, true),
            truth("a2", 0.0, 10.0, 0.0, true),
            truth("n1", 2.0, 2.0, 0.0, false),
            truth("n2", 8.0, 8.0, 4.0, false),
            truth("n3", 5.0, 5.0, 8.0, false),
            truth("n4", 1.0, 9.0, 0.0, false),
        ];
        let pose = |id: &str, x: f64, y: f64, z: f64| PoseRecord {
            t: 0.0,
            id: id.into(),
            x,
            y,
            z,
            roll_rad: None,
            pitch_rad: None,
            yaw_rad: None,
            std_m: None,
            subgraph: "0".into(),
            anchored: true,
        };
        // n3 far off the map, n4 missing
        let p = vec![pose("n1", 2.1, 2.0, 0.0), pose("n2", 8.0, 8.5, 4.0), pose("n3", 500.0, 5.0, 8.0)];
        let (s, e) = evaluate(&t, &p);
        let svg = error_map("test", &t, &e, &s).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
        assert!(svg.contains("1 not localized"), "caption: no missing count");
        assert!(svg.contains("1 off the map"), "caption: no off-map count");
        for label in ["anchor", "not localized", "the worst tenth", "true position", "side view"] {
            assert!(svg.contains(label), "no {label}");
        }
        // three anchors in each view (triangles are polygons) and the legend's
        assert_eq!(svg.matches("<polygon").count(), 2 * 3 + 1, "anchors in both views and the legend's triangle");
        let hex = |c: RGBColor| format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
        assert!(svg.contains(&hex(WORST)) && svg.contains(&hex(WITHIN_MEDIAN)));
        assert!(error_map("empty", &[], &[], &s).is_err());
    }

    #[test]
    fn a_large_map_draws_a_share_of_the_nodes_and_says_so() {
        let t: Vec<TruthRecord> =
            (0..30_000).map(|k| truth(&format!("n{k}"), (k % 200) as f64, (k / 200) as f64, 0.0, false)).collect();
        // a third localized: the crosses are thinned as the estimates are
        let p: Vec<PoseRecord> = t
            .iter()
            .step_by(3)
            .map(|r| PoseRecord {
                t: 0.0,
                id: r.id.clone(),
                x: r.x + 0.1,
                y: r.y,
                z: r.z,
                roll_rad: None,
                pitch_rad: None,
                yaw_rad: None,
                std_m: None,
                subgraph: "0".into(),
                anchored: false,
            })
            .collect();
        let (s, e) = evaluate(&t, &p);
        let svg = error_map("large", &t, &e, &s).unwrap();
        assert!(svg.contains("(1 node in 2 drawn)"), "{}", &svg[..svg.len().min(600)]);
        assert!(svg.contains("20000 not localized"));
        // estimates and crosses both thinned: 5,000 of each (a cross is two lines)
        let dots = svg.matches("<circle").count();
        assert!(dots < 2 * 5_000 + 10, "{dots} circles");
    }
}
