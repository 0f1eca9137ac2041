//! An orbit camera (target, azimuth, elevation, distance) and the framing that picks a figure's
//! view: the travel direction runs left to right, and everything drawn fits with a margin.

use glam::{Mat4, Vec2, Vec3};

/// Vertical field of view: narrow enough that ghosts far apart keep their size.
pub const FOV_Y: f32 = 30.0 * std::f32::consts::PI / 180.0;

/// A camera orbiting `target`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point looked at.
    pub target: Vec3,
    /// Azimuth (radians) of the eye around the Y axis; 0 puts the eye on +Z.
    pub azimuth: f32,
    /// Elevation (radians) of the eye above the ground plane.
    pub elevation: f32,
    /// Distance from the target to the eye.
    pub distance: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            target: Vec3::new(0.0, 0.9, 0.0),
            azimuth: 0.0,
            elevation: 20f32.to_radians(),
            distance: 5.0,
        }
    }
}

impl OrbitCamera {
    /// Unit vector from the target to the eye.
    #[must_use]
    pub fn back(&self) -> Vec3 {
        let (se, ce) = self.elevation.sin_cos();
        let (sa, ca) = self.azimuth.sin_cos();
        Vec3::new(ce * sa, se, ce * ca)
    }

    /// The eye position.
    #[must_use]
    pub fn eye(&self) -> Vec3 {
        self.target + self.back() * self.distance
    }

    /// Camera basis: right, up, forward (forward points from the eye into the scene).
    #[must_use]
    pub fn basis(&self) -> (Vec3, Vec3, Vec3) {
        let f = -self.back();
        let r = f.cross(Vec3::Y).normalize_or(Vec3::X);
        let u = r.cross(f);
        (r, u, f)
    }

    /// World to clip space for a viewport of `aspect` = width / height.
    #[must_use]
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let near = (self.distance * 0.01).clamp(0.01, 0.5);
        let far = self.distance * 20.0 + 50.0;
        // wgpu's clip space: depth 0..1, Y up (glam's "directx" convention).
        let proj = glam::camera::rh::proj::directx::perspective(FOV_Y, aspect.max(1e-3), near, far);
        let view = glam::camera::rh::view::look_at_mat4(self.eye(), self.target, Vec3::Y);
        proj * view
    }

    /// Turns the camera: `dx`, `dy` in radians.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.azimuth -= dx;
        self.elevation = (self.elevation + dy).clamp(-0.2, 1.5);
    }

    /// Moves the target in the view plane; `dx`, `dy` are fractions of the viewport height.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let (r, u, _) = self.basis();
        let scale = 2.0 * self.distance * (FOV_Y * 0.5).tan();
        self.target += (-r * dx + u * dy) * scale;
    }

    /// Multiplies the distance by `factor`.
    pub fn zoom(&mut self, factor: f32) {
        self.distance = (self.distance * factor).clamp(0.2, 500.0);
    }

    /// A camera at `azimuth`/`elevation` that shows all `points` in a viewport of `aspect`,
    /// filling `fill` (0..1) of the tighter dimension.
    #[must_use]
    pub fn fit(points: &[Vec3], azimuth: f32, elevation: f32, aspect: f32, fill: f32) -> Self {
        let mut cam = Self {
            target: Vec3::ZERO,
            azimuth,
            elevation,
            distance: 1.0,
        };
        if points.is_empty() {
            return Self::default();
        }
        let lo = points
            .iter()
            .fold(Vec3::splat(f32::INFINITY), |a, p| a.min(*p));
        let hi = points
            .iter()
            .fold(Vec3::splat(f32::NEG_INFINITY), |a, p| a.max(*p));
        cam.target = (lo + hi) * 0.5;
        let ty = (FOV_Y * 0.5).tan() * fill;
        let tx = ty * aspect;
        let (r, u, f) = cam.basis();
        for _ in 0..4 {
            // Distance so every point projects inside the frame.
            let mut d: f32 = 0.5;
            for p in points {
                let q = *p - cam.target;
                let (x, y, z) = (q.dot(r), q.dot(u), q.dot(f));
                d = d.max(x.abs() / tx - z).max(y.abs() / ty - z);
            }
            cam.distance = d;
            // Centre the projected extent.
            let (mut xmin, mut xmax, mut ymin, mut ymax) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
            for p in points {
                let q = *p - cam.target;
                let depth = (d + q.dot(f)).max(1e-3);
                let (x, y) = (q.dot(r) / depth, q.dot(u) / depth);
                xmin = xmin.min(x);
                xmax = xmax.max(x);
                ymin = ymin.min(y);
                ymax = ymax.max(y);
            }
            cam.target += r * ((xmin + xmax) * 0.5 * d) + u * ((ymin + ymax) * 0.5 * d);
        }
        cam
    }
}

/// The azimuth that shows a path side-on, travelling left to right: the principal horizontal
/// axis of `path`, or the body's front (3/4 view) when the path barely moves.
/// Returns the azimuth and how two-dimensional the path is (minor/major spread, 0..1).
#[must_use]
pub fn side_on_azimuth(path: &[Vec3], facing: Option<Vec3>) -> (f32, f32) {
    let n = path.len().max(1) as f32;
    let mean = path.iter().fold(Vec2::ZERO, |a, p| a + Vec2::new(p.x, p.z)) / n;
    let (mut sxx, mut sxz, mut szz) = (0.0f32, 0.0f32, 0.0f32);
    for p in path {
        let d = Vec2::new(p.x, p.z) - mean;
        sxx += d.x * d.x;
        sxz += d.x * d.y;
        szz += d.y * d.y;
    }
    sxx /= n;
    sxz /= n;
    szz /= n;
    // Eigen-decomposition of the 2x2 covariance.
    let tr = sxx + szz;
    let det = sxx * szz - sxz * sxz;
    let disc = (tr * tr * 0.25 - det).max(0.0).sqrt();
    let (l1, l2) = (tr * 0.5 + disc, (tr * 0.5 - disc).max(0.0));
    let major = l1.sqrt();
    if major < 0.15 || path.len() < 2 {
        // In place: look at the front of the body from 35 degrees to its side.
        let f = facing.unwrap_or(Vec3::Z);
        let az = f.x.atan2(f.z) + 35f32.to_radians();
        return (az, 0.0);
    }
    let mut axis = if sxz.abs() > 1e-9 {
        Vec2::new(l1 - szz, sxz).normalize()
    } else if sxx >= szz {
        Vec2::X
    } else {
        Vec2::Y
    };
    let first = path[0];
    let last = path[path.len() - 1];
    let travel = Vec2::new(last.x - first.x, last.z - first.z);
    if axis.dot(travel) < 0.0 {
        axis = -axis;
    }
    // Right = axis, so the eye direction is (-axis.z, axis.x) in xz.
    let az = (-axis.y).atan2(axis.x);
    (az, (l2.sqrt() / major).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fitted_points_project_inside_the_frame() {
        let pts: Vec<Vec3> = (0..50)
            .map(|i| Vec3::new(i as f32 * 0.1, (i % 7) as f32 * 0.3, (i % 5) as f32 * 0.2))
            .collect();
        for aspect in [0.5, 1.0, 16.0 / 9.0] {
            let cam = OrbitCamera::fit(&pts, 0.7, 0.4, aspect, 0.9);
            let vp = cam.view_proj(aspect);
            let mut max = 0.0f32;
            for p in &pts {
                let c = vp * p.extend(1.0);
                let ndc = c.truncate() / c.w;
                max = max.max(ndc.x.abs()).max(ndc.y.abs());
                assert!(ndc.x.abs() <= 0.92 && ndc.y.abs() <= 0.92, "{ndc:?}");
            }
            // ... and fill it: the farthest point reaches close to the margin.
            assert!(max > 0.85, "{max}");
        }
    }

    #[test]
    fn travel_runs_left_to_right() {
        // Walking along -X: the camera's right must point along -X.
        let path: Vec<Vec3> = (0..20)
            .map(|i| Vec3::new(-0.2 * i as f32, 0.9, 0.05 * (i % 2) as f32))
            .collect();
        let (az, _) = side_on_azimuth(&path, None);
        let cam = OrbitCamera {
            azimuth: az,
            ..OrbitCamera::default()
        };
        let (r, _, _) = cam.basis();
        assert!(r.dot(-Vec3::X) > 0.99, "{r:?}");
    }
}
