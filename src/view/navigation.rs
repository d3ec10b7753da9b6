//! Where an interactive view stands and how input moves it: an orbit around a target (turn,
//! pan, zoom, fit to the scene) or the view through one frame's camera (next / previous). Pure
//! geometry, no window: a window or an embedding app feeds it pointer moves in pixels.

use anyhow::{Result, bail};
use glam::DVec3;

use super::camera::{Bounds, OrbitFrame, Pinhole, ViewCamera, fit_distance};
use super::render::ViewChoice;
use super::scene_data::{FrameCamera, SceneData};

/// Degrees of azimuth or elevation per pixel dragged.
pub const DEGREES_PER_PIXEL: f64 = 0.3;
/// Elevation stops short of straight up or down, where azimuth loses its meaning.
const MAX_ELEVATION: f64 = 89.0;

#[derive(Debug, Clone)]
pub struct Navigator {
    cameras: Vec<FrameCamera>,
    frame: OrbitFrame,
    bounds: Bounds,
    /// The point the orbit turns around and looks at.
    pub target: DVec3,
    /// From the eye to the target.
    pub distance: f64,
    /// Degrees, in the first camera's frame (see [`ViewCamera::orbit`]).
    pub azimuth: f64,
    pub elevation: f64,
    through: Option<usize>,
}

impl Navigator {
    /// Starting at `view` for a target of `size` pixels: the same camera
    /// [`super::RenderOptions::camera`] gives for that size (for [`ViewChoice::Camera`], when
    /// `size` has the photo's shape).
    pub fn new(scene: &SceneData, view: ViewChoice, size: (u32, u32)) -> Result<Navigator> {
        let Some(first) = scene.cameras.first() else {
            bail!(
                "{} lists no frames",
                scene.dir.join("cameras.json").display()
            );
        };
        let bounds = Bounds::of_scene(scene);
        let mut nav = Navigator {
            cameras: scene.cameras.clone(),
            frame: OrbitFrame::of(first),
            bounds,
            target: bounds.centre,
            distance: fit_distance(bounds, size.0.max(1), size.1.max(1)),
            azimuth: super::camera::PREVIEW_AZIMUTH,
            elevation: super::camera::PREVIEW_ELEVATION,
            through: None,
        };
        match view {
            ViewChoice::Preview => {}
            ViewChoice::Orbit { azimuth, elevation } => {
                nav.azimuth = azimuth;
                nav.elevation = elevation;
            }
            ViewChoice::Camera(k) => nav.look_through(k)?,
        }
        Ok(nav)
    }

    /// The camera to draw a `width × height` target with.
    pub fn camera(&self, width: u32, height: u32) -> ViewCamera {
        let (width, height) = (width.max(1), height.max(1));
        match self.through {
            Some(k) => ViewCamera::through_fitted(&self.cameras[k], width, height),
            None => ViewCamera::orbit_at(
                &self.cameras[0],
                self.target,
                self.distance,
                self.azimuth,
                self.elevation,
                width,
                height,
            ),
        }
    }

    /// The frame looked through, if the view has not moved since.
    pub fn through(&self) -> Option<usize> {
        self.through
    }

    pub fn frame_count(&self) -> usize {
        self.cameras.len()
    }

    /// Looks through frame `k`'s camera. The orbit is set to stand at that camera looking the
    /// same way, so that turning or panning from here starts where the picture is.
    pub fn look_through(&mut self, k: usize) -> Result<()> {
        let Some(cam) = self.cameras.get(k) else {
            bail!(
                "camera {k} does not exist: there are frames 0–{}",
                self.cameras.len() - 1
            );
        };
        let eye = cam.center();
        let dir = cam.rotation.row(2);
        // The target stays at the scene's depth along the view, never at the eye itself.
        let depth = (self.bounds.centre - eye).dot(dir);
        self.distance = depth.max(0.1 * self.bounds.radius);
        self.target = eye + self.distance * dir;
        (self.azimuth, self.elevation) = self.frame.angles(dir);
        self.elevation = self.elevation.clamp(-MAX_ELEVATION, MAX_ELEVATION);
        self.through = Some(k);
        Ok(())
    }

    /// Through the next frame's camera (the first, from an orbit), wrapping around.
    pub fn next_camera(&mut self) {
        let k = self.through.map_or(0, |k| (k + 1) % self.cameras.len());
        self.look_through(k).expect("a listed frame");
    }

    /// Through the previous frame's camera (the last, from an orbit), wrapping around.
    pub fn previous_camera(&mut self) {
        let n = self.cameras.len();
        let k = self.through.map_or(n - 1, |k| (k + n - 1) % n);
        self.look_through(k).expect("a listed frame");
    }

    /// Turns the orbit by a drag of `dx, dy` pixels: right turns the scene right, down shows
    /// it more from above.
    pub fn turn(&mut self, dx: f64, dy: f64) {
        self.through = None;
        self.azimuth = (self.azimuth - dx * DEGREES_PER_PIXEL).rem_euclid(360.0);
        self.elevation =
            (self.elevation + dy * DEGREES_PER_PIXEL).clamp(-MAX_ELEVATION, MAX_ELEVATION);
    }

    /// Slides the target by a drag of `dx, dy` pixels on a `width × height` target, so that what
    /// is at the target's depth follows the pointer.
    pub fn pan(&mut self, dx: f64, dy: f64, size: (u32, u32)) {
        let cam = self.camera(size.0, size.1);
        self.through = None;
        let pinhole = Pinhole::centred(
            size.0.max(1),
            size.1.max(1),
            super::camera::ORBIT_FOV_Y_DEGREES.to_radians(),
        );
        let per_pixel = self.distance / pinhole.fy;
        let (right, down) = (cam.rotation.row(0), cam.rotation.row(1));
        self.target -= per_pixel * (dx * right + dy * down);
    }

    /// Moves towards the target (`factor` < 1) or away from it (> 1).
    pub fn zoom(&mut self, factor: f64) {
        if !(factor.is_finite() && factor > 0.0) {
            return;
        }
        self.through = None;
        let r = self.bounds.radius;
        self.distance = (self.distance * factor).clamp(1e-4 * r, 1e3 * r);
    }

    /// Back to the whole scene in a `width × height` target: the orbit's target at the scene's
    /// centre, far enough for all of it to fit; the direction of view stays.
    pub fn fit(&mut self, size: (u32, u32)) {
        self.through = None;
        self.target = self.bounds.centre;
        self.distance = fit_distance(self.bounds, size.0.max(1), size.1.max(1));
    }
}
