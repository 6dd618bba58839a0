//! Contact: the hull against the obstacles and the floor, as a constraint applied after each
//! physics step, and the events a run reports.
//!
//! The hull is a vertical cylinder: the circle that encloses the frame's footprint (length ×
//! width from the vehicle file) and the frame's height. It over-states the sides of a box
//! frame by (diagonal − width)/2 (5.5 cm on a BlueROV2 at its beam), so a contact is never
//! missed and may be reported a few centimetres early; a box would need the vehicle's
//! rotation in the constraint (a glancing hit turns it), which this model leaves out.
//!
//! The constraint (minimum translation, then the velocity into the surface removed):
//! - against an obstacle's side: the centre is put back at one radius from the nearest point
//!   of the polygon, along the outward normal there, and the horizontal velocity into the
//!   obstacle removed, the velocity along it kept, so the vehicle slides along it;
//! - onto an obstacle's top (when the hull comes down on a low obstacle and the vertical
//!   overlap is the smaller one): the hull is put back on the top and the downward velocity
//!   removed, as the physics does on the floor;
//! - the floor itself is the physics' own hard stop (`physics::Model::step` with the floor
//!   depth the world gives it); here it is only detected.
//!
//! No tunnelling: per physics step the vehicle moves millimetres (1.5 m/s at 400 Hz is
//! 3.75 mm) against a radius of 28 cm; when a step moves it more than half a radius (a
//! coarse `dt` in a test), the move is walked in quarter-radius steps and stopped at the
//! first position that touches.

use super::geometry::dot;
use super::{Floor, World};
use crate::model::physics::VehicleState;
use nalgebra::Vector3;
use serde::Serialize;
use std::fmt;

/// Distance a contact must open to before the next touch counts as a new contact, m: a
/// vehicle pinned against a wall by its thrusters touches at every step, and a slide along
/// a rough surface flickers by less than this.
pub const RELEASE_M: f64 = 0.05;

/// Contact events kept for the summary (the count goes on beyond).
pub const MAX_EVENTS: usize = 100;

/// Within this of the floor (m) the hull is on it: the physics clamps it exactly there.
const ON_FLOOR_M: f64 = 1e-6;

/// The hull as contact sees it: a vertical cylinder about the body origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hull {
    /// Radius of the circle enclosing the footprint, m.
    pub radius_m: f64,
    /// Height, m (half above, half below the body origin).
    pub height_m: f64,
}

impl Hull {
    /// The hull of a frame `length_m` × `width_m` × `height_m` (the vehicle file's
    /// `rigid_body`): radius half the footprint's diagonal.
    pub fn of_frame(length_m: f64, width_m: f64, height_m: f64) -> Self {
        Hull {
            radius_m: 0.5 * length_m.hypot(width_m),
            height_m,
        }
    }
}

/// What the hull touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactWith {
    /// Obstacle by its index in the world file.
    Obstacle(usize),
    Floor,
}

impl fmt::Display for ContactWith {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ContactWith::Obstacle(k) => write!(f, "obstacle {k}"),
            ContactWith::Floor => write!(f, "floor"),
        }
    }
}

/// One touch in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub with: ContactWith,
    /// Point of contact on the obstacle or floor, m (NED).
    pub at_ned_m: [f64; 3],
    /// Speed into the surface that was removed, m/s (≥ 0).
    pub speed_mps: f64,
}

/// A contact as a run reports it: when the hull first touched something after being clear
/// of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactEvent {
    /// Simulated time since boot, s.
    pub time_s: f64,
    pub with: ContactWith,
    /// Where, m (NED).
    pub at_ned_m: [f64; 3],
    /// Speed into the surface at the touch, m/s.
    pub speed_mps: f64,
}

impl ContactEvent {
    /// The STATUSTEXT: marked as the simulator's ("SIM: "; ArduSub itself would say
    /// nothing) and within the 50 characters of STATUSTEXT.text.
    pub fn statustext(&self) -> String {
        let [n, e, d] = self.at_ned_m;
        let full = format!("SIM: contact with {} at {n:.1},{e:.1},{d:.1} m", self.with);
        if full.len() <= 50 {
            return full;
        }
        let short = format!("SIM: contact with {} at {n:.0},{e:.0},{d:.0}", self.with);
        if short.len() <= 50 {
            short
        } else {
            format!("SIM: contact with {}", self.with)
        }
    }
}

impl World {
    /// Applies the contact constraint to the state `after` one physics step from `before`
    /// and returns what the hull touches now (empty, without allocating, when nothing).
    /// `floor` is the floor in force (the physics has already kept the hull above it).
    pub fn constrain(
        &self,
        hull: &Hull,
        floor: &Floor,
        surface_z_m: f64,
        before: &VehicleState,
        after: &mut VehicleState,
    ) -> Vec<Contact> {
        let mut touches = Vec::new();
        if !self.obstacles.is_empty() {
            self.stop_before_tunnelling(hull, floor, surface_z_m, before, after);
            for _pass in 0..4 {
                if !self.resolve_once(hull, floor, surface_z_m, before, after, &mut touches) {
                    break;
                }
            }
        }
        let p = after.pos_ned_m;
        let floor_z = floor.depth_at_m(p.x, p.y);
        if p.z + 0.5 * hull.height_m >= floor_z - ON_FLOOR_M {
            touches.push(Contact {
                with: ContactWith::Floor,
                at_ned_m: [p.x, p.y, floor_z],
                speed_mps: before.vel_ned_mps().z.max(0.0),
            });
        }
        touches
    }

    /// Whether the hull at `c` (horizontal) and body-origin depth `z` overlaps an obstacle.
    fn overlaps(&self, hull: &Hull, floor: &Floor, surface_z_m: f64, c: [f64; 2], z: f64) -> bool {
        let bottom = z + 0.5 * hull.height_m;
        self.obstacles.iter().any(|o| {
            o.ring.bbox_distance_m(c) < hull.radius_m
                && World::top_z_m(o, floor).is_none_or(|top| bottom > top.max(surface_z_m))
                && {
                    let n = o.ring.nearest(c);
                    n.inside || n.distance_m < hull.radius_m
                }
        })
    }

    /// A step that moved the hull more than half its radius is walked in quarter-radius
    /// steps; the state stops at the last position clear of every obstacle.
    fn stop_before_tunnelling(
        &self,
        hull: &Hull,
        floor: &Floor,
        surface_z_m: f64,
        before: &VehicleState,
        after: &mut VehicleState,
    ) {
        let (p0, p1) = (before.pos_ned_m, after.pos_ned_m);
        let moved = (p1 - p0).xy().norm();
        if moved <= 0.5 * hull.radius_m {
            return;
        }
        let n = (moved / (0.25 * hull.radius_m)).ceil() as usize;
        for i in 1..=n {
            let p = p0 + (p1 - p0) * (i as f64 / n as f64);
            if self.overlaps(hull, floor, surface_z_m, [p.x, p.y], p.z) {
                // This sample touches: resolve from here (the first overlap is at most a
                // quarter radius deep, so the resolution pushes back out on the near side).
                after.pos_ned_m = p;
                return;
            }
        }
    }

    /// One pass over the obstacles; true if anything was moved.
    fn resolve_once(
        &self,
        hull: &Hull,
        floor: &Floor,
        surface_z_m: f64,
        before: &VehicleState,
        s: &mut VehicleState,
        touches: &mut Vec<Contact>,
    ) -> bool {
        let r = hull.radius_m;
        let half_h = 0.5 * hull.height_m;
        let mut moved = false;
        for o in &self.obstacles {
            let p = s.pos_ned_m;
            let c = [p.x, p.y];
            if o.ring.bbox_distance_m(c) >= r {
                continue;
            }
            let top = World::top_z_m(o, floor).map(|t| t.max(surface_z_m));
            let bottom = p.z + half_h;
            if top.is_some_and(|t| bottom <= t) {
                continue;
            }
            let near = o.ring.nearest(c);
            let signed = if near.inside {
                -near.distance_m
            } else {
                near.distance_m
            };
            let pen_h = r - signed;
            if pen_h <= 0.0 {
                continue;
            }
            // Came down onto the top (the smaller overlap is vertical, and the hull was
            // above the top before this step): rest on it.
            let pen_v = top.map(|t| bottom - t);
            let was_above = top.is_some_and(|t| before.pos_ned_m.z + half_h <= t + 1e-9);
            let mut v = s.vel_ned_mps();
            let (speed, at) = match (pen_v, top) {
                (Some(pv), Some(t)) if pv < pen_h && was_above => {
                    s.pos_ned_m.z = t - half_h;
                    let speed = v.z.max(0.0);
                    v.z = v.z.min(0.0);
                    (speed, [p.x, p.y, t])
                }
                _ => {
                    let n = near.outward;
                    let q = near.point;
                    s.pos_ned_m.x = q[0] + n[0] * r;
                    s.pos_ned_m.y = q[1] + n[1] * r;
                    let vn = dot([v.x, v.y], n);
                    let speed = (-vn).max(0.0);
                    if vn < 0.0 {
                        v.x -= vn * n[0];
                        v.y -= vn * n[1];
                    }
                    (speed, [q[0], q[1], p.z])
                }
            };
            set_vel_ned(s, v);
            moved = true;
            let with = super::ContactWith::Obstacle(o.index);
            match touches.iter_mut().find(|t| t.with == with) {
                Some(t) => t.speed_mps = t.speed_mps.max(speed),
                None => touches.push(Contact {
                    with,
                    at_ned_m: at,
                    speed_mps: speed,
                }),
            }
        }
        moved
    }

    /// How far the hull is from `with`, m: ≥ 0 apart, < 0 overlapping.
    pub fn gap_m(
        &self,
        with: ContactWith,
        hull: &Hull,
        floor: &Floor,
        surface_z_m: f64,
        s: &VehicleState,
    ) -> f64 {
        let p = s.pos_ned_m;
        let bottom = p.z + 0.5 * hull.height_m;
        match with {
            ContactWith::Floor => floor.depth_at_m(p.x, p.y) - bottom,
            ContactWith::Obstacle(k) => {
                let Some(o) = self.obstacles.iter().find(|o| o.index == k) else {
                    return f64::INFINITY;
                };
                let near = o.ring.nearest([p.x, p.y]);
                let horizontal = if near.inside {
                    -near.distance_m - hull.radius_m
                } else {
                    near.distance_m - hull.radius_m
                };
                let vertical = World::top_z_m(o, floor)
                    .map(|t| t.max(surface_z_m) - bottom)
                    .unwrap_or(f64::NEG_INFINITY);
                horizontal.max(vertical)
            }
        }
    }
}

fn set_vel_ned(s: &mut VehicleState, v_ned: Vector3<f64>) {
    let vb = s.att.inverse_transform_vector(&v_ned);
    s.vel_body[0] = vb.x;
    s.vel_body[1] = vb.y;
    s.vel_body[2] = vb.z;
}

/// Turns per-step touches into contact events: a touch is a new contact when the hull had
/// opened at least [`RELEASE_M`] from that obstacle (or the floor) since its last contact.
#[derive(Debug, Clone, Default)]
pub struct ContactTracker {
    /// What the hull is in contact with now (touched and not yet released).
    engaged: Vec<ContactWith>,
    count: u64,
    events: Vec<ContactEvent>,
}

impl ContactTracker {
    /// Feeds one step's touches; returns the contacts that began in it.
    // The world, hull, floor and surface are the constraint's inputs as `World::constrain` takes them; bundling
    // them would only rename `Surroundings`' fields.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        world: &World,
        hull: &Hull,
        floor: &Floor,
        surface_z_m: f64,
        s: &VehicleState,
        touches: &[Contact],
        time_s: f64,
    ) -> Vec<ContactEvent> {
        self.engaged.retain(|&w| {
            touches.iter().any(|t| t.with == w)
                || world.gap_m(w, hull, floor, surface_z_m, s) <= RELEASE_M
        });
        let mut new = Vec::new();
        for t in touches {
            if self.engaged.contains(&t.with) {
                continue;
            }
            self.engaged.push(t.with);
            self.count += 1;
            let e = ContactEvent {
                time_s,
                with: t.with,
                at_ned_m: t.at_ned_m,
                speed_mps: t.speed_mps,
            };
            if self.events.len() < MAX_EVENTS {
                self.events.push(e);
            }
            new.push(e);
        }
        new
    }

    /// Contacts since boot.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The first [`MAX_EVENTS`] contacts.
    pub fn events(&self) -> &[ContactEvent] {
        &self.events
    }

    /// Whether the hull is in contact with anything now.
    pub fn in_contact(&self) -> bool {
        !self.engaged.is_empty()
    }
}
