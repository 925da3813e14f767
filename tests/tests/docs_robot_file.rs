//! `docs/robot-file.example.toml`, the robot model docs/robot-file.md shows, is read by the
//! simulator's own loader with the values the page says.

use std::path::Path;

use footfall_hal::types::{Joint, Topology};
use footfall_sim::model::{RobotModel, load_robot};

#[test]
#[expect(
    clippy::float_cmp,
    reason = "the file's decimal values parse to exactly these"
)]
fn the_example_robot_file_loads_with_its_values() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/robot-file.example.toml");
    let robot = load_robot(path.to_str().expect("a UTF-8 path")).expect("the example loads");
    assert_eq!(robot.name, "five-link-heavy-trunk");
    assert_eq!(robot.topology(), Topology::HipsAndKnees);
    assert_eq!((robot.foot_radius_m, robot.joint_radius_m), (0.01, 0.01));
    assert_eq!(robot.torque_limit_nm(Joint::HipL), 6.0);
    assert_eq!(robot.torque_limit_nm(Joint::KneeR), 5.0);
    assert_eq!(robot.torque_limits_nm(), [6.0, 5.0, 6.0, 5.0]);
    assert_eq!(
        (
            robot.trunk.mass_kg,
            robot.trunk.length_m,
            robot.trunk.inertia_kg_m2
        ),
        (2.4, 0.01, 1.2e-4)
    );
    // The legs are the built-in 5-link robot's (Table II).
    assert_eq!(robot.legs, RobotModel::five_link().legs);
    assert!((robot.total_mass_kg() - (2.4 + 2.0 * (0.64 + 0.15))).abs() < 1e-12);
}
