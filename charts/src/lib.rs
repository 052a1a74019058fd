//! Learning curves as SVG, for `gage report`, `gage sweep` and the service's
//! `curves.svg` endpoints: stacked panels against env steps, each a line per series with
//! its one-sd band shaded (the paper's figures: the mean over seeds, one sd around it).

use engine::sweep::stats::finite_mean_sd;
use plotters::prelude::*;

#[derive(Debug, thiserror::Error)]
#[error("drawing the chart: {0}")]
pub struct ChartError(String);

/// One line: `(env steps, mean, sd)` points; a zero sd draws no band.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// One panel: a y axis and its lines.
pub struct Panel {
    pub y_label: String,
    pub series: Vec<Series>,
}

/// Matplotlib's ten "tab10" colours, blue, red, green and purple first: a sweep's up to ten
/// configurations each get their own colour.
const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The band of several runs' curves (`(env steps, value)` per logged iteration): mean and
/// sd at each iteration over the runs that reached it and have a value there (early
/// rows have none: no episode finished yet); points where no run has one are dropped.
pub fn band(runs: &[Curve]) -> Vec<(f64, f64, f64)> {
    let n = runs.iter().map(Vec::len).max().unwrap_or(0);
    (0..n)
        .filter_map(|i| {
            let here: Vec<(f64, f64)> = runs.iter().filter_map(|r| r.get(i).copied()).collect();
            let xs: Vec<f64> = here.iter().map(|p| p.1).collect();
            let (m, sd) = finite_mean_sd(&xs);
            m.is_finite().then(|| (here[0].0, m, sd))
        })
        .collect()
}

/// One run's curve: `(env steps, value)` per logged iteration.
pub type Curve = Vec<(f64, f64)>;

/// A configuration's label and its runs' curves.
pub type Configuration = (String, Vec<Curve>);

/// A sweep's curves of one metric, the picture `gage sweep` and the service both draw:
/// per configuration (its label, and its runs' `(env steps, value)` curves) the mean
/// with a one-sd band.
pub fn sweep_svg(
    title: &str,
    metric: &str,
    configurations: &[Configuration],
) -> Result<String, ChartError> {
    let series = configurations
        .iter()
        .map(|(label, runs)| Series {
            label: format!("{label}, {} runs", runs.len()),
            points: band(runs),
        })
        .collect();
    svg(
        title,
        &[Panel {
            y_label: metric.replace('_', " "),
            series,
        }],
    )
}

fn draw_error<E: std::fmt::Display>(e: E) -> ChartError {
    ChartError(e.to_string())
}

/// The panels stacked under `title`, as an SVG document.
pub fn svg(title: &str, panels: &[Panel]) -> Result<String, ChartError> {
    let mut out = String::new();
    {
        let height = 40 + 320 * panels.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut out, (900, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let (head, body) = root.split_vertically(40);
        head.titled(title, ("sans-serif", 24)).map_err(draw_error)?;
        let areas = body.split_evenly((panels.len().max(1), 1));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        root.present().map_err(draw_error)?;
    }
    Ok(out)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<(), ChartError>
where
    DB::ErrorType: 'static,
{
    let points = || panel.series.iter().flat_map(|s| &s.points);
    let x_max = points().map(|p| p.0).fold(1.0, f64::max);
    let (lo, hi) = points().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        (lo.min(p.1 - p.2), hi.max(p.1 + p.2))
    });
    let (lo, hi) = if lo < hi { (lo, hi) } else { (0.0, 1.0) };
    let pad = 0.05 * (hi - lo).max(1e-6);
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc("env steps")
        .y_desc(panel.y_label.as_str())
        .x_label_formatter(&|x| format!("{:.0}k", x / 1000.0))
        .draw()
        .map_err(draw_error)?;
    for (k, s) in panel.series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        if s.points.iter().any(|p| p.2 > 0.0) {
            let mut outline: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0, p.1 + p.2)).collect();
            outline.extend(s.points.iter().rev().map(|p| (p.0, p.1 - p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    color.mix(0.2).filled(),
                )))
                .map_err(draw_error)?;
        }
        chart
            .draw_series(LineSeries::new(
                s.points.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))
            .map_err(draw_error)?
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(draw_error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_is_mean_and_sd_over_the_runs_that_reached_each_point() {
        let a = vec![(10.0, f64::NAN), (20.0, 1.0), (30.0, 2.0)];
        let b = vec![(10.0, f64::NAN), (20.0, 3.0)];
        assert_eq!(
            band(&[a, b]),
            vec![(20.0, 2.0, 2f64.sqrt()), (30.0, 2.0, 0.0)]
        );
    }

    #[test]
    fn a_chart_names_its_series_and_axes() {
        let panel = Panel {
            y_label: "goal achievement".into(),
            series: vec![Series {
                label: "c0 (exploration.sigma0 = 0.5)".into(),
                points: vec![(0.0, 0.1, 0.05), (1000.0, 0.4, 0.1)],
            }],
        };
        let svg = svg("cartpole", &[panel]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
        for text in [
            "cartpole",
            "goal achievement",
            "exploration.sigma0 = 0.5",
            "env steps",
        ] {
            assert!(svg.contains(text), "{text}");
        }
    }
}
