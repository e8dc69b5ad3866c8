//! The viewer's camera: orbit around a target, pan, dolly and fly, starting from a scene camera.

use glam::{Quat, Vec3};

use crate::geometry::Aabb;
use crate::scene::Camera;

/// A camera that orbits `target`, with the scene camera's up vector as the world's up.
pub struct OrbitCamera {
    /// Kept exactly as given until the first motion, so the first frames match `strahl render`.
    camera: Camera,
    target: Vec3,
    world_up: Vec3,
    /// The scene's size: the unit of panning and flying.
    scale: f32,
}

impl OrbitCamera {
    /// Starts at `camera`, orbiting the point straight ahead at the depth of the scene's centre.
    pub fn new(camera: Camera, bounds: Aabb) -> OrbitCamera {
        let scale = bounds.extent().length().max(1e-3);
        let centre = 0.5 * (bounds.min + bounds.max);
        let depth = (centre - camera.position).dot(camera.forward).max(0.1 * scale);
        OrbitCamera { camera, target: camera.position + camera.forward * depth, world_up: camera.up.normalize(), scale }
    }

    /// The camera to render with.
    pub fn camera(&self) -> Camera {
        self.camera
    }

    /// The scene's size (the diagonal of its bounds).
    pub fn scale(&self) -> f32 {
        self.scale
    }

    fn look_from(&mut self, position: Vec3) {
        let forward = (self.target - position).normalize();
        let right = forward.cross(self.world_up).normalize();
        if !right.is_finite() {
            return; // looking straight along the up axis: keep the last camera
        }
        self.camera = Camera { position, forward, up: right.cross(forward), yfov: self.camera.yfov };
    }

    /// Rotates around the target by a mouse drag of (dx, dy) pixels.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        let offset = self.camera.position - self.target;
        let yaw = Quat::from_axis_angle(self.world_up, -dx * 0.005);
        let right = self.camera.forward.cross(self.world_up).normalize();
        let pitch = Quat::from_axis_angle(right, -dy * 0.005);
        let turned = pitch * (yaw * offset);
        // Stop short of the poles, where the view would flip.
        if turned.normalize().dot(self.world_up).abs() < 0.995 {
            self.look_from(self.target + turned);
        } else {
            self.look_from(self.target + yaw * offset);
        }
    }

    /// Moves camera and target sideways and up by a drag of (dx, dy) pixels.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let distance = (self.camera.position - self.target).length();
        let right = self.camera.forward.cross(self.camera.up);
        let delta = (-right * dx + self.camera.up * dy) * distance * 0.002;
        self.target += delta;
        self.camera.position += delta;
    }

    /// Moves towards (negative) or away from (positive) the target, by a factor of e^amount.
    pub fn dolly(&mut self, amount: f32) {
        let offset = (self.camera.position - self.target) * amount.exp();
        if offset.length() > 1e-4 * self.scale {
            self.camera.position = self.target + offset;
        }
    }

    /// Flies camera and target by `local` = (right, up, forward) in world units.
    pub fn fly(&mut self, local: Vec3) {
        let right = self.camera.forward.cross(self.camera.up);
        let delta = right * local.x + self.camera.up * local.y + self.camera.forward * local.z;
        self.target += delta;
        self.camera.position += delta;
    }
}
