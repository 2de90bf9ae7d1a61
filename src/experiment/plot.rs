//! SVG plots for the experiment reports, drawn with plotters' SVG backend. The text is written
//! as SVG `<text>` and laid out by the viewer, so no font library is needed to draw them.

use plotters::prelude::*;

/// A plot could not be drawn (the backend's message).
#[derive(Debug, thiserror::Error)]
#[error("plot {name}: {message}")]
pub struct PlotError {
    pub name: String,
    pub message: String,
}

fn plot_error(name: &str) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError {
        name: name.to_string(),
        message,
    }
}

/// One named set of values, drawn in its own colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Group<T> {
    pub label: String,
    pub values: Vec<T>,
}

const SIZE: (u32, u32) = (900, 560);

fn colour(k: usize) -> RGBColor {
    const COLOURS: [RGBColor; 6] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
    ];
    COLOURS[k % COLOURS.len()]
}

/// The most bins a histogram has.
pub const MAX_BINS: usize = 10_000;

/// Counts of `values` in bins of `bin_width` from 0; values at or beyond `x_max` fall in the last
/// bin, so that none is lost from the plot (its title says so). At most [`MAX_BINS`] bins (a
/// non-positive or non-finite width or range gives one).
pub fn bin_counts(values: &[f64], bin_width: f64, x_max: f64) -> Vec<usize> {
    let ratio = x_max / bin_width;
    let bins = if ratio.is_finite() && ratio > 1.0 {
        (ratio.ceil() as usize).min(MAX_BINS)
    } else {
        1
    };
    let mut counts = vec![0; bins];
    for &v in values.iter().filter(|v| v.is_finite()) {
        let k = ((v.max(0.0) / bin_width) as usize).min(bins - 1);
        counts[k] += 1;
    }
    counts
}

/// A histogram of all groups' values together (grey bars) with each group's counts as a line in
/// its colour. `x_max` is the last bin's upper edge; larger values are counted in that bin.
pub fn histogram_svg(
    title: &str,
    x_label: &str,
    groups: &[Group<f64>],
    bin_width: f64,
    x_max: f64,
) -> Result<String, PlotError> {
    let err = plot_error(title);
    if !(bin_width > 0.0 && x_max > bin_width && x_max.is_finite())
        || x_max / bin_width > MAX_BINS as f64
    {
        return Err(err(format!(
            "bin width {bin_width} and range {x_max} give no bins or more than {MAX_BINS}"
        )));
    }
    let all: Vec<f64> = groups.iter().flat_map(|g| g.values.clone()).collect();
    let total = bin_counts(&all, bin_width, x_max);
    let y_max = total.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let caption = format!(
            "{title} (n = {}; the last bin holds all >= {x_max})",
            all.len()
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("objects")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(total.iter().enumerate().map(|(k, &n)| {
                let x0 = k as f64 * bin_width;
                Rectangle::new(
                    [(x0, 0.0), (x0 + bin_width, n as f64)],
                    RGBColor(200, 200, 200).filled(),
                )
            }))
            .map_err(|e| err(e.to_string()))?
            .label("all")
            .legend(|(x, y)| {
                Rectangle::new(
                    [(x, y - 5), (x + 12, y + 5)],
                    RGBColor(200, 200, 200).filled(),
                )
            });
        for (g, group) in groups.iter().enumerate() {
            let counts = bin_counts(&group.values, bin_width, x_max);
            let c = colour(g);
            chart
                .draw_series(LineSeries::new(
                    counts
                        .iter()
                        .enumerate()
                        .map(|(k, &n)| ((k as f64 + 0.5) * bin_width, n as f64)),
                    c.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label(format!("{} (n = {})", group.label, group.values.len()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

/// A horizontal reference line with its label, on a scatter plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub y: f64,
    pub label: String,
}

/// Each group's `(x, y)` points in its colour on a logarithmic y axis, the `line` (black) through
/// them, and dashed-grey reference lines. Points outside `y_range` are drawn at its edge.
#[allow(clippy::too_many_arguments)]
pub fn scatter_log_y_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    groups: &[Group<(f64, f64)>],
    line: &Group<(f64, f64)>,
    references: &[Reference],
    x_range: (f64, f64),
    y_range: (f64, f64),
) -> Result<String, PlotError> {
    let err = plot_error(title);
    if !(x_range.1 > x_range.0 && y_range.0 > 0.0 && y_range.1 > y_range.0) {
        return Err(err(format!(
            "empty or non-positive range: x {x_range:?}, y {y_range:?}"
        )));
    }
    let clamp = |(x, y): (f64, f64)| (x, y.clamp(y_range.0, y_range.1));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x_range.0..x_range.1, (y_range.0..y_range.1).log_scale())
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for reference in references {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_series(DashedLineSeries::new(
                    [(x_range.0, reference.y), (x_range.1, reference.y)],
                    6,
                    4,
                    grey.stroke_width(1),
                ))
                .map_err(|e| err(e.to_string()))?
                .label(reference.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], grey));
        }
        for (g, group) in groups.iter().enumerate() {
            let c = colour(g);
            chart
                .draw_series(
                    group
                        .values
                        .iter()
                        .map(|&p| Circle::new(clamp(p), 2, c.mix(0.6).filled())),
                )
                .map_err(|e| err(e.to_string()))?
                .label(format!("{} (n = {})", group.label, group.values.len()))
                .legend(move |(x, y)| Circle::new((x + 6, y), 3, c.filled()));
        }
        if !line.values.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    line.values.iter().map(|&p| clamp(p)),
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label(line.label.clone())
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], BLACK.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_keep_every_value_and_put_the_tail_in_the_last_bin() {
        let counts = bin_counts(&[0.0, 0.1, 0.26, 0.9, 5.0, f64::NAN], 0.25, 1.0);
        assert_eq!(counts, vec![2, 1, 0, 2]);
    }

    #[test]
    fn plots_are_svg_with_their_labels() {
        let groups = vec![
            Group {
                label: "cone".to_string(),
                values: vec![0.2, 0.4, 0.5, 3.0],
            },
            Group {
                label: "cube".to_string(),
                values: vec![0.1, 12.0],
            },
        ];
        let svg = histogram_svg("error", "mm", &groups, 0.25, 5.0).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("cone (n = 4)") && svg.contains("n = 6"));
        let points = vec![Group {
            label: "cone".to_string(),
            values: vec![(0.4, 0.5), (0.7, 40.0)],
        }];
        let line = Group {
            label: "median".to_string(),
            values: vec![(0.45, 0.5), (0.75, 2.0)],
        };
        let reference = [Reference {
            y: 1.0,
            label: "1 mm".to_string(),
        }];
        let svg = scatter_log_y_svg(
            "vs distance",
            "m",
            "mm",
            &points,
            &line,
            &reference,
            (0.3, 0.9),
            (0.01, 30.0),
        )
        .unwrap();
        assert!(svg.contains("median") && svg.contains("1 mm"));
        assert!(histogram_svg("bad", "mm", &groups, 0.0, 5.0).is_err());
        assert!(histogram_svg("bad", "mm", &groups, 0.25, f64::INFINITY).is_err());
        assert!(histogram_svg("bad", "mm", &groups, 1e-9, 5.0).is_err());
        assert_eq!(bin_counts(&[1.0], 0.0, 5.0), vec![1]);
        assert_eq!(bin_counts(&[1.0], 1e-12, 1.0).len(), MAX_BINS);
        assert!(scatter_log_y_svg(
            "bad",
            "m",
            "mm",
            &points,
            &line,
            &[],
            (0.3, 0.9),
            (0.0, 1.0)
        )
        .is_err());
    }
}
