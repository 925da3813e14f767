//! The robustness grid's figure: counts of walking policies per cell, in groups ([`CountGrid`]).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

// ---------------------------------------------------------------------------------------------
// Counts on a grid (robustness)

/// Counts out of a total on a grid of rows by grouped columns (`robustness`: sensing by plant
/// and slope), each cell coloured by its fraction of the total and labelled "count/total".
#[derive(Debug, Clone, PartialEq)]
pub struct CountGrid {
    /// The caption.
    pub title: String,
    /// What the rows are (written above their labels).
    pub row_title: String,
    /// The row labels, top to bottom.
    pub rows: Vec<String>,
    /// What the columns are (written above them).
    pub column_title: String,
    /// The column groups' labels, left to right.
    pub groups: Vec<String>,
    /// The labels of the columns within each group, repeated under every group.
    pub columns: Vec<String>,
    /// Per row, per group then column within it: the count.
    pub counts: Vec<Vec<u32>>,
    /// What each count is out of.
    pub total: u32,
}

const CELL_PX: (u32, u32) = (58, 34);
const GROUP_GAP_PX: u32 = 8;
const GRID_MARGIN_PX: u32 = 16;
const GRID_TITLE_PX: u32 = 40;
const GRID_HEADER_PX: u32 = 62;
const GRID_BAR_PX: u32 = 110;
const GRID_FONT_PX: u32 = 14;

impl CountGrid {
    // Left edge of the cell area: wide enough for the longest row label.
    fn label_px(&self) -> u32 {
        let chars = self
            .rows
            .iter()
            .map(|r| r.chars().count())
            .chain([self.row_title.chars().count()])
            .max()
            .unwrap_or(0) as u32;
        GRID_MARGIN_PX + chars * GRID_FONT_PX / 2 + 16
    }

    fn column_x(&self, group: usize, column: usize) -> i32 {
        let width = self.columns.len() as u32 * CELL_PX.0 + GROUP_GAP_PX;
        (self.label_px() + group as u32 * width + column as u32 * CELL_PX.0) as i32
    }

    // The picture: the labels, the cells, the colour scale.
    pub(crate) fn size_px(&self) -> (u32, u32) {
        let groups = self.groups.len() as u32;
        let width = self.label_px()
            + groups * (self.columns.len() as u32 * CELL_PX.0 + GROUP_GAP_PX)
            + GRID_BAR_PX;
        let height = GRID_TITLE_PX
            + GRID_HEADER_PX
            + self.rows.len() as u32 * CELL_PX.1
            + 2 * GRID_MARGIN_PX;
        (width.max(480), height.max(240))
    }
}

impl Chart for CountGrid {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(err)?;
        let font = |px: u32| (FONT, px).into_font();
        let at = |h, v| Pos::new(h, v);
        let text = |s: &str, (x, y): (i32, i32), style: TextStyle<'_>| {
            root.draw(&Text::new(s.to_string(), (x, y), style))
                .map_err(err)
        };
        let (width, _) = self.size_px();
        text(
            &self.title,
            (width as i32 / 2, GRID_MARGIN_PX as i32),
            font(18)
                .into_text_style(root)
                .pos(at(HPos::Center, VPos::Top)),
        )?;
        let top = (GRID_TITLE_PX + GRID_HEADER_PX) as i32;
        let small = font(GRID_FONT_PX).into_text_style(root);
        let bold = font(GRID_FONT_PX)
            .style(FontStyle::Bold)
            .into_text_style(root);
        // The column axis: its title, each group over its columns, each column's label.
        let cells_right = self.column_x(self.groups.len(), 0) - GROUP_GAP_PX as i32;
        text(
            &self.column_title,
            (
                (self.label_px() as i32 + cells_right) / 2,
                GRID_TITLE_PX as i32,
            ),
            bold.pos(at(HPos::Center, VPos::Top)),
        )?;
        let group_px = self.columns.len() as i32 * CELL_PX.0 as i32;
        for (g, group) in self.groups.iter().enumerate() {
            let x0 = self.column_x(g, 0);
            text(
                group,
                (x0 + group_px / 2, top - 26),
                small.pos(at(HPos::Center, VPos::Bottom)),
            )?;
            root.draw(&PathElement::new(
                vec![(x0 + 2, top - 24), (x0 + group_px - 2, top - 24)],
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
            for (c, column) in self.columns.iter().enumerate() {
                let x = self.column_x(g, c) + CELL_PX.0 as i32 / 2;
                text(
                    column,
                    (x, top - 4),
                    small.pos(at(HPos::Center, VPos::Bottom)),
                )?;
            }
        }
        // The row axis.
        text(
            &self.row_title,
            (GRID_MARGIN_PX as i32, top - 4),
            bold.pos(at(HPos::Left, VPos::Bottom)),
        )?;
        let total = self.total.max(1);
        for (r, (label, counts)) in self.rows.iter().zip(&self.counts).enumerate() {
            let y0 = top + (r as u32 * CELL_PX.1) as i32;
            let mid = y0 + CELL_PX.1 as i32 / 2;
            text(
                label,
                (GRID_MARGIN_PX as i32, mid),
                small.pos(at(HPos::Left, VPos::Center)),
            )?;
            for (i, &count) in counts.iter().enumerate() {
                let (g, c) = (i / self.columns.len(), i % self.columns.len());
                let x0 = self.column_x(g, c);
                let fraction = f64::from(count) / f64::from(total);
                let fill = ViridisRGB.get_color_normalized(fraction, 0.0, 1.0);
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + CELL_PX.0 as i32, y0 + CELL_PX.1 as i32)],
                    fill.filled(),
                ))
                .map_err(err)?;
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + CELL_PX.0 as i32, y0 + CELL_PX.1 as i32)],
                    WHITE.stroke_width(1),
                ))
                .map_err(err)?;
                // Viridis is dark below the middle, light above.
                let ink = if fraction < 0.55 { WHITE } else { BLACK };
                text(
                    &format!("{count}/{}", self.total),
                    (x0 + CELL_PX.0 as i32 / 2, mid),
                    small.color(&ink).pos(at(HPos::Center, VPos::Center)),
                )?;
            }
        }
        // The colour scale.
        let bar_x = cells_right + 30;
        let bar_h = (self.rows.len() as u32 * CELL_PX.1).max(60) as i32;
        let steps = 50;
        for k in 0..steps {
            let fraction = 1.0 - (f64::from(k) + 0.5) / f64::from(steps);
            let y = top + bar_h * k / steps;
            let y1 = top + bar_h * (k + 1) / steps;
            root.draw(&Rectangle::new(
                [(bar_x, y), (bar_x + 18, y1)],
                ViridisRGB.get_color_normalized(fraction, 0.0, 1.0).filled(),
            ))
            .map_err(err)?;
        }
        for (fraction, label) in [(1.0, "1"), (0.5, "0.5"), (0.0, "0")] {
            let y = top + ((1.0 - fraction) * f64::from(bar_h)) as i32;
            text(
                label,
                (bar_x + 24, y),
                small.pos(at(HPos::Left, VPos::Center)),
            )?;
        }
        text(
            "walking",
            (bar_x, top - 4),
            small.pos(at(HPos::Left, VPos::Bottom)),
        )?;
        Ok(())
    }
}

/// Writes a [`CountGrid`] as `<stem>.svg` and `<stem>.png`, sized to its rows and columns.
pub fn save_count_grid(grid: &CountGrid, stem: &Path) -> Result<Vec<PathBuf>, PlotError> {
    save(grid, stem, grid.size_px())
}
