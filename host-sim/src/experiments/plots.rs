//! The paper's figures from the experiments, as SVG and PNG (plotters).
//!
//! | figure | what | file |
//! |---|---|---|
//! | Fig. 8 | stick figures before learning, after 30 trials, after learning | `fig8-{before,after30,after}-seed<N>` |
//! | Fig. 9 | joint angles of the learned policy walking without exploration | `fig9-joints-seed<N>` |
//! | Fig. 10 | accumulated reward per trial, every seed | `fig10-reward` |
//! | (not in the paper) | steps of each trial's policy walked without exploration, every seed | `fig10-policy-steps` |
//! | Fig. 11 | the learned value function V̂(d, ḋ) | `fig11-value-seed<N>` |
//! | Fig. 13 | \|λ\| of eq. (21) per trial, averaged over the seeds | `fig13-eigenvalues` |
//! | Figs. 3, 4, 12 | stick figures of the timing runs | `fig3-…`, `fig4-…`, `fig12-…` (timing) |
//! | Fig. 5 | the estimated frequency ω̂ over time | `fig5-omega` (timing) |
//!
//! Stick figures are drawn by [`crate::render`]. Every file is drawn to a temporary name and
//! renamed into place, so a killed run never leaves half an image.

use std::ops::Range;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use super::policy::{load_policy, walk_policy};
use super::records::{
    FIGURE_TRIALS, FIGURE_WINDOW_S, FrameSample, LearnConfig, LearnError, POLICY_WALK_S, SeedResult,
};
use super::stability::{EvaluatedAt, MIN_SUPPORT, trained_share};
use crate::model::RobotModel;
use crate::render::{self, Figure, LEFT_LEG_COLOR, RIGHT_LEG_COLOR, RenderOptions};

mod count_grid;

pub use count_grid::{CountGrid, save_count_grid};

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct PlotError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub reason: String,
}

/// The image formats every figure is written in.
pub const FORMATS: [&str; 2] = ["svg", "png"];

// A chart drawn on any backend (an SVG file, a PNG bitmap).
trait Chart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

// `<stem>.tmp.<ext>`: the backend picks nothing from the name, but render.rs does.
fn tmp_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let ext = path.extension().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!("{stem}.tmp.{ext}"))
}

fn finish(tmp: &Path, path: &Path, drawn: Result<(), String>) -> Result<PathBuf, PlotError> {
    let fail = |reason: String| {
        let _ = std::fs::remove_file(tmp);
        PlotError {
            path: path.to_path_buf(),
            reason,
        }
    };
    drawn.map_err(fail)?;
    std::fs::rename(tmp, path).map_err(|e| fail(e.to_string()))?;
    Ok(path.to_path_buf())
}

// Writes `chart` as `<stem>.svg` and `<stem>.png`, `size_px` each.
fn save(chart: &impl Chart, stem: &Path, size_px: (u32, u32)) -> Result<Vec<PathBuf>, PlotError> {
    let mut written = Vec::new();
    for ext in FORMATS {
        let path = stem.with_extension(ext);
        let tmp = tmp_path(&path);
        let drawn = if ext == "svg" {
            let root = SVGBackend::new(&tmp, size_px).into_drawing_area();
            chart.draw(&root).and_then(|()| root.present().map_err(err))
        } else {
            let root = BitMapBackend::new(&tmp, size_px).into_drawing_area();
            chart.draw(&root).and_then(|()| root.present().map_err(err))
        };
        written.push(finish(&tmp, &path, drawn)?);
    }
    Ok(written)
}

// Distinct colours for the seeds' lines.
fn seed_color(i: usize) -> RGBColor {
    const PALETTE: [RGBColor; 10] = [
        RGBColor(0x1f, 0x77, 0xb4),
        RGBColor(0xff, 0x7f, 0x0e),
        RGBColor(0x2c, 0xa0, 0x2c),
        RGBColor(0xd6, 0x27, 0x28),
        RGBColor(0x94, 0x67, 0xbd),
        RGBColor(0x8c, 0x56, 0x4b),
        RGBColor(0xe3, 0x77, 0xc2),
        RGBColor(0x7f, 0x7f, 0x7f),
        RGBColor(0xbc, 0xbd, 0x22),
        RGBColor(0x17, 0xbe, 0xcf),
    ];
    PALETTE[i % PALETTE.len()]
}

const SIZE_PX: (u32, u32) = (900, 560);
const FONT: &str = "sans-serif";

// Lower and upper ends of `values` padded by 5 %, or `fallback` without finite values.
fn padded_range(values: impl Iterator<Item = f64>, fallback: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return fallback;
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

// A chart with f64 axes, as every figure here draws.
type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

// The axes of a line chart.
struct Axes<'s> {
    x: Range<f64>,
    y: Range<f64>,
    x_desc: &'s str,
    y_desc: &'s str,
    // Label x with whole numbers (trial counts).
    whole_x: bool,
}

// A line chart on `area`: the caption (if any), the axes, and a mesh without the light lines.
fn line_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: Option<&str>,
    axes: Axes<'_>,
) -> Result<Chart2d<'a, DB>, String> {
    let mut builder = ChartBuilder::on(area);
    if let Some(caption) = caption {
        builder.caption(caption, (FONT, 20));
    }
    let mut chart = builder
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(axes.x, axes.y)
        .map_err(err)?;
    let whole = |x: &f64| format!("{x:.0}");
    let mut mesh = chart.configure_mesh();
    if axes.whole_x {
        mesh.x_label_formatter(&whole);
    }
    mesh.x_desc(axes.x_desc)
        .y_desc(axes.y_desc)
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    Ok(chart)
}

// The legend of `chart`'s labelled series, boxed, at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart2d<'a, DB>,
    position: SeriesLabelPosition,
    font_px: u32,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, font_px))
        .draw()
        .map_err(err)
}

// A legend entry: a short line in the series' style.
fn legend_line(style: ShapeStyle) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style)
}

// ---------------------------------------------------------------------------------------------
// Fig. 10: accumulated reward per trial (and the policy's own walk per trial)

/// One value per trial, one line per seed: the accumulated reward of Fig. 10, or the steps of
/// the policy walked without exploration after each trial.
pub struct TrialPlot<'a> {
    /// (seed, (trial, value) in trial order): every trial, or those with a value.
    pub seeds: &'a [(u64, Vec<(u32, f32)>)],
    /// The title.
    pub title: &'a str,
    /// The y axis, with its unit.
    pub y_desc: &'a str,
}

impl Chart for TrialPlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let trials = self
            .seeds
            .iter()
            .filter_map(|(_, r)| r.last().map(|&(n, _)| n))
            .max()
            .unwrap_or(1)
            .max(2);
        let (lo, hi) = padded_range(
            self.seeds
                .iter()
                .flat_map(|(_, r)| r.iter().map(|&(_, v)| f64::from(v))),
            (-1.0, 1.0),
        );
        let mut chart = line_chart(
            root,
            Some(self.title),
            Axes {
                x: 1f64..trials as f64,
                y: lo..hi,
                x_desc: "trial",
                y_desc: self.y_desc,
                whole_x: true,
            },
        )?;
        for (i, (seed, rewards)) in self.seeds.iter().enumerate() {
            let color = seed_color(i);
            chart
                .draw_series(LineSeries::new(
                    rewards.iter().map(|&(n, r)| (f64::from(n), f64::from(r))),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(format!("seed {seed}"))
                .legend(legend_line(color.stroke_width(2)));
            // Values of some trials only (the policy checks): a dot at each, the line between
            // them drawn, not measured.
            if rewards.len() < trials as usize / 2 {
                chart
                    .draw_series(rewards.iter().map(|&(n, r)| {
                        Circle::new((f64::from(n), f64::from(r)), 3, color.filled())
                    }))
                    .map_err(err)?;
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 14)
    }
}

// ---------------------------------------------------------------------------------------------
// Fig. 13: |λ| per trial

/// Fig. 13: per trial, the eigenvalue moduli of eq. (21) averaged over the seeds, each seed at
/// its latest estimate (thick; from the first trial every seed has one), and every seed's
/// largest modulus (thin; a filled dot where J was taken at a fixed point, an open one at the
/// mean section state).
pub struct EigenvaluePlot<'a> {
    /// The seeds' runs.
    pub results: &'a [SeedResult],
}

// The y axis ends here: early, untrained maps give moduli of 10 and more, which would flatten
// the part of the curve that matters (around 1). Larger values sit on the top edge.
const LAMBDA_AXIS_MAX: f64 = 2.5;

impl Chart for EigenvaluePlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let trials = self
            .results
            .iter()
            .map(|r| r.trials.len())
            .max()
            .unwrap_or(1)
            .max(2);
        let clip = |v: f32| f64::from(v).min(LAMBDA_AXIS_MAX);
        let mut chart = line_chart(
            root,
            Some("Eigenvalues of the learned Poincaré map's Jacobian (Fig. 13)"),
            Axes {
                x: 1f64..trials as f64,
                y: 0f64..LAMBDA_AXIS_MAX,
                x_desc: "trial",
                y_desc: "|λ| (eq. 21)",
                whole_x: true,
            },
        )?;
        for (i, r) in self.results.iter().enumerate() {
            let color = seed_color(i).mix(0.45);
            let points: Vec<(f64, f64, bool)> = r
                .trials
                .iter()
                .filter_map(|t| {
                    t.stability.map(|s| {
                        (
                            f64::from(t.trial),
                            clip(s.spectral_radius()),
                            s.at == EvaluatedAt::FixedPoint,
                        )
                    })
                })
                .collect();
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.0, p.1)),
                    color.stroke_width(1),
                ))
                .map_err(err)?;
            chart
                .draw_series(points.iter().map(|&(x, y, fixed)| {
                    let style = if fixed {
                        color.filled()
                    } else {
                        color.stroke_width(1)
                    };
                    Circle::new((x, y), 2, style)
                }))
                .map_err(err)?;
        }
        // Means over the seeds, each at its latest estimate: a trial without one (a fall far
        // from the learned states) leaves the seed's map as the previous estimate saw it. A
        // mean over whichever seeds happen to have one would jump with the subset.
        for (k, (color, name)) in [
            (BLACK, "mean |λ₁|"),
            (RGBColor(0x80, 0x80, 0x80), "mean |λ₂|"),
        ]
        .into_iter()
        .enumerate()
        {
            let mut latest: Vec<Option<f64>> = vec![None; self.results.len()];
            let mean: Vec<(f64, f64)> = (0..trials)
                .filter_map(|n| {
                    for (slot, r) in latest.iter_mut().zip(self.results) {
                        if let Some(s) = r.trials.get(n).and_then(|t| t.stability) {
                            *slot = Some(f64::from(s.moduli[k]));
                        }
                    }
                    let all: Option<Vec<f64>> = latest.iter().copied().collect();
                    all.filter(|v| !v.is_empty()).map(|v| {
                        (
                            (n + 1) as f64,
                            (v.iter().sum::<f64>() / v.len() as f64).min(LAMBDA_AXIS_MAX),
                        )
                    })
                })
                .collect();
            chart
                .draw_series(LineSeries::new(mean, color.stroke_width(3)))
                .map_err(err)?
                .label(name)
                .legend(legend_line(color.stroke_width(3)));
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(1.0, 1.0), (trials as f64, 1.0)],
                8,
                6,
                RGBColor(0xd6, 0x27, 0x28).stroke_width(2),
            ))
            .map_err(err)?
            .label("|λ| = 1")
            .legend(legend_line(RGBColor(0xd6, 0x27, 0x28).stroke_width(2)));
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 14)
    }
}

// ---------------------------------------------------------------------------------------------
// Fig. 11: the value function

/// Fig. 11: V̂(d, ḋ) over the state grid as a heat map with contour lines, grey where less than
/// half the activation comes from trained fields (states never visited); the maximum and the
/// learned fixed point marked.
pub struct ValuePlot<'a> {
    /// The learned value function.
    pub value: &'a footfall_firmware::learner::ValueFunction,
    /// The fixed point of the last trial, if one was found.
    pub fixed_point: Option<[f32; 2]>,
    /// The title.
    pub title: String,
}

// Samples per axis of the heat map: 4 per grid step of the 20 × 20 fields.
const VALUE_SAMPLES: usize = 80;
// Contour levels between the smallest and the largest value.
const CONTOUR_LEVELS: usize = 8;

impl ValuePlot<'_> {
    // V̂ on the sample grid (rows: ḋ, columns: d); NaN where the value is mostly untrained.
    fn sample(&self) -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
        let axes = self.value.config().axes;
        let line = |a: footfall_firmware::rfwr::GridAxis| -> Vec<f64> {
            (0..VALUE_SAMPLES)
                .map(|i| {
                    f64::from(a.min)
                        + f64::from(a.max - a.min) * i as f64 / (VALUE_SAMPLES - 1) as f64
                })
                .collect()
        };
        let (ds, dds) = (line(axes[0]), line(axes[1]));
        let grid = dds
            .iter()
            .map(|&dd| {
                ds.iter()
                    .map(|&d| {
                        let x = nalgebra::Vector2::new(d as f32, dd as f32);
                        if trained_share(self.value, &x) < MIN_SUPPORT {
                            return f64::NAN;
                        }
                        self.value
                            .predict_checked(&x)
                            .map_or(f64::NAN, |v| f64::from(v[0]))
                    })
                    .collect()
            })
            .collect();
        (ds, dds, grid)
    }
}

// Marching squares: the segments where the bilinear surface crosses `level` in one cell with
// corners v00 (x0, y0), v10 (x1, y0), v11 (x1, y1), v01 (x0, y1).
fn cell_segments(
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    [v00, v10, v11, v01]: [f64; 4],
    level: f64,
) -> Vec<[(f64, f64); 2]> {
    if [v00, v10, v11, v01].iter().any(|v| !v.is_finite()) {
        return Vec::new();
    }
    let cross = |a: f64, b: f64| (level - a) / (b - a);
    // Edge crossings in order bottom, right, top, left.
    let mut points = Vec::with_capacity(4);
    if (v00 < level) != (v10 < level) {
        points.push((x0 + (x1 - x0) * cross(v00, v10), y0));
    }
    if (v10 < level) != (v11 < level) {
        points.push((x1, y0 + (y1 - y0) * cross(v10, v11)));
    }
    if (v01 < level) != (v11 < level) {
        points.push((x0 + (x1 - x0) * cross(v01, v11), y1));
    }
    if (v00 < level) != (v01 < level) {
        points.push((x0, y0 + (y1 - y0) * cross(v00, v01)));
    }
    match points.as_slice() {
        [a, b] => vec![[*a, *b]],
        // A saddle: pair the crossings in edge order (either pairing is a valid contour).
        [a, b, c, d] => vec![[*a, *b], [*c, *d]],
        _ => Vec::new(),
    }
}

impl Chart for ValuePlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let (ds, dds, grid) = self.sample();
        let (vmin, vmax) = grid
            .iter()
            .flatten()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(*v), hi.max(*v))
            });
        let (vmin, vmax) = if vmin.is_finite() {
            (vmin, vmax.max(vmin + 1e-6))
        } else {
            (0.0, 1.0)
        };
        let (main, bar) = root.split_horizontally(root.dim_in_pixel().0 - 110);
        let (d0, d1) = (ds[0], ds[ds.len() - 1]);
        let (dd0, dd1) = (dds[0], dds[dds.len() - 1]);
        let mut chart = ChartBuilder::on(&main)
            .caption(&self.title, (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(d0..d1, dd0..dd1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("d (m)")
            .y_desc("ḋ = dd/dt (m/s)")
            .draw()
            .map_err(err)?;
        let (hx, hy) = (
            (d1 - d0) / (ds.len() - 1) as f64,
            (dd1 - dd0) / (dds.len() - 1) as f64,
        );
        let untrained = RGBColor(0xee, 0xee, 0xee);
        let (ds_ref, dds_ref) = (&ds, &dds);
        chart
            .draw_series(grid.iter().enumerate().flat_map(|(j, row)| {
                row.iter().enumerate().map(move |(i, v)| {
                    let (x, y) = (ds_ref[i], dds_ref[j]);
                    let color = if v.is_finite() {
                        ViridisRGB.get_color_normalized(*v, vmin, vmax)
                    } else {
                        untrained
                    };
                    Rectangle::new(
                        [(x - hx / 2.0, y - hy / 2.0), (x + hx / 2.0, y + hy / 2.0)],
                        color.filled(),
                    )
                })
            }))
            .map_err(err)?;
        for l in 1..=CONTOUR_LEVELS {
            let level = vmin + (vmax - vmin) * l as f64 / (CONTOUR_LEVELS + 1) as f64;
            let mut segments = Vec::new();
            for j in 0..dds.len() - 1 {
                for i in 0..ds.len() - 1 {
                    segments.extend(cell_segments(
                        (ds[i], ds[i + 1], dds[j], dds[j + 1]),
                        [
                            grid[j][i],
                            grid[j][i + 1],
                            grid[j + 1][i + 1],
                            grid[j + 1][i],
                        ],
                        level,
                    ));
                }
            }
            chart
                .draw_series(
                    segments
                        .into_iter()
                        .map(|s| PathElement::new(s.to_vec(), WHITE.mix(0.7).stroke_width(1))),
                )
                .map_err(err)?;
        }
        // The maximum, and the learned cycle.
        let best = grid
            .iter()
            .enumerate()
            .flat_map(|(j, row)| row.iter().enumerate().map(move |(i, v)| (*v, i, j)))
            .filter(|(v, _, _)| v.is_finite())
            .max_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((v, i, j)) = best {
            let at = (ds[i], dds[j]);
            chart
                .draw_series([Cross::new(at, 7, RED.stroke_width(3))])
                .map_err(err)?
                .label(format!(
                    "max V = {v:.2} at d = {:.3} m, dd/dt = {:.2} m/s",
                    at.0, at.1
                ))
                .legend(|(x, y)| Cross::new((x + 8, y), 5, RED.stroke_width(3)));
        }
        if let Some([d, dd]) = self.fixed_point {
            chart
                .draw_series([Circle::new(
                    (f64::from(d), f64::from(dd)),
                    6,
                    WHITE.stroke_width(3),
                )])
                .map_err(err)?
                .label(format!("fixed point x* = (d {d:.3} m, dd/dt {dd:.2} m/s)"))
                .legend(|(x, y)| Circle::new((x + 8, y), 5, BLACK.stroke_width(2)));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;

        // The colour bar.
        let mut bar_chart = ChartBuilder::on(&bar)
            .margin_top(48)
            .margin_bottom(52)
            .margin_right(8)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..1.0, vmin..vmax)
            .map_err(err)?;
        bar_chart
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc("V")
            .y_label_formatter(&|v| format!("{v:.2}"))
            .y_label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()
            .map_err(err)?;
        let steps = 100;
        bar_chart
            .draw_series((0..steps).map(|k| {
                let a = vmin + (vmax - vmin) * k as f64 / steps as f64;
                let b = vmin + (vmax - vmin) * (k + 1) as f64 / steps as f64;
                Rectangle::new(
                    [(0.0, a), (1.0, b)],
                    ViridisRGB
                        .get_color_normalized(0.5 * (a + b), vmin, vmax)
                        .filled(),
                )
            }))
            .map_err(err)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Fig. 9: joint angles

/// Fig. 9: hip and knee angles over time, left and right, in degrees.
pub struct JointPlot<'a> {
    /// Frames of the walk (state order x, z, hip_l, knee_l, hip_r, knee_r).
    pub frames: &'a [FrameSample],
    /// The robot (which coordinate is which joint).
    pub model: &'a RobotModel,
    /// The title.
    pub title: String,
}

impl Chart for JointPlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        use footfall_hal::types::{Joint, Leg};
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(36);
        top.draw(&Text::new(
            self.title.as_str(),
            (12, 8),
            (FONT, 20).into_font(),
        ))
        .map_err(err)?;
        let panels = rest.split_evenly((2, 1));
        let t_end = self
            .frames
            .last()
            .map_or(1.0, |f| f64::from(f.t_ms) * 1e-3)
            .max(0.1);
        for (panel, (name, joint_of)) in panels.iter().zip([
            ("hip (deg)", Joint::hip as fn(Leg) -> Joint),
            ("knee (deg)", Joint::knee as fn(Leg) -> Joint),
        ]) {
            let series: Vec<(Leg, Vec<(f64, f64)>)> = Leg::BOTH
                .iter()
                .filter_map(|&leg| {
                    let i = self.model.coordinate_index(joint_of(leg))?;
                    Some((
                        leg,
                        self.frames
                            .iter()
                            .filter_map(|f| {
                                f.q.get(i)
                                    .map(|v| (f64::from(f.t_ms) * 1e-3, f64::from(*v).to_degrees()))
                            })
                            .collect(),
                    ))
                })
                .collect();
            if series.is_empty() {
                continue;
            }
            let (lo, hi) = padded_range(
                series.iter().flat_map(|(_, s)| s.iter().map(|p| p.1)),
                (-10.0, 10.0),
            );
            let mut chart = line_chart(
                panel,
                None,
                Axes {
                    x: 0f64..t_end,
                    y: lo..hi,
                    x_desc: "time (s)",
                    y_desc: name,
                    whole_x: false,
                },
            )?;
            for (leg, points) in series {
                let (color, label) = match leg {
                    Leg::Left => (LEFT_LEG_COLOR, "left"),
                    Leg::Right => (RIGHT_LEG_COLOR, "right"),
                };
                chart
                    .draw_series(LineSeries::new(points, color.stroke_width(2)))
                    .map_err(err)?
                    .label(label)
                    .legend(legend_line(color.stroke_width(2)));
            }
            draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Time series (Fig. 5)

/// Lines over time: the estimated frequency ω̂ of the timing runs (Fig. 5).
pub struct TimePlot<'a> {
    /// (label, (t in s, value)).
    pub series: &'a [(String, Vec<(f64, f64)>)],
    /// The title.
    pub title: String,
    /// The y axis label.
    pub y_desc: String,
}

impl Chart for TimePlot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let t_end = self
            .series
            .iter()
            .filter_map(|(_, s)| s.last().map(|p| p.0))
            .fold(0.1f64, f64::max);
        let (lo, hi) = padded_range(
            self.series.iter().flat_map(|(_, s)| s.iter().map(|p| p.1)),
            (0.0, 1.0),
        );
        let mut chart = line_chart(
            root,
            Some(&self.title),
            Axes {
                x: 0f64..t_end,
                y: lo..hi,
                x_desc: "time (s)",
                y_desc: &self.y_desc,
                whole_x: false,
            },
        )?;
        for (i, (label, points)) in self.series.iter().enumerate() {
            let color = seed_color(i);
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(label.as_str())
                .legend(legend_line(color.stroke_width(2)));
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 14)
    }
}

/// Writes a [`TimePlot`] as `<stem>.svg` and `<stem>.png`.
pub fn save_time_plot(plot: &TimePlot<'_>, stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    save(plot, stem, SIZE_PX)
}

// ---------------------------------------------------------------------------------------------
// Stick figures

/// Stick figures of `frames` from `from_s` to `to_s`, one every `every_s`, drawn by
/// [`render::render_figures`] into `<stem>.svg` and `<stem>.png`.
pub fn stick_figures(
    stem: &Path,
    model: &RobotModel,
    slope_deg: f64,
    frames: &[FrameSample],
    (from_s, to_s): (f64, f64),
    every_s: f64,
    title: String,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut figures = Vec::new();
    let mut next_s = from_s;
    for f in frames {
        let t_s = f64::from(f.t_ms) * 1e-3;
        // Half a millisecond of slack: frames sit on a 10 ms grid.
        if t_s + 5e-4 < next_s || t_s > to_s + 5e-4 {
            continue;
        }
        let q: Vec<f64> = f.q.iter().map(|v| f64::from(*v)).collect();
        if let Some(skeleton) = model.link_points(&q) {
            figures.push(Figure { t_s, skeleton });
        }
        next_s += every_s * (((t_s + 5e-4 - next_s) / every_s).floor() + 1.0);
    }
    let options = RenderOptions {
        every_s,
        from_s: Some(from_s),
        to_s: Some(to_s),
        slope_deg,
        ground: true,
        width_px: 1200,
        title: Some(title),
    };
    let mut written = Vec::new();
    for ext in FORMATS {
        let path = stem.with_extension(ext);
        let tmp = tmp_path(&path);
        let drawn = render::render_figures(&figures, model, &options, &tmp)
            .map(|_| ())
            .map_err(|e| e.to_string());
        written.push(finish(&tmp, &path, drawn)?);
    }
    Ok(written)
}

// ---------------------------------------------------------------------------------------------
// The learning run's figures

/// Fig. 10 and Fig. 13 over every seed of a learning run, into `dir`.
pub fn run_figures(dir: &Path, results: &[SeedResult]) -> Result<Vec<PathBuf>, PlotError> {
    let rewards: Vec<(u64, Vec<(u32, f32)>)> = results
        .iter()
        .map(|r| {
            (
                r.seed,
                r.trials.iter().map(|t| (t.trial, t.reward)).collect(),
            )
        })
        .collect();
    let mut written = save(
        &TrialPlot {
            seeds: &rewards,
            title: "Accumulated reward at each trial (Fig. 10)",
            y_desc: "accumulated reward",
        },
        &dir.join("fig10-reward"),
        SIZE_PX,
    )?;
    let policy_steps: Vec<(u64, Vec<(u32, f32)>)> = results
        .iter()
        .map(|r| {
            let steps = r
                .trials
                .iter()
                .filter_map(|t| Some((t.trial, t.policy?.steps as f32)))
                .collect();
            (r.seed, steps)
        })
        .collect();
    written.extend(save(
        &TrialPlot {
            seeds: &policy_steps,
            title: "Steps of the policy at each check, walked without exploration (50: it walks)",
            y_desc: "steps",
        },
        &dir.join("fig10-policy-steps"),
        SIZE_PX,
    )?);
    written.extend(save(
        &EigenvaluePlot { results },
        &dir.join("fig13-eigenvalues"),
        SIZE_PX,
    )?);
    Ok(written)
}

/// One seed's figures, into `dir`: Fig. 11 (value function), Fig. 9 (joint angles of the
/// learned policy walking for [`POLICY_WALK_S`]) and Fig. 8 (stick figures of trial 1, trial 31
/// and the learned policy).
pub fn seed_figures(
    dir: &Path,
    config: &LearnConfig,
    result: &SeedResult,
) -> Result<Vec<PathBuf>, PlotError> {
    let seed = result.seed;
    let slope_deg = config.slope_rad.to_degrees();
    let fixed_point = result
        .trials
        .last()
        .and_then(|t| t.stability)
        .filter(|s| s.at == EvaluatedAt::FixedPoint)
        .map(|s| s.state);
    let mut written = save(
        &ValuePlot {
            value: &result.models.value,
            fixed_point,
            title: format!(
                "Learned value function V(d, ḋ) after {} trials, seed {seed} (Fig. 11)",
                result.trials.len()
            ),
        },
        &dir.join(format!("fig11-value-seed{seed}")),
        SIZE_PX,
    )?;

    // The policy a board gets (policy-<seed>.fflp), which is the final one while it walks.
    let fail = |e: LearnError| PlotError {
        path: dir.join(format!("fig9-joints-seed{seed}")),
        reason: e.to_string(),
    };
    let board = load_policy(config, &result.board_blob).map_err(fail)?;
    let walk = walk_policy(config, &board, POLICY_WALK_S).map_err(fail)?;
    let learned = format!("the policy of trial {}", result.board_policy.trial);
    let walked = match walk.record.outcome {
        Some(footfall_firmware::controller::Outcome::Fell) => {
            format!("fell after {} steps", walk.record.steps)
        }
        _ => format!(
            "{} steps in {:.0} s",
            walk.record.steps, walk.record.duration_s
        ),
    };
    written.extend(save(
        &JointPlot {
            frames: &walk.frames,
            model: &config.model,
            title: format!(
                "Joint angles after learning, seed {seed}: {learned} without exploration, {walked} (Fig. 9)"
            ),
        },
        &dir.join(format!("fig9-joints-seed{seed}")),
        (900, 640),
    )?);

    let window = |frames: &[FrameSample]| {
        let end = frames.last().map_or(0.0, |f| f64::from(f.t_ms) * 1e-3);
        (0.0, end.min(FIGURE_WINDOW_S))
    };
    for (trial, name, label) in [
        (
            FIGURE_TRIALS[0],
            "before",
            "before learning (trial 1)".to_string(),
        ),
        (
            FIGURE_TRIALS[1],
            "after30",
            format!(
                "after {} trials (trial {})",
                FIGURE_TRIALS[1] - 1,
                FIGURE_TRIALS[1]
            ),
        ),
    ] {
        let Some(kept) = result.frames.iter().find(|f| f.trial == trial) else {
            continue;
        };
        let steps = result.trials.get(trial as usize - 1).map_or(0, |t| t.steps);
        written.extend(stick_figures(
            &dir.join(format!("fig8-{name}-seed{seed}")),
            &config.model,
            slope_deg,
            &kept.frames,
            window(&kept.frames),
            0.1,
            format!("Seed {seed}, {label}: {steps} steps (Fig. 8)"),
        )?);
    }
    written.extend(stick_figures(
        &dir.join(format!("fig8-after-seed{seed}")),
        &config.model,
        slope_deg,
        &walk.frames,
        window(&walk.frames),
        0.1,
        format!("Seed {seed}, after learning: {learned} without exploration (Fig. 8)"),
    )?);
    Ok(written)
}

#[cfg(test)]
mod tests;
