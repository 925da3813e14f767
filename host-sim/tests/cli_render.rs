//! Stick-figure rendering: the SVG holds one figure per interval, legs in their colours, the
//! ground at the slope; PNG output is a real PNG of the reported size.

use footfall_hal::types::Topology;
use footfall_sim::model::RobotModel;
use footfall_sim::render::{self, LEFT_LEG_COLOR, RIGHT_LEG_COLOR, RenderOptions};
use footfall_sim::trace::{Trace, TraceRow};

/// A 5-link robot gliding forward at 0.5 m/s for 1.0 s with its legs scissoring.
fn walking_trace() -> Trace {
    let rows = (0..=1000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let s = (10.0 * t).sin();
            TraceRow {
                t_s: t,
                q: vec![0.5 * t, 0.39, 0.2 * s, 0.3, -0.2 * s, 0.1],
                qd: vec![0.5, 0.0, 2.0, 0.0, -2.0, 0.0],
                torque_nm: [0.0; 4],
                contact: [true, false],
            }
        })
        .collect();
    Trace {
        topology: Topology::HipsAndKnees,
        rows,
    }
}

fn hex(c: plotters::style::RGBColor) -> String {
    format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
}

/// The `<polyline …/>` elements of an SVG and their `points` lists.
fn polylines(svg: &str) -> Vec<(String, Vec<(f64, f64)>)> {
    svg.split("<polyline")
        .skip(1)
        .map(|rest| {
            let element = &rest[..rest.find("/>").expect("polyline is self-closed")];
            let attr = |name: &str| {
                let start = element.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
                element[start..start + element[start..].find('"').unwrap()].to_string()
            };
            let points = attr("points")
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect();
            (attr("stroke"), points)
        })
        .collect()
}

#[test]
fn the_svg_has_one_figure_per_interval_with_each_leg_in_its_colour() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.svg");
    let options = RenderOptions {
        every_s: 0.1,
        slope_deg: 4.0,
        title: Some("test".into()),
        ..Default::default()
    };
    let summary =
        render::render(&walking_trace(), &RobotModel::five_link(), &options, &out).unwrap();
    // 0.0, 0.1, …, 1.0 s.
    assert_eq!(summary.figures, 11);
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<svg").count(), svg.matches("</svg>").count());
    let lines = polylines(&svg);
    let left: Vec<_> = lines
        .iter()
        .filter(|(c, _)| *c == hex(LEFT_LEG_COLOR))
        .collect();
    let right: Vec<_> = lines
        .iter()
        .filter(|(c, _)| *c == hex(RIGHT_LEG_COLOR))
        .collect();
    assert_eq!(left.len(), 11);
    assert_eq!(right.len(), 11);
    // A 5-link leg is hip → knee → foot.
    assert!(left.iter().chain(&right).all(|(_, p)| p.len() == 3));
    // The figures move forward: each left-leg hip is right of the previous one (SVG x grows to
    // the right), by 0.05 m at the drawing's scale.
    let hips: Vec<f64> = left.iter().map(|(_, p)| p[0].0).collect();
    let steps: Vec<f64> = hips.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(steps.iter().all(|&d| d > 0.0), "{hips:?}");
    let spread = steps.iter().cloned().fold(f64::MIN, f64::max)
        - steps.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread <= 1.0, "evenly spaced to a pixel: {steps:?}");
}

#[test]
fn the_ground_line_falls_at_the_slope() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.svg");
    let slope_deg = 4.0;
    let options = RenderOptions {
        slope_deg,
        ..Default::default()
    };
    render::render(&walking_trace(), &RobotModel::five_link(), &options, &out).unwrap();
    let svg = std::fs::read_to_string(&out).unwrap();
    let lines = polylines(&svg);
    let ground = lines
        .iter()
        .find(|(c, p)| c == "#000000" && p.len() == 2 && (p[1].0 - p[0].0).abs() > 500.0)
        .expect("a long black ground line");
    let (a, b) = (ground.1[0], ground.1[1]);
    // SVG y grows downwards: a downhill slope in +x goes down the page.
    let drawn_deg = ((b.1 - a.1) / (b.0 - a.0)).atan().to_degrees();
    assert!((drawn_deg - slope_deg).abs() < 0.1, "drawn at {drawn_deg}°");
}

#[test]
fn a_stand_mode_trace_has_no_ground_and_a_three_link_leg_has_no_knee() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stand.svg");
    let trace = Trace {
        topology: Topology::HipsOnly,
        rows: (0..500)
            .map(|k| TraceRow {
                t_s: k as f64 * 1e-3,
                q: vec![0.0, 0.6, 0.3 * (k as f64 * 0.01).cos(), 0.0],
                qd: vec![0.0; 4],
                torque_nm: [0.0; 4],
                contact: [false; 2],
            })
            .collect(),
    };
    let options = RenderOptions {
        every_s: 0.25,
        ground: false,
        title: None,
        ..Default::default()
    };
    let summary = render::render(&trace, &RobotModel::three_link(), &options, &out).unwrap();
    assert_eq!(summary.figures, 2);
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(!svg.contains("<polygon"), "no ground shading");
    let lines = polylines(&svg);
    let legs: Vec<_> = lines
        .iter()
        .filter(|(c, _)| *c == hex(LEFT_LEG_COLOR) || *c == hex(RIGHT_LEG_COLOR))
        .collect();
    assert_eq!(legs.len(), 4);
    assert!(legs.iter().all(|(_, p)| p.len() == 2), "hip → foot");
}

#[test]
fn a_png_is_written_with_the_reported_size() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.png");
    let options = RenderOptions {
        width_px: 800,
        ..Default::default()
    };
    let summary =
        render::render(&walking_trace(), &RobotModel::five_link(), &options, &out).unwrap();
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height, big-endian, right after the chunk length and type.
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((width, height), summary.size_px);
    assert_eq!(width, 800);
}

#[test]
fn an_unknown_image_format_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.gif");
    let err = render::render(
        &walking_trace(),
        &RobotModel::five_link(),
        &RenderOptions::default(),
        &out,
    )
    .unwrap_err();
    assert!(err.to_string().contains(".svg or .png"), "{err}");
    assert!(!out.exists());
}
