//! Drawing of the report's figures, as SVG text and PNG bytes, from a small
//! description (`Chart`: a grid of panels, each with lines, standard-error
//! bands and an optional right-hand axis, plus one legend for the whole
//! figure). The same drawing code runs on both plotters backends, so the SVG
//! and the PNG always show the same picture.
//!
//! Text needs font metrics even for SVG (plotters measures labels to lay
//! out axes and legends), and glyphs for the PNG. Both come from DejaVu
//! Sans compiled into the binary by the `dejavu` crate and handed to
//! plotters' `ab_glyph` renderer, so drawing depends on no system font,
//! fontconfig or freetype, and reads no file.

use plotters::coord::Shift;
use plotters::prelude::*;
pub(crate) use plotters::style::RGBColor;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};
use std::sync::Once;

/// The family name every text style below asks for; registered once.
const FAMILY: &str = "sans-serif";

const PANEL_W: u32 = 560;
const PANEL_H: u32 = 400;
const TITLE_H: u32 = 56;
const LEGEND_H: u32 = 52;

/// Okabe–Ito colours: distinguishable with the common colour-vision
/// deficiencies and in greyscale print.
pub(crate) const BLUE: RGBColor = RGBColor(0, 114, 178);
pub(crate) const ORANGE: RGBColor = RGBColor(230, 159, 0);
pub(crate) const GREEN: RGBColor = RGBColor(0, 158, 115);
pub(crate) const VERMILLION: RGBColor = RGBColor(213, 94, 0);
pub(crate) const PURPLE: RGBColor = RGBColor(204, 121, 167);
pub(crate) const GREY: RGBColor = RGBColor(90, 90, 90);

/// One line of a panel: points `(x, mean, sem)`, drawn as a line with
/// markers and, where `band`, a shaded mean ± sem band.
#[derive(Clone, Debug)]
pub(crate) struct Series {
    pub color: RGBColor,
    pub dashed: bool,
    pub band: bool,
    /// Plot against the panel's right-hand axis.
    pub secondary: bool,
    pub points: Vec<(f64, f64, f64)>,
}

/// The right-hand axis of a panel.
#[derive(Clone, Debug)]
pub(crate) struct Axis2 {
    pub label: String,
    pub range: (f64, f64),
}

#[derive(Clone, Debug)]
pub(crate) struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Fixed left-axis range; `None` fits the primary series.
    pub y_range: Option<(f64, f64)>,
    pub y2: Option<Axis2>,
    pub series: Vec<Series>,
}

#[derive(Clone, Debug)]
pub(crate) struct LegendEntry {
    pub label: String,
    pub color: RGBColor,
    pub dashed: bool,
}

#[derive(Clone, Debug)]
pub(crate) struct Chart {
    pub title: String,
    pub cols: usize,
    pub panels: Vec<Panel>,
    pub legend: Vec<LegendEntry>,
}

/// One heatmap over two lattice components: cells shaded by a value in
/// [0, 1] (0 is white: nothing there), some outlined.
#[derive(Clone, Debug)]
pub(crate) struct HeatPanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// The lattice values along each axis, in order.
    pub x_ticks: Vec<String>,
    pub y_ticks: Vec<String>,
    /// Row-major, `y_ticks.len()` rows of `x_ticks.len()` cells: the shade
    /// and whether the cell is outlined.
    pub cells: Vec<(f64, bool)>,
}

/// A grid of heatmaps with one line of explanation under them.
#[derive(Clone, Debug)]
pub(crate) struct HeatChart {
    pub title: String,
    pub cols: usize,
    pub panels: Vec<HeatPanel>,
    pub note: String,
}

/// What `render` draws: line charts or heatmaps.
pub(crate) trait Drawing {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

fn grid_size(cols: usize, panels: usize, panel: (u32, u32)) -> (u32, u32) {
    let cols = cols.max(1);
    let rows = panels.div_ceil(cols).max(1);
    (panel.0 * cols as u32, TITLE_H + panel.1 * rows as u32 + LEGEND_H)
}

impl Drawing for Chart {
    fn size(&self) -> (u32, u32) {
        grid_size(self.cols, self.panels.len(), (PANEL_W, PANEL_H))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        draw(root, self)
    }
}

const HEAT_W: u32 = 340;
const HEAT_H: u32 = 330;

impl Drawing for HeatChart {
    fn size(&self) -> (u32, u32) {
        grid_size(self.cols, self.panels.len(), (HEAT_W, HEAT_H))
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let (w, h) = root.dim_in_pixel();
        let (title, rest) = root.split_vertically(TITLE_H);
        let (grid, note) = rest.split_vertically(h - TITLE_H - LEGEND_H);
        draw_title(&title, &self.title, w)?;
        let cols = self.cols.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        for (panel, area) in self.panels.iter().zip(grid.split_evenly((rows, cols))) {
            draw_heat(&area, panel)?;
        }
        let (nw, nh) = note.dim_in_pixel();
        note.draw(&Text::new(
            self.note.clone(),
            (nw as i32 / 2, nh as i32 / 2),
            TextStyle::from((FAMILY, 16).into_font()).pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
        root.present()?;
        Ok(())
    }
}

/// White for 0, then light to dark blue as the shade rises to 1.
fn shade_color(v: f64) -> RGBColor {
    if v <= 0.0 || !v.is_finite() {
        return WHITE;
    }
    let t = v.min(1.0);
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * t).round() as u8;
    RGBColor(mix(214, 8), mix(230, 48), mix(244, 107))
}

fn draw_heat<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &HeatPanel) -> DrawResult<DB> {
    let (nx, ny) = (p.x_ticks.len(), p.y_ticks.len());
    let mut ch = ChartBuilder::on(area)
        .caption(&p.title, (FAMILY, 18))
        .margin(6)
        .x_label_area_size(42)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5..nx as f64 - 0.5, -0.5..ny as f64 - 0.5)?;
    let label = |ticks: &[String], v: f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 {
            ticks.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    let xfmt = |v: &f64| label(&p.x_ticks, *v);
    let yfmt = |v: &f64| label(&p.y_ticks, *v);
    ch.configure_mesh()
        .disable_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .x_labels(nx.max(1) * 2 + 1)
        .y_labels(ny.max(1) * 2 + 1)
        .x_label_formatter(&xfmt)
        .y_label_formatter(&yfmt)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 14))
        .draw()?;
    let at = |i: usize| ((i % nx.max(1)) as f64, (i / nx.max(1)) as f64);
    ch.draw_series(p.cells.iter().enumerate().map(|(i, &(v, _))| {
        let (x, y) = at(i);
        Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], shade_color(v).filled())
    }))?;
    ch.draw_series(p.cells.iter().enumerate().filter(|(_, c)| c.1).map(|(i, _)| {
        let (x, y) = at(i);
        Rectangle::new(
            [(x - 0.42, y - 0.42), (x + 0.42, y + 0.42)],
            BLACK.stroke_width(2),
        )
    }))?;
    Ok(())
}

fn draw_title<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, w: u32) -> DrawResult<DB> {
    area.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, TITLE_H as i32 / 2 + 4),
        TextStyle::from((FAMILY, 26).into_font().style(FontStyle::Bold))
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))
}

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font shipped by the crate; should
        // registration ever fail, drawing text reports a font error and
        // `render` returns it rather than panicking.
        let _ = register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular());
        let _ = register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// The figure as SVG text and PNG bytes (8-bit RGB), or the drawing error.
pub(crate) fn render(chart: &impl Drawing) -> Result<(String, Vec<u8>), String> {
    register_fonts();
    let (w, h) = chart.size();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        chart.draw(&root).map_err(|e| format!("SVG: {e}"))?;
    }
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        chart.draw(&root).map_err(|e| format!("bitmap: {e}"))?;
    }
    Ok((svg, encode_png(&rgb, w, h)?))
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| format!("PNG: {e}"))?;
    writer.write_image_data(rgb).map_err(|e| format!("PNG: {e}"))?;
    writer.finish().map_err(|e| format!("PNG: {e}"))?;
    Ok(out)
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, chart: &Chart) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let (w, h) = root.dim_in_pixel();
    let (title, rest) = root.split_vertically(TITLE_H);
    let (grid, legend) = rest.split_vertically(h - TITLE_H - LEGEND_H);
    draw_title(&title, &chart.title, w)?;
    let cols = chart.cols.max(1);
    let rows = chart.panels.len().div_ceil(cols).max(1);
    for (panel, area) in chart.panels.iter().zip(grid.split_evenly((rows, cols))) {
        draw_panel(&area, panel)?;
    }
    draw_legend(&legend, &chart.legend)?;
    root.present()?;
    Ok(())
}

/// The range of the points (with their bands), padded so lines do not sit
/// on the frame; a degenerate range is widened around its value.
fn fit(values: impl Iterator<Item = (f64, f64)>, pad_frac: f64) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
            (lo.min(a), hi.max(b))
        });
    if lo > hi {
        return None;
    }
    let span = hi - lo;
    if span <= 1e-12 {
        let d = if lo.abs() > 1.0 { lo.abs() * 0.1 } else { 1.0 };
        return Some((lo - d, hi + d));
    }
    Some((lo - span * pad_frac, hi + span * pad_frac))
}

/// Tick labels with as many decimals as the axis span needs.
fn tick(v: f64, span: f64) -> String {
    let s = if span >= 20.0 {
        format!("{v:.0}")
    } else if span >= 2.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    };
    // "-0" reads as a glitch on an axis.
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult<DB> {
    let xs = p.series.iter().flat_map(|s| s.points.iter().map(|q| (q.0, q.0)));
    let (x0, x1) = match fit(xs, 0.0) {
        Some((a, b)) if b - a > 1e-9 => {
            // Budgets: a little air on both sides so end markers show.
            let pad = (b - a) * 0.03;
            (a - pad, b + pad)
        }
        Some((a, b)) => (a, b),
        None => (0.0, 1.0),
    };
    let extents: Vec<(f64, f64)> = p
        .series
        .iter()
        .filter(|s| !s.secondary)
        .flat_map(|s| {
            let e = if s.band { 1.0 } else { 0.0 };
            s.points.iter().map(move |q| (q.1 - e * q.2, q.1 + e * q.2))
        })
        .collect();
    let (y0, y1) = p
        .y_range
        .or_else(|| fit(extents.into_iter(), 0.08))
        .unwrap_or((0.0, 1.0));
    let (z0, z1) = p.y2.as_ref().map(|a| a.range).unwrap_or((0.0, 1.0));

    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&p.title, (FAMILY, 20))
        .margin_top(6)
        .margin_left(8)
        .margin_right(if p.y2.is_some() { 14 } else { 20 })
        .margin_bottom(4)
        .x_label_area_size(48)
        .y_label_area_size(72);
    if p.y2.is_some() {
        builder.right_y_label_area_size(64);
    }
    let mut ch = builder
        .build_cartesian_2d(x0..x1, y0..y1)?
        .set_secondary_coord(x0..x1, z0..z1);
    let (yspan, zspan) = (y1 - y0, z1 - z0);
    let yfmt = |v: &f64| tick(*v, yspan);
    let xfmt = |v: &f64| format!("{v:.0}");
    ch.configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&xfmt)
        .y_label_formatter(&yfmt)
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 16))
        .bold_line_style(RGBColor(220, 220, 220))
        .light_line_style(RGBColor(244, 244, 244))
        .draw()?;
    if let Some(ax) = &p.y2 {
        let zfmt = |v: &f64| tick(*v, zspan);
        ch.configure_secondary_axes()
            .y_desc(ax.label.as_str())
            .y_labels(6)
            .y_label_formatter(&zfmt)
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 16))
            .draw()?;
    }

    if p.series.iter().all(|s| s.points.is_empty()) {
        area.draw(&Text::new(
            "no data",
            (area.dim_in_pixel().0 as i32 / 2, area.dim_in_pixel().1 as i32 / 2),
            TextStyle::from((FAMILY, 20).into_font())
                .color(&GREY)
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
        return Ok(());
    }

    // Bands first, so every line stays visible on top of every band.
    for s in p.series.iter().filter(|s| s.band && s.points.len() > 1) {
        let mut poly: Vec<(f64, f64)> = s.points.iter().map(|q| (q.0, q.1 + q.2)).collect();
        poly.extend(s.points.iter().rev().map(|q| (q.0, q.1 - q.2)));
        let shape = Polygon::new(poly, s.color.mix(0.22).filled());
        if s.secondary {
            ch.draw_secondary_series(std::iter::once(shape))?;
        } else {
            ch.draw_series(std::iter::once(shape))?;
        }
    }
    for s in &p.series {
        let pts: Vec<(f64, f64)> = s.points.iter().map(|q| (q.0, q.1)).collect();
        let style = s.color.stroke_width(if s.dashed { 2 } else { 3 });
        // A single budget has no line to draw; its marker and error bar
        // still show the value.
        if s.secondary {
            if s.dashed {
                ch.draw_secondary_series(DashedLineSeries::new(pts.clone(), 8, 5, style))?;
            } else {
                ch.draw_secondary_series(LineSeries::new(pts.clone(), style))?;
            }
            ch.draw_secondary_series(error_bars(s))?;
            ch.draw_secondary_series(markers(s))?;
        } else {
            if s.dashed {
                ch.draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))?;
            } else {
                ch.draw_series(LineSeries::new(pts.clone(), style))?;
            }
            ch.draw_series(error_bars(s))?;
            ch.draw_series(markers(s))?;
        }
    }
    Ok(())
}

/// Point markers: a filled dot per budget. Many budgets make dots merge
/// into a beaded line, so they shrink, and a dashed line (whose dashes are
/// its identity in the legend) drops them.
fn markers(s: &Series) -> Vec<Circle<(f64, f64), i32>> {
    let many = s.points.len() > 12;
    if many && s.dashed {
        return Vec::new();
    }
    let r = if many { 3 } else { 4 };
    s.points
        .iter()
        .map(|q| Circle::new((q.0, q.1), r, s.color.filled()))
        .collect()
}

/// A vertical error bar for a series with one point, where no band can be
/// drawn; empty otherwise.
fn error_bars(s: &Series) -> Vec<PathElement<(f64, f64)>> {
    if !(s.band && s.points.len() == 1) {
        return Vec::new();
    }
    s.points
        .iter()
        .filter(|q| q.2 > 0.0)
        .map(|q| PathElement::new(vec![(q.0, q.1 - q.2), (q.0, q.1 + q.2)], s.color.stroke_width(2)))
        .collect()
}

fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, items: &[LegendEntry]) -> DrawResult<DB> {
    if items.is_empty() {
        return Ok(());
    }
    let style = TextStyle::from((FAMILY, 17).into_font());
    let (seg, gap, sep) = (34i32, 8i32, 30i32);
    let widths: Vec<i32> = items
        .iter()
        .map(|e| area.estimate_text_size(&e.label, &style).map(|(w, _)| w as i32))
        .collect::<Result<_, _>>()?;
    let total: i32 = widths.iter().map(|w| seg + gap + w).sum::<i32>() + sep * (items.len() as i32 - 1);
    let (w, h) = area.dim_in_pixel();
    let mut x = (w as i32 - total).max(0) / 2;
    let y = h as i32 / 2;
    for (e, tw) in items.iter().zip(widths) {
        let line = vec![(x, y), (x + seg, y)];
        if e.dashed {
            area.draw(&plotters::element::DashedPathElement::new(
                line,
                8,
                5,
                e.color.stroke_width(2),
            ))?;
        } else {
            area.draw(&PathElement::new(line, e.color.stroke_width(3)))?;
        }
        area.draw(&Text::new(
            e.label.clone(),
            (x + seg + gap, y),
            style.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
        x += seg + gap + tw + sep;
    }
    Ok(())
}
