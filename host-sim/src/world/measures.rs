//! What the world shows of itself: its model and configuration, the time, the state, the
//! contact forces, the energies and the momentum.

use crate::contact::Ground;
use crate::dynamics::{DofMatrix, Multibody};
use crate::model::{RobotModel, Skeleton};
use footfall_hal::types::Leg;

use super::*;

impl World {
    /// The robot.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The robot as a tree of rigid bodies.
    pub fn multibody(&self) -> &Multibody {
        &self.plant.multibody
    }

    /// The ground plane.
    pub fn ground(&self) -> &Ground {
        &self.plant.ground
    }

    /// Control ticks since the start.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Simulated time, s: ticks × control period.
    pub fn time_s(&self) -> f64 {
        self.ticks as f64 * self.config.control_period_s
    }

    /// The current state.
    pub fn state(&self) -> State {
        let mut s = State::default();
        s.q.copy_from_slice(self.q.as_slice());
        s.qd.copy_from_slice(self.qd.as_slice());
        s
    }

    /// The forces on every contact sphere at the end of the last sub-step (hip, then each leg's
    /// foot and knee).
    pub fn site_forces(&self) -> &[ContactForce] {
        &self.book.forces[..self.plant.site_count]
    }

    /// The force on each foot at the end of the last sub-step, `[left, right]`.
    pub fn contact_forces(&self) -> [ContactForce; 2] {
        let mut feet = [
            ContactForce::idle(Site::Foot(Leg::Left)),
            ContactForce::idle(Site::Foot(Leg::Right)),
        ];
        for c in self.site_forces() {
            if let Site::Foot(leg) = c.site {
                feet[leg.index()] = *c;
            }
        }
        feet
    }

    /// Whether the ground pushed on `leg`'s foot at the end of the last sub-step.
    pub fn foot_in_contact(&self, leg: Leg) -> bool {
        self.contact_forces()[leg.index()].active
    }

    /// Whether `leg`'s foot may touch the ground: always, except under
    /// [`FootClearance::CompassGait`] while it swings through behind the other foot.
    pub fn foot_can_touch(&self, leg: Leg) -> bool {
        self.book.armed[leg.index()]
    }

    /// Whether a knee or the hip has touched the ground since the start or the last
    /// [`World::set_state`].
    pub fn fallen(&self) -> bool {
        self.book.fallen
    }

    /// The hip's vertical height above the ground below it, m.
    pub fn hip_height_above_ground_m(&self) -> f64 {
        self.plant.ground.height_above([self.q[0], self.q[1]])
    }

    /// Kinetic energy, J.
    pub fn kinetic_energy(&self) -> f64 {
        let mb = &self.plant.multibody;
        mb.kinetic_energy(&mb.kinematics(&self.q), &self.qd)
    }

    /// Gravitational potential energy, J (zero at z = 0).
    pub fn potential_energy(&self) -> f64 {
        let mb = &self.plant.multibody;
        mb.potential_energy(&mb.kinematics(&self.q), self.config.gravity_m_s2)
    }

    /// Energy stored in the compressed contact springs, J (`½ k δ²` per sphere the ground may push).
    pub fn elastic_energy(&self) -> f64 {
        if !self.plant.ground_mode {
            return 0.0;
        }
        let mb = &self.plant.multibody;
        let kin = mb.kinematics(&self.q);
        let k = self.config.contact.stiffness_n_per_m;
        self.plant.sites[..self.plant.site_count]
            .iter()
            .map(|spec| {
                let armed = match spec.site {
                    Site::Foot(leg) => self.book.armed[leg.index()],
                    _ => true,
                };
                let centre = mb.point_position(&kin, spec.body, spec.local_m);
                let delta = spec.radius_m - self.plant.ground.signed_distance(centre);
                if armed && delta > 0.0 {
                    0.5 * k * delta * delta
                } else {
                    0.0
                }
            })
            .sum()
    }

    /// Kinetic + gravitational + contact-spring energy, J.
    pub fn total_energy(&self) -> f64 {
        self.kinetic_energy() + self.potential_energy() + self.elastic_energy()
    }

    /// Linear momentum of the whole robot `(p_x, p_z)`, kg·m/s.
    pub fn linear_momentum(&self) -> [f64; 2] {
        let mb = &self.plant.multibody;
        mb.linear_momentum(&mb.kinematics(&self.q), &self.qd)
    }

    /// The joint points for drawing.
    pub fn skeleton(&self) -> Skeleton {
        // The state always holds dof() coordinates, so this never falls back.
        self.model
            .link_points(self.q.as_slice())
            .unwrap_or(Skeleton {
                hip: Default::default(),
                trunk_top: Default::default(),
                knees: [None; 2],
                feet: [Default::default(); 2],
            })
    }

    /// The mass matrix at the current configuration (entries beyond the dof are zero).
    pub fn mass_matrix(&self) -> DofMatrix {
        let mb = &self.plant.multibody;
        mb.mass_matrix(&mb.kinematics(&self.q))
    }
}
