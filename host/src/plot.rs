//! SVG plots of runs (plotters, SVG backend: text is left to the viewer, no font files needed).

use plotters::prelude::*;

/// One curve: name, colour, points.
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// Line colour.
    pub color: RGBColor,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

/// One panel of a figure.
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// X-axis label with unit.
    pub x_label: String,
    /// Y-axis label with unit.
    pub y_label: String,
    /// The curves.
    pub curves: Vec<Curve>,
}

/// The colours used for reference, PI and FF+PI curves.
pub const PALETTE: [RGBColor; 4] = [
    RGBColor(0, 0, 0),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
];

fn bounds(curves: &[Curve]) -> ((f64, f64), (f64, f64)) {
    let pts = curves.iter().flat_map(|c| c.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = ((y1 - y0) * 0.05).max(1e-12);
    ((x0, x1.max(x0 + 1e-12)), (y0 - pad, y1 + pad))
}

/// How a panel's curves are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Joined by lines, in order.
    Lines,
    /// Each point a small dot (a scatter: an operating-point map).
    Points,
}

/// An x-interval shaded behind a panel's curves (a region of the record, a band).
#[derive(Debug, Clone, Copy)]
pub struct Shade {
    /// Start, in the panel's x unit.
    pub from: f64,
    /// End, in the panel's x unit.
    pub to: f64,
    /// Fill colour (drawn at 25 % opacity).
    pub color: RGBColor,
}

/// A panel with its drawing style and shaded x-intervals.
pub struct MarkedPanel {
    /// The panel.
    pub panel: Panel,
    /// How its curves are drawn.
    pub style: Style,
    /// Intervals shaded behind the curves.
    pub shades: Vec<Shade>,
}

/// Draw `panels` stacked vertically into an SVG document under `title`.
pub fn render_svg(title: &str, panels: &[Panel]) -> anyhow::Result<String> {
    let marked: Vec<MarkedPanel> = panels
        .iter()
        .map(|p| MarkedPanel {
            panel: Panel {
                title: p.title.clone(),
                x_label: p.x_label.clone(),
                y_label: p.y_label.clone(),
                curves: p
                    .curves
                    .iter()
                    .map(|c| Curve {
                        label: c.label.clone(),
                        color: c.color,
                        points: c.points.clone(),
                    })
                    .collect(),
            },
            style: Style::Lines,
            shades: Vec::new(),
        })
        .collect();
    render_marked_svg(title, &marked)
}

/// Draw `panels` stacked vertically into an SVG document under `title`, each in its style with
/// its shaded intervals behind the curves.
pub fn render_marked_svg(title: &str, panels: &[MarkedPanel]) -> anyhow::Result<String> {
    let height = 60 + 340 * panels.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, height)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 22))?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, marked) in areas.iter().zip(panels) {
            let panel = &marked.panel;
            let ((x0, x1), (y0, y1)) = bounds(&panel.curves);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, ("sans-serif", 16))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, y0..y1)?;
            chart
                .configure_mesh()
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .light_line_style(RGBColor(235, 235, 235))
                .draw()?;
            chart.draw_series(marked.shades.iter().map(|s| {
                Rectangle::new(
                    [(s.from.max(x0), y0), (s.to.min(x1), y1)],
                    s.color.mix(0.25).filled(),
                )
            }))?;
            for c in &panel.curves {
                let color = c.color;
                let drawn = match marked.style {
                    Style::Lines => chart.draw_series(LineSeries::new(
                        c.points.iter().copied(),
                        color.stroke_width(2),
                    ))?,
                    Style::Points => chart.draw_series(
                        c.points
                            .iter()
                            .map(|&p| Circle::new(p, 2, color.mix(0.6).filled())),
                    )?,
                };
                drawn.label(c.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::LowerRight)
                .draw()?;
        }
        root.present()?;
    }
    Ok(svg)
}
