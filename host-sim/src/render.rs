//! Stick figures of a trace on the slope, as the paper draws its walking patterns (Figs. 3, 4, 8
//! and 12).
//!
//! One figure every [`RenderOptions::every_s`] of simulated time, each drawn where the robot was
//! (so the figures spread along x as it walks): the left leg and the right leg as polylines in
//! two colours (hip → knee → foot; hip → foot on the 3-link robot), the trunk as a short black
//! stroke above a black hip marker, and a dot at each foot. The ground is the slope line through
//! the world origin, `z = −x·tan(slope)`, with the ground below it shaded; in stand mode (the
//! robot hanging on its boom) there is no ground. The drawing keeps the aspect ratio of the world
//! (one metre is as long across as up), and a 10 cm scale bar sits in the upper left corner.
//!
//! The output format follows the file name: `.svg` through plotters' SVG backend, `.png` through
//! its bitmap backend. Figures come from [`RobotModel::link_points`], the same kinematics the
//! simulator uses.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::{Point, RobotModel, Skeleton};
use crate::trace::Trace;

/// The left leg's colour (red), as the paper's figures tell the legs apart.
pub const LEFT_LEG_COLOR: RGBColor = RGBColor(0xd6, 0x27, 0x28);
/// The right leg's colour (blue).
pub const RIGHT_LEG_COLOR: RGBColor = RGBColor(0x1f, 0x77, 0xb4);

/// How to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Time between figures, s.
    pub every_s: f64,
    /// Draw from this time, s (`None`: the trace's start).
    pub from_s: Option<f64>,
    /// Draw up to this time, s (`None`: the trace's end).
    pub to_s: Option<f64>,
    /// Ground slope, degrees, positive = downhill in +x.
    pub slope_deg: f64,
    /// Whether to draw the ground (false in stand mode).
    pub ground: bool,
    /// Width of the image, px; the height follows from the world's aspect ratio.
    pub width_px: u32,
    /// A title above the figures; `None` for none.
    pub title: Option<String>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            // The paper's figures show a few figures per step (half cycle ≈ 0.3-0.4 s).
            every_s: 0.1,
            from_s: None,
            to_s: None,
            slope_deg: 0.0,
            ground: true,
            width_px: 1200,
            title: None,
        }
    }
}

/// What went wrong drawing.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// An option is out of range.
    #[error("`{option}` = {value}: must be {allowed}")]
    Option {
        /// The option.
        option: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// The trace and the robot do not fit together.
    #[error(
        "the trace has {trace} coordinates per row but the robot `{robot}` has {robot_dof}: pass the robot the trace was made with"
    )]
    RobotMismatch {
        /// Coordinates per trace row.
        trace: usize,
        /// The robot's name.
        robot: String,
        /// The robot's coordinates.
        robot_dof: usize,
    },
    /// No row of the trace falls in the time window.
    #[error("no trace rows between {from_s} s and {to_s} s")]
    NothingToDraw {
        /// Window start, s.
        from_s: f64,
        /// Window end, s.
        to_s: f64,
    },
    /// A row to draw holds a NaN or infinity.
    #[error("the trace row at t = {t_s} s has a non-finite coordinate")]
    NonFinite {
        /// The row's time, s.
        t_s: f64,
    },
    /// The output file's extension names no format.
    #[error("cannot tell the image format of `{0}`: the file name must end in .svg or .png")]
    Format(String),
    /// The drawing backend failed (file not writable, font missing, …).
    #[error("drawing: {0}")]
    Draw(String),
}

/// One stick figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figure {
    /// The time of the trace row, s.
    pub t_s: f64,
    /// The joint points.
    pub skeleton: Skeleton,
}

/// What was drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSummary {
    /// Number of stick figures.
    pub figures: usize,
    /// Image size, px.
    pub size_px: (u32, u32),
}

/// The figures to draw: the first row at or after each multiple of `every_s` from the window's
/// start, up to its end.
pub fn figures(
    trace: &Trace,
    model: &RobotModel,
    options: &RenderOptions,
) -> Result<Vec<Figure>, RenderError> {
    if !(options.every_s.is_finite() && options.every_s > 0.0) {
        return Err(RenderError::Option {
            option: "every",
            value: options.every_s,
            allowed: "a time > 0",
        });
    }
    let dof = trace.rows.first().map_or(model.dof(), |r| r.q.len());
    if dof != model.dof() {
        return Err(RenderError::RobotMismatch {
            trace: dof,
            robot: model.name.clone(),
            robot_dof: model.dof(),
        });
    }
    let first_s = trace.rows.first().map_or(0.0, |r| r.t_s);
    let last_s = trace.rows.last().map_or(0.0, |r| r.t_s);
    let from_s = options.from_s.unwrap_or(first_s);
    let to_s = options.to_s.unwrap_or(last_s);
    let mut out = Vec::new();
    let mut next_s = from_s;
    // Half a microsecond of slack: rows sit on a 1 ms grid written in decimal.
    let slack_s = 5e-7;
    for row in &trace.rows {
        if row.t_s + slack_s < next_s || row.t_s > to_s + slack_s {
            continue;
        }
        if !row.q.iter().all(|v| v.is_finite()) {
            return Err(RenderError::NonFinite { t_s: row.t_s });
        }
        let skeleton = model
            .link_points(&row.q)
            .ok_or(RenderError::RobotMismatch {
                trace: row.q.len(),
                robot: model.name.clone(),
                robot_dof: model.dof(),
            })?;
        out.push(Figure {
            t_s: row.t_s,
            skeleton,
        });
        // The next multiple of the interval after this row.
        let k = ((row.t_s - from_s + slack_s) / options.every_s).floor() + 1.0;
        next_s = from_s + k * options.every_s;
    }
    if out.is_empty() {
        return Err(RenderError::NothingToDraw { from_s, to_s });
    }
    Ok(out)
}

/// Shifts the k-th figure by `k · dx_m` along x: a film strip of a stand-mode trace, whose hip
/// does not move.
pub fn spread(figures: &mut [Figure], dx_m: f64) -> Result<(), RenderError> {
    if !dx_m.is_finite() {
        return Err(RenderError::Option {
            option: "spread-m",
            value: dx_m,
            allowed: "a finite distance in m",
        });
    }
    for (k, f) in figures.iter_mut().enumerate() {
        f.skeleton = shifted(f.skeleton, dx_m * k as f64);
    }
    Ok(())
}

fn shifted(s: Skeleton, dx_m: f64) -> Skeleton {
    let shift = |p: Point| Point {
        x_m: p.x_m + dx_m,
        z_m: p.z_m,
    };
    Skeleton {
        hip: shift(s.hip),
        trunk_top: shift(s.trunk_top),
        knees: s.knees.map(|k| k.map(shift)),
        feet: s.feet.map(shift),
    }
}

fn skeleton_points(s: &Skeleton) -> impl Iterator<Item = Point> + '_ {
    [s.hip, s.trunk_top]
        .into_iter()
        .chain(s.knees.iter().flatten().copied())
        .chain(s.feet)
}

fn leg_path(s: &Skeleton, leg: usize) -> Vec<(f64, f64)> {
    let mut path = vec![(s.hip.x_m, s.hip.z_m)];
    if let Some(knee) = s.knees[leg] {
        path.push((knee.x_m, knee.z_m));
    }
    path.push((s.feet[leg].x_m, s.feet[leg].z_m));
    path
}

// Layout constants, px.
const MARGIN_PX: u32 = 20;
const TITLE_PX: u32 = 28;
const MAX_HEIGHT_PX: u32 = 1200;
// The narrowest drawing, in leg lengths: a figure standing still fills a third of the width.
const MIN_SPAN_LEGS: f64 = 3.0;
const MIN_WIDTH_PX: u32 = 200;

/// The world window and image size: equal scale on both axes.
struct Layout {
    x_m: (f64, f64),
    z_m: (f64, f64),
    size_px: (u32, u32),
    px_per_m: f64,
}

fn layout(figures: &[Figure], model: &RobotModel, options: &RenderOptions) -> Layout {
    let (mut x0, mut x1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in figures.iter().flat_map(|f| skeleton_points(&f.skeleton)) {
        x0 = x0.min(p.x_m);
        x1 = x1.max(p.x_m);
        z0 = z0.min(p.z_m);
        z1 = z1.max(p.z_m);
    }
    // Room for the feet, the hip marker and a strip of ground.
    let pad_m = 0.1 * model.leg_length_m();
    x0 -= pad_m;
    x1 += pad_m;
    // A robot that hardly moves still gets a landscape strip, not a tall close-up.
    let min_span_m = MIN_SPAN_LEGS * model.leg_length_m();
    if x1 - x0 < min_span_m {
        let grow = 0.5 * (min_span_m - (x1 - x0));
        x0 -= grow;
        x1 += grow;
    }
    z1 += pad_m;
    if options.ground {
        let tan = options.slope_deg.to_radians().tan();
        z0 = z0.min(-x0 * tan).min(-x1 * tan);
    }
    z0 -= pad_m;
    let title_px = if options.title.is_some() { TITLE_PX } else { 0 };
    let width_px = options.width_px.max(MIN_WIDTH_PX);
    let mut px_per_m = f64::from(width_px - 2 * MARGIN_PX) / (x1 - x0);
    let max_plot_px = f64::from(MAX_HEIGHT_PX - 2 * MARGIN_PX - title_px);
    if (z1 - z0) * px_per_m > max_plot_px {
        px_per_m = max_plot_px / (z1 - z0);
    }
    let plot_w = ((x1 - x0) * px_per_m).round() as u32;
    let plot_h = ((z1 - z0) * px_per_m).round() as u32;
    Layout {
        x_m: (x0, x1),
        z_m: (z0, z1),
        size_px: (plot_w + 2 * MARGIN_PX, plot_h + 2 * MARGIN_PX + title_px),
        px_per_m,
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    figures: &[Figure],
    layout: &Layout,
    model: &RobotModel,
    options: &RenderOptions,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(MARGIN_PX);
    if let Some(title) = &options.title {
        builder.caption(title, ("sans-serif", 18));
    }
    let mut chart = builder
        .build_cartesian_2d(layout.x_m.0..layout.x_m.1, layout.z_m.0..layout.z_m.1)
        .map_err(e)?;
    let (x0, x1) = layout.x_m;
    let (z0, z1) = layout.z_m;

    if options.ground {
        let tan = options.slope_deg.to_radians().tan();
        let surface = [(x0, -x0 * tan), (x1, -x1 * tan)];
        let below = vec![surface[0], surface[1], (x1, z0), (x0, z0)];
        chart
            .draw_series(std::iter::once(Polygon::new(
                below,
                RGBColor(0xe4, 0xe4, 0xe4).filled(),
            )))
            .map_err(e)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                surface.to_vec(),
                BLACK.stroke_width(2),
            )))
            .map_err(e)?;
    }

    // Line widths scale with the figure: about 1.5 % of the leg's drawn length.
    let leg_px = model.leg_length_m() * layout.px_per_m;
    let leg_width = (leg_px * 0.015).round().clamp(1.0, 6.0) as u32;
    let marker_px = (leg_px * 0.03).round().clamp(2.0, 12.0) as u32;
    let foot_px = (model.foot_radius_m * layout.px_per_m)
        .round()
        .clamp(1.0, 8.0) as u32;
    for f in figures {
        let s = &f.skeleton;
        // Right leg first, so the left leg is on top as if nearer the viewer.
        for (leg, color) in [(1, RIGHT_LEG_COLOR), (0, LEFT_LEG_COLOR)] {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    leg_path(s, leg),
                    color.stroke_width(leg_width),
                )))
                .map_err(e)?;
            let foot = s.feet[leg];
            chart
                .draw_series(std::iter::once(Circle::new(
                    (foot.x_m, foot.z_m),
                    foot_px,
                    color.filled(),
                )))
                .map_err(e)?;
        }
        // The trunk: a stroke up from the hip, at least a marker's height so it shows.
        let trunk_m =
            (s.trunk_top.z_m - s.hip.z_m).max(2.0 * f64::from(marker_px) / layout.px_per_m);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(s.hip.x_m, s.hip.z_m), (s.hip.x_m, s.hip.z_m + trunk_m)],
                BLACK.stroke_width(leg_width + 1),
            )))
            .map_err(e)?;
        chart
            .draw_series(std::iter::once(Circle::new(
                (s.hip.x_m, s.hip.z_m),
                marker_px,
                BLACK.filled(),
            )))
            .map_err(e)?;
    }

    // A 10 cm scale bar in the upper left corner, clear of the ground and (mostly) the figures.
    let bar_m = 0.1;
    let bx = x0 + 0.02 * (x1 - x0);
    let bz = z1 - 24.0 / layout.px_per_m;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(bx, bz), (bx + bar_m, bz)],
            BLACK.stroke_width(3),
        )))
        .map_err(e)?;
    chart
        .draw_series(std::iter::once(Text::new(
            "10 cm",
            (bx, bz + 22.0 / layout.px_per_m),
            ("sans-serif", 14).into_font().color(&BLACK),
        )))
        .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// Draws `figures` into `out` (`.svg` or `.png`).
pub fn render_figures(
    figures: &[Figure],
    model: &RobotModel,
    options: &RenderOptions,
    out: &Path,
) -> Result<RenderSummary, RenderError> {
    if figures.is_empty() {
        return Err(RenderError::NothingToDraw {
            from_s: options.from_s.unwrap_or(0.0),
            to_s: options.to_s.unwrap_or(0.0),
        });
    }
    if !(options.slope_deg.is_finite() && options.slope_deg.abs() < 80.0) {
        return Err(RenderError::Option {
            option: "slope-deg",
            value: options.slope_deg,
            allowed: "a number of degrees in (-80, 80)",
        });
    }
    let layout = layout(figures, model, options);
    let extension = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("svg") => {
            let root = SVGBackend::new(out, layout.size_px).into_drawing_area();
            draw(root, figures, &layout, model, options)
        }
        Some("png") => {
            let root = BitMapBackend::new(out, layout.size_px).into_drawing_area();
            draw(root, figures, &layout, model, options)
        }
        _ => return Err(RenderError::Format(out.display().to_string())),
    }
    .map_err(RenderError::Draw)?;
    Ok(RenderSummary {
        figures: figures.len(),
        size_px: layout.size_px,
    })
}

/// Picks the figures of `trace` and draws them into `out` (`.svg` or `.png`).
pub fn render(
    trace: &Trace,
    model: &RobotModel,
    options: &RenderOptions,
    out: &Path,
) -> Result<RenderSummary, RenderError> {
    let figures = figures(trace, model, options)?;
    render_figures(&figures, model, options, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::TraceRow;
    use footfall_hal::types::Topology;

    fn trace(rows: usize) -> Trace {
        Trace {
            topology: Topology::HipsOnly,
            rows: (0..rows)
                .map(|k| TraceRow {
                    t_s: k as f64 * 1e-3,
                    q: vec![0.2 * k as f64 * 1e-3, 0.41, 0.1, -0.1],
                    qd: vec![0.0; 4],
                    torque_nm: [0.0; 4],
                    contact: [true, true],
                })
                .collect(),
        }
    }

    #[test]
    fn figures_fall_on_the_interval_grid() {
        let options = RenderOptions {
            every_s: 0.1,
            ..Default::default()
        };
        // 0.000 … 1.000 s: figures at 0.0, 0.1, … 1.0.
        let f = figures(&trace(1001), &RobotModel::three_link(), &options).unwrap();
        assert_eq!(f.len(), 11);
        for (k, fig) in f.iter().enumerate() {
            assert!((fig.t_s - 0.1 * k as f64).abs() < 1e-9, "{k}: {}", fig.t_s);
        }
    }

    #[test]
    fn spreading_shifts_the_kth_figure_by_k_steps() {
        let model = RobotModel::three_link();
        let plain = figures(&trace(501), &model, &RenderOptions::default()).unwrap();
        let mut spread_out = plain.clone();
        spread(&mut spread_out, 0.25).unwrap();
        for (k, (a, b)) in plain.iter().zip(&spread_out).enumerate() {
            let dx = 0.25 * k as f64;
            assert!((b.skeleton.hip.x_m - a.skeleton.hip.x_m - dx).abs() < 1e-12);
            assert!((b.skeleton.feet[1].x_m - a.skeleton.feet[1].x_m - dx).abs() < 1e-12);
            assert!((b.skeleton.feet[1].z_m - a.skeleton.feet[1].z_m).abs() < 1e-15);
        }
        assert!(spread(&mut spread_out, f64::NAN).is_err());
    }

    #[test]
    fn a_trace_of_another_robot_is_refused() {
        let err = figures(
            &trace(10),
            &RobotModel::five_link(),
            &RenderOptions::default(),
        );
        assert!(matches!(err, Err(RenderError::RobotMismatch { .. })));
    }

    #[test]
    fn an_empty_window_is_refused() {
        let options = RenderOptions {
            from_s: Some(5.0),
            ..Default::default()
        };
        let err = figures(&trace(10), &RobotModel::three_link(), &options);
        assert!(matches!(err, Err(RenderError::NothingToDraw { .. })));
    }
}
