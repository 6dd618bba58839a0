//! What is around the vehicle, stepped with it: the world (obstacles and floor), contact with
//! it, and the sonars that see it. One pure step per physics step, after the physics:
//! the contact constraint on the new state, the contact events, then the pings that fell due.
//!
//! Without a world file the world is empty (the floor the vehicle file's flat one) and
//! contact is not watched, so a run without `--world` behaves as before; the sonars still
//! scan (open water, and the floor below).

use crate::model::params::VehicleParams;
use crate::model::physics::VehicleState;
use crate::model::sonar::{Echosounder, ScanningSonar, Scene, SensorPose};
use crate::model::world::{ContactEvent, ContactTracker, Floor, Hull, World};

/// The world, contact and sonars of one run.
#[derive(Debug, Clone)]
pub struct Surroundings {
    world: World,
    /// A world file was given: contact is constrained and reported.
    watched: bool,
    floor: Floor,
    surface_z_m: f64,
    hull: Hull,
    tracker: ContactTracker,
    sonar: Option<ScanningSonar>,
    echosounder: Option<Echosounder>,
}

impl Surroundings {
    /// Surroundings for `vehicle` in `world` (None: open water over the vehicle file's
    /// floor); the sonars' first pings at `start_s` of simulated time.
    pub fn new(world: Option<World>, vehicle: &VehicleParams, start_s: f64) -> Self {
        let env = &vehicle.environment;
        let watched = world.is_some();
        let world = world.unwrap_or_else(|| World::empty(None));
        let floor = world.floor_or(env.floor_depth_m);
        let rb = &vehicle.rigid_body;
        let seed = env.seed;
        Surroundings {
            world,
            watched,
            floor,
            surface_z_m: env.surface_z_m,
            hull: Hull::of_frame(rb.length_m, rb.width_m, rb.height_m),
            tracker: ContactTracker::default(),
            sonar: vehicle
                .scanning_sonar
                .fitted
                .then(|| ScanningSonar::new(vehicle.scanning_sonar, seed, start_s)),
            echosounder: vehicle
                .echosounder
                .fitted
                .then(|| Echosounder::new(vehicle.echosounder, seed, start_s)),
        }
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Whether a world file is being watched for contact.
    pub fn watched(&self) -> bool {
        self.watched
    }

    /// The floor in force.
    pub fn floor(&self) -> &Floor {
        &self.floor
    }

    /// Earth-frame z of the floor under the vehicle, m: what the physics step clamps to.
    pub fn floor_depth_under(&self, s: &VehicleState) -> f64 {
        self.floor.depth_at_m(s.pos_ned_m.x, s.pos_ned_m.y)
    }

    pub fn hull(&self) -> &Hull {
        &self.hull
    }

    /// Contacts since boot, and the first of them.
    pub fn contacts(&self) -> &ContactTracker {
        &self.tracker
    }

    pub fn sonar(&self) -> Option<&ScanningSonar> {
        self.sonar.as_ref()
    }

    pub fn echosounder(&self) -> Option<&Echosounder> {
        self.echosounder.as_ref()
    }

    /// Whether the body origin at `p` (NED) lies inside an obstacle (a start there is an
    /// error of the world file).
    pub fn inside_obstacle(&self, p_ned_m: [f64; 3]) -> Option<usize> {
        self.world
            .obstacle_at(p_ned_m, &self.floor)
            .map(|o| o.index)
    }

    /// After the physics step from `before` to `after` at simulated time `t_s`: constrains
    /// `after` against the world, returns the contacts that began, and runs the pings due.
    pub fn step(
        &mut self,
        before: &VehicleState,
        after: &mut VehicleState,
        t_s: f64,
    ) -> Vec<ContactEvent> {
        let events = self.contact(before, after, t_s);
        self.ping(after, t_s);
        events
    }

    /// The contact part of [`Self::step`] alone (no pings): constrains `after` against the
    /// world and returns the contacts that began. Nothing without a world file.
    pub fn contact(
        &mut self,
        before: &VehicleState,
        after: &mut VehicleState,
        t_s: f64,
    ) -> Vec<ContactEvent> {
        let mut events = Vec::new();
        if self.watched {
            let touches =
                self.world
                    .constrain(&self.hull, &self.floor, self.surface_z_m, before, after);
            if !touches.is_empty() || self.tracker.in_contact() {
                events = self.tracker.update(
                    &self.world,
                    &self.hull,
                    &self.floor,
                    self.surface_z_m,
                    after,
                    &touches,
                    t_s,
                );
            }
        }
        events
    }

    /// The sonar pings due by `t_s`, from the state `after` the step.
    fn ping(&mut self, after: &VehicleState, t_s: f64) {
        let scene = Scene {
            world: &self.world,
            floor: self.floor,
            surface_z_m: self.surface_z_m,
        };
        if let Some(s) = self.sonar.as_mut().filter(|s| s.next_ping_s() <= t_s) {
            let pose = SensorPose::of(after, s.params().mount_position_m);
            s.advance(t_s, &pose, &scene);
        }
        if let Some(e) = self.echosounder.as_mut().filter(|e| e.next_ping_s() <= t_s) {
            let pose = SensorPose::of(after, e.params().mount_position_m);
            e.advance(t_s, &pose, &scene);
        }
    }
}
