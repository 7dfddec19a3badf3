//! An orbit camera: yaw and pitch about a target point, a distance, a
//! vertical field of view. World axes are the model's: z up.

use glam::{Mat4, Vec3};

/// An orbit/pan/zoom camera (lengths in metres, angles in radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point orbited about (m).
    pub target_m: Vec3,
    /// Angle about the world z axis (rad).
    pub yaw_rad: f32,
    /// Elevation above the xy plane (rad), kept inside (-pi/2, pi/2).
    pub pitch_rad: f32,
    /// Distance from the eye to the target (m).
    pub distance_m: f32,
    /// Vertical field of view (rad).
    pub fov_y_rad: f32,
}

impl OrbitCamera {
    /// A camera looking at a box `[min, max]` (m) from the front and above,
    /// far enough away to see all of it.
    pub fn framing(min: [f32; 3], max: [f32; 3]) -> Self {
        let (min, max) = (Vec3::from(min), Vec3::from(max));
        let radius = ((max - min).length() * 0.5).max(1e-3);
        let fov_y_rad = 40f32.to_radians();
        Self {
            target_m: (min + max) * 0.5,
            yaw_rad: -90f32.to_radians(),
            pitch_rad: 35f32.to_radians(),
            distance_m: radius / (fov_y_rad * 0.5).sin() * 1.05,
            fov_y_rad,
        }
    }

    /// The eye position (m).
    pub fn eye(&self) -> Vec3 {
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        self.target_m + self.distance_m * Vec3::new(cp * cy, cp * sy, sp)
    }

    /// Unit vector from the eye towards the target.
    pub fn forward(&self) -> Vec3 {
        (self.target_m - self.eye()).normalize()
    }

    /// Unit vector to the right of the view.
    pub fn right(&self) -> Vec3 {
        self.forward().cross(Vec3::Z).normalize()
    }

    /// Unit vector up in the view.
    pub fn up(&self) -> Vec3 {
        self.right().cross(self.forward()).normalize()
    }

    /// The view matrix (world to eye).
    pub fn view(&self) -> Mat4 {
        look_at_rh(self.eye(), self.target_m, Vec3::Z)
    }

    /// The projection for a viewport of aspect `width / height`, depth 0..1.
    pub fn projection(&self, aspect: f32) -> Mat4 {
        let near = (self.distance_m * 0.01).max(1e-4);
        let far = self.distance_m * 20.0 + 1.0;
        perspective_rh(self.fov_y_rad, aspect.max(1e-3), near, far)
    }

    /// Orbits by a drag of `dx`, `dy` points.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.yaw_rad -= dx * 0.008;
        self.pitch_rad = (self.pitch_rad + dy * 0.008).clamp(-1.55, 1.55);
    }

    /// Metres per point at distance `depth_m` from the eye in a viewport
    /// `height_pt` points tall.
    pub fn metres_per_point(&self, depth_m: f32, height_pt: f32) -> f32 {
        2.0 * depth_m.max(1e-4) * (self.fov_y_rad * 0.5).tan() / height_pt.max(1.0)
    }

    /// Moves the target in the view plane by a drag of `dx`, `dy` points.
    pub fn pan(&mut self, dx: f32, dy: f32, height_pt: f32) {
        let s = self.metres_per_point(self.distance_m, height_pt);
        self.target_m += (-dx * self.right() + dy * self.up()) * s;
    }

    /// Zooms by a factor (`> 1` moves closer).
    pub fn zoom(&mut self, factor: f32) {
        self.distance_m = (self.distance_m / factor.max(1e-3)).clamp(1e-3, 1e3);
    }

    /// The world displacement (m) of a point at `point_m` that follows a
    /// drag of `dx`, `dy` points in the view plane through that point.
    pub fn drag_in_view_plane(&self, point_m: Vec3, dx: f32, dy: f32, height_pt: f32) -> Vec3 {
        let depth = (point_m - self.eye()).dot(self.forward());
        let s = self.metres_per_point(depth, height_pt);
        (dx * self.right() - dy * self.up()) * s
    }
}

/// A right-handed view matrix: eye at `eye`, looking at `target`.
fn look_at_rh(eye: Vec3, target: Vec3, up: Vec3) -> Mat4 {
    let f = (target - eye).normalize();
    let s = f.cross(up).normalize();
    let u = s.cross(f);
    Mat4::from_cols(
        glam::Vec4::new(s.x, u.x, -f.x, 0.0),
        glam::Vec4::new(s.y, u.y, -f.y, 0.0),
        glam::Vec4::new(s.z, u.z, -f.z, 0.0),
        glam::Vec4::new(-s.dot(eye), -u.dot(eye), f.dot(eye), 1.0),
    )
}

/// A right-handed perspective projection with depth 0 (near) to 1 (far).
fn perspective_rh(fov_y_rad: f32, aspect: f32, near: f32, far: f32) -> Mat4 {
    let h = 1.0 / (0.5 * fov_y_rad).tan();
    let w = h / aspect;
    let r = far / (near - far);
    Mat4::from_cols(
        glam::Vec4::new(w, 0.0, 0.0, 0.0),
        glam::Vec4::new(0.0, h, 0.0, 0.0),
        glam::Vec4::new(0.0, 0.0, r, -1.0),
        glam::Vec4::new(0.0, 0.0, r * near, 0.0),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_looks_at_the_centre_from_outside() {
        let c = OrbitCamera::framing([0.0; 3], [0.2, 0.1, 0.05]);
        assert!((c.target_m - Vec3::new(0.1, 0.05, 0.025)).length() < 1e-6);
        assert!((c.eye() - c.target_m).length() > 0.1);
        // The centre projects to the middle of the viewport.
        let clip = c.projection(1.5) * c.view() * c.target_m.extend(1.0);
        assert!((clip.x / clip.w).abs() < 1e-5 && (clip.y / clip.w).abs() < 1e-5);
        let z = clip.z / clip.w;
        assert!(z > 0.0 && z < 1.0);
    }

    #[test]
    fn dragging_right_moves_right_on_screen() {
        let c = OrbitCamera::framing([0.0; 3], [0.2, 0.1, 0.05]);
        let p = c.target_m;
        let d = c.drag_in_view_plane(p, 100.0, 0.0, 500.0);
        let vp = c.projection(1.0) * c.view();
        let a = vp * p.extend(1.0);
        let b = vp * (p + d).extend(1.0);
        assert!(b.x / b.w > a.x / a.w + 0.1);
        assert!(((b.y / b.w) - (a.y / a.w)).abs() < 1e-4);
        // Dragging down (positive dy) moves down on screen.
        let d = c.drag_in_view_plane(p, 0.0, 100.0, 500.0);
        let b = vp * (p + d).extend(1.0);
        assert!(b.y / b.w < a.y / a.w - 0.1);
    }
}
