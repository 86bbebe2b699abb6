//! Figures of simulation results, as SVG or PNG (chosen by the file extension): stacked time-series panels on a shared time axis, and heat maps for stability sweeps.
//!
//! Inputs are checked before anything is drawn: a NaN or infinite value is an error, never a
//! silently broken figure. Text is laid out with the embedded DejaVu Sans (assets/fonts, Bitstream
//! Vera licence beside it), which the PNG backend also rasterises, so no system font library is
//! needed; SVG viewers draw the text in their own sans-serif font.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::series::DashedLineSeries;
use std::fmt;
use std::path::Path;

/// DejaVu Sans, registered as plotters' "sans-serif" before the first figure.
const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

fn register_font() -> Result<(), PlotError> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Draw("the embedded font cannot be read".into()))
    }
}

/// True when `path` names a PNG file (otherwise the figure is SVG).
fn is_png(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
}

/// Opens the figure at `path` with the backend its extension asks for and hands the drawing area to `draw`.
macro_rules! with_backend {
    ($path:expr, $size:expr, |$root:ident| $body:expr) => {{
        register_font()?;
        if is_png($path) {
            let $root = BitMapBackend::new($path, $size).into_drawing_area();
            $body
        } else {
            let $root = SVGBackend::new($path, $size).into_drawing_area();
            $body
        }
    }};
}

/// Why no figure was written.
#[derive(Debug, Clone, PartialEq)]
pub enum PlotError {
    /// A value is NaN or infinite; the message says where.
    NonFinite(String),
    /// Inputs are empty or do not fit together; the message says how.
    Shape(String),
    /// plotters or the file system failed.
    Draw(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::NonFinite(m) => write!(f, "non-finite value in {m}"),
            PlotError::Shape(m) => write!(f, "bad plot input: {m}"),
            PlotError::Draw(m) => write!(f, "drawing failed: {m}"),
        }
    }
}

impl std::error::Error for PlotError {}

fn draw_err<E: fmt::Display>(e: E) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// One panel: several named series against time.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Shown above the panel.
    pub title: String,
    /// Y axis description, with unit.
    pub y_label: String,
    /// (legend name, points (t, value)).
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    /// Draw series k with its own dash pattern and marker shape as well as colour, so lines that lie on top of each other stay distinguishable.
    pub distinct: bool,
}

/// Dash pattern (dash, gap in pixels; `None` is solid) and marker of the k-th distinct series.
const STROKES: [Option<(u32, u32)>; 4] = [None, Some((12, 7)), Some((3, 5)), Some((22, 6))];

/// Marker k as a polyline around (0, 0) in pixels: circle, triangle, square, cross.
fn marker(k: usize) -> Vec<(i32, i32)> {
    match k % 4 {
        0 => (0..=12)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 12.0;
                (
                    (4.5 * a.cos()).round() as i32,
                    (4.5 * a.sin()).round() as i32,
                )
            })
            .collect(),
        1 => vec![(0, -5), (5, 4), (-5, 4), (0, -5)],
        2 => vec![(-4, -4), (4, -4), (4, 4), (-4, 4), (-4, -4)],
        _ => vec![(-4, -4), (4, 4), (0, 0), (4, -4), (-4, 4)],
    }
}

/// Legend glyph of distinct series k: three pieces of its dash pattern and its marker.
fn legend_pieces(k: usize) -> [Vec<(i32, i32)>; 3] {
    match STROKES[k % STROKES.len()] {
        None => [
            vec![(0, 0), (10, 0)],
            vec![(10, 0), (20, 0)],
            vec![(20, 0), (30, 0)],
        ],
        Some((d, g)) => {
            let (d, g) = ((d as i32).min(8), (g as i32).min(4));
            let seg = |i: i32| vec![(i * (d + g), 0), (i * (d + g) + d, 0)];
            [seg(0), seg(1), seg(2)]
        }
    }
}

/// Pads a data range so flat lines and single points still get a visible axis.
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if hi > lo {
        let m = 0.05 * (hi - lo);
        (lo - m, hi + m)
    } else {
        let m = 0.5 * lo.abs().max(1.0);
        (lo - m, hi + m)
    }
}

const PANEL_HEIGHT: u32 = 260;
const WIDTH: u32 = 1000;
/// Width of the strip right of each panel that holds its legend, so a legend never covers a trace.
const LEGEND_WIDTH: u32 = 190;
/// Vertical spacing of legend entries [px].
const LEGEND_ROW: i32 = 17;

/// Writes `panels` stacked vertically into an SVG at `path`, all sharing the time range of the
/// data, each with its own legend in a strip to the right of its plot area.
pub fn plot_panels(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::Shape("no panels".into()));
    }
    let (mut t_lo, mut t_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y_ranges = Vec::with_capacity(panels.len());
    for p in panels {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (name, pts) in &p.series {
            for &(t, y) in pts {
                if !(t.is_finite() && y.is_finite()) {
                    return Err(PlotError::NonFinite(format!(
                        "series '{name}' of panel '{}'",
                        p.title
                    )));
                }
                t_lo = t_lo.min(t);
                t_hi = t_hi.max(t);
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
        y_ranges.push(if lo <= hi {
            padded(lo, hi)
        } else {
            (-1.0, 1.0)
        });
    }
    if t_lo > t_hi {
        return Err(PlotError::Shape("no data points".into()));
    }
    let (t_lo, t_hi) = if t_hi > t_lo {
        (t_lo, t_hi)
    } else {
        padded(t_lo, t_hi)
    };

    let height = PANEL_HEIGHT * panels.len() as u32 + 50;
    with_backend!(path, (WIDTH, height), |root| draw_panels(
        root,
        title,
        panels,
        (t_lo, t_hi),
        &y_ranges
    ))
}

fn draw_panels<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
    (t_lo, t_hi): (f64, f64),
    y_ranges: &[(f64, f64)],
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(draw_err)?;
    let body = root.titled(title, ("sans-serif", 26)).map_err(draw_err)?;
    let areas = body.split_evenly((panels.len(), 1));
    for ((area, panel), &(y_lo, y_hi)) in areas.iter().zip(panels).zip(y_ranges) {
        let (plot_area, strip) = area.split_horizontally(WIDTH - LEGEND_WIDTH);
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(t_lo..t_hi, y_lo..y_hi)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .x_desc("t [s]")
            .y_desc(panel.y_label.as_str())
            .draw()
            .map_err(draw_err)?;
        for (i, (_, pts)) in panel.series.iter().enumerate() {
            let style = Palette99::pick(i).to_rgba().stroke_width(2);
            if !panel.distinct {
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), style))
                    .map_err(draw_err)?;
                continue;
            }
            match STROKES[i % STROKES.len()] {
                None => chart.draw_series(LineSeries::new(pts.iter().copied(), style)),
                Some((d, g)) => {
                    chart.draw_series(DashedLineSeries::new(pts.iter().copied(), d, g, style))
                }
            }
            .map_err(draw_err)?;
            // Markers at a dozen points, shifted per series so markers of coinciding lines do not hide each other.
            let every = (pts.len() / 12).max(1);
            let first = (i * every / 4).min(pts.len().saturating_sub(1));
            let shape = marker(i);
            let marks = pts
                .iter()
                .skip(first)
                .step_by(every)
                .map(|&p| EmptyElement::at(p) + PathElement::new(shape.clone(), style));
            chart.draw_series(marks).map_err(draw_err)?;
        }
        draw_legend(&strip, panel)?;
    }
    root.present().map_err(draw_err)
}

/// The legend of a panel in its strip: per series its line (with dash pattern and marker when the panel is `distinct`) and its name.
fn draw_legend<DB: DrawingBackend>(
    strip: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), PlotError> {
    // Start level with the top of the plot area, below the panel's caption.
    let top = 40;
    for (i, (name, _)) in panel.series.iter().enumerate() {
        let y = top + LEGEND_ROW * i as i32;
        let style = Palette99::pick(i).to_rgba().stroke_width(2);
        let at = |pts: &[(i32, i32)], dx: i32| {
            pts.iter()
                .map(|&(u, v)| (u + dx, v + y))
                .collect::<Vec<_>>()
        };
        if panel.distinct {
            for piece in legend_pieces(i) {
                strip
                    .draw(&PathElement::new(at(&piece, 6), style))
                    .map_err(draw_err)?;
            }
            strip
                .draw(&PathElement::new(at(&marker(i), 20), style))
                .map_err(draw_err)?;
        } else {
            strip
                .draw(&PathElement::new(vec![(6, y), (32, y)], style))
                .map_err(draw_err)?;
        }
        strip
            .draw(&Text::new(
                name.clone(),
                (42, y - 7),
                ("sans-serif", 13).into_font().color(&BLACK),
            ))
            .map_err(draw_err)?;
    }
    Ok(())
}

/// Labels of a heat map's colour scale.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatmapLegend<'a> {
    /// What the colour means, with unit, e.g. "settling time \[s\]".
    pub value_label: &'a str,
    /// What a `None` cell means, e.g. "diverged"; drawn in grey.
    pub missing_label: &'a str,
}

/// Viridis-like ramp from 5 anchors; u in [0, 1].
fn ramp(u: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let x = u.clamp(0.0, 1.0) * (ANCHORS.len() - 1) as f64;
    let i = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    let mix = |p: f64, q: f64| (p + f * (q - p)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Cell edges around strictly increasing centres: midpoints inside, half a spacing outside.
fn edges(c: &[f64], name: &str) -> Result<Vec<f64>, PlotError> {
    if c.is_empty() {
        return Err(PlotError::Shape(format!("{name} is empty")));
    }
    if c.iter().any(|v| !v.is_finite()) {
        return Err(PlotError::NonFinite(name.to_string()));
    }
    if c.windows(2).any(|w| w[1] <= w[0]) {
        return Err(PlotError::Shape(format!(
            "{name} must be strictly increasing"
        )));
    }
    if c.len() == 1 {
        let (lo, hi) = padded(c[0], c[0]);
        return Ok(vec![lo, hi]);
    }
    let mut e = Vec::with_capacity(c.len() + 1);
    e.push(c[0] - 0.5 * (c[1] - c[0]));
    e.extend(c.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    let n = c.len();
    e.push(c[n - 1] + 0.5 * (c[n - 1] - c[n - 2]));
    Ok(e)
}

/// Writes a heat map into an SVG at `path`: `values[j][i]` is the cell at `(xs[i], ys[j])`;
/// `None` marks a cell without a value (a diverged run, say), drawn grey and named in the
/// legend. A colour bar on the right shows the value scale.
#[allow(clippy::too_many_arguments)]
pub fn plot_heatmap(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    xs: &[f64],
    ys: &[f64],
    values: &[Vec<Option<f64>>],
    legend: &HeatmapLegend,
) -> Result<(), PlotError> {
    let xe = edges(xs, "xs")?;
    let ye = edges(ys, "ys")?;
    if values.len() != ys.len() || values.iter().any(|row| row.len() != xs.len()) {
        return Err(PlotError::Shape(format!(
            "values must be {} rows of {} columns",
            ys.len(),
            xs.len()
        )));
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut any_missing = false;
    for (j, row) in values.iter().enumerate() {
        for (i, v) in row.iter().enumerate() {
            match v {
                Some(v) if !v.is_finite() => {
                    return Err(PlotError::NonFinite(format!("values[{j}][{i}]")));
                }
                Some(v) => {
                    lo = lo.min(*v);
                    hi = hi.max(*v);
                }
                None => any_missing = true,
            }
        }
    }
    let (lo, hi) = if lo > hi {
        (0.0, 1.0)
    } else if hi > lo {
        (lo, hi)
    } else {
        padded(lo, hi)
    };
    let labels = (title, x_label, y_label);
    with_backend!(path, (WIDTH, 700), |root| draw_heatmap(
        root,
        labels,
        (&xe, &ye),
        values,
        (lo, hi, any_missing),
        legend
    ))
}

fn draw_heatmap<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    (title, x_label, y_label): (&str, &str, &str),
    (xe, ye): (&[f64], &[f64]),
    values: &[Vec<Option<f64>>],
    (lo, hi, any_missing): (f64, f64, bool),
    legend: &HeatmapLegend,
) -> Result<(), PlotError> {
    let unit = |v: f64| (v - lo) / (hi - lo);
    let grey = RGBColor(190, 190, 190);
    root.fill(&WHITE).map_err(draw_err)?;
    let body = root.titled(title, ("sans-serif", 26)).map_err(draw_err)?;
    let (main, bar) = body.split_horizontally(WIDTH - 150);

    let (x_lo, x_hi) = (xe[0], xe[xe.len() - 1]);
    let (y_lo, y_hi) = (ye[0], ye[ye.len() - 1]);
    let mut chart = ChartBuilder::on(&main)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .disable_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(draw_err)?;
    let cells = values.iter().enumerate().flat_map(|(j, row)| {
        row.iter().enumerate().map(move |(i, v)| {
            let color = match v {
                Some(v) => ramp(unit(*v)),
                None => grey,
            };
            Rectangle::new([(xe[i], ye[j]), (xe[i + 1], ye[j + 1])], color.filled())
        })
    });
    chart.draw_series(cells).map_err(draw_err)?;
    if any_missing {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(draw_err)?
            .label(legend.missing_label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], grey.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
    }

    let mut scale = ChartBuilder::on(&bar)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(draw_err)?;
    scale
        .configure_mesh()
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .disable_mesh()
        .disable_x_axis()
        .y_desc(legend.value_label)
        .draw()
        .map_err(draw_err)?;
    const STEPS: usize = 100;
    let strips = (0..STEPS).map(|k| {
        let (a, b) = (k as f64 / STEPS as f64, (k + 1) as f64 / STEPS as f64);
        let (va, vb) = (lo + a * (hi - lo), lo + b * (hi - lo));
        Rectangle::new([(0.0, va), (1.0, vb)], ramp(0.5 * (a + b)).filled())
    });
    scale.draw_series(strips).map_err(draw_err)?;
    root.present().map_err(draw_err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn out(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rtnum-plot-tests-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn read_svg(p: &Path) -> String {
        let s = std::fs::read_to_string(p).unwrap();
        std::fs::remove_file(p).unwrap();
        assert!(s.len() > 1000, "suspiciously small svg: {} bytes", s.len());
        s
    }

    fn wave(f: fn(f64) -> f64) -> Vec<(f64, f64)> {
        (0..200)
            .map(|i| i as f64 * 0.05)
            .map(|t| (t, f(t)))
            .collect()
    }

    #[test]
    fn panels_are_written_as_svg_with_titles_and_legends() {
        let p = out("panels.svg");
        let panels = vec![
            Panel {
                distinct: false,
                title: "attitude".into(),
                y_label: "angle [rad]".into(),
                series: vec![
                    ("phi".into(), wave(f64::sin)),
                    ("theta".into(), wave(f64::cos)),
                ],
            },
            Panel {
                distinct: false,
                title: "altitude".into(),
                y_label: "z [m]".into(),
                series: vec![("z".into(), wave(|t| 5.0 - (-t).exp()))],
            },
            Panel {
                distinct: false,
                title: "flat".into(),
                y_label: "c".into(),
                series: vec![("c".into(), vec![(0.0, 2.0), (1.0, 2.0)])],
            },
        ];
        plot_panels(&p, "case 1", &panels).unwrap();
        let s = read_svg(&p);
        assert!(s.trim_start().starts_with("<svg"));
        for text in ["case 1", "attitude", "altitude", "theta", "z [m]"] {
            assert!(s.contains(text), "missing '{text}'");
        }
    }

    #[test]
    fn non_finite_series_is_an_error_and_writes_nothing() {
        let p = out("nan.svg");
        let panels = vec![Panel {
            distinct: false,
            title: "x".into(),
            y_label: "x".into(),
            series: vec![("x".into(), vec![(0.0, 1.0), (1.0, f64::NAN)])],
        }];
        assert!(matches!(
            plot_panels(&p, "t", &panels),
            Err(PlotError::NonFinite(_))
        ));
        assert!(!p.exists());
        let panels = vec![Panel {
            distinct: false,
            title: "x".into(),
            y_label: "x".into(),
            series: vec![("x".into(), vec![(f64::INFINITY, 1.0)])],
        }];
        assert!(matches!(
            plot_panels(&p, "t", &panels),
            Err(PlotError::NonFinite(_))
        ));
        assert!(matches!(
            plot_panels(&p, "t", &[]),
            Err(PlotError::Shape(_))
        ));
    }

    #[test]
    fn heatmap_is_written_as_svg_with_missing_cells_in_the_legend() {
        let p = out("heat.svg");
        let xs: Vec<f64> = (0..12).map(|i| 0.5 + 0.25 * i as f64).collect();
        let ys: Vec<f64> = (0..8).map(|j| 0.02 + 0.02 * j as f64).collect();
        let values: Vec<Vec<Option<f64>>> = ys
            .iter()
            .map(|y| {
                xs.iter()
                    .map(|x| if x * y > 0.3 { None } else { Some(1.0 + x / y) })
                    .collect()
            })
            .collect();
        let legend = HeatmapLegend {
            value_label: "settling time [s]",
            missing_label: "diverged",
        };
        plot_heatmap(
            &p,
            "stability map",
            "wc [rad/s]",
            "tau_s [s]",
            &xs,
            &ys,
            &values,
            &legend,
        )
        .unwrap();
        let s = read_svg(&p);
        assert!(s.trim_start().starts_with("<svg"));
        for text in [
            "stability map",
            "diverged",
            "settling time [s]",
            "tau_s [s]",
        ] {
            assert!(s.contains(text), "missing '{text}'");
        }
    }

    #[test]
    fn heatmap_rejects_non_finite_values_and_bad_grids() {
        let p = out("heat-bad.svg");
        let legend = HeatmapLegend {
            value_label: "v",
            missing_label: "none",
        };
        let xs = [0.0, 1.0];
        let ys = [0.0];
        let nan = vec![vec![Some(1.0), Some(f64::NAN)]];
        assert!(matches!(
            plot_heatmap(&p, "t", "x", "y", &xs, &ys, &nan, &legend),
            Err(PlotError::NonFinite(_))
        ));
        let short = vec![vec![Some(1.0)]];
        assert!(matches!(
            plot_heatmap(&p, "t", "x", "y", &xs, &ys, &short, &legend),
            Err(PlotError::Shape(_))
        ));
        let ok = vec![vec![Some(1.0), None]];
        assert!(matches!(
            plot_heatmap(&p, "t", "x", "y", &[1.0, 0.0], &ys, &ok, &legend),
            Err(PlotError::Shape(_))
        ));
        assert!(!p.exists());
    }

    #[test]
    fn png_figures_are_drawn_with_the_embedded_font() {
        let p = out("panels.png");
        let panels = vec![Panel {
            title: "attitude".into(),
            y_label: "angle [rad]".into(),
            series: vec![("phi".into(), wave(f64::sin))],
            distinct: false,
        }];
        plot_panels(&p, "case 1", &panels).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let h = out("heat.png");
        let legend = HeatmapLegend {
            value_label: "v",
            missing_label: "none",
        };
        plot_heatmap(
            &h,
            "t",
            "x",
            "y",
            &[0.0, 1.0],
            &[0.0],
            &[vec![Some(1.0), None]],
            &legend,
        )
        .unwrap();
        assert_eq!(&std::fs::read(&h).unwrap()[..4], b"\x89PNG");
        std::fs::remove_file(&h).unwrap();
    }

    #[test]
    fn distinct_series_that_coincide_are_drawn_with_dashes_and_markers() {
        // Two identical series: with `distinct` the second is drawn in dash pieces plus markers, so it cannot hide the first.
        let draw = |distinct: bool| {
            let p = out(&format!("distinct-{distinct}.svg"));
            let panels = vec![Panel {
                title: "y".into(),
                y_label: "y".into(),
                series: vec![
                    ("case 1".into(), wave(f64::sin)),
                    ("case 3".into(), wave(f64::sin)),
                ],
                distinct,
            }];
            plot_panels(&p, "cmp", &panels).unwrap();
            read_svg(&p)
        };
        let colour = {
            let (r, g, b) = Palette99::pick(1).to_rgba().rgb();
            format!("#{r:02X}{g:02X}{b:02X}")
        };
        let plain = draw(false).matches(&colour).count();
        let styled = draw(true).matches(&colour).count();
        assert!(plain >= 1);
        assert!(
            styled > plain + 12,
            "{styled} elements of series 2 vs {plain} plain"
        );
    }
}

/// One histogram panel of a campaign figure: the values of one metric over the runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    pub title: String,
    /// X axis description, with unit.
    pub x_label: String,
    pub values: Vec<f64>,
    /// Number of bins (at least 1).
    pub bins: usize,
}

/// Writes histograms side by side (one row of panels) into `path`; a panel without values says so.
pub fn plot_histograms(path: &Path, title: &str, panels: &[Histogram]) -> Result<(), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::Shape("no panels".into()));
    }
    for p in panels {
        if p.values.iter().any(|v| !v.is_finite()) {
            return Err(PlotError::NonFinite(format!("histogram '{}'", p.title)));
        }
    }
    with_backend!(path, (WIDTH, 420), |root| draw_histograms(
        root, title, panels
    ))
}

fn draw_histograms<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Histogram],
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(draw_err)?;
    let body = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
    let areas = body.split_evenly((1, panels.len()));
    for (area, p) in areas.iter().zip(panels) {
        let (lo, hi) = p
            .values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let (lo, hi) = if lo > hi {
            (0.0, 1.0)
        } else if hi > lo {
            (lo, hi)
        } else {
            padded(lo, hi)
        };
        let bins = p.bins.max(1);
        let width = (hi - lo) / bins as f64;
        let mut counts = vec![0usize; bins];
        for v in &p.values {
            let k = (((v - lo) / width).floor() as usize).min(bins - 1);
            counts[k] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.08;
        let caption = if p.values.is_empty() {
            format!("{} (no values)", p.title)
        } else {
            format!("{} ({} runs)", p.title, p.values.len())
        };
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(lo..hi, 0.0..top)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .x_desc(p.x_label.as_str())
            .y_desc("runs")
            .draw()
            .map_err(draw_err)?;
        let fill = RGBColor(59, 82, 139).mix(0.75).filled();
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &c)| {
                let x0 = lo + k as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], fill)
            }))
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}

/// One scatter panel: named groups of points, each group with its own colour (group 0 green, 1 red, then the palette).
#[derive(Debug, Clone, PartialEq)]
pub struct Scatter {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub groups: Vec<(String, Vec<(f64, f64)>)>,
}

/// Writes scatter panels in a grid of two columns into `path`.
pub fn plot_scatter(path: &Path, title: &str, panels: &[Scatter]) -> Result<(), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::Shape("no panels".into()));
    }
    for p in panels {
        for (name, pts) in &p.groups {
            if pts.iter().any(|(x, y)| !(x.is_finite() && y.is_finite())) {
                return Err(PlotError::NonFinite(format!(
                    "group '{name}' of '{}'",
                    p.title
                )));
            }
        }
    }
    let rows = panels.len().div_ceil(2);
    with_backend!(path, (WIDTH, 380 * rows as u32 + 40), |root| draw_scatter(
        root, title, panels, rows
    ))
}

fn group_colour(k: usize) -> RGBColor {
    match k {
        0 => RGBColor(40, 150, 60),
        1 => RGBColor(210, 40, 40),
        k => {
            let c = Palette99::pick(k).to_rgba();
            RGBColor(c.0, c.1, c.2)
        }
    }
}

fn draw_scatter<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Scatter],
    rows: usize,
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(draw_err)?;
    let body = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
    let cols = if panels.len() == 1 { 1 } else { 2 };
    let areas = body.split_evenly((rows, cols));
    for (area, p) in areas.iter().zip(panels) {
        let pts = p.groups.iter().flat_map(|(_, v)| v.iter());
        let (mut xl, mut xh, mut yl, mut yh) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in pts {
            xl = xl.min(x);
            xh = xh.max(x);
            yl = yl.min(y);
            yh = yh.max(y);
        }
        let (xl, xh) = if xl > xh { (0.0, 1.0) } else { padded(xl, xh) };
        let (yl, yh) = if yl > yh { (0.0, 1.0) } else { padded(yl, yh) };
        let mut chart = ChartBuilder::on(area)
            .caption(p.title.as_str(), ("sans-serif", 15))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xl..xh, yl..yh)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .draw()
            .map_err(draw_err)?;
        for (k, (name, v)) in p.groups.iter().enumerate() {
            let c = group_colour(k);
            chart
                .draw_series(
                    v.iter()
                        .map(|&(x, y)| Circle::new((x, y), 2, c.mix(0.6).filled())),
                )
                .map_err(draw_err)?
                .label(format!("{name} ({})", v.len()))
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, c.filled()));
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}
