//! Drawing: figures described as data ([`Figure`], [`Panel`]) and rendered by one generic
//! routine on either plotters backend (PNG bitmap or SVG).

use super::{Format, PlotError};
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

/// The family every text element asks for. It is registered with plotters' `ab_glyph` font
/// table from bytes embedded in the binary (no system font lookup); an SVG names it in its
/// `font-family` attributes, so that a viewer substitutes its own sans-serif face.
const FONT: &str = "sans-serif";

static FONT_INIT: Once = Once::new();
static FONT_OK: AtomicBool = AtomicBool::new(false);

/// Registers the embedded font once per process.
pub(super) fn ensure_font() -> super::Result<()> {
    FONT_INIT.call_once(|| {
        let ok = plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok();
        FONT_OK.store(ok, Ordering::Release);
    });
    if FONT_OK.load(Ordering::Acquire) {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Colours told apart with the common colour-vision deficiencies and in greyscale print (the
/// Okabe–Ito palette: "tab10"'s red and green are one colour to a deuteranope), and the
/// assist contour's light grey.
pub(super) const BLUE_: RGBColor = RGBColor(0, 114, 178);
pub(super) const ORANGE_: RGBColor = RGBColor(230, 159, 0);
pub(super) const GREEN_: RGBColor = RGBColor(0, 158, 115);
/// Vermillion: the compared run, against this run's blue.
pub(super) const RED_: RGBColor = RGBColor(213, 94, 0);
pub(super) const PURPLE_: RGBColor = RGBColor(204, 121, 167);
pub(super) const SKY_: RGBColor = RGBColor(86, 180, 233);
pub(super) const PALETTE: [RGBColor; 6] = [BLUE_, ORANGE_, GREEN_, RED_, PURPLE_, SKY_];
/// Event marks: dark enough to read, lighter than the data.
const MARK: RGBColor = RGBColor(90, 90, 90);
const CONTOUR: RGBColor = RGBColor(150, 150, 150);
const GRID: RGBColor = RGBColor(232, 232, 232);
const GRID_BOLD: RGBColor = RGBColor(205, 205, 205);

/// One line of a chart.
pub(super) struct Series {
    pub label: String,
    pub color: RGBColor,
    /// Already decimated and finite.
    pub points: Vec<(f64, f64)>,
}

/// A planar path chart (equal x/y scales) or a time-series chart.
pub(super) enum Panel {
    Path {
        title: String,
        series: Vec<Series>,
        /// The assist contour (or the grasped object), drawn dashed in light grey, and its
        /// legend.
        contour: Option<Vec<(f64, f64)>>,
        contour_label: &'static str,
        /// The axes' descriptions ([`METRES`] for the thesis' task spaces).
        axes: [&'static str; 2],
    },
    Time {
        title: String,
        y_desc: String,
        series: Vec<Series>,
        log: bool,
        /// What happened when (assist toggled, reconfigured, the safe state…): a thin vertical
        /// line and its name at each.
        marks: Vec<Mark>,
    },
}

/// Something that happened at time `t` (s), marked on a time chart.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Mark {
    pub t: f64,
    pub label: String,
}

/// Axes of a path in the plane of the thesis' task spaces.
pub(super) const METRES: [&str; 2] = ["x (m)", "y (m)"];

/// A whole image: one panel, or several in a grid under a common title.
pub(super) struct Figure {
    pub size: (u32, u32),
    pub title: Option<String>,
    pub cols: usize,
    pub panels: Vec<Panel>,
}

/// Sizes (pixels) that scale with the figure.
#[derive(Clone, Copy)]
struct Sizes {
    title: u32,
    axis_desc: u32,
    tick: u32,
    legend: u32,
    margin: u32,
    x_label_area: u32,
    y_label_area: u32,
    /// Drawing on a bitmap (see [`Polyline`]).
    raster: bool,
}

const FULL: Sizes = Sizes {
    title: 26,
    axis_desc: 20,
    tick: 16,
    legend: 17,
    margin: 18,
    x_label_area: 62,
    y_label_area: 96,
    raster: false,
};
const SMALL: Sizes = Sizes {
    title: 22,
    axis_desc: 18,
    tick: 15,
    legend: 15,
    margin: 14,
    x_label_area: 56,
    y_label_area: 92,
    raster: false,
};

/// Why plotters could not draw: its message. Its errors are generic over the backend (and
/// their causes only in their text), so the text is what is kept.
pub(super) struct Failed(String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for Failed {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Failed(e.to_string())
    }
}

/// Renders `fig` to `path` in `format`.
pub(super) fn render(fig: &Figure, path: &Path, format: Format) -> super::Result<()> {
    ensure_font()?;
    let drawn = match format {
        Format::Png => {
            let root = BitMapBackend::new(path, fig.size).into_drawing_area();
            draw_figure(&root, fig, true).and_then(|()| Ok(root.present()?))
        }
        Format::Svg => {
            let root = SVGBackend::new(path, fig.size).into_drawing_area();
            draw_figure(&root, fig, false).and_then(|()| Ok(root.present()?))
        }
    };
    drawn.map_err(|Failed(why)| PlotError::Draw { path: path.to_path_buf(), why })
}

fn draw_figure<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure, raster: bool) -> Result<(), Failed> {
    root.fill(&WHITE)?;
    // A little room above the first title (glyphs may rise above plotters' text box).
    let top = root.margin(8, 0, 0, 0);
    let area = match &fig.title {
        Some(t) => top.titled(t, (FONT, FULL.title + 4))?.margin(6, 0, 0, 0),
        None => top,
    };
    if fig.panels.len() <= 1 {
        if let Some(p) = fig.panels.first() {
            draw_panel(&area, p, Sizes { raster, ..FULL })?;
        }
        return Ok(());
    }
    let cols = fig.cols.max(1);
    let rows = fig.panels.len().div_ceil(cols);
    for (cell, panel) in area.split_evenly((rows, cols)).iter().zip(&fig.panels) {
        draw_panel(cell, panel, Sizes { raster, ..SMALL })?;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel, sz: Sizes) -> Result<(), Failed> {
    match panel {
        Panel::Path { title, series, contour, contour_label, axes } => {
            draw_path(area, title, series, (contour.as_deref(), contour_label), *axes, sz)
        }
        Panel::Time { title, y_desc, series, log, marks } => draw_time(area, title, y_desc, series, *log, marks, sz),
    }
}

/// A closed interval of data values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Span {
    pub lo: f64,
    pub hi: f64,
}

impl Span {
    fn of(values: impl Iterator<Item = f64>) -> Option<Self> {
        values.filter(|v| v.is_finite()).fold(None, |acc: Option<Span>, v| match acc {
            None => Some(Span { lo: v, hi: v }),
            Some(s) => Some(Span { lo: s.lo.min(v), hi: s.hi.max(v) }),
        })
    }

    /// Widened by `frac` of its length on each side; a degenerate span gets a width.
    fn padded(self, frac: f64) -> Self {
        let w = self.hi - self.lo;
        if w > 1e-12 * self.lo.abs().max(self.hi.abs()) && w > f64::MIN_POSITIVE {
            Span { lo: self.lo - frac * w, hi: self.hi + frac * w }
        } else {
            let d = (0.1 * self.lo.abs()).max(1e-6);
            Span { lo: self.lo - d, hi: self.hi + d }
        }
    }

    fn mid(self) -> f64 {
        0.5 * (self.lo + self.hi)
    }

    fn len(self) -> f64 {
        self.hi - self.lo
    }
}

/// Ranges with the same data units per pixel on both axes, covering `x` and `y`, for a
/// plotting area of `w`×`h` pixels.
pub(super) fn equal_aspect(x: Span, y: Span, (w, h): (u32, u32)) -> (Span, Span) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let per_px = (x.len() / w).max(y.len() / h);
    let (hx, hy) = (0.5 * per_px * w, 0.5 * per_px * h);
    (Span { lo: x.mid() - hx, hi: x.mid() + hx }, Span { lo: y.mid() - hy, hi: y.mid() + hy })
}

/// Whether a polyline ends where it starts (to a nanometre).
fn is_closed(c: &[(f64, f64)]) -> bool {
    match (c.first(), c.last()) {
        (Some(a), Some(b)) if c.len() > 2 => (a.0 - b.0).abs().max((a.1 - b.1).abs()) < 1e-9,
        _ => false,
    }
}

/// The part of the segment a–b inside the box `x` × `y` (Liang–Barsky), if any.
fn clip_segment(a: (f64, f64), b: (f64, f64), x: Span, y: Span) -> Option<((f64, f64), (f64, f64))> {
    let d = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-d.0, a.0 - x.lo), (d.0, x.hi - a.0), (-d.1, a.1 - y.lo), (d.1, y.hi - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    let at = |t: f64| (a.0 + t * d.0, a.1 + t * d.1);
    (t0 < t1).then_some((at(t0), at(t1)))
}

/// Tick labels of a linear axis over `span`: as many decimals as its label step needs, no
/// "-0", scientific notation for very small or large values.
fn linear_label(span: Span, labels: usize) -> impl Fn(&f64) -> String {
    let big = span.lo.abs().max(span.hi.abs());
    let step = label_step(span, labels);
    let scientific = big >= 1e5 || (step > 0.0 && step < 1e-5);
    let decimals = if step > 0.0 { (-step.log10().floor()).clamp(0.0, 6.0) as usize } else { 2 };
    move |v: &f64| {
        let text = if scientific { format!("{v:.2e}") } else { format!("{v:.decimals$}") };
        match text.strip_prefix('-') {
            Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
            _ => text,
        }
    }
}

/// The label step plotters picks for `span` with at most `labels` labels, found as plotters'
/// `compute_f64_key_points` finds it: from 10ᵏ ≤ the span it refines by 2, 5 and 10 while the
/// labels that fall on multiples of the step *inside the span* stay few enough. Counting only
/// the multiples inside (not span / step) lets it go one notch finer than span / step ≤ labels
/// would, and the labels' decimals must follow the step it takes.
fn label_step(span: Span, labels: usize) -> f64 {
    let (lo, hi) = (span.lo.min(span.hi), span.lo.max(span.hi));
    if !(lo.is_finite() && hi.is_finite() && hi - lo > f64::EPSILON) || labels == 0 {
        return 0.0;
    }
    let rem = |a: f64, b: f64| {
        let r = a - (a / b).floor() * b;
        if (r - b).abs() < f64::EPSILON {
            0.0
        } else {
            r
        }
    };
    let mut scale = 10f64.powf((hi - lo).log10().floor());
    if 1 + ((hi - lo) / scale).floor() as usize > labels {
        scale *= 10.0;
    }
    // Bounded: each round divides the step by 10, and a step below the span's 1e-12 would have
    // far more than `labels` multiples in it.
    for _ in 0..40 {
        let old = scale;
        for nxt in [2.0, 5.0, 10.0] {
            let step = old / nxt;
            let mut left = lo - rem(lo, step);
            if left < lo {
                left += step;
            }
            let right = hi - rem(hi, step);
            if (1.0 + (right - left) / step).round() as usize > labels {
                return scale;
            }
            scale = step;
        }
    }
    scale
}

/// Draws the series `$s` 2 px wide, labelled in the legend: natively on vector output, with
/// [`raster_line`] on a bitmap.
macro_rules! draw_line {
    ($chart:expr, $s:expr, $raster:expr) => {{
        let s: &Series = $s;
        let anno = if $raster {
            raster_line($chart.plotting_area(), s)?;
            $chart.draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
        } else {
            $chart.draw_series(LineSeries::new(s.points.iter().copied(), s.color.stroke_width(2)))?
        };
        anno.label(s.label.as_str()).legend(legend_line(s.color));
    }};
}

/// A 2-px line on a bitmap, drawn pixel by pixel with a 2×2 brush along Bresenham lines.
///
/// Plotters fills a wide line as one polygon, which leaves gaps wherever the line turns back
/// sharply (spikes, chattering forces), and its anti-aliased 1-px lines look dotted when
/// made of many short segments; this brush has neither problem.
fn raster_line<DB: DrawingBackend, CT: CoordTranslate<From = (f64, f64)>>(
    area: &DrawingArea<DB, CT>,
    s: &Series,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let base = area.get_base_pixel();
    let pixels = area.strip_coord_spec();
    let mut prev: Option<(i32, i32)> = None;
    for p in &s.points {
        let b = area.map_coordinate(p);
        let q = (b.0 - base.0, b.1 - base.1);
        if prev == Some(q) {
            continue;
        }
        brush_segment(&pixels, prev.unwrap_or(q), q, &s.color)?;
        prev = Some(q);
    }
    Ok(())
}

fn brush_segment<DB: DrawingBackend>(
    pixels: &DrawingArea<DB, Shift>,
    from: (i32, i32),
    to: (i32, i32),
    color: &RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (dx, dy) = ((to.0 - from.0).abs(), -(to.1 - from.1).abs());
    let (sx, sy) = ((to.0 - from.0).signum(), (to.1 - from.1).signum());
    let (mut x, mut y, mut err) = (from.0, from.1, dx + dy);
    loop {
        for (ox, oy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            pixels.draw_pixel((x + ox, y + oy), color)?;
        }
        if (x, y) == to {
            return Ok(());
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

fn legend_line(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new([(x, y), (x + 22, y)], color.stroke_width(3))
}

fn draw_path<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[Series],
    (contour, contour_label): (Option<&[(f64, f64)]>, &str),
    axes: [&str; 2],
    sz: Sizes,
) -> Result<(), Failed> {
    let area = area.titled(title, (FONT, sz.title))?;
    let mut builder = ChartBuilder::on(&area);
    builder
        .margin(sz.margin)
        .margin_right(sz.margin + 10)
        .x_label_area_size(sz.x_label_area)
        .y_label_area_size(sz.y_label_area);
    // The plotting area's pixel size, to make metres per pixel equal on both axes (the
    // probe chart draws nothing).
    let px = builder.build_cartesian_2d(0f64..1f64, 0f64..1f64)?.plotting_area().dim_in_pixel();

    // A closed contour is framed with the data; an open one (a straight guide, drawn as a
    // long segment) is clipped to the data's frame instead.
    let closed = contour.is_some_and(is_closed);
    let framed = contour.filter(|_| closed);
    let all = || series.iter().flat_map(|s| s.points.iter()).chain(framed.into_iter().flatten());
    let xs = Span::of(all().map(|p| p.0)).unwrap_or(Span { lo: -1.0, hi: 1.0 });
    let ys = Span::of(all().map(|p| p.1)).unwrap_or(Span { lo: -1.0, hi: 1.0 });
    let (xr, yr) = equal_aspect(xs.padded(0.06), ys.padded(0.06), px);
    let mut chart = builder.build_cartesian_2d(xr.lo..xr.hi, yr.lo..yr.hi)?;
    let (x_fmt, y_fmt) = (linear_label(xr, 10), linear_label(yr, 10));
    chart
        .configure_mesh()
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .max_light_lines(4)
        .x_desc(axes[0])
        .y_desc(axes[1])
        .axis_desc_style((FONT, sz.axis_desc))
        .label_style((FONT, sz.tick))
        .bold_line_style(GRID_BOLD)
        .light_line_style(GRID)
        .x_labels(10)
        .y_labels(10)
        .draw()?;

    let clipped: Option<Vec<(f64, f64)>> = contour.map(|c| {
        if closed {
            c.to_vec()
        } else {
            c.windows(2).filter_map(|w| clip_segment(w[0], w[1], xr, yr)).flat_map(|(a, b)| [a, b]).collect()
        }
    });
    if let Some(c) = clipped.as_deref().filter(|c| c.len() >= 2) {
        chart
            .draw_series(DashedLineSeries::new(c.iter().copied(), 9, 6, CONTOUR.stroke_width(2)))?
            .label(contour_label)
            .legend(|(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new([(0, 0), (9, 0)], CONTOUR.stroke_width(3))
                    + PathElement::new([(14, 0), (22, 0)], CONTOUR.stroke_width(3))
            });
    }
    for s in series {
        draw_line!(chart, s, sz.raster);
    }
    // The start of each path: a filled dot in the path's colour, ringed in black.
    let mut starts = series.iter().filter_map(|s| s.points.first().map(|p| (*p, s.color))).peekable();
    if starts.peek().is_some() {
        let dots: Vec<_> = starts.collect();
        chart.draw_series(dots.iter().map(|(p, c)| Circle::new(*p, 6, c.filled())))?;
        chart
            .draw_series(dots.iter().map(|(p, _)| Circle::new(*p, 7, BLACK.stroke_width(2))))?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 11, y), 6, BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.6))
        .label_font((FONT, sz.legend))
        .draw()?;
    Ok(())
}

/// Tick labels of a log axis: 1e-3, 2e-3, …
fn log_label(v: &f64) -> String {
    format!("{v:.0e}")
}

fn draw_time<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    y_desc: &str,
    series: &[Series],
    log: bool,
    marks: &[Mark],
    sz: Sizes,
) -> Result<(), Failed> {
    let area = area.titled(title, (FONT, sz.title))?;
    let mut builder = ChartBuilder::on(&area);
    builder
        .margin(sz.margin)
        .margin_right(sz.margin + 10)
        .x_label_area_size(sz.x_label_area)
        .y_label_area_size(sz.y_label_area);
    let all = || series.iter().flat_map(|s| s.points.iter());
    let ts = Span::of(all().map(|p| p.0)).unwrap_or(Span { lo: 0.0, hi: 1.0 });
    let ts = if ts.len() > 0.0 { ts } else { ts.padded(0.0) };
    let t_fmt = linear_label(ts, 10);

    macro_rules! finish {
        ($chart:expr, $formatter:expr, $y_lo:expr, $y_hi:expr, $label_at:expr) => {{
            let mut chart = $chart;
            let mut mesh = chart.configure_mesh();
            mesh.x_label_formatter(&t_fmt)
                .max_light_lines(4)
                .x_desc("t (s)")
                .y_desc(y_desc)
                .axis_desc_style((FONT, sz.axis_desc))
                .label_style((FONT, sz.tick))
                .bold_line_style(GRID_BOLD)
                .light_line_style(GRID)
                .x_labels(10)
                .y_labels(8);
            if let Some(f) = $formatter {
                mesh.y_label_formatter(f);
            }
            mesh.draw()?;
            // Under the data: a mark explains a change, it does not hide it. Names alternate
            // between two rows so that marks close together stay readable.
            for (i, m) in marks.iter().filter(|m| ts.lo <= m.t && m.t <= ts.hi).enumerate() {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(m.t, $y_lo), (m.t, $y_hi)],
                    MARK.mix(0.7).stroke_width(1),
                )))?;
                let style = (FONT, sz.tick.saturating_sub(3)).into_font().color(&MARK);
                chart.draw_series(std::iter::once(Text::new(m.label.clone(), (m.t, $label_at(i % 2)), style)))?;
            }
            for s in series {
                draw_line!(chart, s, sz.raster);
            }
            // A single series is named by the y axis already.
            if series.len() > 1 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK.mix(0.6))
                    .label_font((FONT, sz.legend))
                    .draw()?;
            }
        }};
    }

    if log {
        // Values are positive here (the caller clamps them to a floor); give the axis a
        // little room in log space.
        let ys = Span::of(all().map(|p| p.1).filter(|v| *v > 0.0)).unwrap_or(Span { lo: 1e-12, hi: 1.0 });
        let (lo, hi) = if ys.hi > ys.lo { (ys.lo / 1.5, ys.hi * 1.5) } else { (ys.lo / 10.0, ys.hi * 10.0) };
        let chart = builder.build_cartesian_2d(ts.lo..ts.hi, (lo..hi).log_scale())?;
        let fmt: &dyn Fn(&f64) -> String = &log_label;
        // Label rows a little below the top, in log space.
        let at = |row: usize| hi * (lo / hi).powf(0.02 + 0.05 * row as f64);
        finish!(chart, Some(fmt), lo, hi, at);
    } else {
        let ys = Span::of(all().map(|p| p.1)).unwrap_or(Span { lo: -1.0, hi: 1.0 }).padded(0.05);
        let chart = builder.build_cartesian_2d(ts.lo..ts.hi, ys.lo..ys.hi)?;
        let y_fmt = linear_label(ys, 8);
        let fmt: &dyn Fn(&f64) -> String = &y_fmt;
        let at = |row: usize| ys.hi - ys.len() * (0.02 + 0.05 * row as f64);
        finish!(chart, Some(fmt), ys.lo, ys.hi, at);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_aspect_gives_the_same_units_per_pixel_on_both_axes() {
        for (x, y, px) in [
            (Span { lo: 0.3, hi: 0.7 }, Span { lo: -0.4, hi: 0.0 }, (1000, 600)),
            (Span { lo: 0.0, hi: 10.0 }, Span { lo: 0.0, hi: 1.0 }, (500, 800)),
        ] {
            let (xr, yr) = equal_aspect(x, y, px);
            let (ux, uy) = (xr.len() / px.0 as f64, yr.len() / px.1 as f64);
            assert!((ux - uy).abs() < 1e-12 * ux, "{ux} vs {uy}");
            assert!(xr.lo <= x.lo && xr.hi >= x.hi && yr.lo <= y.lo && yr.hi >= y.hi);
        }
    }

    #[test]
    fn linear_labels_have_enough_decimals_and_no_negative_zero() {
        let f = linear_label(Span { lo: -0.45, hi: 0.02 }, 10);
        assert_eq!(f(&-1e-17), "0.00");
        assert_eq!(f(&-0.15), "-0.15");
        let p = linear_label(Span { lo: 0.1, hi: 0.9 }, 10);
        assert_eq!(p(&0.3), "0.3");
        let t = linear_label(Span { lo: 0.0, hi: 20.0 }, 10);
        assert_eq!(t(&4.0), "4");
        let tiny = linear_label(Span { lo: 0.0, hi: 2e-6 }, 10);
        assert_eq!(tiny(&1e-6), "1.00e-6");
        assert_eq!(label_step(Span { lo: 0.1, hi: 0.9 }, 10), 0.1);
        // Not the finest step that fits (2 would give 11 labels): plotters refines 10 by 2, 5
        // and 10 from the same start, and stops at the first too fine, so 5.
        assert_eq!(label_step(Span { lo: 0.0, hi: 20.0 }, 10), 5.0);
        assert_eq!(label_step(Span { lo: 0.5, hi: 0.5 }, 10), 0.0);
        // 0.1 to 4.4 with 8 labels: span / 0.5 = 8.6 labels, too many by that count, but only
        // 0.5, 1.0, …, 4.0 (eight) fall inside, so plotters labels every 0.5 — and the labels
        // need a decimal (they read 0, 1, 2, 2, 3, 4, … when the step was taken to be 1).
        let step = label_step(Span { lo: 0.1, hi: 4.4 }, 8);
        assert_eq!(step, 0.5, "the step plotters labels 0.1…4.4 with");
        let f = linear_label(Span { lo: 0.1, hi: 4.4 }, 8);
        assert_eq!((f(&3.5), f(&4.0)), ("3.5".to_string(), "4.0".to_string()), "3.5 must not read 4");
    }

    #[test]
    fn circles_and_ellipses_are_closed_lines_are_not() {
        use teleop_core::laws::field::Contour;
        let pts = |c: Contour| -> Vec<(f64, f64)> { c.polyline(360).into_iter().map(|p| (p[0], p[1])).collect() };
        assert!(is_closed(&pts(Contour::Circle { centre: [0.5, -0.2], radius: 0.2 })));
        assert!(is_closed(&pts(Contour::Ellipse { centre: [0.5, -0.2], semi_axes: [0.3, 0.1], angle: 0.5 })));
        assert!(!is_closed(&pts(Contour::Line { point: [0.5, -0.2], direction: [1.0, 1.0] })));
    }

    #[test]
    fn open_contours_are_clipped_to_the_frame() {
        let (x, y) = (Span { lo: 0.0, hi: 1.0 }, Span { lo: 0.0, hi: 1.0 });
        let (a, b) = clip_segment((-1.0, 0.5), (2.0, 0.5), x, y).unwrap();
        assert_eq!((a, b), ((0.0, 0.5), (1.0, 0.5)));
        assert!(clip_segment((-1.0, 2.0), (2.0, 2.0), x, y).is_none());
        let (a, b) = clip_segment((0.2, 0.2), (0.4, 0.6), x, y).unwrap();
        assert_eq!((a, b), ((0.2, 0.2), (0.4, 0.6)));
    }

    #[test]
    fn degenerate_spans_get_a_width() {
        let s = Span::of([0.5, 0.5].into_iter()).unwrap().padded(0.05);
        assert!(s.len() > 0.0);
        let z = Span::of([0.0].into_iter()).unwrap().padded(0.05);
        assert!(z.len() > 0.0);
        assert_eq!(Span::of([f64::NAN].into_iter()), None);
    }
}
