//! Tests of the figures.

use super::*;

#[test]
fn a_contour_crosses_cell_edges_where_the_bilinear_surface_meets_the_level() {
    // v = x + y on the unit cell; the level 1 runs from (1, 0) to (0, 1).
    let s = cell_segments((0.0, 1.0, 0.0, 1.0), [0.0, 1.0, 2.0, 1.0], 0.5);
    assert_eq!(s.len(), 1);
    let [a, b] = s[0];
    // Level 0.5 crosses the bottom edge at x = 0.5 and the left edge at y = 0.5.
    assert!((a.0 - 0.5).abs() < 1e-12 && a.1.abs() < 1e-12, "{a:?}");
    assert!(b.0.abs() < 1e-12 && (b.1 - 0.5).abs() < 1e-12, "{b:?}");
    // Nothing where the level is outside the corner values, or a corner is missing.
    assert!(cell_segments((0.0, 1.0, 0.0, 1.0), [0.0, 1.0, 2.0, 1.0], 3.0).is_empty());
    assert!(cell_segments((0.0, 1.0, 0.0, 1.0), [f64::NAN, 1.0, 2.0, 1.0], 0.5).is_empty());
}

#[test]
fn temporary_names_keep_the_format_extension() {
    assert_eq!(
        tmp_path(Path::new("out/fig10-reward.png")),
        PathBuf::from("out/fig10-reward.tmp.png")
    );
}
