//! The paper's figures, redrawn from our own computations as SVG (plotters). Shared drawing code
//! lives here; each figure is one file that computes its data and hands a [`LinePlot`] to
//! [`LinePlot::render_svg`].

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

pub mod fig11;
pub mod fig4;
pub mod fig6;
pub mod fig7;
pub mod fig8;
pub mod fig9;
pub mod workspace;

/// One polyline of a plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text (empty: not in the legend).
    pub label: String,
    /// (x, y) points in data units.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: RGBColor,
    /// Dashed instead of solid.
    pub dashed: bool,
    /// Stroke width, px.
    pub width: u32,
    /// Each point drawn as a dot, no line between them.
    pub dots: bool,
}

impl Series {
    /// A solid series of width 2.
    pub fn solid(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            points,
            color,
            dashed: false,
            width: 2,
            dots: false,
        }
    }

    /// Points drawn as dots.
    pub fn dots(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            dots: true,
            ..Self::solid(label, points, color)
        }
    }

    /// A dashed series of width 2.
    pub fn dashed(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            dashed: true,
            ..Self::solid(label, points, color)
        }
    }
}

/// A 2-D line chart: title, axis labels, series; the ranges fit the data unless given.
#[derive(Debug, Clone, Default)]
pub struct LinePlot {
    /// Caption above the chart.
    pub title: String,
    /// x-axis description.
    pub x_label: String,
    /// y-axis description.
    pub y_label: String,
    /// The lines, drawn in order.
    pub series: Vec<Series>,
    /// Fixed x range (default: the data's).
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range (default: the data's, with 5 % headroom).
    pub y_range: Option<(f64, f64)>,
    /// Where the legend goes (default: upper left).
    pub legend_at: LegendAt,
}

/// Legend corner.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum LegendAt {
    /// Top left.
    #[default]
    UpperLeft,
    /// Top right.
    UpperRight,
    /// Bottom left.
    LowerLeft,
    /// Bottom right.
    LowerRight,
}

/// Colours for series that stand for the same kind of thing (joints, runs): distinct, printable.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
    RGBColor(127, 127, 127),
];

/// The colour that marks a violation (the paper draws the joint over its limit in red).
pub const ALERT: RGBColor = RGBColor(214, 39, 40);

/// Further reds for when several series violate: still red, still told apart.
pub const ALERTS: [RGBColor; 3] = [ALERT, RGBColor(120, 10, 20), RGBColor(250, 120, 110)];

fn data_range(series: &[Series], pick: impl Fn(&(f64, f64)) -> f64) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for p in series.iter().flat_map(|s| &s.points) {
        let v = pick(p);
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
        let mid = if lo.is_finite() { lo } else { 0.0 };
        return (mid - 1.0, mid + 1.0);
    }
    (lo, hi)
}

impl LinePlot {
    /// Draws the plot to an SVG file of `size` pixels, creating the parent folder.
    pub fn render_svg(&self, path: &Path, size: (u32, u32)) -> anyhow::Result<()> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let root = SVGBackend::new(path, size).into_drawing_area();
        self.draw(&root)
            .map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))?;
        root.present()
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
        Ok(())
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let (x0, x1) = self
            .x_range
            .unwrap_or_else(|| data_range(&self.series, |p| p.0));
        let (y0, y1) = self.y_range.unwrap_or_else(|| {
            let (lo, hi) = data_range(&self.series, |p| p.1);
            let pad = 0.05 * (hi - lo);
            (lo - pad, hi + pad)
        });
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        for s in &self.series {
            let style = s.color.stroke_width(s.width);
            let color = s.color;
            let anno = if s.dots {
                chart.draw_series(
                    s.points
                        .iter()
                        .map(|p| Circle::new(*p, 5 * s.width, color.filled())),
                )?
            } else if s.dashed {
                chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 7, 4, style))?
            } else {
                chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?
            };
            if !s.label.is_empty() {
                let dashed = s.dashed;
                let anno = anno.label(&s.label);
                if s.dots {
                    anno.legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
                } else {
                    anno.legend(move |(x, y)| {
                        let end = if dashed { x + 10 } else { x + 20 };
                        PathElement::new(vec![(x, y), (end, y)], color.stroke_width(2))
                    });
                }
            }
        }
        if self.series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .position(match self.legend_at {
                    LegendAt::UpperLeft => SeriesLabelPosition::UpperLeft,
                    LegendAt::UpperRight => SeriesLabelPosition::UpperRight,
                    LegendAt::LowerLeft => SeriesLabelPosition::LowerLeft,
                    LegendAt::LowerRight => SeriesLabelPosition::LowerRight,
                })
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_an_svg_with_the_labels() {
        let dir = std::env::temp_dir().join(format!("pneumarm-fig-{}", std::process::id()));
        let path = dir.join("t.svg");
        let plot = LinePlot {
            title: "T".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Series::solid("a", vec![(0.0, 0.0), (1.0, 1.0)], PALETTE[0]),
                Series::dashed("b", vec![(0.0, 1.0), (1.0, 0.0)], ALERT),
            ],
            ..LinePlot::default()
        };
        plot.render_svg(&path, (320, 240)).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("\na\n") && svg.contains("\nb\n"));
        std::fs::remove_dir_all(dir).unwrap();
    }
}
